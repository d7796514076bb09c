//! `hmas-worker --nats URL`: a remote worker host. It registers with the run published under a
//! subject prefix, heartbeats, evaluates candidates on `--threads` threads and answers; when the
//! run ends (or its coordinator vanishes) it waits for the next run, or exits with `--once`.
//! Subjects and messages: `hmas_proto::nats`. No iceoryx2 here: a remote host shares no memory
//! with its coordinator.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use futures_util::StreamExt;
use hmas_model::config::Config;
use hmas_model::evaluator::Evaluator;
use hmas_proto::hex;
use hmas_proto::nats::{self, Heartbeat, HeartbeatAck, Register, Registered, Stop};
use hmas_transport::nats::auth::{self, NatsAuth};
use hmas_transport::wire::to_wire;

/// Heartbeats in a row without an answer after which the coordinator counts as gone.
const COORDINATOR_MISSES: u32 = 6;

pub struct RemoteOptions {
    pub url: String,
    pub subject: String,
    pub threads: usize,
    pub once: bool,
    /// The worker's own config; `None` = take the coordinator's.
    pub config: Option<Config>,
    pub protocol_version: u32,
    pub auth: NatsAuth,
    /// Tests only: hang after this many evaluations.
    pub hang_after: Option<u64>,
    /// Answer wrongly (tests of the coordinator's checks only).
    pub lie: Option<crate::Lie>,
}

#[derive(Debug)]
pub enum RemoteError {
    /// Cannot connect or authenticate; the message names the server and the reason.
    Connect(String),
    Refused(String),
    /// The coordinator's config does not build or does not hash as announced.
    Config(String),
    Nats(String),
}

impl core::fmt::Display for RemoteError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Connect(m) => write!(f, "cannot connect to NATS: {m}"),
            Self::Refused(m) => write!(f, "refused by coordinator: {m}"),
            Self::Config(m) => write!(f, "{m}"),
            Self::Nats(m) => write!(f, "NATS: {m}"),
        }
    }
}

impl RemoteError {
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Nats(_) => 1,
            Self::Config(_) => 2,
            Self::Refused(_) => 3,
            Self::Connect(_) => 5,
        }
    }
}

fn nats_err<E: core::fmt::Display>(what: &'static str) -> impl FnOnce(E) -> RemoteError {
    move |e| RemoteError::Nats(format!("{what}: {e}"))
}

/// Why a run ended for this worker.
#[derive(Debug)]
enum Leave {
    Stopped,
    /// The coordinator answered a heartbeat with "unknown": it gave up on us (timeout).
    Forgotten,
    CoordinatorGone,
}

pub fn run(opts: RemoteOptions) -> Result<(), RemoteError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| RemoteError::Nats(format!("tokio runtime: {e}")))?;
    rt.block_on(serve(opts))
}

fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_owned())
        .ok()
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

async fn serve(opts: RemoteOptions) -> Result<(), RemoteError> {
    let host = host_name();
    let shown = auth::redact_url(&opts.url);
    let connect = opts
        .auth
        .connect_options(
            &format!("hmas-worker@{host}/{}", std::process::id()),
            auth::url_has_user(&opts.url),
        )
        .map_err(RemoteError::Connect)?;
    let (connect, mut errors) = auth::server_errors(connect);
    let client = connect
        .connect(opts.url.as_str())
        .await
        .map_err(|e| RemoteError::Connect(format!("{shown}: {e}")))?;
    eprintln!(
        "hmas-worker: connected to {shown} ({}), {} evaluation thread(s), subject prefix {}",
        opts.auth.method(),
        opts.threads,
        opts.subject
    );
    let threads = rayon::ThreadPoolBuilder::new()
        .num_threads(opts.threads.max(1))
        .thread_name(|i| format!("hmas-eval-{i}"))
        .build()
        .map_err(|e| RemoteError::Nats(format!("thread pool: {e}")))?;
    let own = match &opts.config {
        Some(cfg) => {
            let ev = Evaluator::from_config(cfg)
                .map_err(|e| RemoteError::Config(format!("cannot build the evaluator: {e}")))?;
            Some((
                hmas_model::evaluator::evaluation_identity(cfg, &ev),
                Arc::new(ev),
            ))
        }
        None => None,
    };
    let mut stop_sub = client
        .subscribe(nats::stop_subject(&opts.subject))
        .await
        .map_err(nats_err("subscribe stop"))?;

    loop {
        // A fresh private subject per run, subscribed before we register.
        let inbox = client.new_inbox();
        let token = inbox.rsplit('.').next().unwrap_or(&inbox).to_owned();
        // Under the NATS user's own branch when there is one, so that per-user permissions
        // (`<p>.work.<user>.>`) keep every worker's work private.
        let token = match &opts.auth.user {
            Some(u) => format!("{}.{token}", auth::subject_token(u)),
            None => token,
        };
        let work_subject = nats::work_subject(&opts.subject, &token);
        let mut work = client
            .subscribe(work_subject.clone())
            .await
            .map_err(nats_err("subscribe work"))?;
        client.flush().await.map_err(nats_err("flush"))?;
        let register = Register {
            protocol_version: opts.protocol_version,
            config_hash: own.as_ref().map(|(h, _)| *h),
            work_subject: work_subject.clone(),
            threads: u32::try_from(opts.threads).unwrap_or(u32::MAX),
            host: host.clone(),
            pid: std::process::id(),
        };
        let reg = register_until_answered(&client, &opts.subject, &register, &mut errors).await?;
        // Refused for another reason than the handshake (a ban, a limit): the reason alone,
        // without the handshake's explanation, which would mislead.
        let handshake = reg.protocol_version != register.protocol_version
            || register.config_hash.is_some_and(|h| h != reg.config_hash);
        if !reg.accepted && !handshake {
            return Err(RemoteError::Refused(reg.reason));
        }
        if !reg.accepted {
            return Err(RemoteError::Refused(format!(
                "{} (worker: protocol {}, config {}; coordinator: protocol {}, config {}); a config \
                 hash covers the model and the bits of one evaluation: another config, another \
                 hmas build or other machine arithmetic all differ",
                reg.reason,
                register.protocol_version,
                register
                    .config_hash
                    .map_or_else(|| "(the coordinator's)".to_owned(), |h| hex(&h)),
                reg.protocol_version,
                hex(&reg.config_hash)
            )));
        }
        let evaluator = match &own {
            Some((_, ev)) => Arc::clone(ev),
            None => Arc::new(evaluator_from(&reg)?),
        };
        eprintln!(
            "hmas-worker: joined run {:016x} as remote worker {}",
            reg.run_id, reg.worker_id
        );
        let leave = serve_run(
            &client,
            &opts,
            &reg,
            (&mut work, &mut stop_sub, &mut errors),
            &threads,
            evaluator,
        )
        .await?;
        let _ = work.unsubscribe().await;
        eprintln!(
            "hmas-worker: left run {:016x}: {}",
            reg.run_id,
            match leave {
                Leave::Stopped => "the run is over",
                Leave::Forgotten => "the coordinator dropped this worker (timeout)",
                Leave::CoordinatorGone => "the coordinator stopped answering",
            }
        );
        if opts.once {
            return Ok(());
        }
    }
}

fn evaluator_from(reg: &Registered) -> Result<Evaluator, RemoteError> {
    let cfg = Config::from_toml_sections(&reg.config_toml, crate::FOREIGN_SECTIONS)
        .map(|(c, _)| c)
        .map_err(|e| RemoteError::Config(format!("the coordinator's config is invalid: {e}")))?;
    let ev = Evaluator::from_config(&cfg)
        .map_err(|e| RemoteError::Config(format!("cannot build the evaluator: {e}")))?;
    let here = hmas_model::evaluator::evaluation_identity(&cfg, &ev);
    if here != reg.config_hash {
        return Err(RemoteError::Config(format!(
            "config hash mismatch: the coordinator's config evaluates to {} here, it announced \
             {}: another hmas build, or a machine whose arithmetic differs",
            hex(&here),
            hex(&reg.config_hash)
        )));
    }
    Ok(ev)
}

async fn register_until_answered(
    client: &async_nats::Client,
    subject: &str,
    register: &Register,
    errors: &mut tokio::sync::mpsc::UnboundedReceiver<String>,
) -> Result<Registered, RemoteError> {
    let mut logged = false;
    loop {
        while let Ok(e) = errors.try_recv() {
            let warning =
                auth::classify_server_error(&e, "worker").map_err(RemoteError::Connect)?;
            eprintln!("hmas-worker: {warning}");
        }
        match client
            .request(
                nats::register_subject(subject),
                nats::encode_json(register).into(),
            )
            .await
        {
            Ok(m) => {
                return nats::decode_json(&m.payload, "registration reply")
                    .map_err(RemoteError::Nats)
            }
            Err(e)
                if matches!(
                    e.kind(),
                    async_nats::RequestErrorKind::NoResponders
                        | async_nats::RequestErrorKind::TimedOut
                ) =>
            {
                if !logged {
                    eprintln!(
                        "hmas-worker: waiting for a coordinator on {}",
                        nats::register_subject(subject)
                    );
                    logged = true;
                }
                tokio::time::sleep(Duration::from_millis(500)).await;
            }
            Err(e) => return Err(RemoteError::Nats(format!("register: {e}"))),
        }
    }
}

async fn serve_run(
    client: &async_nats::Client,
    opts: &RemoteOptions,
    reg: &Registered,
    (work, stop_sub, errors): (
        &mut async_nats::Subscriber,
        &mut async_nats::Subscriber,
        &mut tokio::sync::mpsc::UnboundedReceiver<String>,
    ),
    threads: &rayon::ThreadPool,
    evaluator: Arc<Evaluator>,
) -> Result<Leave, RemoteError> {
    let (tx, mut results) = tokio::sync::mpsc::unbounded_channel();
    let done = Arc::new(AtomicU64::new(0));
    // Cleared when the run ends, so queued candidates of a finished run are skipped, not computed.
    let live = Arc::new(AtomicBool::new(true));
    let mut heartbeat = tokio::spawn(heartbeats(
        client.clone(),
        nats::heartbeat_subject(&opts.subject),
        Heartbeat {
            run_id: reg.run_id,
            worker_id: reg.worker_id,
            secret: reg.secret.clone(),
        },
        Duration::from_millis(reg.heartbeat_ms.max(10)),
    ));
    let leave = loop {
        tokio::select! {
            Some(e) = errors.recv() => match auth::classify_server_error(&e, "worker") {
                Ok(warning) => eprintln!("hmas-worker: {warning}"),
                Err(fatal) => break Err(RemoteError::Connect(fatal)),
            },
            m = work.next() => {
                let Some(m) = m else {
                    break Err(RemoteError::Nats("work subscription closed".into()));
                };
                let c = match nats::decode_candidate(&m.payload) {
                    Ok(c) if c.run_id == reg.run_id => c,
                    Ok(_) => continue,
                    Err(e) => {
                        eprintln!("hmas-worker: ignoring a malformed candidate: {e}");
                        continue;
                    }
                };
                let (tx, ev, live, worker_id) = (tx.clone(), Arc::clone(&evaluator), Arc::clone(&live), reg.worker_id);
                let (done, hang_after, lie) = (Arc::clone(&done), opts.hang_after, opts.lie);
                threads.spawn(move || {
                    if !live.load(Ordering::Relaxed) {
                        return;
                    }
                    crate::hang_if_asked(hang_after, done.fetch_add(1, Ordering::Relaxed));
                    let t0 = Instant::now();
                    let mut out = to_wire(&crate::evaluate_as_asked(&ev, &c, lie));
                    out.eval_ns = u64::try_from(t0.elapsed().as_nanos()).unwrap_or(u64::MAX);
                    out.run_id = c.run_id;
                    out.generation = c.generation;
                    out.index = c.index;
                    out.worker_id = worker_id;
                    let _ = tx.send((m.reply, out));
                });
            }
            Some((reply, out)) = results.recv() => {
                if let Some(reply) = reply {
                    client
                        .publish(reply, nats::encode_outcome(&out).into())
                        .await
                        .map_err(nats_err("publish outcome"))?;
                }
            }
            m = stop_sub.next() => match m {
                Some(m) => {
                    if nats::decode_json::<Stop>(&m.payload, "stop").is_ok_and(|s| s.run_id == reg.run_id) {
                        break Ok(Leave::Stopped);
                    }
                }
                None => break Err(RemoteError::Nats("stop subscription closed".into())),
            },
            why = &mut heartbeat => {
                break why.map_err(|e| RemoteError::Nats(format!("heartbeat task: {e}")));
            }
        }
    };
    live.store(false, Ordering::Relaxed);
    heartbeat.abort();
    leave
}

/// Heartbeat until the coordinator forgets us or stops answering.
async fn heartbeats(
    client: async_nats::Client,
    subject: String,
    beat: Heartbeat,
    every: Duration,
) -> Leave {
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut misses = 0;
    loop {
        tick.tick().await;
        let answer = tokio::time::timeout(
            every.max(Duration::from_millis(500)),
            client.request(subject.clone(), nats::encode_json(&beat).into()),
        )
        .await;
        match answer {
            Ok(Ok(m)) => match nats::decode_json::<HeartbeatAck>(&m.payload, "heartbeat ack") {
                Ok(ack) if ack.known => misses = 0,
                Ok(_) => return Leave::Forgotten,
                Err(_) => misses += 1,
            },
            _ => misses += 1,
        }
        if misses >= COORDINATOR_MISSES {
            return Leave::CoordinatorGone;
        }
    }
}
