//! hmas-ga: the genetic algorithm that tunes the 15 LQR weights, and its `[ga]` settings.
//!
//! Read `batch` (the one trait through which the GA sees evaluation), then `settings`, then
//! `search` (the GA state and its steps); `pareto` holds the multi-objective search (NSGA-II). The crate knows nothing of the physics: an outcome is
//! anything [`Scored`], so Cargo itself keeps the GA from calling the model.

pub mod batch;
pub mod pareto;
pub mod search;
pub mod settings;
pub mod tie;

pub use batch::{
    BatchError, BatchEvaluator, GeneBox, Point, Scored, WeightSet, MAX_EXTRA, N_WEIGHTS,
};
pub use search::{GaState, Genome, HistoryRow};
pub use settings::{gray_decode, Encoding, GaConfig, GaConfigError, GaSettings, DEFAULT_GA};
pub use tie::WeightTie;
