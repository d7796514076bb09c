//! hmas-worker: the worker's side of every transport, run by `hmas worker`.
//!
//! * [`local`] (feature `ipc`): a process started by the coordinator, fed over iceoryx2.
//! * [`remote`] (feature `nats`): a worker host that joins runs over NATS with a thread pool.
//!
//! Both build the evaluator once from the run's configuration and answer candidates with
//! `hmas_model::evaluator::Evaluator::evaluate`, nothing else.

use std::path::Path;

use hmas_model::config::Config;

#[cfg(feature = "ipc")]
pub mod local;
#[cfg(feature = "nats")]
pub mod remote;

/// Top-level tables of a run's configuration file that belong to the coordinator (the search
/// settings); a worker reads past them.
pub use hmas_model::config::SEARCH_SECTIONS as FOREIGN_SECTIONS;

/// The model part of a run's configuration file; the error names the file.
pub fn load_config(path: &Path) -> Result<Config, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read config {}: {e}", path.display()))?;
    Config::from_toml_sections(&text, FOREIGN_SECTIONS)
        .map(|(c, _)| c)
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// `--lie MODE` (tests of the coordinator's checks only): how a buggy or hostile worker answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lie {
    /// A plausible wrong result: RMS values scaled by 0.9 and scored consistently, so only a
    /// re-evaluation can tell.
    Forge,
    /// An inconsistent result: fitness −1 whatever the RMS values say.
    Garbage,
    /// A liar that avoids the coordinator's standing checks: honest for its first 20 results
    /// (each worker's first 20 are re-evaluated), then RMS values halved and scored
    /// consistently, but only when the forged fitness stays worse than its best so far (every
    /// would-be best is re-evaluated). Only a 3 % sample, or `--untrusted-accounts`, sees it.
    Stealth,
}

impl std::str::FromStr for Lie {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "forge" => Ok(Lie::Forge),
            "garbage" => Ok(Lie::Garbage),
            "stealth" => Ok(Lie::Stealth),
            _ => Err(format!("--lie {s}: expected forge, garbage or stealth")),
        }
    }
}

/// The evaluation of candidate `c`, falsified as `lie` says.
pub(crate) fn evaluate_as_asked(
    ev: &hmas_model::evaluator::Evaluator,
    c: &hmas_proto::Candidate,
    lie: Option<Lie>,
) -> hmas_model::evaluator::Outcome {
    let honest = ev.evaluate_point(&c.weights, &c.extra);
    match lie {
        None => honest,
        Some(Lie::Forge) if honest.status == hmas_model::evaluator::Status::Ok => {
            let mut m = hmas_model::evaluator::Measures::of(&honest);
            m.rms.y = m.rms.y.map(|v| 0.9 * v);
            ev.score(&m)
        }
        Some(Lie::Forge) => honest,
        Some(Lie::Stealth) if honest.status == hmas_model::evaluator::Status::Ok => {
            // (results so far, forgeries, best fitness answered): one liar per process.
            static SEEN: std::sync::Mutex<(u32, u32, f64)> =
                std::sync::Mutex::new((0, 0, f64::INFINITY));
            let mut m = hmas_model::evaluator::Measures::of(&honest);
            m.rms.y = m.rms.y.map(|v| 0.5 * v);
            let forged = ev.score(&m);
            let mut seen = SEEN.lock().unwrap_or_else(|e| e.into_inner());
            seen.0 += 1;
            let out = if seen.0 > 20 && forged.fitness > seen.2 {
                seen.1 += 1;
                eprintln!("hmas-worker: stealth forgery {}", seen.1);
                forged
            } else {
                honest
            };
            seen.2 = seen.2.min(out.fitness);
            out
        }
        Some(Lie::Stealth) => honest,
        Some(Lie::Garbage) => hmas_model::evaluator::Outcome {
            fitness: -1.0,
            ..honest
        },
    }
}

/// `--hang-after N`: block forever once N evaluations are done (the process stays alive and, for
/// a remote worker, keeps heartbeating: only the evaluation timeout can catch it). Tests only.
pub(crate) fn hang_if_asked(hang_after: Option<u64>, done: u64) {
    if hang_after.is_some_and(|n| done >= n) {
        loop {
            std::thread::sleep(std::time::Duration::from_secs(3600));
        }
    }
}
