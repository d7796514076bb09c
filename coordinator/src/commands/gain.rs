//! `hmas gain`: the LQR gain K, X and the closed-loop poles of one weight set.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use hmas_model::evaluator::Evaluator;

use super::{emit, load_design};
use crate::export::{Design, Format};

pub fn run(
    weights: &Path,
    config: Option<&Path>,
    format: Format,
    out: Option<PathBuf>,
) -> Result<()> {
    let mut cfg = super::config_for_weights(weights, config)?;
    let d = load_design(weights)?;
    d.apply(&mut cfg);
    let w = d.weights;
    let ev = Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
    let outcome = ev.evaluate(&w);
    let design =
        Design::solve(&ev, &w, &outcome).map_err(|e| anyhow!("Riccati solve failed: {e}"))?;
    emit(&design, format, out)
}
