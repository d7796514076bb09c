//! How the GA sees evaluation: a batch of points (weight sets, and the extra design variables
//! of a run that has them) in, outcomes out, in the same order.
//! Whatever transport sits behind it (in-process threads, iceoryx2 worker processes, remote
//! workers over NATS), results are returned by index, so a run is a pure function of
//! (config, seed).

/// Number of weights the GA tunes: 11 output weights q_1..q_11, 4 input weights r_1..r_4.
pub const N_WEIGHTS: usize = 15;

/// One GA candidate's weights (q_1..q_11, r_1..r_4).
pub type WeightSet = [f64; N_WEIGHTS];

/// The most design variables a genome carries beyond the 15 weights (the filter's knobs,
/// `[sensing] tune`).
pub const MAX_EXTRA: usize = 2;

/// A box of one extra design variable, searched in log10: `10^lo ..= 10^hi`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GeneBox {
    pub lo: f64,
    pub hi: f64,
}

impl GeneBox {
    /// The box of values `lo ..= hi` (both > 0).
    pub fn of_values(lo: f64, hi: f64) -> Self {
        GeneBox {
            lo: lo.log10(),
            hi: hi.log10(),
        }
    }
    pub fn is_valid(&self) -> bool {
        self.lo.is_finite() && self.hi.is_finite() && self.lo < self.hi
    }
}

/// One point the search asks to evaluate: the weights and, in slot j, the value of extra
/// design variable j (NaN in the slots the run does not search).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point {
    pub weights: WeightSet,
    pub extra: [f64; MAX_EXTRA],
}

impl Point {
    /// A point of the weights alone.
    pub fn weights(weights: WeightSet) -> Self {
        Point {
            weights,
            extra: [f64::NAN; MAX_EXTRA],
        }
    }
}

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
    /// Evaluates `points`; `result[i]` belongs to `points[i]`.
    fn evaluate_batch(&mut self, generation: u32, points: &[Point]) -> Result<Vec<O>, BatchError>;
    /// A short description for logs ("in-process, 2 threads", "iceoryx2 pool, 2 workers").
    fn describe(&self) -> String;
}
