//! `hmas plot` and the figures of a run: simulate each controller, draw, write.

use anyhow::{anyhow, Context, Result};
use hmas::compare::{bryson_for, gains};
use hmas::config::{Config, ScenarioKind};
use hmas::control::{ControllerKind, Weights};
use hmas::evaluator::Evaluator;
use hmas_coordinator::ga::HistoryRow;
use hmas_coordinator::plot::{convergence_figures, figures_for, simulate, write_figure};
use std::path::{Path, PathBuf};

/// Draws every figure into `out` and returns the PNG paths (SVGs sit beside them).
pub fn make_plots(
    cfg: &Config,
    scenarios: &[ScenarioKind],
    extra: Option<&(String, Weights)>,
    history: &[HistoryRow],
    out: &Path,
) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let ev = Evaluator::from_config(cfg).map_err(|e| anyhow!("{e}"))?;
    let bryson = bryson_for(cfg).map_err(|e| anyhow!("{e}"))?;
    let weights = extra.map(|(_, w)| *w);
    let mut controllers = Vec::new();
    for (kind, k) in
        gains(cfg, &ev.plant, &bryson, weights.as_ref(), &ev).map_err(|e| anyhow!("{e}"))?
    {
        let name = match (kind, extra) {
            (ControllerKind::LqrWeights, Some((n, _))) => n.clone(),
            _ => kind.title().to_string(),
        };
        controllers.push((name, k));
    }
    let mut files = Vec::new();
    for &sc in scenarios {
        let runs = simulate(cfg, sc, &controllers).map_err(|e| anyhow!("{e}"))?;
        for fig in figures_for(&runs, sc) {
            files.push(
                write_figure(out, &fig)
                    .map_err(|e| anyhow!("drawing {}: {e}", fig.file_stem))?
                    .1,
            );
        }
    }
    if !history.is_empty() {
        for fig in convergence_figures(history) {
            files.push(
                write_figure(out, &fig)
                    .map_err(|e| anyhow!("drawing {}: {e}", fig.file_stem))?
                    .1,
            );
        }
    }
    Ok(files)
}
