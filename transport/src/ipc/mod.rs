//! Local worker processes over iceoryx2: the service definitions both sides share
//! ([`services`]) and the coordinator's side ([`link`]). The worker's side is
//! `hmas_worker::local`.

pub mod link;
pub mod services;

pub use link::{IpcConfig, IpcLink, WorkerCommand, ENV_WORKER_BIN};
