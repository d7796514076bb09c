//! The hmas coordinator: the genetic algorithm, scheduling over a `BatchEvaluator`
//! (in-process, iceoryx2 pool with optional remote NATS workers), checkpoints, exports and reports. `main.rs` is the CLI.

pub mod batch;
pub mod checkpoint;
pub mod export;
pub mod ga;
pub mod plot;
pub mod pool;
pub mod remote;
pub mod report;
pub mod run;
