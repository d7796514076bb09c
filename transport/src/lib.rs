//! hmas-transport: the links between the scheduler and the workers, as peers behind one
//! [`link::Link`] trait.
//!
//! * [`link`]: the trait, its events and the doorbell every link rings.
//! * [`inproc`]: evaluation threads in the coordinator's own process.
//! * [`ipc`] (feature `ipc`): local worker processes over iceoryx2 shared memory.
//! * [`nats`] (feature `nats`): remote worker hosts over NATS.
//! * [`wire`]: the evaluator's outcome in its wire form and back.
//!
//! Each transport module owns its dependencies behind its feature: a build without `nats` has no
//! tokio or async-nats, one without `ipc` no iceoryx2, and a NATS-only run creates no shared
//! memory.

pub mod inproc;
#[cfg(feature = "ipc")]
pub mod ipc;
pub mod link;
#[cfg(feature = "nats")]
pub mod nats;
pub mod wire;
