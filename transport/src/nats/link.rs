//! The NATS link: remote worker hosts that join a run, as seen by the scheduler.
//!
//! A hub thread owns the NATS connection (async-nats on a single-threaded tokio runtime). It
//! answers registrations (the same handshake as the iceoryx2 link: protocol version and model
//! hash) and heartbeats, forwards candidates to the worker the scheduler chose, and reports
//! joins, departures and results as [`HubEvent`]s, ringing the scheduler's doorbell for each:
//! that is this link's whole wake-up path, no shared memory involved. The scheduling itself
//! (who gets what, re-dispatch, timeouts, counting) is the scheduler's: remote workers are
//! workers like the local ones.

use std::collections::{BTreeMap, BTreeSet};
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
    /// NATS users whose every result the coordinator re-evaluates before the search sees it
    /// (`hmas run --untrusted-accounts`). When it is not empty, a worker whose user cannot be
    /// told ([`account_of_reply`] is `None`) counts as untrusted too.
    pub untrusted_accounts: BTreeSet<String>,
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
            untrusted_accounts: BTreeSet::new(),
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
            .field("untrusted_accounts", &self.untrusted_accounts)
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
        account: Option<String>,
    },
    /// A registration of a banned account refused; `first`: the first since the ban.
    RefusedBanned {
        account: Option<String>,
        first: bool,
    },
    /// `account` is refused for the rest of the run; `dropped`: its other workers, removed.
    Banned {
        account: Option<String>,
        dropped: Vec<u32>,
        reason: String,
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
    /// Forget a worker and refuse its account (NATS user) for the rest of the run.
    Ban {
        id: u32,
        reason: String,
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
                    banned: BTreeMap::new(),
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
    account: Option<String>,
}

/// The NATS user a registration comes from, as its reply subject shows: an hmas worker with a
/// user of its own sends requests from the inbox `_INBOX_<user>.` (`auth::subject_token`), and
/// the shipped permissions let each user read only its own, so a client that is to learn its
/// registration secret must register from it. `None`: the reply names no user (token, nkey or
/// creds logins share the plain `_INBOX.`); such workers count as one account.
pub fn account_of_reply(reply: &str) -> Option<&str> {
    let (user, tail) = reply.strip_prefix("_INBOX_")?.split_once('.')?;
    (!user.is_empty() && !tail.is_empty()).then_some(user)
}

/// A registration's account in logs.
fn shown(account: Option<&str>) -> String {
    account.map_or_else(
        || "(workers without a NATS user of their own)".to_owned(),
        |a| format!("NATS user {a}"),
    )
}

/// Where a registration may place its work subject: a worker of a known user only under that
/// user's branch `<p>.work.<user>.` (the one the shipped permissions let it read); and no
/// registration may ask for replies inside the run's tree (a genuine worker replies from an
/// inbox), which would give one user a second identity.
fn check_account(
    prefix: &str,
    reply: &str,
    account: Option<&str>,
    work: &str,
) -> Result<(), String> {
    if reply.starts_with(&format!("{prefix}.")) {
        return Err(format!(
            "the registration's reply subject {reply} lies in the run's subject tree: a worker \
             registers with a request from its own inbox"
        ));
    }
    match account {
        Some(a) if !work.starts_with(&format!("{prefix}.work.{a}.")) => Err(format!(
            "work subject {work:?} is outside the branch of NATS user {a}: a worker registers \
             only under its own user's branch {prefix}.work.{a}.<token>"
        )),
        _ => Ok(()),
    }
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
    /// Accounts refused for the rest of the run, with the registrations refused since.
    banned: BTreeMap<Option<String>, u64>,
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
                        // The server's "no responders" notice for a candidate sent to a work
                        // subject nobody reads: that worker is gone (or never listened), not a
                        // malformed answer.
                        let no_responders = m.status == Some(async_nats::StatusCode::NO_RESPONDERS);
                        match (from, nats::decode_outcome(&m.payload)) {
                            (Some(id), _) if no_responders => {
                                if self.workers.remove(&id).is_some() {
                                    let reason = "nobody listens on its work subject (NATS no responders)".to_owned();
                                    self.emit(HubEvent::Left { id, reason });
                                }
                            }
                            (None, _) if no_responders => {}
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
                    Some(HubCommand::Ban { id, reason }) => self.ban(id, reason),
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

    /// Refuse the account of worker `id` for the rest of the run and drop all its workers: one
    /// user's registrations are one client as far as trust goes.
    fn ban(&mut self, id: u32, reason: String) {
        let Some(w) = self.workers.remove(&id) else {
            return;
        };
        let account = w.account;
        if self.banned.contains_key(&account) {
            return;
        }
        self.banned.insert(account.clone(), 0);
        let dropped: Vec<u32> = self
            .workers
            .iter()
            .filter(|(_, m)| m.account == account)
            .map(|(id, _)| *id)
            .collect();
        for id in &dropped {
            self.workers.remove(id);
        }
        self.emit(HubEvent::Banned {
            account,
            dropped,
            reason,
        });
    }

    async fn on_register(&mut self, client: &async_nats::Client, m: async_nats::Message) {
        let Some(reply) = m.reply else { return };
        let account = account_of_reply(reply.as_str()).map(str::to_owned);
        if let Some(n) = self.banned.get_mut(&account) {
            *n += 1;
            let first = *n == 1;
            self.emit(HubEvent::RefusedBanned {
                account: account.clone(),
                first,
            });
            let answer = Registered {
                accepted: false,
                reason: format!(
                    "{} is banned for the rest of this run (evicted for wrong or bad answers)",
                    shown(account.as_deref())
                ),
                protocol_version: PROTOCOL_VERSION,
                config_hash: self.config_hash,
                run_id: self.run_id,
                worker_id: u32::MAX,
                config_toml: String::new(),
                heartbeat_ms: u64::try_from(self.cfg.heartbeat.as_millis()).unwrap_or(u64::MAX),
                secret: String::new(),
            };
            let _ = client
                .publish(reply, nats::encode_json(&answer).into())
                .await;
            return;
        }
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
            check_account(
                &self.cfg.subject,
                reply.as_str(),
                account.as_deref(),
                &reg.work_subject,
            )
        })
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
                        account: account.clone(),
                    },
                );
                self.emit(HubEvent::Joined {
                    id,
                    threads: reg.threads.max(1),
                    host: reg.host.clone(),
                    pid: reg.pid,
                    account,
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

/// A remote worker as this link knows it.
struct Joined {
    threads: usize,
    account: Option<String>,
    /// Every result of it is re-evaluated ([`RemoteConfig::untrusted_accounts`]).
    untrusted: bool,
}

/// Remote workers over NATS.
pub struct NatsLink {
    hub: Hub,
    prefetch: usize,
    members: BTreeMap<u32, Joined>,
    stats: LinkStats,
    shut_down: bool,
    untrusted: BTreeSet<String>,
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
        let untrusted = cfg.untrusted_accounts.clone();
        let hub = Hub::start(cfg, config_hash, run_id, doorbell)?;
        Ok(Self {
            hub,
            prefetch,
            members: BTreeMap::new(),
            stats: LinkStats::default(),
            shut_down: false,
            untrusted,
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
                    account,
                } => {
                    let threads = threads as usize;
                    self.stats.joined += 1;
                    let untrusted = !self.untrusted.is_empty()
                        && account.as_ref().is_none_or(|a| self.untrusted.contains(a));
                    eprintln!(
                        "hmas: remote worker {id} joined: {host} pid {pid}, {threads} thread(s), \
                         {}{}",
                        shown(account.as_deref()),
                        if untrusted {
                            " (untrusted: every result re-evaluated)"
                        } else {
                            ""
                        }
                    );
                    self.members.insert(
                        id,
                        Joined {
                            threads,
                            account,
                            untrusted,
                        },
                    );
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
                HubEvent::RefusedBanned { account, first } => {
                    self.stats.banned_refused += 1;
                    if first {
                        eprintln!(
                            "hmas: refused a registration of the banned {} (further ones are \
                             refused and counted without a message)",
                            shown(account.as_deref())
                        );
                    }
                }
                HubEvent::Banned {
                    account,
                    dropped,
                    reason,
                } => {
                    self.stats.accounts_banned += 1;
                    eprintln!(
                        "hmas: {} banned for the rest of the run ({reason}); its other \
                         worker(s) dropped: {dropped:?}",
                        shown(account.as_deref())
                    );
                    for id in dropped {
                        if self.members.remove(&id).is_some() {
                            self.stats.lost += 1;
                            let reason = format!("its account was banned: {reason}");
                            events.push(LinkEvent::Lost { worker: id, reason });
                        }
                    }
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

    /// A wrong result: the worker's account is refused for the run.
    fn ban(&mut self, worker: u32, reason: &str) -> Result<(), LinkError> {
        self.strike_out(worker, reason)
    }

    /// Repeated bad answers: the worker's account is refused for the run, or the same client
    /// would register again at once under a new id.
    fn strike_out(&mut self, worker: u32, reason: &str) -> Result<(), LinkError> {
        if self.members.remove(&worker).is_some() {
            self.stats.lost += 1;
            eprintln!("hmas: remote worker {worker} evicted: {reason}");
        }
        self.hub.send(HubCommand::Ban {
            id: worker,
            reason: reason.to_owned(),
        })
    }

    fn verify_all(&self, worker: u32) -> bool {
        self.members.get(&worker).is_some_and(|m| m.untrusted)
    }

    fn account(&self, worker: u32) -> Option<String> {
        self.members
            .get(&worker)
            .map(|m| shown(m.account.as_deref()))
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
