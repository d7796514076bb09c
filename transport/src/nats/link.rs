//! The NATS link: remote worker hosts that join a run, as seen by the scheduler.
//!
//! A hub thread owns the NATS connection (async-nats on a single-threaded tokio runtime). It
//! answers registrations (the same handshake as the iceoryx2 link: protocol version and model
//! hash) and heartbeats, forwards candidates to the worker the scheduler chose, and reports
//! joins, departures and results as [`HubEvent`]s, ringing the scheduler's doorbell for each:
//! that is this link's whole wake-up path, no shared memory involved. The scheduling itself
//! (who gets what, re-dispatch, timeouts, counting) is the scheduler's: remote workers are
//! workers like the local ones.

use std::collections::BTreeMap;
use std::sync::mpsc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use std::sync::Arc;

use futures_util::StreamExt;
use hmas_proto::nats::{self, Heartbeat, HeartbeatAck, Register, Registered, Stop};
use hmas_proto::{check_peer, Candidate, Outcome, PROTOCOL_VERSION};

use super::auth::{self, NatsAuth};
use crate::link::{Doorbell, Link, LinkError, LinkEvent, LinkStats};

/// Ids of remote workers start here (local slots are 0..N), so logs and `Outcome::worker_id`
/// tell them apart.
pub const REMOTE_ID_BASE: u32 = 1_000;

/// Where and how remote workers join a run.
#[derive(Clone)]
pub struct RemoteConfig {
    /// NATS server URL(s), comma-separated.
    pub url: String,
    /// Subject prefix of the run (`hmas worker --subject`).
    pub subject: String,
    pub auth: NatsAuth,
    /// Heartbeat period asked of the workers.
    pub heartbeat: Duration,
    /// A worker silent for this long is lost: its candidates go to others.
    pub lost_after: Duration,
    /// Candidates queued at a remote worker per evaluation thread (covers the network latency).
    pub prefetch: usize,
    /// The run's config, sent to workers that have none of their own.
    pub config_toml: String,
}

impl RemoteConfig {
    pub fn new(url: impl Into<String>, auth: NatsAuth, config_toml: String) -> Self {
        Self {
            url: url.into(),
            subject: nats::DEFAULT_SUBJECT.to_owned(),
            auth,
            heartbeat: Duration::from_millis(500),
            lost_after: Duration::from_secs(3),
            prefetch: 2,
            config_toml,
        }
    }
}

impl core::fmt::Debug for RemoteConfig {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RemoteConfig")
            .field("url", &auth::redact_url(&self.url))
            .field("subject", &self.subject)
            .field("auth", &self.auth)
            .field("heartbeat", &self.heartbeat)
            .field("lost_after", &self.lost_after)
            .field("prefetch", &self.prefetch)
            .finish_non_exhaustive()
    }
}

/// What the hub tells the scheduler.
#[derive(Debug)]
enum HubEvent {
    Joined {
        id: u32,
        threads: u32,
        host: String,
        pid: u32,
    },
    Refused {
        host: String,
        pid: u32,
        reason: String,
    },
    Left {
        id: u32,
        reason: String,
    },
    /// An answer on the result subject of worker `id` (its secret), credited to it.
    Result {
        id: u32,
        outcome: Box<Outcome>,
    },
    /// The hub cannot go on (connection lost for good, ...).
    Failed(String),
}

/// What the scheduler tells the hub.
#[derive(Debug)]
enum HubCommand {
    Work {
        id: u32,
        candidate: Candidate,
    },
    /// Forget a worker (hung): its next heartbeat is answered "unknown".
    Evict {
        id: u32,
    },
    Shutdown,
}

struct Hub {
    commands: tokio::sync::mpsc::UnboundedSender<HubCommand>,
    events: mpsc::Receiver<HubEvent>,
    thread: Option<JoinHandle<()>>,
    url_shown: String,
    subject: String,
}

impl Hub {
    /// Connect, subscribe and start answering; returns once the hub is listening.
    fn start(
        cfg: RemoteConfig,
        config_hash: [u8; 32],
        run_id: u64,
        wake: Arc<Doorbell>,
    ) -> Result<Self, LinkError> {
        let (cmd_tx, cmd_rx) = tokio::sync::mpsc::unbounded_channel();
        let (ev_tx, ev_rx) = mpsc::channel();
        let (ready_tx, ready_rx) = mpsc::channel();
        let url_shown = auth::redact_url(&cfg.url);
        let subject = cfg.subject.clone();
        let thread = std::thread::Builder::new()
            .name("hmas-nats".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread()
                    .enable_all()
                    .build()
                {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = ready_tx.send(Err(format!("tokio runtime: {e}")));
                        return;
                    }
                };
                let hub = HubTask {
                    cfg,
                    config_hash,
                    run_id,
                    events: ev_tx,
                    wake,
                    workers: BTreeMap::new(),
                    next_id: REMOTE_ID_BASE,
                    unsigned_answers: 0,
                };
                rt.block_on(hub.run(cmd_rx, ready_tx));
            })
            .map_err(|e| LinkError(format!("cannot start the NATS thread: {e}")))?;
        match ready_rx.recv_timeout(Duration::from_secs(20)) {
            Ok(Ok(())) => Ok(Self {
                commands: cmd_tx,
                events: ev_rx,
                thread: Some(thread),
                url_shown,
                subject,
            }),
            Ok(Err(e)) => {
                let _ = thread.join();
                Err(LinkError(e))
            }
            Err(_) => Err(LinkError(format!(
                "no connection to NATS at {url_shown} after 20 s"
            ))),
        }
    }

    fn send(&self, cmd: HubCommand) -> Result<(), LinkError> {
        self.commands
            .send(cmd)
            .map_err(|_| LinkError("the NATS thread has stopped".into()))
    }

    fn try_event(&self) -> Option<HubEvent> {
        match self.events.try_recv() {
            Ok(e) => Some(e),
            Err(mpsc::TryRecvError::Empty) => None,
            Err(mpsc::TryRecvError::Disconnected) => {
                Some(HubEvent::Failed("the NATS thread has stopped".into()))
            }
        }
    }

    /// Tell the workers the run is over, then stop the thread (waits up to `timeout`).
    fn shutdown(&mut self, timeout: Duration) {
        let _ = self.commands.send(HubCommand::Shutdown);
        if let Some(t) = self.thread.take() {
            let deadline = Instant::now() + timeout;
            while !t.is_finished() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            }
            if t.is_finished() {
                let _ = t.join();
            }
        }
    }
}

impl Drop for Hub {
    fn drop(&mut self) {
        self.shutdown(Duration::from_secs(2));
    }
}

struct Member {
    subject: String,
    /// The registration secret: the last token of this worker's result subject.
    secret: String,
    last_seen: Instant,
}

/// 128 unpredictable bits as hex, from the OS-seeded hasher keys of the standard library: a
/// worker's registration secret, which no other client can guess.
fn new_secret() -> String {
    use std::hash::{BuildHasher, Hasher};
    let mut out = String::new();
    for i in 0..2u64 {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u64(i);
        out.push_str(&format!("{:016x}", h.finish()));
    }
    out
}

struct HubTask {
    cfg: RemoteConfig,
    config_hash: [u8; 32],
    run_id: u64,
    events: mpsc::Sender<HubEvent>,
    wake: Arc<Doorbell>,
    workers: BTreeMap<u32, Member>,
    next_id: u32,
    /// Answers dropped because their subject carried no current worker's secret.
    unsigned_answers: u64,
}

impl HubTask {
    fn emit(&self, e: HubEvent) {
        let _ = self.events.send(e);
        self.wake.ring();
    }

    async fn run(
        mut self,
        mut commands: tokio::sync::mpsc::UnboundedReceiver<HubCommand>,
        ready: mpsc::Sender<Result<(), String>>,
    ) {
        let shown = auth::redact_url(&self.cfg.url);
        let connect = async {
            let o = self
                .cfg
                .auth
                .connect_options("hmas-coordinator", auth::url_has_user(&self.cfg.url))?;
            let (o, errors) = auth::server_errors(o);
            let client = o
                .connect(self.cfg.url.as_str())
                .await
                .map_err(|e| format!("cannot connect to NATS at {shown}: {e}"))?;
            let p = &self.cfg.subject;
            let sub = |s: String| {
                let client = client.clone();
                async move {
                    client
                        .subscribe(s.clone())
                        .await
                        .map_err(|e| format!("subscribe {s}: {e}"))
                }
            };
            let register = sub(nats::register_subject(p)).await?;
            let heartbeat = sub(nats::heartbeat_subject(p)).await?;
            let results = sub(format!("{}.*", nats::result_subject(p, self.run_id))).await?;
            client
                .flush()
                .await
                .map_err(|e| format!("flush to {shown}: {e}"))?;
            Ok::<_, String>((client, register, heartbeat, results, errors))
        };
        let (client, mut register, mut heartbeat, mut results, mut errors) = match connect.await {
            Ok(v) => {
                let _ = ready.send(Ok(()));
                v
            }
            Err(e) => {
                let _ = ready.send(Err(e));
                return;
            }
        };
        let results_head = format!("{}.", nats::result_subject(&self.cfg.subject, self.run_id));
        let mut tick =
            tokio::time::interval((self.cfg.heartbeat / 2).max(Duration::from_millis(10)));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
        loop {
            tokio::select! {
                Some(e) = errors.recv() => match auth::classify_server_error(&e, "coordinator") {
                    Ok(warning) => eprintln!("hmas: {warning}"),
                    Err(fatal) => break self.emit(HubEvent::Failed(fatal)),
                },
                m = register.next() => match m {
                    Some(m) => self.on_register(&client, m).await,
                    None => break self.emit(HubEvent::Failed("registration subscription closed".into())),
                },
                m = heartbeat.next() => match m {
                    Some(m) => self.on_heartbeat(&client, m).await,
                    None => break self.emit(HubEvent::Failed("heartbeat subscription closed".into())),
                },
                m = results.next() => match m {
                    Some(m) => {
                        // Credited by the secret in the subject, whatever the outcome claims.
                        let secret = m.subject.as_str().strip_prefix(results_head.as_str());
                        let from = secret.and_then(|sec| {
                            self.workers.iter().find(|(_, w)| w.secret == sec).map(|(id, _)| *id)
                        });
                        match (from, nats::decode_outcome(&m.payload)) {
                            (Some(id), Ok(o)) => self.emit(HubEvent::Result { id, outcome: Box::new(o) }),
                            (Some(id), Err(e)) => {
                                eprintln!("hmas: ignoring a malformed answer of remote worker {id}: {e}")
                            }
                            (None, _) => {
                                self.unsigned_answers += 1;
                                if self.unsigned_answers.is_power_of_two() {
                                    eprintln!(
                                        "hmas: {} answer(s) without a current worker's secret ignored",
                                        self.unsigned_answers
                                    );
                                }
                            }
                        }
                    }
                    None => break self.emit(HubEvent::Failed("result subscription closed".into())),
                },
                c = commands.recv() => match c {
                    Some(HubCommand::Work { id, candidate }) => {
                        // A worker removed meanwhile: the scheduler gets (or got) its `Left`.
                        if let Some(w) = self.workers.get(&id) {
                            let reply_to = nats::worker_result_subject(
                                &self.cfg.subject,
                                self.run_id,
                                &w.secret,
                            );
                            let sent = client
                                .publish_with_reply(
                                    w.subject.clone(),
                                    reply_to,
                                    nats::encode_candidate(&candidate).into(),
                                )
                                .await;
                            if let Err(e) = sent {
                                self.workers.remove(&id);
                                self.emit(HubEvent::Left { id, reason: format!("publish failed: {e}") });
                            }
                        }
                    }
                    Some(HubCommand::Evict { id }) => {
                        self.workers.remove(&id);
                    }
                    Some(HubCommand::Shutdown) | None => {
                        let stop = nats::encode_json(&Stop { run_id: self.run_id });
                        let _ = client.publish(nats::stop_subject(&self.cfg.subject), stop.into()).await;
                        let _ = tokio::time::timeout(Duration::from_secs(1), client.flush()).await;
                        break;
                    }
                },
                _ = tick.tick() => {
                    let now = Instant::now();
                    let lost: Vec<u32> = self
                        .workers
                        .iter()
                        .filter(|(_, w)| now.duration_since(w.last_seen) > self.cfg.lost_after)
                        .map(|(id, _)| *id)
                        .collect();
                    for id in lost {
                        self.workers.remove(&id);
                        let reason = format!("no heartbeat for {:?}", self.cfg.lost_after);
                        self.emit(HubEvent::Left { id, reason });
                    }
                }
            }
        }
    }

    async fn on_register(&mut self, client: &async_nats::Client, m: async_nats::Message) {
        let Some(reply) = m.reply else { return };
        let reg: Register = match nats::decode_json(&m.payload, "registration") {
            Ok(r) => r,
            Err(e) => {
                eprintln!("hmas: ignoring a malformed registration: {e}");
                return;
            }
        };
        // Validated before anything is sent to it: a registration must not make the
        // coordinator publish outside the run's tree, take an unbounded share of the queue, or
        // crowd out the real workers.
        let verdict = check_peer(
            reg.protocol_version,
            reg.config_hash.as_ref(),
            &self.config_hash,
        )
        .and_then(|()| nats::check_work_subject(&self.cfg.subject, &reg.work_subject))
        .and_then(|()| {
            if (1..=nats::MAX_WORKER_THREADS).contains(&reg.threads) {
                Ok(())
            } else {
                Err(format!(
                    "{} threads announced: a worker may have 1 to {}",
                    reg.threads,
                    nats::MAX_WORKER_THREADS
                ))
            }
        })
        .and_then(|()| {
            if self.workers.len() < nats::MAX_REMOTE_WORKERS {
                Ok(())
            } else {
                Err(format!(
                    "the run already has {} remote workers, its limit",
                    nats::MAX_REMOTE_WORKERS
                ))
            }
        });
        let secret = new_secret();
        let id = self.next_id;
        let answer = Registered {
            accepted: verdict.is_ok(),
            reason: verdict.clone().err().unwrap_or_default(),
            protocol_version: PROTOCOL_VERSION,
            config_hash: self.config_hash,
            run_id: self.run_id,
            worker_id: if verdict.is_ok() { id } else { u32::MAX },
            config_toml: if verdict.is_ok() && reg.config_hash.is_none() {
                self.cfg.config_toml.clone()
            } else {
                String::new()
            },
            heartbeat_ms: u64::try_from(self.cfg.heartbeat.as_millis()).unwrap_or(u64::MAX),
            secret: if verdict.is_ok() {
                secret.clone()
            } else {
                String::new()
            },
        };
        match verdict {
            Ok(()) => {
                self.next_id += 1;
                self.workers.insert(
                    id,
                    Member {
                        subject: reg.work_subject.clone(),
                        secret,
                        last_seen: Instant::now(),
                    },
                );
                self.emit(HubEvent::Joined {
                    id,
                    threads: reg.threads.max(1),
                    host: reg.host.clone(),
                    pid: reg.pid,
                });
            }
            Err(reason) => self.emit(HubEvent::Refused {
                host: reg.host.clone(),
                pid: reg.pid,
                reason,
            }),
        }
        let _ = client
            .publish(reply, nats::encode_json(&answer).into())
            .await;
    }

    async fn on_heartbeat(&mut self, client: &async_nats::Client, m: async_nats::Message) {
        let Some(reply) = m.reply else { return };
        let known = match nats::decode_json::<Heartbeat>(&m.payload, "heartbeat") {
            Ok(b) if b.run_id == self.run_id => match self.workers.get_mut(&b.worker_id) {
                Some(w) if w.secret == b.secret => {
                    w.last_seen = Instant::now();
                    true
                }
                _ => false,
            },
            _ => false,
        };
        let ack = nats::encode_json(&HeartbeatAck { known });
        let _ = client.publish(reply, ack.into()).await;
    }
}

/// A remote worker as this link knows it (for the log line when it joins).
struct Joined {
    threads: usize,
}

/// Remote workers over NATS.
pub struct NatsLink {
    hub: Hub,
    prefetch: usize,
    members: BTreeMap<u32, Joined>,
    stats: LinkStats,
    shut_down: bool,
}

impl NatsLink {
    /// Connects and starts answering registrations; workers join whenever they come.
    pub fn start(
        cfg: RemoteConfig,
        config_hash: [u8; 32],
        run_id: u64,
        doorbell: Arc<Doorbell>,
    ) -> Result<Self, LinkError> {
        let prefetch = cfg.prefetch.max(1);
        let hub = Hub::start(cfg, config_hash, run_id, doorbell)?;
        Ok(Self {
            hub,
            prefetch,
            members: BTreeMap::new(),
            stats: LinkStats::default(),
            shut_down: false,
        })
    }

    /// Ids of the remote workers in the run now.
    pub fn workers(&self) -> Vec<u32> {
        self.members.keys().copied().collect()
    }
}

impl Link for NatsLink {
    fn describe(&self) -> String {
        format!(
            "remote workers over NATS at {} (subject {})",
            self.hub.url_shown, self.hub.subject
        )
    }

    fn kind(&self) -> &'static str {
        "remote"
    }

    fn poll(&mut self, events: &mut Vec<LinkEvent>) -> Result<(), LinkError> {
        while let Some(event) = self.hub.try_event() {
            match event {
                HubEvent::Joined {
                    id,
                    threads,
                    host,
                    pid,
                } => {
                    let threads = threads as usize;
                    self.stats.joined += 1;
                    eprintln!(
                        "hmas: remote worker {id} joined: {host} pid {pid}, {threads} thread(s)"
                    );
                    self.members.insert(id, Joined { threads });
                    events.push(LinkEvent::Ready {
                        worker: id,
                        capacity: threads * self.prefetch,
                        running: threads,
                    });
                }
                HubEvent::Refused { host, pid, reason } => {
                    self.stats.refused += 1;
                    eprintln!("hmas: refused remote worker {host} pid {pid}: {reason}");
                }
                HubEvent::Left { id, reason } => {
                    if let Some(m) = self.members.remove(&id) {
                        self.stats.lost += 1;
                        eprintln!(
                            "hmas: remote worker {id} lost ({reason}; it had {} thread(s))",
                            m.threads
                        );
                        events.push(LinkEvent::Lost { worker: id, reason });
                    }
                }
                HubEvent::Result { id, outcome } => {
                    // Only a current member's answers reach the scheduler.
                    if self.members.contains_key(&id) {
                        events.push(LinkEvent::Answer {
                            worker: id,
                            outcome: *outcome,
                        });
                    }
                }
                HubEvent::Failed(why) => return Err(LinkError(format!("remote workers: {why}"))),
            }
        }
        Ok(())
    }

    fn send(&mut self, worker: u32, candidate: &Candidate) -> Result<(), LinkError> {
        self.hub.send(HubCommand::Work {
            id: worker,
            candidate: *candidate,
        })
    }

    fn evict(&mut self, worker: u32, reason: &str) -> Result<(), LinkError> {
        if self.members.remove(&worker).is_some() {
            self.stats.lost += 1;
            eprintln!("hmas: remote worker {worker} evicted: {reason}");
        }
        self.hub.send(HubCommand::Evict { id: worker })
    }

    fn idle_hint(&self) -> Option<String> {
        Some(format!(
            "start `hmas worker --nats {} --subject {}` on a worker host",
            self.hub.url_shown, self.hub.subject
        ))
    }

    fn stats(&self) -> LinkStats {
        self.stats
    }

    fn shutdown(&mut self, grace: Duration) {
        if self.shut_down {
            return;
        }
        self.shut_down = true;
        self.members.clear();
        self.hub.shutdown(grace);
    }
}
