//! hmas-model: the physics and numerics of hmas, active air-suspension design for hub-motor
//! electric vehicles (Energies 2022, 15(11), 3916).
//!
//! Read in this order: `config` → `model` (+ `umf`) → `road` → `control` (+ `riccati`) →
//! `closed_loop` → `stationary` / `timedomain` → `margins` → `evaluator` (fitness) → `compare`
//! (baselines).
//! Everything here is pure computation: configs arrive as strings, options as arguments; no
//! files, environment, processes, clocks, transports or CLI (Cargo keeps them out: see
//! `tests/walls.rs` of the workspace's `tests` crate).

// Dense numerics read best with explicit indices, and `!(x < y)` is how a NaN is made to fail
// a check on purpose.
#![allow(clippy::needless_range_loop, clippy::neg_cmp_op_on_partial_ord)]

pub mod actuator;
pub mod closed_loop;
pub mod comfort;
pub mod compare;
pub mod config;
pub mod control;
pub mod ecu;
pub mod evaluator;
pub mod linalg;
pub mod lqg;
pub mod margins;
pub mod math;
pub mod model;
pub mod objectives;
pub mod preview;
pub mod riccati;
pub mod road;
pub mod schedule;
pub mod spectral;
pub mod stationary;
pub mod timedomain;
pub mod umf;
pub mod uncertainty;
pub mod validity;
