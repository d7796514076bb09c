//! `hmas compare`: passive, Skyhook, LQR without GA (Bryson) and LQR with given weights on
//! the random road and the speed bump (the paper's Tables 3 and 4).

use std::path::Path;

use anyhow::{anyhow, bail, Result};
use hmas_model::compare::compare;
use hmas_model::config::{EvaluatorKind, ScenarioKind};

use super::load_design;
use crate::config::RunConfig;
use crate::report;

/// `scenario`/`evaluator` `None`: both roads, the config's evaluator on the random road.
pub fn run(
    config: Option<&Path>,
    scenario: Option<ScenarioKind>,
    evaluator: Option<EvaluatorKind>,
    weights: Option<&Path>,
    json: bool,
) -> Result<()> {
    let mut cfg = match weights {
        Some(w) => super::config_for_weights(w, config)?,
        None => RunConfig::load_or_default(config)?.model,
    };
    let d = weights.map(load_design).transpose()?;
    if let Some(d) = &d {
        d.apply(&mut cfg);
    }
    let w = d.map(|d| d.weights);
    let scenarios = match scenario {
        Some(s) => vec![s],
        None => vec![ScenarioKind::Random, ScenarioKind::Bump],
    };
    let mut docs = Vec::new();
    for sc in scenarios {
        let kind = match (sc, evaluator) {
            (ScenarioKind::Bump, Some(EvaluatorKind::Stationary)) => {
                bail!("the stationary evaluator applies to the random road only; use --evaluator time")
            }
            (ScenarioKind::Bump, _) => EvaluatorKind::Time,
            (_, Some(k)) => k,
            (_, None) => cfg.evaluator.kind,
        };
        let c = compare(&cfg, sc, kind, w.as_ref()).map_err(|e| anyhow!("{e}"))?;
        if json {
            docs.push(report::comparison_json(&c));
        } else {
            println!("{}", report::comparison_table(&c));
        }
    }
    if json {
        let v = if docs.len() == 1 {
            docs.remove(0)
        } else {
            serde_json::Value::Array(docs)
        };
        println!("{}", serde_json::to_string_pretty(&v)?);
    }
    Ok(())
}
