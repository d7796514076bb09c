//! The scheduler behind [`BatchEvaluator`]: one queue of candidates, dealt to the workers of any
//! number of [`Link`]s (in-process threads, iceoryx2 worker processes, NATS worker hosts) under
//! the same in-flight bounds, re-dispatch and counting rules, so the GA cannot tell where a
//! result was computed. Results are collected by index: a run is a pure function of
//! (config, seed), whatever the links and their timing.
//!
//! The scheduler keeps one blocking wait, on the [`Doorbell`] every link rings. A worker that
//! holds work without an answer for `eval_timeout` is evicted (its link replaces or forgets it);
//! a candidate whose evaluation lost its worker (or got a bad answer) `max_attempts` times is
//! evaluated by the coordinator itself when it has a [`Checker`], so that no worker, however
//! often it comes back, can sink a candidate; without one it is reported as
//! `status::WORKER_LOST` (`Outcome::failed(ResponseFailed)` for the GA) and counted.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hmas_ga::{BatchError, BatchEvaluator, Point};
use hmas_proto::{Candidate, Outcome};

// A point's extra design variables travel in the candidate's slots.
const _: () = assert!(hmas_ga::MAX_EXTRA == hmas_proto::N_EXTRA);
use hmas_transport::link::{Doorbell, Link, LinkError, LinkEvent, LinkStats};
use hmas_transport::wire::from_wire;

use crate::evaluated::Evaluated;
use rand::{RngExt, SeedableRng};

/// Upper bound of one blocking wait: how soon an interrupt (Ctrl-C) or a link's own deadline
/// (a child process to check) is seen.
const TICK: Duration = Duration::from_millis(10);

/// What the coordinator knows about a correct result, to check the results of workers outside
/// its process: `consistent` is cheap and runs on every answer; `evaluate` is the coordinator's
/// own evaluation, bit-identical to an honest worker's, for the results it re-checks.
pub trait Checker: Send + Sync {
    fn consistent(&self, o: &Outcome) -> Result<(), String>;
    fn evaluate(&self, point: &Point) -> Outcome;
}

/// Which results of out-of-process workers the coordinator re-evaluates: every one that would
/// become the best so far, the first `first` of every worker, and a random `share` of the rest
/// (drawn from a stream seeded by the run id, which no worker knows in advance).
#[derive(Debug, Clone, Copy)]
pub struct VerifyPolicy {
    pub first: u32,
    pub share: f64,
}

impl Default for VerifyPolicy {
    fn default() -> Self {
        Self {
            first: 20,
            share: 0.03,
        }
    }
}

/// Malformed, inconsistent, wrong-id or duplicate answers a worker may send before it is
/// evicted.
const MAX_STRIKES: u32 = 3;

/// Scheduling rules.
#[derive(Debug, Clone)]
pub struct SchedulerConfig {
    /// A worker that holds work and produces no answer for this long is evicted.
    pub eval_timeout: Duration,
    /// A candidate whose evaluation lost its worker this many times is evaluated by the
    /// coordinator (or, without a [`Checker`], reported lost).
    pub max_attempts: u32,
    /// Grace period for workers to stop before they are forced.
    pub shutdown_timeout: Duration,
}

impl Default for SchedulerConfig {
    fn default() -> Self {
        Self {
            eval_timeout: Duration::from_secs(30),
            max_attempts: 3,
            shutdown_timeout: Duration::from_secs(2),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum SchedulerError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("invalid scheduler setup: {0}")]
    Invalid(String),
    #[error("the scheduler is shut down")]
    ShutDown,
    #[error("interrupted")]
    Interrupted,
}

impl From<SchedulerError> for BatchError {
    fn from(e: SchedulerError) -> Self {
        match e {
            SchedulerError::Interrupted => BatchError::Interrupted,
            e => BatchError::Failed(e.to_string()),
        }
    }
}

/// Counters since the scheduler was created: its own and the sum over its links.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SchedulerStats {
    pub links: LinkStats,
    /// Workers evicted for holding work without an answer for `eval_timeout`.
    pub timeouts: u64,
    /// Answers dropped: stale, duplicate, or not matching what was sent.
    pub ignored_answers: u64,
    /// Candidates dispatched again after their worker was lost.
    pub redispatched: u64,
    /// Candidates given up with `status::WORKER_LOST` (only without a [`Checker`]).
    pub lost_candidates: u64,
    /// Candidates the coordinator evaluated itself once their attempts were used up.
    pub rescued: u64,
    /// Answers refused on arrival as inconsistent (ratios, H or fitness not following from
    /// the RMS values, non-finite values).
    pub malformed_answers: u64,
    /// Workers evicted for repeated bad answers (strikes).
    pub strike_evictions: u64,
    /// Results the coordinator re-evaluated, and those that differed from the worker's.
    pub verified: u64,
    pub mismatches: u64,
    /// Of `verified`: results of untrusted accounts (every one of them is re-evaluated).
    pub verified_untrusted: u64,
}

/// A worker as the scheduler sees it.
struct Worker {
    link: usize,
    id: u32,
    capacity: usize,
    running: usize,
    /// (candidate index, sent at), oldest first.
    in_flight: Vec<(u32, Instant)>,
    /// Last answer, or when the worker went from idle to busy.
    progress_at: Instant,
    strikes: u32,
}

struct Batch {
    generation: u32,
    points: Vec<Point>,
    results: Vec<Option<Outcome>>,
    queue: VecDeque<u32>,
    attempts: Vec<u32>,
    remaining: usize,
    /// (link, worker) of each accepted result.
    producer: Vec<Option<(usize, u32)>>,
    /// Whether the coordinator can evaluate a candidate itself (it has a [`Checker`]).
    can_rescue: bool,
    /// Candidates out of attempts, for the coordinator to evaluate.
    rescue: Vec<u32>,
}

impl Batch {
    /// Return a lost worker's unfinished candidates to the front of the queue, oldest first.
    /// The first `running` of them were being evaluated and count an attempt; a candidate out
    /// of attempts gets `status::WORKER_LOST` instead.
    fn give_back(
        &mut self,
        w: &Worker,
        max_attempts: u32,
        run_id: u64,
        stats: &mut SchedulerStats,
    ) {
        for (k, &(index, _)) in w.in_flight.iter().enumerate().rev() {
            self.retry(index, k < w.running, max_attempts, run_id, stats);
        }
    }

    /// Candidate `index` goes to the front of the queue again, `attempted` counting one more
    /// attempt; out of attempts, it goes to the coordinator ([`Batch::rescue`]), or without a
    /// checker gets `status::WORKER_LOST`. A candidate answered meanwhile is left alone.
    fn retry(
        &mut self,
        index: u32,
        attempted: bool,
        max_attempts: u32,
        run_id: u64,
        stats: &mut SchedulerStats,
    ) {
        let idx = index as usize;
        if idx >= self.results.len() || self.results[idx].is_some() || self.rescue.contains(&index)
        {
            return;
        }
        if attempted {
            self.attempts[idx] += 1;
        }
        if self.attempts[idx] >= max_attempts && self.can_rescue {
            self.rescue.push(index);
            stats.rescued += 1;
        } else if self.attempts[idx] >= max_attempts {
            self.results[idx] = Some(Outcome::worker_lost(run_id, self.generation, index));
            self.remaining -= 1;
            stats.lost_candidates += 1;
        } else {
            self.queue.push_front(index);
            stats.redispatched += 1;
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
                    weights: self.points[index as usize].weights,
                    extra: self.points[index as usize].extra,
                });
            }
        }
    }

    /// Record an answer; `false` if it is stale, duplicate or does not match its request.
    fn accept(&mut self, run_id: u64, answer: Outcome) -> bool {
        let idx = answer.index as usize;
        let matches = answer.run_id == run_id
            && answer.generation == self.generation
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

static RUN_COUNTER: AtomicU32 = AtomicU32::new(0);

/// A run id unique on this host for this process's lifetime (pid, a counter, the clock), so
/// answers of another run or an earlier scheduler are told apart.
pub fn new_run_id() -> u64 {
    let n = RUN_COUNTER.fetch_add(1, Ordering::Relaxed);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.subsec_nanos())
        .unwrap_or(0);
    (u64::from(std::process::id()) << 32) | u64::from(nanos ^ n.rotate_left(24))
}

/// One queue over any number of links. Not `Send` (iceoryx2 ports stay on their thread).
pub struct Scheduler {
    links: Vec<Box<dyn Link>>,
    doorbell: Arc<Doorbell>,
    cfg: SchedulerConfig,
    run_id: u64,
    workers: Vec<Worker>,
    stats: SchedulerStats,
    events: Vec<LinkEvent>,
    completed: Arc<AtomicUsize>,
    interrupt: Arc<AtomicBool>,
    round_trips: Vec<Duration>,
    answered_by: BTreeMap<(usize, u32), u64>,
    idle_since: Option<Instant>,
    /// Sent as the candidates' `generation`: one number per batch, so an answer left over from
    /// an earlier batch (the GA's memetic step sends several batches per generation) can never
    /// match a candidate of this one.
    batch_seq: u32,
    shut_down: bool,
    checker: Option<Arc<dyn Checker>>,
    policy: VerifyPolicy,
    /// The sampling stream of [`VerifyPolicy::share`].
    sample: rand_chacha::ChaCha8Rng,
    /// The lowest fitness accepted so far (every result that would go below it is verified).
    best_so_far: f64,
    /// Results re-evaluated per (link, worker).
    checked: BTreeMap<(usize, u32), u32>,
    /// Workers caught with a wrong result: refused for the rest of the run.
    banned: BTreeSet<(usize, u32)>,
    /// One line per integrity event (bad answers, evictions, mismatches), for the report.
    events_log: Vec<String>,
    /// The coordinator's own results of checked candidates: (batch, index, outcome).
    #[allow(clippy::type_complexity)]
    checks: (
        std::sync::mpsc::Sender<(u32, usize, Outcome)>,
        std::sync::mpsc::Receiver<(u32, usize, Outcome)>,
    ),
    checks_pending: usize,
}

impl Scheduler {
    /// `doorbell` is the one every link was given; `run_id` the one they stamp on candidates.
    pub fn new(
        links: Vec<Box<dyn Link>>,
        doorbell: Arc<Doorbell>,
        run_id: u64,
        cfg: SchedulerConfig,
    ) -> Result<Self, SchedulerError> {
        if links.is_empty() || cfg.max_attempts == 0 {
            return Err(SchedulerError::Invalid(
                "at least one link and max_attempts >= 1 are needed".into(),
            ));
        }
        Ok(Self {
            links,
            doorbell,
            cfg,
            run_id,
            workers: Vec::new(),
            stats: SchedulerStats::default(),
            events: Vec::new(),
            completed: Arc::new(AtomicUsize::new(0)),
            interrupt: Arc::new(AtomicBool::new(false)),
            round_trips: Vec::new(),
            answered_by: BTreeMap::new(),
            idle_since: None,
            batch_seq: 0,
            shut_down: false,
            checker: None,
            policy: VerifyPolicy::default(),
            sample: rand_chacha::ChaCha8Rng::seed_from_u64(run_id),
            best_so_far: f64::INFINITY,
            checked: BTreeMap::new(),
            banned: BTreeSet::new(),
            events_log: Vec::new(),
            checks: std::sync::mpsc::channel(),
            checks_pending: 0,
        })
    }

    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// Check the results of every worker outside this process: each answer on arrival
    /// ([`Checker::consistent`]) and the ones `policy` names by re-evaluation. A worker whose
    /// result differs is evicted and refused for the rest of the run, and all its results of
    /// the batch are replaced by the coordinator's own.
    pub fn set_checker(&mut self, checker: Arc<dyn Checker>, policy: VerifyPolicy) {
        self.checker = Some(checker);
        self.policy = policy;
    }

    /// The integrity events so far (bad answers, evictions, wrong results), one line each.
    pub fn integrity_log(&self) -> &[String] {
        &self.events_log
    }

    /// Whether results from this link come from outside the process.
    fn untrusted(&self, link: usize) -> bool {
        self.links[link].kind() != "in-process"
    }

    fn log(&mut self, line: String) {
        eprintln!("hmas: {line}");
        self.events_log.push(line);
    }

    /// One more bad answer of a worker; at [`MAX_STRIKES`] it is evicted ([`Link::strike_out`]:
    /// a local slot is restarted, a remote account refused for the run) and its unanswered
    /// candidates go to others.
    fn strike(&mut self, link: usize, worker: u32, why: &str, batch: Option<&mut Batch>) {
        let Some(k) = self.find(link, worker) else {
            return;
        };
        self.workers[k].strikes += 1;
        if self.workers[k].strikes < MAX_STRIKES {
            return;
        }
        let w = self.workers.remove(k);
        self.stats.strike_evictions += 1;
        let by = self.links[link]
            .account(worker)
            .map(|a| format!(" of {a}, banned for the run"))
            .unwrap_or_default();
        self.log(format!(
            "{} worker {worker}{by} evicted after {MAX_STRIKES} bad answers (last: {why})",
            self.links[link].kind()
        ));
        if let Some(b) = batch {
            b.give_back(&w, self.cfg.max_attempts, self.run_id, &mut self.stats);
        }
        let _ = self.links[link].strike_out(worker, why);
    }

    pub fn stats(&self) -> SchedulerStats {
        let mut s = self.stats;
        for l in &self.links {
            let ls = l.stats();
            s.links.spawned += ls.spawned;
            s.links.respawns += ls.respawns;
            s.links.deaths += ls.deaths;
            s.links.dead_nodes_cleaned += ls.dead_nodes_cleaned;
            s.links.joined += ls.joined;
            s.links.refused += ls.refused;
            s.links.lost += ls.lost;
            s.links.accounts_banned += ls.accounts_banned;
            s.links.banned_refused += ls.banned_refused;
        }
        s
    }

    /// Process ids of the local worker processes of every link, in link order.
    pub fn worker_pids(&self) -> Vec<Option<u32>> {
        self.links.iter().flat_map(|l| l.processes()).collect()
    }

    /// Accepted answers per (link index, worker id) so far.
    pub fn answered_by(&self) -> &BTreeMap<(usize, u32), u64> {
        &self.answered_by
    }

    /// "local 0: 812, remote 1000: 620": who evaluated how much.
    pub fn answered_summary(&self) -> String {
        self.answered_by
            .iter()
            .map(|((l, id), n)| format!("{} {id}: {n}", self.links[*l].kind()))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Ids of the workers ready now, per link index.
    pub fn ready_workers(&self) -> Vec<(usize, u32)> {
        self.workers.iter().map(|w| (w.link, w.id)).collect()
    }

    /// Send-to-answer time of every candidate of the last batch, in completion order.
    pub fn last_batch_round_trips(&self) -> &[Duration] {
        &self.round_trips
    }

    /// Results received so far in the running (or last) batch; readable from any thread.
    pub fn completed_counter(&self) -> Arc<AtomicUsize> {
        Arc::clone(&self.completed)
    }

    /// A flag that makes a running batch return [`SchedulerError::Interrupted`] within a few
    /// milliseconds (set it from a signal handler or any thread). Clear it to run batches again.
    pub fn interrupt_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.interrupt)
    }

    /// Use `flag` (e.g. the one a signal handler sets) as the interrupt flag.
    pub fn set_interrupt_flag(&mut self, flag: Arc<AtomicBool>) {
        self.interrupt = flag;
    }

    /// Reach every link once (joins, deaths), without a batch; e.g. to let workers announce
    /// themselves before the first one.
    pub fn poll_links(&mut self) -> Result<(), SchedulerError> {
        self.pump(None)
    }

    /// Stops every link's workers. Idempotent.
    pub fn shutdown(&mut self) {
        if self.shut_down {
            return;
        }
        self.shut_down = true;
        let remote = self.links.iter().any(|l| l.kind() == "remote");
        if (self.links.len() > 1 || remote) && !self.answered_by.is_empty() {
            eprintln!("hmas: evaluations per worker: {}", self.answered_summary());
        }
        for l in &mut self.links {
            l.cancel_all();
            l.shutdown(self.cfg.shutdown_timeout);
        }
        self.workers.clear();
    }

    fn check_interrupt(&self) -> Result<(), SchedulerError> {
        if self.interrupt.load(Ordering::Relaxed) {
            Err(SchedulerError::Interrupted)
        } else {
            Ok(())
        }
    }

    /// Drain every link's events; between batches (`batch == None`) answers are stale.
    fn pump(&mut self, mut batch: Option<&mut Batch>) -> Result<(), SchedulerError> {
        let now = Instant::now();
        for li in 0..self.links.len() {
            let mut events = std::mem::take(&mut self.events);
            self.links[li].poll(&mut events)?;
            for e in events.drain(..) {
                self.handle(li, e, batch.as_deref_mut(), now);
            }
            self.events = events;
        }
        Ok(())
    }

    fn find(&self, link: usize, id: u32) -> Option<usize> {
        self.workers
            .iter()
            .position(|w| w.link == link && w.id == id)
    }

    fn handle(&mut self, link: usize, e: LinkEvent, batch: Option<&mut Batch>, now: Instant) {
        match e {
            LinkEvent::Ready {
                worker,
                capacity,
                running,
            } => {
                if self.banned.contains(&(link, worker)) {
                    return;
                }
                let w = Worker {
                    link,
                    id: worker,
                    capacity: capacity.max(1),
                    running: running.clamp(1, capacity.max(1)),
                    in_flight: Vec::new(),
                    progress_at: now,
                    strikes: 0,
                };
                match self.find(link, worker) {
                    Some(k) => {
                        let old = std::mem::replace(&mut self.workers[k], w);
                        if let Some(b) = batch {
                            b.give_back(&old, self.cfg.max_attempts, self.run_id, &mut self.stats);
                        }
                    }
                    None => self.workers.push(w),
                }
            }
            LinkEvent::Lost { worker, reason } => {
                if let Some(k) = self.find(link, worker) {
                    let w = self.workers.remove(k);
                    if !w.in_flight.is_empty() {
                        eprintln!(
                            "hmas: {} candidate(s) of worker {worker} go to others ({reason})",
                            w.in_flight.len()
                        );
                    }
                    if let Some(b) = batch {
                        b.give_back(&w, self.cfg.max_attempts, self.run_id, &mut self.stats);
                    }
                }
            }
            LinkEvent::Answer {
                worker,
                mut outcome,
            } => {
                // Credited to the worker the link names (NATS: by the secret in the answer's
                // subject), whatever id the answer claims.
                outcome.worker_id = worker;
                let sent = self.find(link, worker).and_then(|k| {
                    let w = &mut self.workers[k];
                    let i = w.in_flight.iter().position(|f| f.0 == outcome.index)?;
                    w.progress_at = now;
                    Some(w.in_flight.remove(i).1)
                });
                if let Some(t) = sent {
                    self.round_trips.push(now.duration_since(t));
                }
                let Some(b) = batch else {
                    self.stats.ignored_answers += 1;
                    return;
                };
                let current = outcome.run_id == self.run_id && outcome.generation == b.generation;
                let verdict = if sent.is_none() {
                    // Left over from an abandoned batch (honest), or an answer to a candidate
                    // this worker was never given (not).
                    if current {
                        Err("an answer to a candidate it was not given".to_string())
                    } else {
                        Ok(false)
                    }
                } else if !current {
                    Err("an answer with a wrong run or batch id".to_string())
                } else if self.untrusted(link) {
                    match self.checker.as_ref().map(|c| c.consistent(&outcome)) {
                        Some(Err(e)) => {
                            self.stats.malformed_answers += 1;
                            Err(format!("an inconsistent result: {e}"))
                        }
                        _ => Ok(true),
                    }
                } else {
                    Ok(true)
                };
                let idx = outcome.index as usize;
                match verdict {
                    Ok(true) if b.accept(self.run_id, outcome) => {
                        b.producer[idx] = Some((link, worker));
                        if self.untrusted(link) {
                            self.maybe_check(b, idx, (link, worker));
                        }
                        self.completed.fetch_add(1, Ordering::Relaxed);
                        *self.answered_by.entry((link, worker)).or_default() += 1;
                    }
                    Ok(_) => self.stats.ignored_answers += 1,
                    Err(why) => {
                        self.stats.ignored_answers += 1;
                        // The candidate it held goes again, and the bad answer counts as an
                        // attempt, so a candidate no worker answers properly ends as lost.
                        if sent.is_some() {
                            b.retry(
                                idx as u32,
                                true,
                                self.cfg.max_attempts,
                                self.run_id,
                                &mut self.stats,
                            );
                        }
                        self.strike(link, worker, &why, Some(b));
                    }
                }
            }
        }
    }

    /// Re-evaluates the results [`VerifyPolicy`] names, in candidate order, and replaces every
    /// result of a worker caught with a wrong one. Results are equal bit for bit whoever
    /// computed them honestly, so this never changes a run's course.
    fn verify(&mut self, b: &mut Batch) -> Result<(), SchedulerError> {
        let Some(checker) = self.checker.clone() else {
            return Ok(());
        };
        let mut mine: Vec<(usize, Outcome)> = Vec::with_capacity(self.checks_pending);
        while self.checks_pending > 0 {
            let got = self
                .checks
                .1
                .recv()
                .map_err(|_| SchedulerError::Invalid("the verification pool stopped".into()))?;
            self.checks_pending -= 1;
            if got.0 == b.generation {
                mine.push((got.1, got.2));
            }
        }
        // Candidate order, so that what is logged does not depend on timing.
        mine.sort_by_key(|m| m.0);
        self.stats.verified += mine.len() as u64;
        for (i, mine) in &mine {
            let theirs = b.results[*i].expect("complete batch");
            // A worker caught earlier in this batch has had all its results replaced.
            if let Some(key) = b.producer[*i] {
                if !same_result(mine, &theirs) {
                    self.stats.mismatches += 1;
                    self.catch(key, b, &*checker, *i, &theirs, mine)?;
                }
            }
        }
        for o in b.results.iter().flatten() {
            if o.fitness < self.best_so_far {
                self.best_so_far = o.fitness;
            }
        }
        Ok(())
    }

    /// On arrival of an accepted result of an out-of-process worker: re-evaluate it in the
    /// background if [`VerifyPolicy`] names it, while the workers go on with the batch.
    fn maybe_check(&mut self, b: &Batch, i: usize, key: (usize, u32)) {
        let Some(checker) = self.checker.clone() else {
            return;
        };
        let o = b.results[i].expect("accepted");
        let seen = self.checked.entry(key).or_default();
        let draw = self.sample.random::<f64>();
        // Failures too are checked in the first and sampled results: a worker must not be
        // able to sink good candidates either.
        // An untrusted account's results are all checked: then no result of it reaches the
        // search unchecked, and the run's outcome does not depend on its honesty.
        let all = self.links[key.0].verify_all(key.1);
        let must = all
            || (o.status == hmas_proto::status::OK && o.fitness < self.best_so_far)
            || *seen < self.policy.first
            || draw < self.policy.share;
        if !must {
            return;
        }
        *seen += 1;
        if all {
            self.stats.verified_untrusted += 1;
        }
        if o.fitness < self.best_so_far {
            // Later arrivals of this batch are checked against it (which ones depends on
            // timing; the results never do).
            self.best_so_far = o.fitness;
        }
        let (run_id, generation, point) = (self.run_id, b.generation, b.points[i]);
        let tx = self.checks.0.clone();
        self.checks_pending += 1;
        rayon::spawn(move || {
            let mine = own_result(&*checker, run_id, generation, &point, i);
            let _ = tx.send((generation, i, mine));
        });
    }

    /// The coordinator's own result for candidate `i` of `b`, with the batch's identity.
    fn own(&self, checker: &dyn Checker, b: &Batch, i: usize) -> Outcome {
        own_result(checker, self.run_id, b.generation, &b.points[i], i)
    }

    /// A worker's result differed from the coordinator's: evict and refuse it, and replace all
    /// its results of this batch (every one is suspect) by the coordinator's.
    fn catch(
        &mut self,
        key: (usize, u32),
        b: &mut Batch,
        checker: &dyn Checker,
        i: usize,
        theirs: &Outcome,
        mine: &Outcome,
    ) -> Result<(), SchedulerError> {
        let (link, worker) = key;
        let kind = self.links[link].kind();
        let by = self.links[link]
            .account(worker)
            .map(|a| format!(" of {a}"))
            .unwrap_or_default();
        self.banned.insert(key);
        if let Some(k) = self.find(link, worker) {
            self.workers.remove(k);
        }
        let mut replaced = 0;
        for j in 0..b.results.len() {
            if b.producer[j] == Some(key) {
                b.results[j] = Some(self.own(checker, b, j));
                b.producer[j] = None;
                replaced += 1;
            }
        }
        self.log(format!(
            "{kind} worker {worker}{by} returned a wrong result (candidate {i}: fitness {} where the \
             coordinator computes {}): evicted and refused for the rest of the run; its {replaced} \
             result(s) of this batch re-evaluated by the coordinator",
            theirs.fitness, mine.fitness
        ));
        self.links[link].ban(
            worker,
            "returned a result that differs from the coordinator's",
        )?;
        Ok(())
    }

    /// When every local worker was refused and no remote link can bring new ones, the
    /// coordinator evaluates what is left itself rather than wait for ever.
    fn evaluate_left_over(&mut self, b: &mut Batch) {
        let Some(checker) = self.checker.clone() else {
            return;
        };
        if !self.workers.is_empty()
            || self.banned.is_empty()
            || self.links.iter().any(|l| l.kind() == "remote")
        {
            return;
        }
        while let Some(c) = b.next_candidate(self.run_id) {
            let i = c.index as usize;
            b.results[i] = Some(self.own(&*checker, b, i));
            b.remaining -= 1;
        }
    }

    /// The coordinator's own results for the candidates whose attempts ran out: none is given
    /// up while the coordinator can evaluate it (bit-identical to a worker's result, so the run
    /// does not depend on which workers failed).
    fn evaluate_rescued(&mut self, b: &mut Batch) {
        let Some(checker) = self.checker.clone() else {
            return;
        };
        for index in std::mem::take(&mut b.rescue) {
            let i = index as usize;
            if b.results[i].is_some() {
                continue; // a late answer of its last worker came first
            }
            b.results[i] = Some(self.own(&*checker, b, i));
            b.remaining -= 1;
            self.completed.fetch_add(1, Ordering::Relaxed);
            self.log(format!(
                "candidate {index} of batch {} evaluated by the coordinator after {} failed \
                 attempts (lost or bad answers)",
                b.generation, self.cfg.max_attempts
            ));
        }
    }

    /// Evict workers that hold work without an answer for `eval_timeout`.
    fn check_timeouts(&mut self, b: &mut Batch) -> Result<(), SchedulerError> {
        let now = Instant::now();
        let mut k = 0;
        while k < self.workers.len() {
            let w = &self.workers[k];
            if w.in_flight.is_empty() || now.duration_since(w.progress_at) <= self.cfg.eval_timeout
            {
                k += 1;
                continue;
            }
            let w = self.workers.remove(k);
            self.stats.timeouts += 1;
            let reason = format!("no answer for {:?}", self.cfg.eval_timeout);
            eprintln!(
                "hmas: worker {} evicted ({reason}); {} candidate(s) go again",
                w.id,
                w.in_flight.len()
            );
            b.give_back(&w, self.cfg.max_attempts, self.run_id, &mut self.stats);
            self.links[w.link].evict(w.id, &reason)?;
        }
        Ok(())
    }

    /// One candidate per worker with room per round, so a batch spreads evenly.
    fn dispatch(&mut self, b: &mut Batch) -> Result<(), SchedulerError> {
        let mut touched = vec![false; self.links.len()];
        'rounds: loop {
            let mut sent_any = false;
            for w in &mut self.workers {
                if w.in_flight.len() >= w.capacity {
                    continue;
                }
                let Some(c) = b.next_candidate(self.run_id) else {
                    break 'rounds;
                };
                if let Err(e) = self.links[w.link].send(w.id, &c) {
                    b.queue.push_front(c.index);
                    return Err(e.into());
                }
                let now = Instant::now();
                if w.in_flight.is_empty() {
                    w.progress_at = now;
                }
                w.in_flight.push((c.index, now));
                touched[w.link] = true;
                sent_any = true;
            }
            if !sent_any {
                break;
            }
        }
        for (l, _) in self.links.iter_mut().zip(&touched).filter(|(_, t)| **t) {
            l.flush()?;
        }
        Ok(())
    }

    fn next_timeout(&self) -> Duration {
        let now = Instant::now();
        self.workers
            .iter()
            .filter(|w| !w.in_flight.is_empty())
            .map(|w| w.progress_at + self.cfg.eval_timeout)
            .chain(self.links.iter().filter_map(|l| l.next_deadline()))
            .map(|t| t.saturating_duration_since(now))
            .fold(TICK, Duration::min)
    }

    /// No worker at all (remote only, nobody joined yet): say what to start, now and then.
    fn idle_hint(&mut self) {
        let now = Instant::now();
        if !self.workers.is_empty() {
            self.idle_since = None;
            return;
        }
        let since = *self.idle_since.get_or_insert(now);
        if now.duration_since(since) >= Duration::from_secs(10) {
            for h in self.links.iter().filter_map(|l| l.idle_hint()) {
                eprintln!("hmas: waiting for workers: {h}");
            }
            self.idle_since = Some(now);
        }
    }

    fn run_batch(&mut self, b: &mut Batch) -> Result<(), SchedulerError> {
        loop {
            self.check_interrupt()?;
            self.pump(Some(b))?;
            self.check_timeouts(b)?;
            self.evaluate_rescued(b);
            if b.remaining == 0 {
                return Ok(());
            }
            self.dispatch(b)?;
            self.evaluate_left_over(b);
            if b.remaining == 0 {
                return Ok(());
            }
            self.idle_hint();
            self.doorbell.wait(self.next_timeout());
        }
    }

    /// Evaluates one generation and returns the wire outcomes (with `worker_id`, `eval_ns`) in
    /// candidate order: `result[i].index == i`. Lost candidates have `status::WORKER_LOST`.
    pub fn evaluate_batch_wire(
        &mut self,
        generation: u32,
        points: &[Point],
    ) -> Result<Vec<Outcome>, SchedulerError> {
        if self.shut_down {
            return Err(SchedulerError::ShutDown);
        }
        let n = u32::try_from(points.len())
            .map_err(|_| SchedulerError::Invalid("batch too large".into()))?;
        // Leftovers of a batch that ended in an error.
        for l in &mut self.links {
            l.cancel_all();
        }
        for w in &mut self.workers {
            w.in_flight.clear();
        }
        self.round_trips.clear();
        self.completed.store(0, Ordering::Relaxed);
        self.batch_seq = self.batch_seq.wrapping_add(1);
        let mut b = Batch {
            generation: self.batch_seq,
            points: points.to_vec(),
            results: vec![None; points.len()],
            queue: (0..n).collect(),
            attempts: vec![0; points.len()],
            remaining: points.len(),
            producer: vec![None; points.len()],
            can_rescue: self.checker.is_some(),
            rescue: Vec::new(),
        };
        self.run_batch(&mut b)?;
        self.verify(&mut b)?;
        Ok(b.results
            .into_iter()
            .map(|o| {
                let mut o = o.expect("every candidate has an outcome");
                o.generation = generation;
                o
            })
            .collect())
    }
}

/// `worker_id` of a result the coordinator computed itself.
const COORDINATOR_ID: u32 = u32::MAX - 1;

/// The coordinator's own result for candidate `i` (`point`) of batch `generation`.
fn own_result(
    checker: &dyn Checker,
    run_id: u64,
    generation: u32,
    point: &Point,
    i: usize,
) -> Outcome {
    let mut o = checker.evaluate(point);
    o.run_id = run_id;
    o.generation = generation;
    o.index = i as u32;
    o.worker_id = COORDINATOR_ID;
    o
}

/// Equal bit for bit in everything the GA uses (NaN-safe).
fn same_result(a: &Outcome, b: &Outcome) -> bool {
    from_wire(a).bits() == from_wire(b).bits()
}

impl BatchEvaluator<Evaluated> for Scheduler {
    fn evaluate_batch(
        &mut self,
        generation: u32,
        points: &[Point],
    ) -> Result<Vec<Evaluated>, BatchError> {
        let wire = self.evaluate_batch_wire(generation, points)?;
        Ok(wire.iter().map(|w| Evaluated(from_wire(w))).collect())
    }

    fn describe(&self) -> String {
        self.links
            .iter()
            .map(|l| l.describe())
            .collect::<Vec<_>>()
            .join(" + ")
    }
}

impl Drop for Scheduler {
    fn drop(&mut self) {
        self.shutdown();
    }
}
