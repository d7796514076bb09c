//! The iceoryx2 link: local worker processes (`hmas worker`, started from the coordinator's
//! own executable), each fed through its own request-response service.
//!
//! Services of one run (`<p>` = `<root>/<run id>`): `<p>/coord` (event, workers -> coordinator),
//! `<p>/hello` (request-response `Hello -> Welcome`, the coordinator is the only server), and
//! per worker `<p>/worker/<id>` (request-response `Candidate -> Outcome`, the worker is the
//! server) with `<p>/worker/<id>/wake` (event, coordinator -> worker).
//!
//! Wake-up path: a thread of this link listens on `<p>/coord` (with its own iceoryx2 node:
//! ports stay on the thread that made them) and rings the scheduler's doorbell; the ports that
//! send candidates and receive answers stay on the scheduler's thread.
//!
//! A worker must pass the handshake (same protocol version, same model hash) before it gets
//! work; a refusal is fatal. A worker that dies, or that the scheduler evicts, is killed, its
//! stale iceoryx2 resources removed and a new one started (announced `Ready` again).

use core::time::Duration;
use std::ffi::OsString;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::thread::JoinHandle;
use std::time::Instant;

use hmas_proto::{check_hello, Candidate, Hello, Outcome, Welcome, PROTOCOL_VERSION};
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::request_response::PortFactory as RrFactory;

use super::services::{self, worker_event};
use crate::link::{Doorbell, Link, LinkError, LinkEvent, LinkStats};

/// Environment variable naming another program to start as the worker (a wrapper script in
/// tests); it is started with the same arguments (`worker --config F`).
pub const ENV_WORKER_BIN: &str = "HMAS_WORKER_BIN";

/// Environment variables that must not reach a local worker: they would turn it into a NATS
/// worker, or hand it the coordinator's credentials.
const NATS_ENV: &[&str] = &[
    "HMAS_NATS_URL",
    "HMAS_NATS_USER",
    "HMAS_NATS_PASSWORD",
    "HMAS_NATS_TOKEN",
    "HMAS_NATS_NKEY",
    "HMAS_NATS_CREDS",
    "HMAS_NATS_TLS_CA",
    "HMAS_NATS_TLS_CERT",
    "HMAS_NATS_TLS_KEY",
    "HMAS_NATS_TLS",
];

/// How long the wake-up thread sleeps between checks of its stop flag.
const WAKER_TICK: Duration = Duration::from_millis(50);

type WorkFactory = RrFactory<ipc::Service, Candidate, (), Outcome, ()>;
type WorkClient = Client<ipc::Service, Candidate, (), Outcome, ()>;
type WorkPending = PendingResponse<ipc::Service, Candidate, (), Outcome, ()>;
type HelloFactory = RrFactory<ipc::Service, Hello, (), Welcome, ()>;
type HelloServer = Server<ipc::Service, Hello, (), Welcome, ()>;

/// How to start a worker process. The link adds `HMAS_IPC_PREFIX` and `HMAS_IPC_WORKER_ID`.
#[derive(Debug, Clone)]
pub struct WorkerCommand {
    pub program: PathBuf,
    pub args: Vec<OsString>,
    pub envs: Vec<(OsString, OsString)>,
}

impl WorkerCommand {
    pub fn new(program: impl Into<PathBuf>) -> Self {
        Self {
            program: program.into(),
            args: Vec::new(),
            envs: Vec::new(),
        }
    }

    /// `<this executable> worker --config <config_path>` (or `$HMAS_WORKER_BIN worker ...`):
    /// one executable to ship, nothing to discover.
    pub fn this_executable(config_path: &std::path::Path) -> Result<Self, LinkError> {
        let program = match std::env::var_os(ENV_WORKER_BIN) {
            Some(p) => PathBuf::from(p),
            None => std::env::current_exe()
                .map_err(|e| LinkError(format!("cannot locate the hmas executable: {e}")))?,
        };
        Ok(Self::new(program)
            .arg("worker")
            .arg("--config")
            .arg(config_path.as_os_str()))
    }

    pub fn arg(mut self, a: impl Into<OsString>) -> Self {
        self.args.push(a.into());
        self
    }

    pub fn env(mut self, k: impl Into<OsString>, v: impl Into<OsString>) -> Self {
        self.envs.push((k.into(), v.into()));
        self
    }
}

/// Size and tuning of an [`IpcLink`].
#[derive(Debug, Clone)]
pub struct IpcConfig {
    /// Number of worker processes (>= 1).
    pub workers: usize,
    /// Candidates queued at one worker at a time (1 = strict ping-pong).
    pub max_in_flight: usize,
    /// Time from spawn to "server ready" before a start counts as failed.
    pub startup_timeout: Duration,
    /// Consecutive failed starts of one worker slot before the link gives up.
    pub max_failed_starts: u32,
    /// First component of all service names (`<root>/<run id>/...`).
    pub service_root: String,
    /// If set, worker stdout/stderr go to `<dir>/worker-<id>.log` (appended across restarts);
    /// otherwise they are inherited.
    pub worker_log_dir: Option<PathBuf>,
}

impl Default for IpcConfig {
    fn default() -> Self {
        Self {
            workers: 1,
            max_in_flight: 4,
            startup_timeout: Duration::from_secs(10),
            max_failed_starts: 3,
            service_root: "hmas".to_owned(),
            worker_log_dir: None,
        }
    }
}

fn ipc<E: core::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> LinkError {
    move |e| LinkError(format!("iceoryx2: {what}: {e:?}"))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SlotState {
    Starting { since: Instant, welcomed: bool },
    Ready,
    Stopped,
}

struct InFlight {
    index: u32,
    pending: WorkPending,
}

struct Slot {
    id: u32,
    state: SlotState,
    child: Option<Child>,
    in_flight: Vec<InFlight>,
    failed_starts: u32,
    touched: bool,
    // ports before their factories
    client: WorkClient,
    wake: Notifier<ipc::Service>,
    work_service: WorkFactory,
    _wake_service: EventFactory<ipc::Service>,
}

impl Slot {
    /// Kill its process (if any) and forget its work: the slot is stopped until started again.
    fn stop(&mut self) {
        self.in_flight.clear();
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
        self.state = SlotState::Stopped;
    }
}

/// The thread that turns iceoryx2 notifications on `<p>/coord` into doorbell rings.
struct Waker {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Waker {
    fn start(service: String, doorbell: Arc<Doorbell>) -> Result<Self, LinkError> {
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let stop2 = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name("hmas-ipc-wake".into())
            .spawn(move || {
                let setup = || -> Result<_, LinkError> {
                    let node = NodeBuilder::new()
                        .name(&NodeName::new("hmas-coordinator-wake").map_err(ipc("node name"))?)
                        .signal_handling_mode(SignalHandlingMode::Disabled)
                        .create::<ipc::Service>()
                        .map_err(ipc("wake-up node"))?;
                    let svc = node
                        .service_builder(&services::service_name(&service).map_err(LinkError)?)
                        .event()
                        .open()
                        .map_err(ipc("open the coordinator event service"))?;
                    let listener = svc
                        .listener_builder()
                        .create()
                        .map_err(ipc("create listener"))?;
                    Ok((listener, svc, node))
                };
                let (listener, _svc, _node) = match setup() {
                    Ok(x) => {
                        let _ = ready_tx.send(Ok(()));
                        x
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return;
                    }
                };
                while !stop2.load(Ordering::Relaxed) {
                    let mut got = false;
                    match listener.timed_wait(|_| got = true, WAKER_TICK) {
                        Ok(_)
                        | Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => {}
                        Err(_) => std::thread::sleep(WAKER_TICK),
                    }
                    if got {
                        doorbell.ring();
                    }
                }
            })
            .map_err(|e| LinkError(format!("cannot start the iceoryx2 wake-up thread: {e}")))?;
        match ready_rx.recv_timeout(Duration::from_secs(10)) {
            Ok(Ok(())) => Ok(Self {
                stop,
                thread: Some(thread),
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(e)
            }
            Err(_) => {
                stop.store(true, Ordering::Relaxed);
                Err(LinkError(
                    "the iceoryx2 wake-up thread did not start within 10 s".into(),
                ))
            }
        }
    }
}

impl Drop for Waker {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Local worker processes over iceoryx2. Not `Send`: keep it on the thread that created it.
pub struct IpcLink {
    cfg: IpcConfig,
    worker: WorkerCommand,
    config_hash: [u8; 32],
    run_id: u64,
    prefix: String,
    slots: Vec<Slot>,
    stats: LinkStats,
    pending_events: Vec<LinkEvent>,
    doorbell: Arc<Doorbell>,
    shut_down: bool,
    // the wake-up thread, then ports, then services, then the node
    waker: Option<Waker>,
    hello_server: HelloServer,
    _hello_service: HelloFactory,
    _coord_service: EventFactory<ipc::Service>,
    _node: Node<ipc::Service>,
}

impl IpcLink {
    /// Clean stale resources of crashed runs, create all services, start the workers and wait
    /// until every one of them passed the handshake. `config_hash` is the coordinator's
    /// `evaluation_identity` of the run's config; workers presenting another one are refused.
    pub fn start(
        worker: WorkerCommand,
        config_hash: [u8; 32],
        run_id: u64,
        cfg: IpcConfig,
        doorbell: Arc<Doorbell>,
    ) -> Result<Self, LinkError> {
        if cfg.workers == 0 || cfg.max_in_flight == 0 || cfg.max_failed_starts == 0 {
            return Err(LinkError(
                "invalid iceoryx2 link: workers, max_in_flight and max_failed_starts must be >= 1"
                    .into(),
            ));
        }
        let workers = u32::try_from(cfg.workers)
            .map_err(|_| LinkError("invalid iceoryx2 link: too many workers".into()))?;
        let stats = LinkStats {
            dead_nodes_cleaned: services::cleanup_dead_nodes() as u64,
            ..LinkStats::default()
        };
        let prefix = format!("{}/{run_id:016x}", cfg.service_root);
        let node = NodeBuilder::new()
            .name(&NodeName::new("hmas-coordinator").map_err(ipc("node name"))?)
            // Signals belong to the caller, who calls `shutdown`.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(ipc("create node"))?;
        let name = |s: String| services::service_name(&s).map_err(LinkError);

        let coord_name = services::coord_events_name(&prefix);
        let coord_service = services::coord_events(&node, &name(coord_name.clone())?, cfg.workers)
            .create()
            .map_err(ipc("create coordinator event service"))?;
        let hello_service =
            services::hello_create(&node, &name(services::hello_name(&prefix))?, cfg.workers)
                .create()
                .map_err(ipc("create hello service"))?;
        let hello_server = hello_service
            .server_builder()
            .create()
            .map_err(ipc("create hello server"))?;

        let mut slots = Vec::with_capacity(cfg.workers);
        for id in 0..workers {
            let work_service = services::work_create(
                &node,
                &name(services::work_name(&prefix, id))?,
                cfg.max_in_flight,
            )
            .create()
            .map_err(ipc("create work service"))?;
            let client = work_service
                .client_builder()
                .max_active_requests(cfg.max_in_flight)
                .create()
                .map_err(ipc("create client"))?;
            let wake_service =
                services::wake_events(&node, &name(services::wake_name(&prefix, id))?)
                    .create()
                    .map_err(ipc("create wake event service"))?;
            let wake = wake_service
                .notifier_builder()
                .create()
                .map_err(ipc("create notifier"))?;
            slots.push(Slot {
                id,
                state: SlotState::Stopped,
                child: None,
                in_flight: Vec::new(),
                failed_starts: 0,
                touched: false,
                client,
                wake,
                work_service,
                _wake_service: wake_service,
            });
        }
        // The listener must exist before any worker can notify.
        let waker = Waker::start(coord_name, Arc::clone(&doorbell))?;
        let mut link = Self {
            cfg,
            worker,
            config_hash,
            run_id,
            prefix,
            slots,
            stats,
            pending_events: Vec::new(),
            doorbell,
            shut_down: false,
            waker: Some(waker),
            hello_server,
            _hello_service: hello_service,
            _coord_service: coord_service,
            _node: node,
        };
        for i in 0..link.slots.len() {
            if let Err(e) = link.start_slot(i, false) {
                link.shutdown(Duration::from_secs(2));
                return Err(e);
            }
        }
        if let Err(e) = link.wait_all_ready() {
            link.shutdown(Duration::from_secs(2));
            return Err(e);
        }
        Ok(link)
    }

    /// Service prefix of this run (`<root>/<run id>`).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    fn spawn_child(&self, id: u32) -> Result<Child, LinkError> {
        let mut cmd = Command::new(&self.worker.program);
        cmd.args(&self.worker.args);
        for k in NATS_ENV {
            cmd.env_remove(k);
        }
        cmd.envs(self.worker.envs.iter().map(|(k, v)| (k, v)))
            .env(services::ENV_PREFIX, &self.prefix)
            .env(services::ENV_WORKER_ID, id.to_string())
            .stdin(Stdio::null())
            // Own process group: a terminal Ctrl-C reaches only the coordinator, which then
            // stops the workers through `shutdown`.
            .process_group(0);
        if let Some(dir) = &self.cfg.worker_log_dir {
            let path = dir.join(format!("worker-{id}.log"));
            let open = || {
                std::fs::OpenOptions::new()
                    .create(true)
                    .append(true)
                    .open(&path)
            };
            let err = |e: std::io::Error| LinkError(format!("cannot open {}: {e}", path.display()));
            cmd.stdout(open().map_err(err)?)
                .stderr(open().map_err(err)?);
        }
        cmd.spawn().map_err(|e| {
            LinkError(format!(
                "cannot start worker {id} ({}): {e}",
                self.worker.program.display()
            ))
        })
    }

    fn start_slot(&mut self, i: usize, respawn: bool) -> Result<(), LinkError> {
        let child = self.spawn_child(self.slots[i].id)?;
        if respawn {
            self.stats.respawns += 1;
        }
        self.stats.spawned += 1;
        let slot = &mut self.slots[i];
        slot.child = Some(child);
        slot.state = SlotState::Starting {
            since: Instant::now(),
            welcomed: false,
        };
        Ok(())
    }

    /// Make sure the process is gone, remove its stale iceoryx2 resources and start a new one.
    /// A slot that was ready is announced lost first. `failed_start` describes why a start
    /// failed (counts towards `max_failed_starts`).
    fn restart(&mut self, i: usize, failed_start: Option<String>) -> Result<(), LinkError> {
        if self.slots[i].state == SlotState::Ready {
            self.pending_events.push(LinkEvent::Lost {
                worker: self.slots[i].id,
                reason: "worker process replaced".into(),
            });
        }
        self.slots[i].stop();
        let slot = &mut self.slots[i];
        if let Some(why) = failed_start {
            slot.failed_starts += 1;
            if slot.failed_starts >= self.cfg.max_failed_starts {
                return Err(LinkError(format!(
                    "worker {} failed to start: {why} ({} consecutive failed starts)",
                    slot.id, slot.failed_starts
                )));
            }
        }
        self.stats.dead_nodes_cleaned += services::cleanup_dead_nodes() as u64;
        self.start_slot(i, true)
    }

    /// Answer hellos. A refusal is fatal: a misconfigured worker will not fix itself by being
    /// restarted.
    fn handle_hellos(&mut self) -> Result<(), LinkError> {
        let mut refusal = None;
        while let Some(request) = self.hello_server.receive().map_err(ipc("receive hello"))? {
            let hello = *request.payload();
            let slot = self.slots.iter_mut().find(|s| s.id == hello.worker_id);
            let verdict = match &slot {
                None => Err(format!(
                    "unknown worker id {} (this run has {})",
                    hello.worker_id, self.cfg.workers
                )),
                Some(_) => check_hello(&hello, &self.config_hash),
            };
            let (ok, reason) = match &verdict {
                Ok(()) => (true, "ok"),
                Err(r) => (false, r.as_str()),
            };
            let welcome = Welcome::new(ok, PROTOCOL_VERSION, self.config_hash, self.run_id, reason);
            request.send_copy(welcome).map_err(ipc("send welcome"))?;
            drop(request);
            if let Some(slot) = slot {
                let _ = slot.wake.notify_with_custom_event_id(worker_event::WELCOME);
                match verdict {
                    Ok(()) => {
                        if let SlotState::Starting { since, .. } = slot.state {
                            slot.state = SlotState::Starting {
                                since,
                                welcomed: true,
                            };
                        }
                    }
                    Err(reason) => {
                        refusal = Some(LinkError(format!("worker {} refused: {reason}", slot.id)))
                    }
                }
            }
        }
        refusal.map_or(Ok(()), Err)
    }

    /// Promote welcomed workers whose server exists; restart exited or stuck ones.
    fn check_children(&mut self) -> Result<(), LinkError> {
        let now = Instant::now();
        for i in 0..self.slots.len() {
            let slot = &mut self.slots[i];
            let exited = match slot.child.as_mut().map(Child::try_wait) {
                Some(Ok(Some(status))) => Some(status.to_string()),
                Some(Ok(None)) => None,
                Some(Err(e)) => Some(e.to_string()),
                None => continue,
            };
            match (slot.state, exited) {
                (SlotState::Stopped, _) => {}
                (SlotState::Ready, Some(status)) => {
                    self.stats.deaths += 1;
                    eprintln!("hmas: worker {} died ({status}); restarting it", slot.id);
                    self.restart(i, None)?;
                }
                (SlotState::Starting { .. }, Some(status)) => {
                    self.stats.deaths += 1;
                    self.restart(i, Some(format!("worker exited during startup: {status}")))?;
                }
                (SlotState::Starting { since, welcomed }, None) => {
                    if welcomed && slot.work_service.dynamic_config().number_of_servers() >= 1 {
                        slot.state = SlotState::Ready;
                        slot.failed_starts = 0;
                        self.pending_events.push(LinkEvent::Ready {
                            worker: slot.id,
                            capacity: self.cfg.max_in_flight,
                            // A worker evaluates in arrival order: only the oldest runs.
                            running: 1,
                        });
                    } else if now.duration_since(since) > self.cfg.startup_timeout {
                        let why = format!("not ready after {:?}", self.cfg.startup_timeout);
                        self.restart(i, Some(why))?;
                    }
                }
                (SlotState::Ready, None) => {}
            }
        }
        Ok(())
    }

    fn wait_all_ready(&mut self) -> Result<(), LinkError> {
        loop {
            self.handle_hellos()?;
            self.check_children()?;
            if self.slots.iter().all(|s| s.state == SlotState::Ready) {
                return Ok(());
            }
            self.doorbell.wait(Duration::from_millis(10));
        }
    }

    fn collect(&mut self, events: &mut Vec<LinkEvent>) {
        for slot in &mut self.slots {
            let mut k = 0;
            while k < slot.in_flight.len() {
                let answer = match slot.in_flight[k].pending.receive() {
                    Ok(Some(response)) => *response,
                    Ok(None) | Err(_) => {
                        k += 1;
                        continue;
                    }
                };
                let f = slot.in_flight.remove(k);
                let mut outcome = answer;
                if outcome.index != f.index {
                    // Not what was asked: report it for the request it answers, with a
                    // generation no batch has, so the scheduler drops it and queues the
                    // candidate again at once.
                    outcome.index = f.index;
                    outcome.generation = u32::MAX;
                }
                events.push(LinkEvent::Answer {
                    worker: slot.id,
                    outcome,
                });
            }
        }
    }
}

impl Link for IpcLink {
    fn describe(&self) -> String {
        format!(
            "iceoryx2, {} worker process(es), {} in flight each",
            self.slots.len(),
            self.cfg.max_in_flight
        )
    }

    fn kind(&self) -> &'static str {
        "local"
    }

    fn poll(&mut self, events: &mut Vec<LinkEvent>) -> Result<(), LinkError> {
        if self.shut_down {
            return Ok(());
        }
        events.append(&mut self.pending_events);
        self.handle_hellos()?;
        self.collect(events);
        self.check_children()?;
        events.append(&mut self.pending_events);
        Ok(())
    }

    fn send(&mut self, worker: u32, candidate: &Candidate) -> Result<(), LinkError> {
        let slot = self
            .slots
            .iter_mut()
            .find(|s| s.id == worker && s.state == SlotState::Ready)
            .ok_or_else(|| LinkError(format!("worker {worker} is not ready")))?;
        let pending = slot
            .client
            .loan_uninit()
            .map_err(|e| format!("{e:?}"))
            .and_then(|r| {
                r.write_payload(*candidate)
                    .send()
                    .map_err(|e| format!("{e:?}"))
            })
            .map_err(|e| {
                LinkError(format!(
                    "iceoryx2: send candidate {} to worker {worker}: {e}",
                    candidate.index
                ))
            })?;
        slot.in_flight.push(InFlight {
            index: candidate.index,
            pending,
        });
        slot.touched = true;
        Ok(())
    }

    fn flush(&mut self) -> Result<(), LinkError> {
        for slot in self.slots.iter_mut().filter(|s| s.touched) {
            slot.touched = false;
            slot.wake
                .notify_with_custom_event_id(worker_event::REQUEST)
                .map_err(ipc("notify worker"))?;
        }
        Ok(())
    }

    fn evict(&mut self, worker: u32, reason: &str) -> Result<(), LinkError> {
        if let Some(i) = self.slots.iter().position(|s| s.id == worker) {
            eprintln!("hmas: worker {worker} hung ({reason}); restarting it");
            // Already removed by the scheduler: no Lost event for it.
            self.slots[i].state = SlotState::Stopped;
            self.restart(i, None)?;
        }
        Ok(())
    }

    fn ban(&mut self, worker: u32, reason: &str) -> Result<(), LinkError> {
        if let Some(slot) = self.slots.iter_mut().find(|s| s.id == worker) {
            eprintln!("hmas: worker {worker} stopped for the rest of the run ({reason})");
            slot.stop();
        }
        Ok(())
    }

    fn cancel_all(&mut self) {
        for slot in &mut self.slots {
            // Dropping a pending response cancels it.
            slot.in_flight.clear();
        }
    }

    fn next_deadline(&self) -> Option<Instant> {
        self.slots
            .iter()
            .filter_map(|s| match s.state {
                SlotState::Starting { since, .. } => Some(since + self.cfg.startup_timeout),
                _ => None,
            })
            .min()
    }

    fn stats(&self) -> LinkStats {
        self.stats
    }

    fn processes(&self) -> Vec<Option<u32>> {
        self.slots
            .iter()
            .map(|s| s.child.as_ref().map(Child::id))
            .collect()
    }

    fn shutdown(&mut self, grace: Duration) {
        if self.shut_down {
            return;
        }
        self.shut_down = true;
        self.cancel_all();
        let deadline = Instant::now() + grace;
        loop {
            let mut running = 0;
            for slot in &mut self.slots {
                if let Some(child) = slot.child.as_mut() {
                    match child.try_wait() {
                        Ok(Some(_)) | Err(_) => slot.child = None,
                        Ok(None) => {
                            running += 1;
                            // Repeated: a worker that is still starting may not have had its
                            // listener yet, and a notification without listener is lost.
                            let _ = slot.wake.notify_with_custom_event_id(worker_event::STOP);
                        }
                    }
                }
            }
            if running == 0 || Instant::now() >= deadline {
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        for slot in &mut self.slots {
            slot.stop();
        }
        self.waker = None;
        self.stats.dead_nodes_cleaned += services::cleanup_dead_nodes() as u64;
    }
}

impl Drop for IpcLink {
    fn drop(&mut self) {
        self.shutdown(Duration::from_secs(2));
    }
}
