//! hmas: active air-suspension design for hub-motor electric vehicles (Energies 2022, 15, 3916).
//!
//! Read in this order: `config` → `model` (+ `umf`) → `road` → `control` (+ `riccati`) →
//! `closed_loop` → `stationary` / `timedomain` → `evaluator` (fitness). Everything here is pure
//! computation: no files, no processes, no clocks.

pub mod closed_loop;
pub mod compare;
pub mod config;
pub mod control;
pub mod evaluator;
pub mod linalg;
pub mod model;
pub mod riccati;
pub mod road;
pub mod spectral;
pub mod stationary;
pub mod timedomain;
pub mod umf;
