//! hmas-coordinator: the imperative shell around the model and the GA.
//!
//! Read `config` (a run's file: the model's sections and `[ga]`) → `evaluated` (the outcome
//! as the GA keeps it) → `scheduler` (the GA's `BatchEvaluator` over the transports' links) →
//! `backend` (which links a command line asks for) → `run` and `checkpoint` (a run directory)
//! → `report`, `plot`, `export` (what a run leaves) → `commands` (one module per `hmas`
//! command; `main.rs` only parses arguments).

pub mod backend;
pub mod checkpoint;
pub mod commands;
pub mod config;
pub mod ecu_c;
pub mod ecu_fmu;
pub mod evaluated;
pub mod export;
pub mod export_controller;
pub mod fmu;
pub mod lock;
pub mod margin_price;
pub mod margins_report;
pub mod pareto;
pub mod plot;
pub mod report;
pub mod run;
pub mod schedule;
pub mod scheduler;
