//! Remote worker hosts over NATS: connection settings and credentials ([`auth`]) and the
//! coordinator's side ([`link`]). The worker's side is `hmas_worker::remote`; subjects and
//! messages are `hmas_proto::nats`.

pub mod auth;
pub mod link;

pub use auth::{refuse_url_credentials, NatsAuth};
pub use link::{NatsLink, RemoteConfig, REMOTE_ID_BASE};
