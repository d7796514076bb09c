//! The worker pool behind [`BatchEvaluator`]: local `hmas-worker` processes fed through
//! per-worker iceoryx2 request-response services, plus (with [`PoolConfig::remote`]) remote
//! worker hosts that join over NATS (`crate::remote`). One scheduler serves both: the same
//! queue, the same in-flight bounds, the same re-dispatch and counting rules, so the GA cannot
//! tell where a result was computed.
//!
//! Services of one run (`<p>` = `<root>/<pid>-<n>-<nanos>`, see [`hmas_proto::services`]):
//! `<p>/coord` (event, workers -> coordinator), `<p>/hello` (request-response `Hello -> Welcome`,
//! the coordinator is the only server), and per worker `<p>/worker/<id>` (request-response
//! `Candidate -> Outcome`, the worker is the server) with `<p>/worker/<id>/wake` (event,
//! coordinator -> worker).
//!
//! A worker must pass the handshake (same [`PROTOCOL_VERSION`], same `Config::model_hash`) before
//! it gets work; a refusal is fatal for the pool. A worker that dies or exceeds `eval_timeout`
//! is killed, its stale iceoryx2 resources removed and a new one spawned; its unfinished
//! candidates are dispatched again. A candidate that killed its worker `max_attempts` times is
//! reported as `Outcome::failed(ResponseFailed)` (`status::WORKER_LOST` on the wire).
//!
//! Remote workers come and go: one that fails the handshake is refused and logged (the run goes
//! on); one whose heartbeat stops (`RemoteConfig::lost_after`) or that holds work without an
//! answer for `eval_timeout` is dropped and its candidates are dispatched again.

use core::time::Duration;
use std::collections::VecDeque;
use std::ffi::OsString;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

use hmas::evaluator::Outcome as EvalOutcome;
use hmas::wire::from_wire;
use hmas_proto::services::{self, worker_event};
use hmas_proto::{check_hello, Candidate, Hello, Outcome, Welcome, N_WEIGHTS, PROTOCOL_VERSION};
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::request_response::PortFactory as RrFactory;

use crate::batch::{BatchError, BatchEvaluator, WeightSet};
use crate::remote::{Hub, HubCommand, HubEvent, RemoteConfig};

/// Name of the worker executable.
pub const WORKER_BIN_NAME: &str = "hmas-worker";
/// Environment variable naming the worker executable explicitly.
pub const ENV_WORKER_BIN: &str = "HMAS_WORKER_BIN";

/// Upper bound of one blocking wait of the coordinator; also the child-exit polling period.
const TICK: Duration = Duration::from_millis(10);

type WorkFactory = RrFactory<ipc::Service, Candidate, (), Outcome, ()>;
type WorkClient = Client<ipc::Service, Candidate, (), Outcome, ()>;
type WorkPending = PendingResponse<ipc::Service, Candidate, (), Outcome, ()>;
type HelloFactory = RrFactory<ipc::Service, Hello, (), Welcome, ()>;
type HelloServer = Server<ipc::Service, Hello, (), Welcome, ()>;

/// The `hmas-worker` executable: `$HMAS_WORKER_BIN` if set, else next to the current executable
/// (its directory, then the parent directory, which covers test executables in
/// `target/<profile>/deps`), else the first match on `PATH`.
pub fn worker_binary() -> Result<PathBuf, PoolError> {
    let mut tried = Vec::new();
    if let Some(p) = std::env::var_os(ENV_WORKER_BIN) {
        let p = PathBuf::from(p);
        if p.is_file() {
            return Ok(p);
        }
        return Err(PoolError::WorkerBinaryNotFound(format!(
            "{ENV_WORKER_BIN}={} is not a file",
            p.display()
        )));
    }
    tried.push(format!("${ENV_WORKER_BIN} (not set)"));
    let file = format!("{WORKER_BIN_NAME}{}", std::env::consts::EXE_SUFFIX);
    if let Ok(exe) = std::env::current_exe() {
        for dir in exe
            .parent()
            .into_iter()
            .chain(exe.parent().and_then(Path::parent))
        {
            let p = dir.join(&file);
            if p.is_file() {
                return Ok(p);
            }
            tried.push(p.display().to_string());
        }
    }
    if let Some(path) = std::env::var_os("PATH") {
        for dir in std::env::split_paths(&path) {
            let p = dir.join(&file);
            if p.is_file() {
                return Ok(p);
            }
        }
    }
    tried.push("PATH".into());
    Err(PoolError::WorkerBinaryNotFound(format!(
        "tried {}; build it with `cargo build --release` (or `cargo build --release --workspace \
         --bins`) or set {ENV_WORKER_BIN}",
        tried.join(", ")
    )))
}

/// How to start a worker process. The pool adds `HMAS_IPC_PREFIX` and `HMAS_IPC_WORKER_ID` to
/// its environment.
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

    /// `<program> --config <config_path>`.
    pub fn hmas_worker(program: impl Into<PathBuf>, config_path: &Path) -> Self {
        Self::new(program)
            .arg("--config")
            .arg(config_path.as_os_str())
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

/// Size and tuning of a [`Pool`].
#[derive(Debug, Clone)]
pub struct PoolConfig {
    /// Number of worker processes.
    pub workers: usize,
    /// Candidates queued at one worker at a time (1 = strict ping-pong).
    pub max_in_flight: usize,
    /// A worker that holds work and produces no answer for this long is killed and respawned.
    pub eval_timeout: Duration,
    /// Time from spawn to "server ready" before a start counts as failed.
    pub startup_timeout: Duration,
    /// Grace period for workers to exit after stop before they are killed.
    pub shutdown_timeout: Duration,
    /// A candidate whose evaluation killed or hung its worker this many times is reported lost
    /// instead of being retried forever.
    pub max_attempts: u32,
    /// Consecutive failed starts of one worker slot before the pool gives up.
    pub max_failed_starts: u32,
    /// First component of all service names (`<root>/<pid>-<n>-<nanos>/...`).
    pub service_root: String,
    /// If set, worker stdout/stderr go to `<dir>/worker-<id>.log` (appended across respawns);
    /// otherwise they are inherited.
    pub worker_log_dir: Option<PathBuf>,
    /// Also accept remote workers over NATS. With it, `workers` may be 0 (remote only).
    pub remote: Option<RemoteConfig>,
}

impl PoolConfig {
    /// Defaults with `workers` processes.
    pub fn new(workers: usize) -> Self {
        Self {
            workers,
            ..Self::default()
        }
    }
}

impl Default for PoolConfig {
    fn default() -> Self {
        Self {
            workers: 1,
            max_in_flight: 4,
            eval_timeout: Duration::from_secs(30),
            startup_timeout: Duration::from_secs(10),
            shutdown_timeout: Duration::from_secs(2),
            max_attempts: 3,
            max_failed_starts: 3,
            service_root: "hmas".to_owned(),
            worker_log_dir: None,
            remote: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum PoolError {
    /// A worker failed the handshake; `reason` names both sides' versions/hashes.
    #[error("worker {worker_id} refused: {reason}")]
    Refused { worker_id: u32, reason: String },
    /// A worker slot could not be (re)started `max_failed_starts` times in a row.
    #[error("worker {worker_id} failed to start: {detail}")]
    WorkerStartFailed { worker_id: u32, detail: String },
    /// Spawning the worker process failed.
    #[error("cannot spawn worker {}: {error}", program.display())]
    Spawn {
        program: PathBuf,
        error: std::io::Error,
    },
    /// [`worker_binary`] found no `hmas-worker`.
    #[error("hmas-worker executable not found: {0}")]
    WorkerBinaryNotFound(String),
    #[error("invalid pool config: {0}")]
    InvalidConfig(String),
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// The NATS side (connection, authentication, the hub thread).
    #[error("remote workers: {0}")]
    Remote(String),
    /// The pool was shut down.
    #[error("pool is shut down")]
    ShutDown,
    /// The flag from [`Pool::interrupt_flag`] was set; the batch was abandoned.
    #[error("interrupted")]
    Interrupted,
}

impl From<PoolError> for BatchError {
    fn from(e: PoolError) -> Self {
        match e {
            PoolError::Interrupted => BatchError::Interrupted,
            e => BatchError::Failed(e.to_string()),
        }
    }
}

fn ipc<E: core::fmt::Debug>(what: &'static str) -> impl FnOnce(E) -> PoolError {
    move |e| PoolError::Ipc(format!("{what}: {e:?}"))
}

/// Counters since the pool was created.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PoolStats {
    pub spawned: u64,
    /// Spawns after the initial ones (deaths, timeouts, failed starts).
    pub respawns: u64,
    /// Workers found exited while they should have been running.
    pub deaths: u64,
    /// Workers killed for exceeding `eval_timeout`.
    pub timeouts: u64,
    /// Answers ignored because that (generation, index) already had a result, or that did not
    /// match the request.
    pub ignored_answers: u64,
    /// Candidates dispatched again after their worker was lost.
    pub redispatched: u64,
    /// Candidates given up with `status::WORKER_LOST`.
    pub lost_candidates: u64,
    /// Dead iceoryx2 nodes whose resources this pool removed.
    pub dead_nodes_cleaned: u64,
    /// Remote workers that joined, were refused (handshake), or were lost (heartbeat, timeout).
    pub remote_joined: u64,
    pub remote_refused: u64,
    pub remote_lost: u64,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum SlotState {
    Starting { since: Instant, welcomed: bool },
    Ready,
    Stopped,
}

struct InFlight {
    index: u32,
    sent_at: Instant,
    pending: WorkPending,
}

struct Slot {
    id: u32,
    state: SlotState,
    child: Option<Child>,
    in_flight: Vec<InFlight>,
    /// Last answer, or when the worker went from idle to busy.
    progress_at: Instant,
    failed_starts: u32,
    // ports before their factories
    client: WorkClient,
    wake: Notifier<ipc::Service>,
    work_service: WorkFactory,
    _wake_service: EventFactory<ipc::Service>,
}

/// A remote worker host, scheduled like a local slot.
struct Remote {
    id: u32,
    threads: usize,
    capacity: usize,
    /// (candidate index, sent at), oldest first.
    in_flight: Vec<(u32, Instant)>,
    progress_at: Instant,
}

struct Batch {
    generation: u32,
    weights: Vec<[f64; N_WEIGHTS]>,
    results: Vec<Option<Outcome>>,
    queue: VecDeque<u32>,
    attempts: Vec<u32>,
    remaining: usize,
}

impl Batch {
    /// Return a lost worker's unfinished candidates to the front of the queue, oldest first.
    /// The first `running` of them were being evaluated and count an attempt; a candidate out of
    /// attempts gets `status::WORKER_LOST` instead.
    fn give_back(
        &mut self,
        indices: &[u32],
        running: usize,
        max_attempts: u32,
        run_id: u64,
        stats: &mut PoolStats,
    ) {
        for (k, &index) in indices.iter().enumerate().rev() {
            let idx = index as usize;
            if self.results[idx].is_some() {
                continue;
            }
            if k < running {
                self.attempts[idx] += 1;
            }
            if self.attempts[idx] >= max_attempts {
                self.results[idx] = Some(Outcome::worker_lost(run_id, self.generation, index));
                self.remaining -= 1;
                stats.lost_candidates += 1;
            } else {
                self.queue.push_front(index);
                stats.redispatched += 1;
            }
        }
    }

    /// The next queued candidate that still needs a result (one answered meanwhile, possible
    /// after a re-dispatch, is skipped).
    fn next_candidate(&mut self, run_id: u64) -> Option<Candidate> {
        loop {
            let index = self.queue.pop_front()?;
            if self.results[index as usize].is_none() {
                return Some(Candidate {
                    run_id,
                    generation: self.generation,
                    index,
                    weights: self.weights[index as usize],
                });
            }
        }
    }

    /// [`Batch::give_back`] for a lost remote worker: up to `threads` of its candidates ran.
    fn give_back_remote(
        &mut self,
        r: &Remote,
        max_attempts: u32,
        run_id: u64,
        stats: &mut PoolStats,
    ) {
        let indices: Vec<u32> = r.in_flight.iter().map(|f| f.0).collect();
        self.give_back(&indices, r.threads, max_attempts, run_id, stats);
    }

    /// Record an answer; `false` if it is stale, duplicate or does not match its request.
    fn accept(&mut self, run_id: u64, answer: Outcome, index: u32) -> bool {
        let idx = index as usize;
        let matches = answer.run_id == run_id
            && answer.generation == self.generation
            && answer.index == index
            && idx < self.results.len();
        if matches && self.results[idx].is_none() {
            self.results[idx] = Some(answer);
            self.remaining -= 1;
            true
        } else {
            false
        }
    }
}

/// A pool of worker processes. Not `Send`: keep it on the thread that created it.
pub struct Pool {
    cfg: PoolConfig,
    worker: WorkerCommand,
    config_hash: [u8; 32],
    completed: Arc<AtomicUsize>,
    prefix: String,
    run_id: u64,
    slots: Vec<Slot>,
    stats: PoolStats,
    round_trips: Vec<Duration>,
    shut_down: bool,
    interrupt: Arc<AtomicBool>,
    hub: Option<Hub>,
    remotes: Vec<Remote>,
    /// Accepted answers per worker id (local slots and remote workers), for the final log.
    answered_by: std::collections::BTreeMap<u32, u64>,
    /// When the pool last had no worker at all (remote-only, nobody joined yet), for the log.
    idle_since: Option<Instant>,
    // ports, then services, then the node
    hello_server: HelloServer,
    listener: Listener<ipc::Service>,
    _hello_service: HelloFactory,
    _coord_service: EventFactory<ipc::Service>,
    _node: Node<ipc::Service>,
}

static POOL_COUNTER: AtomicU32 = AtomicU32::new(0);

impl Pool {
    /// Clean stale resources of crashed runs, create all services, spawn the workers and wait
    /// until every one of them passed the handshake.
    ///
    /// `config_hash` is the coordinator's `Config::model_hash()`; workers presenting another one
    /// are refused.
    pub fn new(
        worker: WorkerCommand,
        config_hash: [u8; 32],
        cfg: PoolConfig,
    ) -> Result<Self, PoolError> {
        if (cfg.workers == 0 && cfg.remote.is_none())
            || cfg.max_in_flight == 0
            || cfg.max_attempts == 0
        {
            return Err(PoolError::InvalidConfig(
                "workers (unless remote workers are enabled), max_in_flight and max_attempts \
                 must be >= 1"
                    .into(),
            ));
        }
        let workers = u32::try_from(cfg.workers)
            .map_err(|_| PoolError::InvalidConfig("too many workers".into()))?;
        let stats = PoolStats {
            dead_nodes_cleaned: services::cleanup_dead_nodes() as u64,
            ..PoolStats::default()
        };

        let pid = std::process::id();
        let n = POOL_COUNTER.fetch_add(1, Ordering::Relaxed);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
        let prefix = format!("{}/{pid}-{n}-{nanos:08x}", cfg.service_root);
        let run_id = (u64::from(pid) << 32) | u64::from(nanos ^ n.rotate_left(24));

        let node = NodeBuilder::new()
            .name(&NodeName::new("hmas-coordinator").map_err(ipc("node name"))?)
            // Ctrl-C belongs to the caller, who calls `shutdown`.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(ipc("create node"))?;
        let name = |s: String| services::service_name(&s).map_err(PoolError::Ipc);

        // One more notifier than workers: the NATS thread's.
        let coord_service = services::coord_events(
            &node,
            &name(services::coord_events_name(&prefix))?,
            cfg.workers + 1,
        )
        .create()
        .map_err(ipc("create coordinator event service"))?;
        let listener = coord_service
            .listener_builder()
            .create()
            .map_err(ipc("create listener"))?;
        let hello_service =
            services::hello_create(&node, &name(services::hello_name(&prefix))?, cfg.workers)
                .create()
                .map_err(ipc("create hello service"))?;
        let hello_server = hello_service
            .server_builder()
            .create()
            .map_err(ipc("create hello server"))?;

        let mut slots = Vec::with_capacity(cfg.workers);
        let now = Instant::now();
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
                progress_at: now,
                failed_starts: 0,
                client,
                wake,
                work_service,
                _wake_service: wake_service,
            });
        }

        let hub = match &cfg.remote {
            Some(r) => Some(Hub::start(
                r.clone(),
                config_hash,
                run_id,
                services::coord_events_name(&prefix),
            )?),
            None => None,
        };
        let mut pool = Self {
            cfg,
            worker,
            config_hash,
            completed: Arc::new(AtomicUsize::new(0)),
            prefix,
            run_id,
            slots,
            stats,
            round_trips: Vec::new(),
            shut_down: false,
            interrupt: Arc::new(AtomicBool::new(false)),
            hub,
            remotes: Vec::new(),
            answered_by: std::collections::BTreeMap::new(),
            idle_since: None,
            hello_server,
            listener,
            _hello_service: hello_service,
            _coord_service: coord_service,
            _node: node,
        };
        for i in 0..pool.slots.len() {
            pool.start(i, false)?;
        }
        pool.wait_all_ready()?;
        Ok(pool)
    }

    /// [`Pool::new`] with `hmas-worker --config <config_path>` ([`worker_binary`]); `workers`
    /// overrides `opts.workers`.
    pub fn spawn(
        config_path: &Path,
        config_hash: [u8; 32],
        workers: usize,
        opts: PoolConfig,
    ) -> Result<Self, PoolError> {
        let worker = WorkerCommand::hmas_worker(worker_binary()?, config_path);
        Self::new(worker, config_hash, PoolConfig { workers, ..opts })
    }

    /// Number of local worker slots.
    pub fn workers(&self) -> usize {
        self.slots.len()
    }

    /// Ids of the remote workers currently in the run.
    pub fn remote_workers(&self) -> Vec<u32> {
        self.remotes.iter().map(|r| r.id).collect()
    }

    /// Service prefix of this run (`<root>/<pid>-<n>-<nanos>`).
    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    pub fn stats(&self) -> PoolStats {
        self.stats
    }

    /// Accepted answers per worker id so far (local slot ids, remote ids from
    /// [`crate::remote::REMOTE_ID_BASE`]).
    pub fn answered_by(&self) -> &std::collections::BTreeMap<u32, u64> {
        &self.answered_by
    }

    /// Current process id of each worker slot.
    pub fn worker_pids(&self) -> Vec<Option<u32>> {
        self.slots
            .iter()
            .map(|s| s.child.as_ref().map(Child::id))
            .collect()
    }

    /// Send-to-answer time of every candidate of the last batch, in completion order
    /// (includes queueing at the worker when `max_in_flight > 1`).
    pub fn last_batch_round_trips(&self) -> &[Duration] {
        &self.round_trips
    }

    /// Number of results received so far in the running (or last) batch; readable from any
    /// thread (progress display, tests).
    pub fn completed_counter(&self) -> Arc<AtomicUsize> {
        Arc::clone(&self.completed)
    }

    /// A flag that makes a running [`BatchEvaluator::evaluate_batch`] return
    /// [`PoolError::Interrupted`] within a few milliseconds. Set it from a Ctrl-C handler (or any
    /// thread), then call [`Pool::shutdown`] (or drop the pool). Clear it to run batches again.
    pub fn interrupt_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.interrupt)
    }

    fn check_interrupt(&self) -> Result<(), PoolError> {
        if self.interrupt.load(Ordering::Relaxed) {
            Err(PoolError::Interrupted)
        } else {
            Ok(())
        }
    }

    /// Stop all workers: send stop, wait up to `shutdown_timeout`, then kill. Idempotent.
    pub fn shutdown(&mut self) {
        if self.shut_down {
            return;
        }
        self.shut_down = true;
        for slot in &mut self.slots {
            slot.in_flight.clear();
        }
        self.remotes.clear();
        if let Some(hub) = self.hub.as_mut() {
            hub.shutdown(self.cfg.shutdown_timeout);
            let by: Vec<String> = self
                .answered_by
                .iter()
                .map(|(id, n)| {
                    let kind = if *id >= crate::remote::REMOTE_ID_BASE {
                        "remote"
                    } else {
                        "local"
                    };
                    format!("{kind} {id}: {n}")
                })
                .collect();
            eprintln!("hmas: evaluations per worker: {}", by.join(", "));
        }
        let deadline = Instant::now() + self.cfg.shutdown_timeout;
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
            if let Some(mut child) = slot.child.take() {
                let _ = child.kill();
                let _ = child.wait();
            }
            slot.state = SlotState::Stopped;
        }
        self.stats.dead_nodes_cleaned += services::cleanup_dead_nodes() as u64;
    }

    // ---------------------------------------------------------------- process management

    fn spawn_child(&self, id: u32) -> Result<Child, PoolError> {
        let mut cmd = Command::new(&self.worker.program);
        cmd.args(&self.worker.args)
            .envs(self.worker.envs.iter().map(|(k, v)| (k, v)))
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
            let err = |error| PoolError::Spawn {
                program: path.clone(),
                error,
            };
            cmd.stdout(open().map_err(err)?)
                .stderr(open().map_err(err)?);
        }
        cmd.spawn().map_err(|error| PoolError::Spawn {
            program: self.worker.program.clone(),
            error,
        })
    }

    fn start(&mut self, i: usize, respawn: bool) -> Result<(), PoolError> {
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

    /// Give back the slot's unfinished candidates, make sure the process is gone, remove its
    /// stale iceoryx2 resources and start a new one.
    /// `failed_start` describes why a start failed (counts towards `max_failed_starts`).
    fn restart(
        &mut self,
        i: usize,
        batch: Option<&mut Batch>,
        failed_start: Option<String>,
    ) -> Result<(), PoolError> {
        let in_flight = std::mem::take(&mut self.slots[i].in_flight);
        if let Some(b) = batch {
            // The worker evaluates in arrival order: only the oldest candidate was running.
            let indices: Vec<u32> = in_flight.iter().map(|f| f.index).collect();
            b.give_back(
                &indices,
                1,
                self.cfg.max_attempts,
                self.run_id,
                &mut self.stats,
            );
        }
        let slot = &mut self.slots[i];
        if let Some(mut child) = slot.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
        slot.state = SlotState::Stopped;
        if let Some(why) = failed_start {
            slot.failed_starts += 1;
            if slot.failed_starts >= self.cfg.max_failed_starts {
                return Err(PoolError::WorkerStartFailed {
                    worker_id: slot.id,
                    detail: format!("{why} ({} consecutive failed starts)", slot.failed_starts),
                });
            }
        }
        self.stats.dead_nodes_cleaned += services::cleanup_dead_nodes() as u64;
        self.start(i, true)
    }

    /// Answer hellos. A refusal is fatal for the pool: a misconfigured worker will not fix
    /// itself by being respawned.
    fn handle_hellos(&mut self) -> Result<(), PoolError> {
        let mut refusal = None;
        while let Some(request) = self.hello_server.receive().map_err(ipc("receive hello"))? {
            let hello = *request.payload();
            let slot = self.slots.iter_mut().find(|s| s.id == hello.worker_id);
            let verdict = match &slot {
                None => Err(format!(
                    "unknown worker id {} (pool has {})",
                    hello.worker_id, self.cfg.workers
                )),
                Some(_) => check_hello(&hello, &self.config_hash),
            };
            let welcome = match &verdict {
                Ok(()) => Welcome::new(true, PROTOCOL_VERSION, self.config_hash, self.run_id, "ok"),
                Err(reason) => Welcome::new(
                    false,
                    PROTOCOL_VERSION,
                    self.config_hash,
                    self.run_id,
                    reason,
                ),
            };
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
                        refusal = Some(PoolError::Refused {
                            worker_id: slot.id,
                            reason,
                        })
                    }
                }
            }
        }
        refusal.map_or(Ok(()), Err)
    }

    /// Promote welcomed workers whose server exists, restart exited or stuck ones.
    fn check_children(&mut self, mut batch: Option<&mut Batch>) -> Result<(), PoolError> {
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
                    eprintln!(
                        "hmas: worker {} died ({status}); restarting it, {} candidate(s) go again",
                        slot.id,
                        slot.in_flight.len()
                    );
                    self.restart(i, batch.as_deref_mut(), None)?;
                }
                (SlotState::Starting { .. }, Some(status)) => {
                    self.stats.deaths += 1;
                    self.restart(
                        i,
                        batch.as_deref_mut(),
                        Some(format!("worker exited during startup: {status}")),
                    )?;
                }
                (SlotState::Starting { since, welcomed }, None) => {
                    if welcomed && slot.work_service.dynamic_config().number_of_servers() >= 1 {
                        slot.state = SlotState::Ready;
                        slot.failed_starts = 0;
                        slot.progress_at = now;
                    } else if now.duration_since(since) > self.cfg.startup_timeout {
                        let why = format!("not ready after {:?}", self.cfg.startup_timeout);
                        self.restart(i, batch.as_deref_mut(), Some(why))?;
                    }
                }
                (SlotState::Ready, None) => {
                    if !slot.in_flight.is_empty()
                        && now.duration_since(slot.progress_at) > self.cfg.eval_timeout
                    {
                        self.stats.timeouts += 1;
                        eprintln!(
                            "hmas: worker {} hung (no answer for {:?}); restarting it, {} \
                             candidate(s) go again",
                            slot.id,
                            self.cfg.eval_timeout,
                            slot.in_flight.len()
                        );
                        self.restart(i, batch.as_deref_mut(), None)?;
                    }
                }
            }
        }
        Ok(())
    }

    fn wait_all_ready(&mut self) -> Result<(), PoolError> {
        loop {
            let step = self
                .check_interrupt()
                .and_then(|()| self.handle_hellos())
                .and_then(|()| self.check_children(None));
            if let Err(e) = step {
                self.shutdown();
                return Err(e);
            }
            if self.slots.iter().all(|s| s.state == SlotState::Ready) {
                return Ok(());
            }
            self.wait(TICK)?;
        }
    }

    fn wait(&self, timeout: Duration) -> Result<(), PoolError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(_) => Ok(()),
            // A signal for the caller (Ctrl-C): return to the loop, which re-checks state.
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
            Err(e) => Err(PoolError::Ipc(format!("listener wait: {e:?}"))),
        }
    }

    // ---------------------------------------------------------------- batch machinery

    fn collect(&mut self, b: &mut Batch) {
        let now = Instant::now();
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
                slot.progress_at = now;
                self.round_trips.push(now.duration_since(f.sent_at));
                if b.accept(self.run_id, answer, f.index) {
                    self.completed.fetch_add(1, Ordering::Relaxed);
                    *self.answered_by.entry(slot.id).or_default() += 1;
                } else {
                    self.stats.ignored_answers += 1;
                    if b.results[f.index as usize].is_none() {
                        b.queue.push_front(f.index);
                    }
                }
            }
        }
    }

    fn dispatch(&mut self, b: &mut Batch) -> Result<(), PoolError> {
        let max = self.cfg.max_in_flight;
        let mut touched = vec![false; self.slots.len()];
        // One candidate per ready worker per round, so a batch spreads evenly.
        'rounds: loop {
            let mut sent_any = false;
            for (i, slot) in self.slots.iter_mut().enumerate() {
                if slot.state != SlotState::Ready || slot.in_flight.len() >= max {
                    continue;
                }
                let Some(candidate) = b.next_candidate(self.run_id) else {
                    break 'rounds;
                };
                let index = candidate.index;
                let sent = slot
                    .client
                    .loan_uninit()
                    .map_err(|e| format!("{e:?}"))
                    .and_then(|r| {
                        r.write_payload(candidate)
                            .send()
                            .map_err(|e| format!("{e:?}"))
                    });
                match sent {
                    Ok(pending) => {
                        if slot.in_flight.is_empty() {
                            slot.progress_at = Instant::now();
                        }
                        slot.in_flight.push(InFlight {
                            index,
                            sent_at: Instant::now(),
                            pending,
                        });
                        touched[i] = true;
                        sent_any = true;
                    }
                    Err(e) => {
                        b.queue.push_front(index);
                        return Err(PoolError::Ipc(format!(
                            "send candidate {index} to worker {}: {e}",
                            slot.id
                        )));
                    }
                }
            }
            if let Some(hub) = &self.hub {
                for r in &mut self.remotes {
                    if r.in_flight.len() >= r.capacity {
                        continue;
                    }
                    let Some(candidate) = b.next_candidate(self.run_id) else {
                        break 'rounds;
                    };
                    let index = candidate.index;
                    if let Err(e) = hub.send(HubCommand::Work {
                        id: r.id,
                        candidate,
                    }) {
                        b.queue.push_front(index);
                        return Err(e);
                    }
                    let now = Instant::now();
                    if r.in_flight.is_empty() {
                        r.progress_at = now;
                    }
                    r.in_flight.push((index, now));
                    sent_any = true;
                }
            }
            if !sent_any {
                break;
            }
        }
        for (slot, _) in self.slots.iter().zip(&touched).filter(|(_, t)| **t) {
            slot.wake
                .notify_with_custom_event_id(worker_event::REQUEST)
                .map_err(ipc("notify worker"))?;
        }
        Ok(())
    }

    /// How long the next blocking wait may last.
    fn next_timeout(&self) -> Duration {
        let now = Instant::now();
        self.slots
            .iter()
            .filter_map(|s| match s.state {
                SlotState::Ready if !s.in_flight.is_empty() => {
                    Some(s.progress_at + self.cfg.eval_timeout)
                }
                SlotState::Starting { since, .. } => Some(since + self.cfg.startup_timeout),
                _ => None,
            })
            .chain(
                self.remotes
                    .iter()
                    .filter(|r| !r.in_flight.is_empty())
                    .map(|r| r.progress_at + self.cfg.eval_timeout),
            )
            .map(|t| t.saturating_duration_since(now))
            .fold(TICK, Duration::min)
    }

    fn run_batch(&mut self, b: &mut Batch) -> Result<(), PoolError> {
        // Slots given up after failed starts in an earlier batch get a fresh chance.
        for i in 0..self.slots.len() {
            if self.slots[i].state == SlotState::Stopped {
                self.slots[i].failed_starts = 0;
                self.start(i, true)?;
            }
        }
        loop {
            self.check_interrupt()?;
            self.handle_hellos()?;
            self.collect(b);
            self.check_children(Some(b))?;
            self.handle_remote(Some(b))?;
            if b.remaining == 0 {
                return Ok(());
            }
            self.dispatch(b)?;
            self.wait(self.next_timeout())?;
        }
    }

    // ---------------------------------------------------------------- remote workers

    /// Joins, departures and answers of remote workers; evicts those that hold work without
    /// an answer for `eval_timeout`. Between batches (`batch == None`) answers are stale.
    fn handle_remote(&mut self, mut batch: Option<&mut Batch>) -> Result<(), PoolError> {
        let Some(hub) = &self.hub else {
            return Ok(());
        };
        let prefetch = self.cfg.remote.as_ref().map_or(1, |r| r.prefetch.max(1));
        let now = Instant::now();
        while let Some(event) = hub.try_event() {
            match event {
                HubEvent::Joined {
                    id,
                    threads,
                    host,
                    pid,
                } => {
                    let threads = threads as usize;
                    self.stats.remote_joined += 1;
                    eprintln!(
                        "hmas: remote worker {id} joined: {host} pid {pid}, {threads} thread(s)"
                    );
                    self.remotes.push(Remote {
                        id,
                        threads,
                        capacity: threads * prefetch,
                        in_flight: Vec::new(),
                        progress_at: now,
                    });
                }
                HubEvent::Refused { host, pid, reason } => {
                    self.stats.remote_refused += 1;
                    eprintln!("hmas: refused remote worker {host} pid {pid}: {reason}");
                }
                HubEvent::Left { id, reason } => {
                    if let Some(k) = self.remotes.iter().position(|r| r.id == id) {
                        let r = self.remotes.remove(k);
                        self.stats.remote_lost += 1;
                        eprintln!(
                            "hmas: remote worker {id} lost ({reason}); {} candidate(s) go to others",
                            r.in_flight.len()
                        );
                        if let Some(b) = batch.as_deref_mut() {
                            b.give_back_remote(
                                &r,
                                self.cfg.max_attempts,
                                self.run_id,
                                &mut self.stats,
                            );
                        }
                    }
                }
                HubEvent::Result(answer) => {
                    let answer = *answer;
                    let sent_at = self
                        .remotes
                        .iter_mut()
                        .find(|r| r.id == answer.worker_id)
                        .and_then(|r| {
                            let k = r.in_flight.iter().position(|f| f.0 == answer.index)?;
                            r.progress_at = now;
                            Some(r.in_flight.remove(k).1)
                        });
                    if let Some(t) = sent_at {
                        self.round_trips.push(now.duration_since(t));
                    }
                    let accepted = batch
                        .as_deref_mut()
                        .is_some_and(|b| b.accept(self.run_id, answer, answer.index));
                    if accepted {
                        self.completed.fetch_add(1, Ordering::Relaxed);
                        *self.answered_by.entry(answer.worker_id).or_default() += 1;
                    } else {
                        self.stats.ignored_answers += 1;
                    }
                }
                HubEvent::Failed(why) => return Err(PoolError::Remote(why)),
            }
        }
        let hung: Vec<usize> = self
            .remotes
            .iter()
            .enumerate()
            .filter(|(_, r)| {
                !r.in_flight.is_empty() && now.duration_since(r.progress_at) > self.cfg.eval_timeout
            })
            .map(|(k, _)| k)
            .collect();
        for k in hung.into_iter().rev() {
            let r = self.remotes.remove(k);
            self.stats.timeouts += 1;
            self.stats.remote_lost += 1;
            eprintln!(
                "hmas: remote worker {} evicted: no answer for {:?}",
                r.id, self.cfg.eval_timeout
            );
            hub.send(HubCommand::Evict { id: r.id })?;
            if let Some(b) = batch.as_deref_mut() {
                b.give_back_remote(&r, self.cfg.max_attempts, self.run_id, &mut self.stats);
            }
        }
        // Remote only and nobody there: say what to start, now and then.
        if self.slots.is_empty() && self.remotes.is_empty() && batch.is_some() {
            let since = *self.idle_since.get_or_insert(now);
            if now.duration_since(since) >= Duration::from_secs(10) {
                eprintln!(
                    "hmas: waiting for remote workers: start `hmas-worker --nats {} --subject {}` \
                     on a worker host",
                    hub.url_shown, hub.subject
                );
                self.idle_since = Some(now);
            }
        } else {
            self.idle_since = None;
        }
        Ok(())
    }

    /// Evaluate one generation and return the wire outcomes (with `worker_id`, `eval_ns`), in
    /// candidate order: `result[i].index == i`. Lost candidates have `status::WORKER_LOST`.
    pub fn evaluate_batch_wire(
        &mut self,
        generation: u32,
        weights: &[[f64; N_WEIGHTS]],
    ) -> Result<Vec<Outcome>, PoolError> {
        if self.shut_down {
            return Err(PoolError::ShutDown);
        }
        let n = u32::try_from(weights.len())
            .map_err(|_| PoolError::InvalidConfig("batch too large".into()))?;
        // Leftovers of a batch that ended in an error: cancel them (drop = cancel).
        for slot in &mut self.slots {
            slot.in_flight.clear();
        }
        for r in &mut self.remotes {
            r.in_flight.clear();
        }
        self.round_trips.clear();
        self.completed.store(0, Ordering::Relaxed);
        let mut b = Batch {
            generation,
            weights: weights.to_vec(),
            results: vec![None; weights.len()],
            queue: (0..n).collect(),
            attempts: vec![0; weights.len()],
            remaining: weights.len(),
        };
        self.run_batch(&mut b)?;
        Ok(b.results
            .into_iter()
            .map(|o| o.expect("every candidate has an outcome"))
            .collect())
    }
}

impl BatchEvaluator for Pool {
    fn evaluate_batch(
        &mut self,
        generation: u32,
        weights: &[WeightSet],
    ) -> Result<Vec<EvalOutcome>, BatchError> {
        let wire = self.evaluate_batch_wire(generation, weights)?;
        Ok(wire.iter().map(from_wire).collect())
    }

    fn describe(&self) -> String {
        let local = format!(
            "iceoryx2 pool, {} worker process(es), {} in flight each",
            self.slots.len(),
            self.cfg.max_in_flight
        );
        match &self.hub {
            Some(h) => format!(
                "{local}, plus remote workers over NATS at {} (subject {})",
                h.url_shown, h.subject
            ),
            None => local,
        }
    }
}

impl Drop for Pool {
    fn drop(&mut self) {
        self.shutdown();
    }
}
