//! Service names, event ids and the service-builder settings shared by both sides.
//!
//! The coordinator *creates* every service (it owns the sizing); workers *open* them and only
//! insist on the settings whose violation would be a correctness problem (safe overflow off).

use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::Builder as EventBuilder;
use iceoryx2::service::builder::request_response::Builder as RrBuilder;

use hmas_proto::{Candidate, Hello, Outcome, Welcome};

/// Environment variables through which the pool tells a worker process who it is.
pub const ENV_PREFIX: &str = "HMAS_IPC_PREFIX";
pub const ENV_WORKER_ID: &str = "HMAS_IPC_WORKER_ID";

/// Events on `<prefix>/coord` (workers -> coordinator).
pub mod coord_event {
    use iceoryx2::prelude::EventId;
    /// A worker sent a response.
    pub const RESPONSE: EventId = EventId::new(1);
    /// A worker sent a hello request.
    pub const HELLO: EventId = EventId::new(2);
    /// A worker's server port exists; it is ready for requests.
    pub const READY: EventId = EventId::new(3);
    /// Emitted by iceoryx2 when a dead worker's notifier was cleaned up.
    pub const NOTIFIER_DEAD: EventId = EventId::new(4);
}

/// Events on `<prefix>/worker/<id>/wake` (coordinator -> one worker).
pub mod worker_event {
    use iceoryx2::prelude::EventId;
    /// Requests are available on the worker's request-response service.
    pub const REQUEST: EventId = EventId::new(1);
    /// Stop: finish and exit.
    pub const STOP: EventId = EventId::new(2);
    /// The welcome response to the worker's hello is available.
    pub const WELCOME: EventId = EventId::new(3);
}

pub const MAX_EVENT_ID: usize = 7;

pub fn coord_events_name(prefix: &str) -> String {
    format!("{prefix}/coord")
}
pub fn hello_name(prefix: &str) -> String {
    format!("{prefix}/hello")
}
pub fn work_name(prefix: &str, worker_id: u32) -> String {
    format!("{prefix}/worker/{worker_id}")
}
pub fn wake_name(prefix: &str, worker_id: u32) -> String {
    format!("{prefix}/worker/{worker_id}/wake")
}

pub type WorkBuilder = RrBuilder<Candidate, (), Outcome, (), ipc::Service>;
pub type HelloBuilder = RrBuilder<Hello, (), Welcome, (), ipc::Service>;

/// Settings both sides agree on for request-response services: no silent overwrite.
fn strict<Req, Resp>(
    b: RrBuilder<Req, (), Resp, (), ipc::Service>,
) -> RrBuilder<Req, (), Resp, (), ipc::Service>
where
    Req: core::fmt::Debug + ZeroCopySend,
    Resp: core::fmt::Debug + ZeroCopySend,
{
    b.enable_safe_overflow_for_requests(false)
        .enable_safe_overflow_for_responses(false)
        .enable_fire_and_forget_requests(false)
}

/// Per-worker work service, as opened by the worker.
pub fn work_open(node: &Node<ipc::Service>, name: &ServiceName) -> WorkBuilder {
    strict(
        node.service_builder(name)
            .request_response::<Candidate, Outcome>(),
    )
}

/// Per-worker work service, as created by the coordinator: one client (coordinator), one
/// server (worker) plus one slot each for a dead port awaiting cleanup.
pub fn work_create(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    max_in_flight: usize,
) -> WorkBuilder {
    work_open(node, name)
        .max_active_requests_per_client(max_in_flight)
        .max_loaned_requests(2)
        .max_response_buffer_size(2)
        .max_borrowed_responses_per_pending_response(2)
        .max_clients(2)
        .max_servers(2)
        .max_nodes(4)
}

pub fn hello_open(node: &Node<ipc::Service>, name: &ServiceName) -> HelloBuilder {
    strict(
        node.service_builder(name)
            .request_response::<Hello, Welcome>(),
    )
}

/// Hello service: the coordinator is the only server, every worker (and every dead worker not
/// yet cleaned up) is a client.
pub fn hello_create(node: &Node<ipc::Service>, name: &ServiceName, workers: usize) -> HelloBuilder {
    let ports = 2 * workers + 2;
    hello_open(node, name)
        .max_active_requests_per_client(1)
        .max_loaned_requests(1)
        .max_response_buffer_size(2)
        .max_clients(ports)
        .max_servers(1)
        .max_nodes(ports + 1)
}

/// `<prefix>/coord`: one listener (the coordinator's wake-up thread), a notifier per worker.
pub fn coord_events(
    node: &Node<ipc::Service>,
    name: &ServiceName,
    workers: usize,
) -> EventBuilder<ipc::Service> {
    let ports = 2 * workers + 2;
    node.service_builder(name)
        .event()
        .event_id_max_value(MAX_EVENT_ID)
        .max_listeners(2)
        .max_notifiers(ports)
        .max_nodes(ports + 2)
        .notifier_dead_event(coord_event::NOTIFIER_DEAD)
}

/// `<prefix>/worker/<id>/wake`: one notifier (coordinator), one listener (worker), plus dead
/// ports awaiting cleanup.
pub fn wake_events(node: &Node<ipc::Service>, name: &ServiceName) -> EventBuilder<ipc::Service> {
    node.service_builder(name)
        .event()
        .event_id_max_value(MAX_EVENT_ID)
        .max_listeners(3)
        .max_notifiers(2)
        .max_nodes(4)
}

pub fn service_name(s: &str) -> Result<ServiceName, String> {
    ServiceName::new(s).map_err(|e| format!("invalid service name {s:?}: {e:?}"))
}

/// Remove the resources of every dead iceoryx2 node on this machine (crashed workers or
/// coordinators of earlier runs). Returns the number of nodes cleaned.
pub fn cleanup_dead_nodes() -> usize {
    let mut cleaned = 0;
    let _ = Node::<ipc::Service>::list(Config::global_config(), |state| {
        if let NodeState::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                cleaned += 1;
            }
        }
        CallbackProgression::Continue
    });
    cleaned
}
