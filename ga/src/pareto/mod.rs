//! The Pareto search (SPEC §12): NSGA-II on the log10 weights, and the pieces it is made of.
//! Read `settings` (`[pareto]`), `dominance` (constrained domination, sorting, crowding),
//! `hypervolume` (exact), `knee`, then `nsga2` (the state and its steps).

pub mod dominance;
pub mod hypervolume;
pub mod knee;
pub mod nsga2;
pub mod settings;

pub use hypervolume::hypervolume;
pub use knee::knee;
pub use nsga2::{Genes, Member, MultiScored, ParetoRow, ParetoState};
pub use settings::{ParetoConfig, ParetoSettings, DEFAULT_PARETO};
