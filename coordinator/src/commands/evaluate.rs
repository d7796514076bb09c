//! `hmas evaluate`: hmas's evaluator for any other optimiser (pymoo, Optuna, MATLAB). One
//! weight set per input line (JSON Lines, `{"q": [11], "r": [4]}`, with `"filter":
//! {"process_noise": σ_p, "input_noise": σ_u}` for the knobs a config tunes), one outcome per
//! output line in the same order.

use std::io::{Read, Write};
use std::path::Path;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use hmas_model::config::SensingCfg;
use hmas_model::control::Weights;
use hmas_model::evaluator::{Evaluator, Outcome};
use hmas_model::model::OUTPUT_NAMES;
use rayon::prelude::*;
use serde_json::{json, Map, Value};

use crate::config::RunConfig;
use crate::report;

/// One output line. A NaN (a failed evaluation) is written as `null`.
pub fn outcome_json(o: &Outcome) -> Value {
    let keyed = |v: &[f64]| -> Value {
        let m: Map<String, Value> = OUTPUT_NAMES
            .iter()
            .zip(v)
            .map(|(k, x)| ((*k).to_owned(), json!(x)))
            .collect();
        Value::Object(m)
    };
    json!({
        "h": o.h,
        "fitness": o.fitness,
        "feasible": o.feasible,
        "status": o.status.name(),
        "ratios": keyed(&o.ratios),
        "rms": keyed(&o.rms),
        "force_rms": o.force_rms.to_vec(),
        "force_peak": o.force_peak.to_vec(),
        "comfort": crate::run::named_comfort(&o.comfort),
        "comfort_ratios": crate::run::named_comfort(&o.comfort_ratios),
        "violation": o.violation,
    })
}

/// One point to evaluate: the weights and the values of the config's tuned knobs.
pub type Line = (Weights, [f64; hmas_ga::MAX_EXTRA]);

/// Every point of a JSON Lines text (blank lines skipped); the error names the line. A tuned
/// knob (`sensing.tune`) the line does not give keeps its configured value.
pub fn parse_lines(text: &str, sensing: &SensingCfg) -> Result<Vec<Line>> {
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let v: Value = serde_json::from_str(line)
            .map_err(|e| anyhow!("line {}: not valid JSON: {e}", i + 1))?;
        let w = report::parse_weights(&v).map_err(|e| anyhow!("line {}: {e}", i + 1))?;
        let mut extra = [f64::NAN; hmas_ga::MAX_EXTRA];
        for (j, k) in sensing.tune.iter().enumerate() {
            extra[j] = sensing.knob(*k);
        }
        for (k, x) in report::parse_filter(&v).map_err(|e| anyhow!("line {}: {e}", i + 1))? {
            let j = sensing.tune.iter().position(|t| *t == k).ok_or_else(|| {
                anyhow!(
                    "line {}: `filter.{}`: the config does not tune it (add it to \
                     [sensing] tune, or set sensing.{} in the config)",
                    i + 1,
                    k.name(),
                    k.name()
                )
            })?;
            extra[j] = x;
        }
        if let Some(j) = (0..sensing.tune.len()).find(|&j| extra[j].is_nan() || extra[j] <= 0.0) {
            let k = sensing.tune[j].name();
            bail!(
                "line {}: the config tunes `{k}` (sensing.tune) but neither the line's \
                 `filter.{k}` nor the config's sensing.{k} gives it a value > 0",
                i + 1
            );
        }
        out.push((w, extra));
    }
    Ok(out)
}

/// Evaluates every line of `input` (`-` = stdin) with `threads` threads (0 = one per core),
/// writes the outcomes to stdout and the throughput to stderr.
pub fn run(input: &Path, config: Option<&Path>, threads: usize) -> Result<()> {
    let cfg = RunConfig::load_or_default(config)?.model;
    let text = if input == Path::new("-") {
        let mut s = String::new();
        std::io::stdin()
            .read_to_string(&mut s)
            .context("reading stdin")?;
        s
    } else {
        std::fs::read_to_string(input)
            .with_context(|| format!("cannot read {}", input.display()))?
    };
    let weights = parse_lines(&text, &cfg.sensing)?;
    if weights.is_empty() {
        bail!(
            "{}: no weight sets (one {{\"q\": [11], \"r\": [4]}} per line)",
            input.display()
        );
    }
    let ev = Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
    let threads = if threads == 0 {
        crate::backend::default_workers()
    } else {
        threads
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| anyhow!("cannot start {threads} threads: {e}"))?;
    let t = Instant::now();
    let outcomes: Vec<Outcome> = pool.install(|| {
        weights
            .par_iter()
            .map(|(w, extra)| ev.evaluate_point(w, extra))
            .collect()
    });
    let secs = t.elapsed().as_secs_f64();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    for o in &outcomes {
        writeln!(out, "{}", outcome_json(o))?;
    }
    out.flush()?;
    eprintln!(
        "hmas evaluate: {} weight sets in {:.3} s ({:.0} evaluations/s, {threads} thread(s))",
        outcomes.len(),
        secs,
        outcomes.len() as f64 / secs
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use hmas_model::config::Knob;

    #[test]
    fn a_bad_line_is_named() {
        let q = vec![1.0; 11];
        let good = json!({"q": q, "r": [1.0, 1.0, 1.0, 1.0]}).to_string();
        let text = format!("{good}\n\n{good}\n{{\"q\": [1]}}\n");
        let s = SensingCfg::default();
        let e = parse_lines(&text, &s).unwrap_err().to_string();
        assert!(e.starts_with("line 4:"), "{e}");
        assert_eq!(
            parse_lines(&format!("{good}\n{good}\n"), &s).unwrap().len(),
            2
        );
        let e = parse_lines("{", &s).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("JSON"), "{e}");
    }

    #[test]
    fn tuned_knobs_come_from_the_line_or_the_config() {
        let s = SensingCfg {
            tune: vec![Knob::InputNoise, Knob::ProcessNoise],
            process_noise: 2.0,
            ..SensingCfg::default()
        };
        let q = vec![1.0; 11];
        let line = json!({"q": q, "r": [1.0, 1.0, 1.0, 1.0], "filter": {"input_noise": 30.0}});
        let got = parse_lines(&line.to_string(), &s).unwrap();
        assert_eq!(got[0].1, [30.0, 2.0]);
        let e = parse_lines(&line.to_string(), &SensingCfg::default()).unwrap_err();
        assert!(e.to_string().contains("does not tune"), "{e}");
    }
}
