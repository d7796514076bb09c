//! How the GA sees evaluation: a batch of weight sets in, outcomes out, in the same order.
//! Whatever transport sits behind it (in-process threads, the iceoryx2 pool, remote workers),
//! results are returned by index, so a run is a pure function of (config, seed).

use hmas::config::N_WEIGHTS;
use hmas::evaluator::{Evaluator, Outcome};
use rayon::prelude::*;
use std::sync::Arc;

/// One GA candidate's weights (p_1..p_11, s_1..s_4).
pub type WeightSet = [f64; N_WEIGHTS];

/// A batch that could not be evaluated (the pool is gone, interrupted, refused, ...).
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error("evaluation interrupted")]
    Interrupted,
    #[error("{0}")]
    Failed(String),
}

/// The GA's only view of evaluation.
pub trait BatchEvaluator {
    /// Evaluates `weights`; `result[i]` belongs to `weights[i]`.
    fn evaluate_batch(
        &mut self,
        generation: u32,
        weights: &[WeightSet],
    ) -> Result<Vec<Outcome>, BatchError>;
    /// A short description for logs ("in-process, 2 threads", "iceoryx2 pool, 2 workers").
    fn describe(&self) -> String;
}

/// In-process evaluation on a rayon thread pool (`--workers 0`).
pub struct InProcess {
    evaluator: Arc<Evaluator>,
    pool: rayon::ThreadPool,
    threads: usize,
}

impl InProcess {
    pub fn new(evaluator: Arc<Evaluator>, threads: usize) -> Self {
        let threads = threads.max(1);
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        InProcess {
            evaluator,
            pool,
            threads,
        }
    }
}

impl BatchEvaluator for InProcess {
    fn evaluate_batch(
        &mut self,
        _generation: u32,
        weights: &[WeightSet],
    ) -> Result<Vec<Outcome>, BatchError> {
        let ev = &self.evaluator;
        Ok(self
            .pool
            .install(|| weights.par_iter().map(|w| ev.evaluate(w)).collect()))
    }
    fn describe(&self) -> String {
        format!("in-process, {} thread(s)", self.threads)
    }
}
