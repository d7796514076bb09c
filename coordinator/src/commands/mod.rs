//! One module per `hmas` command: each takes its parsed options and does the whole job, so
//! the binary only parses arguments. Shared here: reading weight files and writing exports.

pub mod care;
pub mod compare;
pub mod evaluate;
pub mod export;
pub mod gain;
pub mod plot;
pub mod run;
pub mod simulate;

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};

use crate::export::{render, Design, Format};
use crate::report;

/// A design read from a weights file: its weights and, from a run that tuned them, the
/// filter's knobs (`filter`).
pub struct LoadedDesign {
    pub weights: hmas_model::control::Weights,
    pub filter: Vec<(hmas_model::config::Knob, f64)>,
}

impl LoadedDesign {
    /// `cfg` with the design's filter knobs in `[sensing]` (a full-state config ignores them,
    /// with a warning).
    pub fn apply(&self, cfg: &mut hmas_model::config::Config) {
        if self.filter.is_empty() {
            return;
        }
        if cfg.control.controller.is_lqr() {
            eprintln!(
                "hmas: warning: the weights file gives tuned filter knobs, but the config is \
                 full-state (controller = \"lqr\"): they are ignored"
            );
            return;
        }
        for (k, v) in &self.filter {
            cfg.sensing.set(*k, *v);
        }
    }
}

/// A weights file `{"q": [11], "r": [4]}` (with `filter` when the filter's knobs were
/// tuned), a run's `best.json`, or a run directory (its `best.json`).
pub fn load_design(path: &Path) -> Result<LoadedDesign> {
    let (v, path) = read_json(path)?;
    let weights = report::parse_weights(&v).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let filter = report::parse_filter(&v).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    Ok(LoadedDesign { weights, filter })
}

/// The weights of a weights file (see [`load_design`]).
pub fn load_weights(path: &Path) -> Result<hmas_model::control::Weights> {
    Ok(load_design(path)?.weights)
}

fn read_json(path: &Path) -> Result<(serde_json::Value, PathBuf)> {
    let file;
    let path = if path.is_dir() {
        file = path.join(crate::run::BEST);
        file.as_path()
    } else {
        path
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read weights {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not valid JSON", path.display()))?;
    Ok((v, path.to_path_buf()))
}

/// The model configuration a design read from `weights` is evaluated with: the run's own
/// `config.toml` when `weights` is a run directory or a file in one (its `best.json`), unless
/// `config` is given; a `config` that differs from the run's own is used, with a warning that
/// names the differing keys. Elsewhere `config`, or the embedded defaults.
pub fn config_for_weights(
    weights: &Path,
    config: Option<&Path>,
) -> Result<hmas_model::config::Config> {
    let dir = if weights.is_dir() {
        Some(weights)
    } else {
        weights.parent()
    };
    let own = dir
        .filter(|d| d.join(crate::run::CHECKPOINT).exists())
        .map(|d| d.join(crate::run::CONFIG))
        .filter(|c| c.exists());
    let Some(own) = own else {
        return Ok(crate::config::RunConfig::load_or_default(config)?.model);
    };
    let run = crate::config::RunConfig::load(&own)?.model;
    let Some(config) = config else {
        return Ok(run);
    };
    let given = crate::config::RunConfig::load(config)?.model;
    let differ = differing_keys(&run, &given);
    if !differ.is_empty() {
        eprintln!(
            "hmas: warning: {} differs from the run's own {} in {}: the weights were tuned for \
             the run's; drop --config to use it",
            config.display(),
            own.display(),
            differ.join(", ")
        );
    }
    Ok(given)
}

/// The dotted keys whose values differ between two configurations.
fn differing_keys(a: &hmas_model::config::Config, b: &hmas_model::config::Config) -> Vec<String> {
    fn flat(prefix: &str, v: &toml::Value, out: &mut std::collections::BTreeMap<String, String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, x) in t {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    flat(&key, x, out);
                }
            }
            other => {
                out.insert(prefix.to_string(), other.to_string());
            }
        }
    }
    let (mut fa, mut fb) = (Default::default(), Default::default());
    flat(
        "",
        &toml::Value::try_from(a).expect("a config serialises"),
        &mut fa,
    );
    flat(
        "",
        &toml::Value::try_from(b).expect("a config serialises"),
        &mut fb,
    );
    let mut keys: Vec<String> = fa
        .keys()
        .chain(fb.keys())
        .filter(|k| fa.get(*k) != fb.get(*k))
        .cloned()
        .collect();
    keys.sort();
    keys.dedup();
    keys
}

/// Writes an export to `out`, or to stdout for the text formats.
pub fn emit(design: &Design, format: Format, out: Option<PathBuf>) -> Result<()> {
    write_out(&render(design, format)?, format, out)
}

/// Writes an export to `out`, or to stdout when it is text.
pub fn write_out(bytes: &[u8], format: Format, out: Option<PathBuf>) -> Result<()> {
    match out {
        Some(p) => {
            std::fs::write(&p, bytes).with_context(|| format!("cannot write {}", p.display()))?;
            eprintln!("wrote {}", p.display());
        }
        None => {
            if format.is_binary() {
                bail!(
                    "the {0} format is binary: give --out FILE.{0}",
                    format.extension()
                );
            }
            use std::io::Write;
            std::io::stdout().write_all(bytes)?;
        }
    }
    Ok(())
}
