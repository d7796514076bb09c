//! A local worker: started by the coordinator's iceoryx2 link as `hmas worker --config FILE`
//! with `HMAS_IPC_PREFIX` / `HMAS_IPC_WORKER_ID` in its environment (or `--prefix` /
//! `--worker-id`). It loads the config, builds the evaluator once, presents `PROTOCOL_VERSION`
//! and the config's model hash to the coordinator, then answers candidates until told to stop,
//! orphaned, or sent SIGINT/SIGTERM.

use core::time::Duration;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use hmas_model::evaluator::Evaluator;
use hmas_proto::{hex, Candidate, Hello, Outcome, PROTOCOL_VERSION};
use hmas_transport::ipc::services::{self, coord_event, worker_event};
use hmas_transport::wire::to_wire;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

/// How often an idle worker checks that its coordinator is still there.
const LIVENESS_TICK: Duration = Duration::from_millis(200);
/// How long a worker waits for the coordinator's answer to its hello.
const HANDSHAKE_TIMEOUT: Duration = Duration::from_secs(10);

/// Why [`run_worker`] returned an error.
#[derive(Debug)]
enum WorkerError {
    /// The coordinator refused this worker; the message names both sides.
    Refused(String),
    /// The coordinator did not answer the hello in time.
    HandshakeTimeout,
    /// An iceoryx2 operation failed.
    Ipc(String),
}

impl core::fmt::Display for WorkerError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Refused(m) => write!(f, "refused by coordinator: {m}"),
            Self::HandshakeTimeout => write!(
                f,
                "coordinator did not answer the hello within {HANDSHAKE_TIMEOUT:?}"
            ),
            Self::Ipc(m) => write!(f, "iceoryx2: {m}"),
        }
    }
}

impl WorkerError {
    fn exit_code(&self) -> ExitCode {
        match self {
            Self::Ipc(_) => ExitCode::from(1),
            Self::Refused(_) => ExitCode::from(3),
            Self::HandshakeTimeout => ExitCode::from(4),
        }
    }
}

fn ipc<E: core::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> WorkerError {
    move |e| WorkerError::Ipc(format!("{what}: {e:?}"))
}

/// A local worker's orders, as the `hmas worker` command received them.
#[derive(Debug, Clone, Default)]
pub struct LocalOptions {
    /// The run's configuration file (its model hash must match the coordinator's).
    pub config: PathBuf,
    /// iceoryx2 service prefix of the run (default: `$HMAS_IPC_PREFIX`, set by the coordinator).
    pub prefix: Option<String>,
    /// Worker slot id (default: `$HMAS_IPC_WORKER_ID`).
    pub worker_id: Option<u32>,
    /// Protocol version announced in the hello (tests of the refusal only).
    pub protocol_version: Option<u32>,
    /// Stop answering after this many evaluations (tests of the hung-worker handling only).
    pub hang_after: Option<u64>,
    /// Answer wrongly (tests of the coordinator's checks only).
    pub lie: Option<crate::Lie>,
}

/// Serves one coordinator until it says stop, disappears, or the process gets SIGINT/SIGTERM.
/// Exit codes: 0 stopped normally, 1 iceoryx2 failure, 2 bad arguments / config, 3 refused by
/// the coordinator (version or config mismatch), 4 handshake timeout.
pub fn serve(opts: LocalOptions) -> ExitCode {
    // iceoryx2 warns once per process that no config file exists; IOX2_LOG_LEVEL overrides.
    set_log_level_from_env_or(LogLevel::Error);
    let config_path = opts.config.clone();
    let prefix = match opts
        .prefix
        .or_else(|| std::env::var(services::ENV_PREFIX).ok())
    {
        Some(p) => p,
        None => {
            eprintln!(
                "hmas worker: no service prefix: pass --prefix or set {} (the coordinator does), \
                 or pass --nats URL for a remote worker",
                services::ENV_PREFIX
            );
            return ExitCode::from(2);
        }
    };
    let worker_id = match opts.worker_id {
        Some(id) => id,
        None => match std::env::var(services::ENV_WORKER_ID).map(|v| v.parse::<u32>()) {
            Ok(Ok(id)) => id,
            Ok(Err(_)) => {
                eprintln!("hmas worker: {} is not a u32", services::ENV_WORKER_ID);
                return ExitCode::from(2);
            }
            Err(_) => {
                eprintln!(
                    "hmas worker: no worker id: pass --worker-id or set {} (the coordinator does)",
                    services::ENV_WORKER_ID
                );
                return ExitCode::from(2);
            }
        },
    };
    let config = match crate::load_config(&config_path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("hmas worker {worker_id}: {e}");
            return ExitCode::from(2);
        }
    };
    let evaluator = match Evaluator::from_config(&config) {
        Ok(e) => e,
        Err(e) => {
            eprintln!(
                "hmas worker {worker_id}: cannot build the evaluator from {}: {e}",
                config_path.display()
            );
            return ExitCode::from(2);
        }
    };
    let mut hello = Hello::new(
        hmas_model::evaluator::evaluation_identity(&config, &evaluator),
        worker_id,
    );
    if let Some(v) = opts.protocol_version {
        hello.protocol_version = v;
    }
    let mut done = 0u64;
    match run_worker(&prefix, worker_id, hello, |c| {
        crate::hang_if_asked(opts.hang_after, done);
        done += 1;
        to_wire(&crate::evaluate_as_asked(&evaluator, c, opts.lie))
    }) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hmas worker {worker_id}: {e}");
            e.exit_code()
        }
    }
}

/// Run one worker until the coordinator sends stop, disappears, or the process gets
/// SIGINT/SIGTERM.
///
/// `eval` computes the physics; `run_id`, `generation`, `index`, `worker_id` and `eval_ns` of the
/// returned outcome are overwritten here.
fn run_worker<F: FnMut(&Candidate) -> Outcome>(
    service_prefix: &str,
    worker_id: u32,
    hello: Hello,
    mut eval: F,
) -> Result<(), WorkerError> {
    let node_name = NodeName::new(&format!("hmas-worker-{worker_id}")).map_err(ipc("node name"))?;
    let node = NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(ipc("create node"))?;
    let name = |s: String| services::service_name(&s).map_err(WorkerError::Ipc);

    // 1. Our wake-up listener first: notifications sent before it exists would be lost.
    let wake_service = node
        .service_builder(&name(services::wake_name(service_prefix, worker_id))?)
        .event()
        .open()
        .map_err(ipc("open wake event service"))?;
    let listener = wake_service
        .listener_builder()
        .create()
        .map_err(ipc("create listener"))?;

    let coord_service = node
        .service_builder(&name(services::coord_events_name(service_prefix))?)
        .event()
        .open()
        .map_err(ipc("open coordinator event service"))?;
    let coord = coord_service
        .notifier_builder()
        .create()
        .map_err(ipc("create notifier"))?;

    // 2. Handshake.
    let hello_service = services::hello_open(&node, &name(services::hello_name(service_prefix))?)
        .open()
        .map_err(ipc("open hello service"))?;
    let hello_client = hello_service
        .client_builder()
        .create()
        .map_err(ipc("create hello client"))?;
    let pending = hello_client.send_copy(hello).map_err(ipc("send hello"))?;
    coord
        .notify_with_custom_event_id(coord_event::HELLO)
        .map_err(ipc("notify hello"))?;
    let deadline = Instant::now() + HANDSHAKE_TIMEOUT;
    let mut stop = false;
    let welcome = loop {
        if let Some(resp) = pending.receive().map_err(ipc("receive welcome"))? {
            break *resp;
        }
        if stop {
            // The coordinator shut down (e.g. after refusing another worker) before answering.
            return Ok(());
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(WorkerError::HandshakeTimeout);
        }
        listener
            .timed_wait(
                |e| stop |= e.id == worker_event::STOP,
                left.min(LIVENESS_TICK),
            )
            .map_err(ipc("wait for welcome"))?;
    };
    drop(pending);
    drop(hello_client);
    if !welcome.is_accepted() {
        return Err(WorkerError::Refused(format!(
            "{} (worker: protocol {}, config {}; coordinator: protocol {}, config {}); a config \
                 hash covers the model and the bits of one evaluation: another config, another \
                 hmas build or other machine arithmetic all differ",
            welcome.reason_str(),
            hello.protocol_version,
            hex(&hello.config_hash),
            welcome.protocol_version,
            hex(&welcome.config_hash),
        )));
    }
    debug_assert_eq!(welcome.protocol_version, PROTOCOL_VERSION);

    // 3. Work service; the coordinator dispatches once it sees our server.
    let work_service = services::work_open(
        &node,
        &name(services::work_name(service_prefix, worker_id))?,
    )
    .open()
    .map_err(ipc("open work service"))?;
    let server = work_service
        .server_builder()
        .create()
        .map_err(ipc("create server"))?;
    coord
        .notify_with_custom_event_id(coord_event::READY)
        .map_err(ipc("notify ready"))?;

    // 4. Event loop.
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::HandleTerminationRequests)
        .create::<ipc::Service>()
        .map_err(ipc("create waitset"))?;
    let wake_guard = waitset
        .attach_notification(&listener)
        .map_err(ipc("attach listener"))?;
    let tick_guard = waitset
        .attach_interval(LIVENESS_TICK)
        .map_err(ipc("attach interval"))?;

    let mut failure: Option<WorkerError> = None;
    let mut serve = |stop: &mut bool| -> Result<(), WorkerError> {
        while let Some(request) = server.receive().map_err(ipc("receive request"))? {
            if !request.is_connected() {
                continue; // the coordinator gave up on this one (worker respawn / shutdown)
            }
            let c = *request.payload();
            let t0 = Instant::now();
            let mut out = eval(&c);
            out.eval_ns = u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX);
            out.run_id = c.run_id;
            out.generation = c.generation;
            out.index = c.index;
            out.worker_id = worker_id;
            match request.send_copy(out) {
                Ok(()) => {}
                // Cancelled while we evaluated (the coordinator dropped its pending response).
                Err(_) if !request.is_connected() => continue,
                Err(e) => return Err(WorkerError::Ipc(format!("send response: {e:?}"))),
            }
            drop(request);
            coord
                .notify_with_custom_event_id(coord_event::RESPONSE)
                .map_err(ipc("notify response"))?;
            // A stop that arrived meanwhile wins over the remaining queue.
            listener
                .try_wait(|e| *stop |= e.id == worker_event::STOP)
                .map_err(ipc("poll listener"))?;
            if *stop {
                break;
            }
        }
        Ok(())
    };

    while !stop {
        let result = waitset.wait_and_process_once(|id| {
            if id.has_event_from(&wake_guard) {
                if let Err(e) = listener.try_wait(|e| stop |= e.id == worker_event::STOP) {
                    failure = Some(WorkerError::Ipc(format!("listener: {e:?}")));
                    return CallbackProgression::Stop;
                }
            } else if id.has_event_from(&tick_guard) {
                // Orphan check: a coordinator killed with -9 leaves its client registered until
                // someone removes its stale resources.
                services::cleanup_dead_nodes();
                if work_service.dynamic_config().number_of_clients() == 0 {
                    stop = true;
                }
            }
            CallbackProgression::Continue
        });
        if let Some(e) = failure.take() {
            return Err(e);
        }
        match result {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => break,
            Ok(_) => {}
            Err(e) => return Err(WorkerError::Ipc(format!("waitset: {e:?}"))),
        }
        if stop {
            break;
        }
        // Drain on every wake-up (event or tick): never rely on a notification alone.
        serve(&mut stop)?;
    }
    Ok(())
}
