//! The in-process link (`--workers 0`): a rayon thread pool in the coordinator's own process,
//! announced to the scheduler as one worker that evaluates `threads` candidates at once.
//! Answers wake the scheduler through its doorbell, like every other link.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use hmas_model::evaluator::Evaluator;
use hmas_proto::{Candidate, Outcome};

use crate::link::{Doorbell, Link, LinkError, LinkEvent};
use crate::wire::to_wire;

/// Candidates queued per thread, so a thread never waits for the scheduler.
const PER_THREAD: usize = 2;

pub struct InProcessLink {
    evaluator: Arc<Evaluator>,
    pool: rayon::ThreadPool,
    threads: usize,
    answers: Arc<Mutex<Vec<Outcome>>>,
    doorbell: Arc<Doorbell>,
    /// Bumped by `cancel_all`: queued candidates of an older epoch are skipped.
    epoch: Arc<AtomicU64>,
    announced: bool,
}

impl InProcessLink {
    pub fn new(
        evaluator: Arc<Evaluator>,
        threads: usize,
        doorbell: Arc<Doorbell>,
    ) -> Result<Self, LinkError> {
        let threads = threads.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("hmas-eval-{i}"))
            .build()
            .map_err(|e| LinkError(format!("cannot start {threads} evaluation threads: {e}")))?;
        Ok(Self {
            evaluator,
            pool,
            threads,
            answers: Arc::new(Mutex::new(Vec::new())),
            doorbell,
            epoch: Arc::new(AtomicU64::new(0)),
            announced: false,
        })
    }
}

impl Link for InProcessLink {
    fn describe(&self) -> String {
        format!("in-process, {} thread(s)", self.threads)
    }

    fn kind(&self) -> &'static str {
        "in-process"
    }

    fn poll(&mut self, events: &mut Vec<LinkEvent>) -> Result<(), LinkError> {
        if !self.announced {
            self.announced = true;
            events.push(LinkEvent::Ready {
                worker: 0,
                capacity: self.threads * PER_THREAD,
                running: self.threads,
            });
        }
        let answers = std::mem::take(&mut *self.answers.lock().unwrap_or_else(|e| e.into_inner()));
        events.extend(
            answers
                .into_iter()
                .map(|outcome| LinkEvent::Answer { worker: 0, outcome }),
        );
        Ok(())
    }

    fn send(&mut self, _worker: u32, candidate: &Candidate) -> Result<(), LinkError> {
        let c = *candidate;
        let ev = Arc::clone(&self.evaluator);
        let answers = Arc::clone(&self.answers);
        let doorbell = Arc::clone(&self.doorbell);
        let epoch = Arc::clone(&self.epoch);
        let mine = epoch.load(Ordering::Relaxed);
        self.pool.spawn(move || {
            if epoch.load(Ordering::Relaxed) != mine {
                return;
            }
            let t = Instant::now();
            let mut o = to_wire(&ev.evaluate_point(&c.weights, &c.extra));
            o.run_id = c.run_id;
            o.generation = c.generation;
            o.index = c.index;
            o.eval_ns = u64::try_from(t.elapsed().as_nanos()).unwrap_or(u64::MAX);
            answers.lock().unwrap_or_else(|e| e.into_inner()).push(o);
            doorbell.ring();
        });
        Ok(())
    }

    fn evict(&mut self, _worker: u32, reason: &str) -> Result<(), LinkError> {
        // Threads of this process cannot be replaced; on a machine so loaded that the pool
        // answered nothing for `eval_timeout`, take the candidates again (their late answers are
        // dropped) rather than fail the run.
        eprintln!("hmas: in-process evaluation slow ({reason}); its candidates go again");
        self.announced = false;
        Ok(())
    }

    fn cancel_all(&mut self) {
        self.epoch.fetch_add(1, Ordering::Relaxed);
        self.answers
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clear();
    }

    fn shutdown(&mut self, _grace: Duration) {
        self.cancel_all();
    }
}
