//! Wire types and the handshake of hmas.
