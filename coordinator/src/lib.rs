//! The hmas coordinator: the genetic algorithm, scheduling over a `BatchEvaluator`
//! (in-process, iceoryx2 pool), checkpoints, exports and reports. `main.rs` is the CLI.

pub mod batch;
pub mod export;
pub mod pool;
pub mod report;
