//! `hmas plot` and the figures of a run: simulate each controller, draw, write.

use anyhow::{anyhow, Context, Result};
use hmas_ga::HistoryRow;
use hmas_model::compare::{bryson_for, gains};
use hmas_model::config::{Config, ScenarioKind};
use hmas_model::control::{ControllerKind, Weights};
use hmas_model::evaluator::Evaluator;

use crate::config::RunConfig;
use crate::plot::{
    convergence_figures, exact_psds, figures_for, simulate, write_figure, Axes, Figure,
};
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
        // The figures simulate full-state feedback loops: the LQG and preview columns are in
        // the tables, and with preview the LQR lines say that they are feedback only.
        if kind.law() != hmas_model::config::ControlLaw::Lqr || kind.previews() {
            continue;
        }
        let name = match (kind, extra) {
            (ControllerKind::LqrWeights, Some((n, _))) => n.clone(),
            _ => kind.title().to_string(),
        };
        let name = if ev.previews()
            && kind != ControllerKind::Skyhook
            && kind != ControllerKind::Passive
        {
            format!("{name} (feedback only)")
        } else {
            name
        };
        controllers.push((name, k));
    }
    let mut files = Vec::new();
    // With operating conditions the random road of the figures is the first condition's (its
    // speed, roughness and payload), said in every title; not the nominal [scenario.random],
    // which may be none of them.
    let conds = cfg.conditions();
    let first = (conds.len() > 1).then(|| {
        let c = conds[0];
        (
            cfg.for_condition(&c),
            format!(
                " — condition 1 of {}: {} km/h, {} kg",
                conds.len(),
                c.v_kmh,
                c.payload
            ),
        )
    });
    for &sc in scenarios {
        let (at, label) = match (&first, sc) {
            (Some((c, l)), ScenarioKind::Random) => (c, l.as_str()),
            _ => (cfg, ""),
        };
        let runs = simulate(at, sc, &controllers).map_err(|e| anyhow!("{e}"))?;
        let exact = match sc {
            ScenarioKind::Random => Some(exact_psds(at, &controllers).map_err(|e| anyhow!("{e}"))?),
            ScenarioKind::Bump => None,
        };
        for mut fig in figures_for(&runs, sc, exact.as_deref()) {
            fig.title.push_str(label);
            files.push(
                write_figure(out, &fig)
                    .map_err(|e| anyhow!("drawing {}: {e}", fig.file_stem))?
                    .1,
            );
        }
    }
    if ev.conditions.len() > 1 {
        for fig in condition_figures(&ev, &controllers) {
            files.push(
                write_figure(out, &fig)
                    .map_err(|e| anyhow!("drawing {}: {e}", fig.file_stem))?
                    .1,
            );
        }
    }
    if !history.is_empty() {
        let passive_h = cfg.fitness.passive_h();
        for fig in convergence_figures(history, passive_h) {
            files.push(
                write_figure(out, &fig)
                    .map_err(|e| anyhow!("drawing {}: {e}", fig.file_stem))?
                    .1,
            );
        }
    }
    Ok(files)
}

/// What `hmas plot` draws: from a run directory (its best design and convergence), or the
/// compared controllers plus an optional weights file.
pub fn run(
    config: Option<&Path>,
    scenario: Option<ScenarioKind>,
    weights: Option<&Path>,
    run_dir: Option<&Path>,
    out: Option<PathBuf>,
) -> Result<()> {
    let scenarios = match scenario {
        Some(s) => vec![s],
        None => vec![ScenarioKind::Random, ScenarioKind::Bump],
    };
    let (cfg, extra, history) = match run_dir {
        Some(d) => {
            let (ck, cfg) = crate::run::load::<crate::evaluated::RunState>(d)?;
            let p = ck
                .state
                .best_point()
                .ok_or_else(|| anyhow!("the run has no result yet"))?;
            let ev = Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
            (
                crate::run::config_of(&cfg, &ev, &p),
                Some(("LQR (GA)".to_string(), p.weights)),
                ck.state.history.clone(),
            )
        }
        None => {
            let mut cfg = match weights {
                Some(w) => super::config_for_weights(w, config)?,
                None => RunConfig::load_or_default(config)?.model,
            };
            let d = weights.map(super::load_design).transpose()?;
            if let Some(d) = &d {
                d.apply(&mut cfg);
            }
            let w = d.map(|d| d.weights);
            (cfg, w.map(|w| ("LQR (weights)".to_string(), w)), Vec::new())
        }
    };
    let out = out.unwrap_or_else(|| match run_dir {
        Some(d) => d.join("plots"),
        None => PathBuf::from("plots"),
    });
    for f in make_plots(&cfg, &scenarios, extra.as_ref(), &history, &out)? {
        println!("{}", f.display());
    }
    Ok(())
}

/// With several operating conditions: H_c and the z̈_s ratio over speed, one line per
/// controller and payload (a gain that does not stabilise a condition leaves a gap).
fn condition_figures(ev: &Evaluator, controllers: &[(String, faer::Mat<f64>)]) -> Vec<Figure> {
    let mut payloads: Vec<f64> = ev.conditions.iter().map(|c| c.condition.payload).collect();
    payloads.sort_by(f64::total_cmp);
    payloads.dedup();
    // Colour = controller; the first payload thick, the next one thin in the same colours.
    // Passive is 11 everywhere and left out.
    let shown: Vec<_> = controllers
        .iter()
        .filter(|(n, _)| n != ControllerKind::Passive.title())
        .map(|(n, k)| (n, ev.score_gain(k).1))
        .collect();
    let mut h = Vec::new();
    let mut zs = Vec::new();
    for &m in &payloads {
        for (name, each) in &shown {
            let mut ph = Vec::new();
            let mut pz = Vec::new();
            for (c, o) in ev.conditions.iter().zip(each.iter()) {
                if c.condition.payload == m {
                    ph.push((c.condition.v_kmh, o.h));
                    pz.push((c.condition.v_kmh, o.ratios[0]));
                }
            }
            ph.sort_by(|a, b| a.0.total_cmp(&b.0));
            pz.sort_by(|a, b| a.0.total_cmp(&b.0));
            let label = format!("{name}, +{m} kg");
            h.push((label.clone(), ph));
            zs.push((label, pz));
        }
    }
    let thin = (payloads.len() == 2).then_some(shown.len());
    let fig = |stem: &str, title: &str, y: &str, series| Figure {
        file_stem: stem.into(),
        title: title.into(),
        x_label: "speed (km/h)".into(),
        y_label: y.into(),
        axes: Axes::Linear,
        band: None,
        series,
        thin_from: thin,
    };
    vec![
        fig(
            "conditions-h",
            "H in each operating condition (passive = 11 in every one; thin: the loaded car)",
            "H_c",
            h,
        ),
        fig(
            "conditions-zs-ratio",
            "Body acceleration against passive in each condition (thin: the loaded car)",
            "zs_acc ratio",
            zs,
        ),
    ]
}
