//! The scheduler behind [`BatchEvaluator`]: one queue of candidates, dealt to the workers of any
//! number of [`Link`]s (in-process threads, iceoryx2 worker processes, NATS worker hosts) under
//! the same in-flight bounds, re-dispatch and counting rules, so the GA cannot tell where a
//! result was computed. Results are collected by index: a run is a pure function of
//! (config, seed), whatever the links and their timing.
//!
//! The scheduler keeps one blocking wait, on the [`Doorbell`] every link rings. A worker that
//! holds work without an answer for `eval_timeout` is evicted (its link replaces or forgets it);
//! a candidate whose evaluation lost its worker `max_attempts` times is reported as
//! `status::WORKER_LOST` (`Outcome::failed(ResponseFailed)` for the GA).

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use hmas_ga::{BatchError, BatchEvaluator, WeightSet};
use hmas_proto::{Candidate, Outcome, N_WEIGHTS};
use hmas_transport::link::{Doorbell, Link, LinkError, LinkEvent, LinkStats};
use hmas_transport::wire::from_wire;

use crate::evaluated::Evaluated;

/// Upper bound of one blocking wait: how soon an interrupt (Ctrl-C) or a link's own deadline
/// (a child process to check) is seen.
const TICK: Duration = Duration::from_millis(10);

/// Scheduling rules.
#[derive(Debug, Clone)]
pub struct SchedulerConfig {
    /// A worker that holds work and produces no answer for this long is evicted.
    pub eval_timeout: Duration,
    /// A candidate whose evaluation lost its worker this many times is reported lost.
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
    /// Candidates given up with `status::WORKER_LOST`.
    pub lost_candidates: u64,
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
            let idx = index as usize;
            if self.results[idx].is_some() {
                continue;
            }
            if k < w.running {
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
        })
    }

    pub fn run_id(&self) -> u64 {
        self.run_id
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
                let w = Worker {
                    link,
                    id: worker,
                    capacity: capacity.max(1),
                    running: running.clamp(1, capacity.max(1)),
                    in_flight: Vec::new(),
                    progress_at: now,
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
                // Credited to the worker the link names (for NATS, still the id the answer
                // claims: the link cannot tell senders apart yet).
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
                if sent.is_some() && b.accept(self.run_id, outcome) {
                    self.completed.fetch_add(1, Ordering::Relaxed);
                    *self.answered_by.entry((link, worker)).or_default() += 1;
                } else {
                    self.stats.ignored_answers += 1;
                    let idx = outcome.index as usize;
                    if sent.is_some() && idx < b.results.len() && b.results[idx].is_none() {
                        b.queue.push_front(outcome.index);
                    }
                }
            }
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
            if b.remaining == 0 {
                return Ok(());
            }
            self.dispatch(b)?;
            self.idle_hint();
            self.doorbell.wait(self.next_timeout());
        }
    }

    /// Evaluates one generation and returns the wire outcomes (with `worker_id`, `eval_ns`) in
    /// candidate order: `result[i].index == i`. Lost candidates have `status::WORKER_LOST`.
    pub fn evaluate_batch_wire(
        &mut self,
        generation: u32,
        weights: &[[f64; N_WEIGHTS]],
    ) -> Result<Vec<Outcome>, SchedulerError> {
        if self.shut_down {
            return Err(SchedulerError::ShutDown);
        }
        let n = u32::try_from(weights.len())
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
            weights: weights.to_vec(),
            results: vec![None; weights.len()],
            queue: (0..n).collect(),
            attempts: vec![0; weights.len()],
            remaining: weights.len(),
        };
        self.run_batch(&mut b)?;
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

impl BatchEvaluator<Evaluated> for Scheduler {
    fn evaluate_batch(
        &mut self,
        generation: u32,
        weights: &[WeightSet],
    ) -> Result<Vec<Evaluated>, BatchError> {
        let wire = self.evaluate_batch_wire(generation, weights)?;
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
