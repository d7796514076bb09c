//! The price of a margin requirement (SPEC §14.3, docs/model.md §11e): a GA run with
//! `[fitness] min_disk_margin > 0` is repeated without it — same seed, same budget, same seeds
//! and every other constraint kept — so that the report can say what the margin costs in H.
//!
//! The companion search runs in this process once the run is finished (its evaluations are
//! bit for bit what workers return, so the result does not depend on where it ran) and is
//! kept in `price_of_margin.json`, keyed by what defines it, so a repeated finish reuses it.

use std::path::Path;
use std::sync::Arc;

use anyhow::{anyhow, Result};
use hmas_model::compare::bryson_for;
use hmas_model::evaluator::Evaluator;
use hmas_model::margins::Scope;
use serde::{Deserialize, Serialize};

use crate::backend::{self, ExecOptions};
use crate::checkpoint::Checkpoint;
use crate::config::RunConfig;
use crate::evaluated::RunState;

/// Where a run keeps its companion search's result.
pub const FILE: &str = "price_of_margin.json";

/// The best H with and without the margin requirement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Price {
    /// What the companion search is a function of (its model hash, seed and budget).
    pub key: String,
    pub min_disk_margin: f64,
    pub h_with: f64,
    pub feasible_with: bool,
    pub h_without: f64,
    pub feasible_without: bool,
    /// The smallest multiloop margin over the conditions of the companion's best design.
    pub alpha_without: f64,
    pub evaluations: u64,
    /// The run was extended (`--generations`) beyond its config: a fresh search of that length
    /// (the companion) ends its memetic step elsewhere, so part of the difference is the
    /// searches' own spread.
    pub extended: bool,
}

/// The price of the margin of the finished run `ck` in `dir`: `None` when its fitness asks for
/// no margin. Runs the companion search unless `dir` already holds its result.
pub fn price(ck: &Checkpoint, dir: &Path) -> Result<Option<Price>> {
    let interrupt = crate::commands::run::interrupt_flag();
    let run = RunConfig::from_toml_str(&ck.config_toml)?;
    let a_min = run.model.fitness.min_disk_margin;
    let Some((_, best)) = &ck.state.best else {
        return Ok(None);
    };
    if a_min <= 0.0 {
        return Ok(None);
    }
    let mut free = run.clone();
    free.model.fitness.min_disk_margin = 0.0;
    let s = &ck.state.settings;
    let settings = serde_json::to_vec(s).expect("serialisable settings");
    let key = format!(
        "model {} search {}",
        hmas_proto::hex(&free.model.model_hash()[..8]),
        hmas_proto::hex(&<sha2::Sha256 as sha2::Digest>::digest(&settings)[..8])
    );
    let file = dir.join(FILE);
    if let Some(p) = std::fs::read(&file)
        .ok()
        .and_then(|b| serde_json::from_slice::<Price>(&b).ok())
        .filter(|p| p.key == key && p.h_with.to_bits() == best.h.to_bits())
    {
        return Ok(Some(p));
    }
    let ev = Arc::new(Evaluator::from_config(&free.model).map_err(|e| anyhow!("{e}"))?);
    let seeds = if s.ga.seed_bryson {
        vec![free.seed_point(bryson_for(&free.model).map_err(|e| anyhow!("{e}"))?)]
    } else {
        vec![]
    };
    let mut state = RunState::new(s.clone(), &seeds);
    let exec = ExecOptions {
        workers: Some(0),
        ..ExecOptions::default()
    };
    let identity = hmas_model::evaluator::evaluation_identity(&free.model, &ev);
    let mut be = backend::scheduler(&free, dir, ev.clone(), identity, &exec, interrupt.clone())?;
    eprintln!(
        "price of the margin: the same search without min_disk_margin ({} × {}, in-process)",
        s.ga.population, s.ga.generations
    );
    let every = (s.ga.generations / 5).max(1);
    loop {
        state.step(&mut be, 0.0).map_err(|e| match e {
            hmas_ga::BatchError::Interrupted => anyhow!("interrupted"),
            e => anyhow!("{e}"),
        })?;
        if state.finished() {
            break;
        }
        if state.generation.is_multiple_of(every) {
            eprintln!(
                "  gen {:>4}/{}  best H {:.4}",
                state.generation,
                s.ga.generations - 1,
                state.best.as_ref().map_or(f64::NAN, |b| b.1.h)
            );
        }
    }
    let (_, o) = state.best.clone().expect("a finished search has a best");
    let point = state.best_point().expect("best");
    // Its margin, by the run's own evaluator (the margins do not depend on the fitness).
    let with = Evaluator::from_config(&run.model).map_err(|e| anyhow!("{e}"))?;
    let with = crate::run::evaluator_of(&with, &point)?;
    let alpha_without = with
        .lqr(&point.weights)
        .ok()
        .and_then(|sol| with.margins_for_gain(&sol.k, Scope::All).ok())
        .map(|v| v.iter().map(|m| m.alpha()).fold(f64::INFINITY, f64::min))
        .unwrap_or(f64::NAN);
    let p = Price {
        key,
        min_disk_margin: a_min,
        h_with: best.h,
        feasible_with: best.feasible,
        h_without: o.h,
        feasible_without: o.feasible,
        alpha_without,
        evaluations: state.evaluations,
        extended: s.ga.generations != run.ga.generations,
    };
    let text = serde_json::to_string_pretty(&p)? + "\n";
    crate::checkpoint::write_atomic(&file, text.as_bytes())?;
    Ok(Some(p))
}

/// The report's lines about the price.
pub fn lines(p: &Price) -> Vec<String> {
    let d = p.h_with - p.h_without;
    let mut out = vec![format!(
        "The margin requirement α ≥ {} (in every condition) costs {d:+.4} in H ({:+.2} %): \
         best H {:.4}{} with it, {:.4}{} for the same search without it (same seed, budget \
         and every other constraint; {} evaluations).",
        p.min_disk_margin,
        100.0 * d / p.h_without,
        p.h_with,
        if p.feasible_with { "" } else { " (infeasible)" },
        p.h_without,
        if p.feasible_without {
            ""
        } else {
            " (infeasible)"
        },
        p.evaluations
    )];
    if p.extended {
        out.push(
            "The run was extended beyond its config's generations; the companion search ran to \
             the extended length from the start, so part of the difference is the two \
             searches' own spread."
                .into(),
        );
    }
    out.push(if p.alpha_without >= p.min_disk_margin {
        format!(
            "Without the requirement the best design has α = {:.3}: it meets the requirement \
             anyway, so the difference in H is the two searches' own spread, not a price.",
            p.alpha_without
        )
    } else if p.alpha_without.is_finite() {
        format!(
            "Without the requirement the best design has α = {:.3} (its worst condition), \
             below the {} required.",
            p.alpha_without, p.min_disk_margin
        )
    } else {
        "The margin of the best design without the requirement could not be computed.".into()
    });
    out
}
