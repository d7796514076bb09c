//! The evaluator's outcome as the GA keeps it: a newtype, because the GA's [`Scored`] and the
//! model's `Outcome` live in crates that do not know each other (that is the wall).

use hmas_ga::Scored;
use hmas_model::evaluator::Outcome;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Evaluated(pub Outcome);

impl std::ops::Deref for Evaluated {
    type Target = Outcome;
    fn deref(&self) -> &Outcome {
        &self.0
    }
}

impl Scored for Evaluated {
    fn fitness(&self) -> f64 {
        self.0.fitness
    }
    fn h(&self) -> f64 {
        self.0.h
    }
    fn feasible(&self) -> bool {
        self.0.feasible
    }
}

/// The GA's state for this model.
pub type RunState = hmas_ga::GaState<Evaluated>;
