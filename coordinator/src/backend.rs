//! Where a run's evaluations go: the links a command line asks for, behind one scheduler.
//! `--workers 0` without `--nats` = in-process threads; `--workers N` = N local worker
//! processes over iceoryx2; `--nats URL` adds remote worker hosts (and with `--workers 0`, only
//! them: then no shared memory is created at all).

use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{anyhow, Result};
use hmas_model::evaluator::Evaluator;
use hmas_transport::inproc::InProcessLink;
use hmas_transport::ipc::{IpcConfig, IpcLink, WorkerCommand};
use hmas_transport::link::{Doorbell, Link};
use hmas_transport::nats::{NatsAuth, NatsLink, RemoteConfig};
use hmas_transport::wire::{from_wire, to_wire};

use crate::config::RunConfig;
use crate::scheduler::{new_run_id, Checker, Scheduler, SchedulerConfig, VerifyPolicy};

/// The run's own evaluator as the judge of workers' results.
struct EvaluatorChecker(Arc<Evaluator>);

impl Checker for EvaluatorChecker {
    fn consistent(&self, o: &hmas_proto::Outcome) -> Result<(), String> {
        use hmas_proto::status;
        if ![status::OK, status::CARE_FAILED, status::RESPONSE_FAILED].contains(&o.status) {
            return Err(format!("status {} is not an evaluator's", o.status));
        }
        let mut back = from_wire(o);
        // from_wire keeps a failure's fitness only for known codes: compare the wire value.
        back.fitness = o.fitness;
        self.0.consistent(&back)
    }

    fn evaluate(&self, p: &hmas_ga::Point) -> hmas_proto::Outcome {
        to_wire(&self.0.evaluate_point(&p.weights, &p.extra))
    }
}

/// Remote workers: where they join and how this coordinator authenticates.
#[derive(Debug, Clone)]
pub struct NatsOptions {
    pub url: String,
    pub subject: String,
    pub heartbeat_timeout: Duration,
    pub auth: NatsAuth,
    /// NATS users whose every result is re-evaluated ([`RemoteConfig::untrusted_accounts`]).
    pub untrusted_accounts: std::collections::BTreeSet<String>,
}

/// What the command line says about evaluation.
#[derive(Debug, Clone)]
pub struct ExecOptions {
    /// Local worker processes; `None` = one per core.
    pub workers: Option<usize>,
    pub eval_timeout: Duration,
    pub nats: Option<NatsOptions>,
    /// Which results of worker processes the coordinator re-evaluates.
    pub verify: VerifyPolicy,
}

impl Default for ExecOptions {
    fn default() -> Self {
        Self {
            workers: None,
            eval_timeout: Duration::from_secs(30),
            nats: None,
            verify: VerifyPolicy::default(),
        }
    }
}

pub fn default_workers() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// The scheduler over the links `exec` asks for. Local workers read `dir/config.toml` and log
/// to `dir/worker-<id>.log`; `interrupt` becomes the scheduler's interrupt flag. `hash` is the
/// run's `evaluation_identity`: workers must share the model and the exact arithmetic of its
/// evaluation.
pub fn scheduler(
    cfg: &RunConfig,
    dir: &Path,
    evaluator: Arc<Evaluator>,
    hash: [u8; 32],
    exec: &ExecOptions,
    interrupt: Arc<AtomicBool>,
) -> Result<Scheduler> {
    let doorbell = Arc::new(Doorbell::new());
    let run_id = new_run_id();
    let workers = exec.workers.unwrap_or_else(default_workers);
    let mut links: Vec<Box<dyn Link>> = Vec::new();
    if workers == 0 && exec.nats.is_none() {
        links.push(Box::new(
            InProcessLink::new(
                Arc::clone(&evaluator),
                default_workers(),
                Arc::clone(&doorbell),
            )
            .map_err(|e| anyhow!("{e}"))?,
        ));
    }
    if workers > 0 {
        let ipc = IpcConfig {
            workers,
            worker_log_dir: Some(dir.to_path_buf()),
            ..IpcConfig::default()
        };
        let cmd = WorkerCommand::this_executable(&dir.join(crate::run::CONFIG))
            .map_err(|e| anyhow!("{e}"))?;
        let link = IpcLink::start(cmd, hash, run_id, ipc, Arc::clone(&doorbell)).map_err(|e| {
            anyhow!(
                "cannot start the local workers: {e} (see {}/worker-*.log, or use --workers 0 \
                 for in-process evaluation)",
                dir.display()
            )
        })?;
        links.push(Box::new(link));
    }
    if let Some(n) = &exec.nats {
        let remote = RemoteConfig {
            subject: n.subject.clone(),
            lost_after: n.heartbeat_timeout,
            untrusted_accounts: n.untrusted_accounts.clone(),
            ..RemoteConfig::new(n.url.clone(), n.auth.clone(), cfg.to_toml_string())
        };
        let link = NatsLink::start(remote, hash, run_id, Arc::clone(&doorbell))
            .map_err(|e| anyhow!("{e}"))?;
        links.push(Box::new(link));
    }
    let sched_cfg = SchedulerConfig {
        eval_timeout: exec.eval_timeout,
        ..SchedulerConfig::default()
    };
    let mut s = Scheduler::new(links, doorbell, run_id, sched_cfg).map_err(|e| anyhow!("{e}"))?;
    s.set_interrupt_flag(interrupt);
    s.set_checker(Arc::new(EvaluatorChecker(evaluator)), exec.verify);
    Ok(s)
}
