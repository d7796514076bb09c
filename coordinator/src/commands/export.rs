//! `hmas export`: the best design of a run in a format other tools read.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, Result};
use hmas_model::evaluator::Evaluator;

use super::emit;
use crate::export::Format;

pub fn run(run_dir: &Path, format: Format, out: Option<PathBuf>) -> Result<()> {
    let (ck, cfg) = crate::run::load(run_dir)?;
    let ev = Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
    let d = crate::run::best_design(&ck.state, &ev)?;
    emit(&d, format, out)
}
