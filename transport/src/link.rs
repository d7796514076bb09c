//! The one abstraction the scheduler sees: a [`Link`] to some workers. Each transport
//! (in-process threads, iceoryx2 worker processes, NATS worker hosts) is one link with its own
//! way of waking the scheduler: everything a link learns ends in [`Doorbell::ring`], and the
//! scheduler blocks on that one doorbell, whatever mix of links a run has.

use std::sync::{Condvar, Mutex};
use std::time::{Duration, Instant};

use hmas_proto::{Candidate, Outcome};

/// What a link reports to the scheduler, drained by [`Link::poll`].
// Answers dominate and travel through one reused Vec: boxing them would allocate per answer.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum LinkEvent {
    /// `worker` takes work: at most `capacity` candidates queued, of which the first `running`
    /// are being evaluated at once (they count an attempt when the worker is lost). A worker
    /// that is replaced (restarted process) is announced again with the same id.
    Ready {
        worker: u32,
        capacity: usize,
        running: usize,
    },
    /// An answer from `worker` (identity fields as the worker sent them: the scheduler checks).
    Answer { worker: u32, outcome: Outcome },
    /// `worker` is gone (died, lost its heartbeat, left); its unanswered candidates go to others.
    Lost { worker: u32, reason: String },
}

/// Why a link cannot go on; fatal for the run (a worker refused for a wrong config will not
/// fix itself by being restarted).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct LinkError(pub String);

/// Counters of one link since it was created; the scheduler adds them up.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkStats {
    /// Processes started (local workers).
    pub spawned: u64,
    /// Starts after the initial ones (deaths, timeouts, failed starts).
    pub respawns: u64,
    /// Workers found dead while they should have been running.
    pub deaths: u64,
    /// Dead iceoryx2 nodes whose resources were removed.
    pub dead_nodes_cleaned: u64,
    /// Remote workers that joined, were refused at the handshake, or were lost.
    pub joined: u64,
    pub refused: u64,
    pub lost: u64,
    /// Remote accounts (NATS users) banned for the rest of the run, and the registrations of
    /// banned accounts refused since.
    pub accounts_banned: u64,
    pub banned_refused: u64,
}

/// A transport to some workers, driven by one scheduler thread.
pub trait Link {
    /// One line for logs ("iceoryx2, 2 worker processes").
    fn describe(&self) -> String;
    /// What kind of worker this link has, for per-worker counts ("in-process", "local",
    /// "remote").
    fn kind(&self) -> &'static str;
    /// Appends what happened since the last call; never blocks.
    fn poll(&mut self, events: &mut Vec<LinkEvent>) -> Result<(), LinkError>;
    /// Hands one candidate to a worker announced [`LinkEvent::Ready`] and not lost since.
    fn send(&mut self, worker: u32, candidate: &Candidate) -> Result<(), LinkError>;
    /// End of a dispatch round (e.g. one notification per worker that got work).
    fn flush(&mut self) -> Result<(), LinkError> {
        Ok(())
    }
    /// The scheduler gave up on `worker` (no answer for too long): replace or forget it. Its
    /// candidates were already taken back; late answers from it are dropped (they are no longer
    /// in flight), the candidates are evaluated again elsewhere.
    fn evict(&mut self, worker: u32, reason: &str) -> Result<(), LinkError>;
    /// Evict a worker caught with a wrong result and do not replace it: a local slot stays
    /// stopped; a remote worker is dropped (the scheduler ignores its id from then on).
    fn ban(&mut self, worker: u32, reason: &str) -> Result<(), LinkError> {
        self.evict(worker, reason)
    }
    /// Evict a worker for repeated bad answers. A link that starts its workers itself replaces
    /// it (a fresh process of this build is as good as any); a link whose workers come on their
    /// own refuses where it came from (a remote account), or the same client would register
    /// again at once and go on sinking candidates.
    fn strike_out(&mut self, worker: u32, reason: &str) -> Result<(), LinkError> {
        self.evict(worker, reason)
    }
    /// Whether every result of `worker` must be re-evaluated before the search sees it (it
    /// comes from an account the operator does not trust).
    fn verify_all(&self, worker: u32) -> bool {
        let _ = worker;
        false
    }
    /// Who stands behind `worker` when the link can tell (a remote worker's NATS user), for
    /// the integrity log.
    fn account(&self, worker: u32) -> Option<String> {
        let _ = worker;
        None
    }
    /// Forget work sent before an abandoned batch (its answers would be stale anyway).
    fn cancel_all(&mut self) {}
    /// When this link next needs a [`Link::poll`] without being rung (startup deadlines).
    fn next_deadline(&self) -> Option<Instant> {
        None
    }
    /// What to tell the user when no worker at all is available.
    fn idle_hint(&self) -> Option<String> {
        None
    }
    fn stats(&self) -> LinkStats {
        LinkStats::default()
    }
    /// Process ids of this link's local worker processes, by worker id (logs, tests).
    fn processes(&self) -> Vec<Option<u32>> {
        Vec::new()
    }
    /// Stops every worker: ask, wait up to `grace`, then force. Idempotent.
    fn shutdown(&mut self, grace: Duration);
}

/// The scheduler's one blocking wait. Rings are not counted: one wake-up drains everything.
#[derive(Debug, Default)]
pub struct Doorbell {
    rung: Mutex<bool>,
    cv: Condvar,
}

impl Doorbell {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn ring(&self) {
        let mut r = self.rung.lock().unwrap_or_else(|e| e.into_inner());
        *r = true;
        self.cv.notify_one();
    }

    /// Waits until rung (returns at once if it rang since the last wait) or `timeout` passed.
    pub fn wait(&self, timeout: Duration) {
        let mut r = self.rung.lock().unwrap_or_else(|e| e.into_inner());
        if !*r {
            r = self
                .cv
                .wait_timeout(r, timeout)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        *r = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    #[test]
    fn a_ring_before_the_wait_is_not_lost() {
        let d = Doorbell::new();
        d.ring();
        let t = Instant::now();
        d.wait(Duration::from_secs(5));
        assert!(t.elapsed() < Duration::from_secs(1));
        // Consumed: the next wait times out.
        let t = Instant::now();
        d.wait(Duration::from_millis(30));
        assert!(t.elapsed() >= Duration::from_millis(25));
    }

    #[test]
    fn a_ring_from_another_thread_wakes_the_waiter() {
        let d = Arc::new(Doorbell::new());
        let d2 = Arc::clone(&d);
        let h = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(20));
            d2.ring();
        });
        let t = Instant::now();
        d.wait(Duration::from_secs(5));
        assert!(t.elapsed() < Duration::from_secs(2));
        h.join().unwrap();
    }
}
