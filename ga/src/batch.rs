//! How the GA sees evaluation: a batch of weight sets in, outcomes out, in the same order.
//! Whatever transport sits behind it (in-process threads, iceoryx2 worker processes, remote
//! workers over NATS), results are returned by index, so a run is a pure function of
//! (config, seed).

/// Number of weights the GA tunes: 11 output weights q_1..q_11, 4 input weights r_1..r_4.
pub const N_WEIGHTS: usize = 15;

/// One GA candidate's weights (q_1..q_11, r_1..r_4).
pub type WeightSet = [f64; N_WEIGHTS];

/// What the GA needs of an outcome; the rest (RMS, ratios, forces) travels with it untouched
/// into the cache, the checkpoint and the report.
pub trait Scored: Clone {
    /// What the GA minimises (H when feasible, penalised otherwise).
    fn fitness(&self) -> f64;
    /// The objective H itself (for the mean over feasible individuals in the history).
    fn h(&self) -> f64;
    fn feasible(&self) -> bool;
}

/// A batch that could not be evaluated (the pool is gone, interrupted, refused, ...).
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error("evaluation interrupted")]
    Interrupted,
    #[error("{0}")]
    Failed(String),
}

/// The GA's only view of evaluation.
pub trait BatchEvaluator<O> {
    /// Evaluates `weights`; `result[i]` belongs to `weights[i]`.
    fn evaluate_batch(
        &mut self,
        generation: u32,
        weights: &[WeightSet],
    ) -> Result<Vec<O>, BatchError>;
    /// A short description for logs ("in-process, 2 threads", "iceoryx2 pool, 2 workers").
    fn describe(&self) -> String;
}
