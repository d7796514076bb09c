//! `hmas schedule`: a gain schedule over speed (SPEC §9.3). One robust GA run per speed
//! breakpoint (over the config's payloads at that speed) and one over every breakpoint ×
//! payload (or the robust design of `--robust DIR`), each a run directory of its own under the
//! schedule's (`v30/`, `v60/`, …, `robust/`), with its checkpoint, lock, verification and
//! resume; then the checks and the exports. Run the same command again to continue an
//! interrupted schedule: finished runs are reused, interrupted ones resumed, bit for bit.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use faer::Mat;
use hmas_model::config::{Condition, Config};
use hmas_model::control::Weights;
use hmas_model::evaluator::Evaluator;
use hmas_model::model::{state_names_of, CONTROL_NAMES};
use hmas_model::schedule::{checks, Check, Schedule};
use serde_json::{json, Value};

use crate::backend::ExecOptions;
use crate::config::RunConfig;
use crate::export::{f64_bytes, npy_array};
use crate::lock::RunLock;
use crate::plot::{write_figure, Axes, Figure};
use crate::report;

/// The file the schedule is written to.
pub const SCHEDULE: &str = "schedule.json";

/// Parses `--speeds 30,60,90,120`.
pub fn parse_speeds(s: &str) -> Result<Vec<f64>> {
    let v: Vec<f64> = s
        .split(',')
        .map(|x| {
            x.trim()
                .parse::<f64>()
                .map_err(|_| anyhow!("--speeds {s}: `{x}` is not a number (km/h)"))
        })
        .collect::<Result<_>>()?;
    if v.len() < 2 {
        bail!("--speeds {s}: give at least two breakpoints, e.g. --speeds 30,60,90,120");
    }
    if !v.iter().all(|x| x.is_finite() && *x > 0.0 && *x <= 300.0)
        || v.windows(2).any(|w| w[1] <= w[0])
    {
        bail!("--speeds {s}: the speeds must be in (0, 300] km/h and strictly increasing");
    }
    Ok(v)
}

/// The payloads of the config's conditions (0 without conditions), each once, in order.
fn payloads(cfg: &Config) -> Vec<f64> {
    let mut out: Vec<f64> = Vec::new();
    for c in cfg.conditions() {
        if !out.contains(&c.payload) {
            out.push(c.payload);
        }
    }
    out
}

/// The config of a run over `speeds` × `payloads` on the first condition's road.
fn over(cfg: &RunConfig, speeds: &[f64], payloads: &[f64]) -> RunConfig {
    let road = cfg.model.conditions()[0];
    let points: Vec<Condition> = speeds
        .iter()
        .flat_map(|&v| {
            payloads.iter().map(move |&m| Condition {
                v_kmh: v,
                payload: m,
                weight: 1.0,
                ..road
            })
        })
        .collect();
    RunConfig {
        model: cfg.model.with_conditions(&points),
        ..cfg.clone()
    }
}

/// Runs (or resumes, or reuses) the GA run in `dir` and returns its best weights.
fn ga_run(cfg: RunConfig, dir: &Path, exec: &ExecOptions, what: &str) -> Result<Weights> {
    let done = dir.join("report.md").exists() && dir.join(crate::run::BEST).exists();
    let ran = if done {
        eprintln!("{what}: reusing the finished run in {}", dir.display());
        Ok(())
    } else if crate::run::checkpoint_path(dir).exists() {
        eprintln!("{what}: resuming {}", dir.display());
        crate::commands::run::resume(dir, None, false, exec)
    } else {
        eprintln!("{what}: a new run in {}", dir.display());
        crate::commands::run::start(cfg, dir, exec)
    };
    // An infeasible best is a result like any other here: the schedule's checks judge it.
    match ran {
        Err(e)
            if e.downcast_ref::<crate::commands::run::InfeasibleBest>()
                .is_some() =>
        {
            eprintln!("{what}: {e}")
        }
        other => other?,
    }
    crate::commands::load_weights(dir).with_context(|| format!("the best design of {what}"))
}

/// The whole schedule: the breakpoint runs, the robust run (or `robust`), the checks, the files.
pub fn run(
    cfg: RunConfig,
    speeds: &[f64],
    dir: &Path,
    robust: Option<&Path>,
    exec: &ExecOptions,
) -> Result<()> {
    if !cfg.model.control.preview.is_none() {
        bail!(
            "config field `control.preview`: a gain schedule with road preview is not available: \
             the checks between breakpoints interpolate K, and an interpolated gain has no \
             preview design of its own; run `hmas run` with preview at each speed, or set \
             preview = \"none\" for the schedule"
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let _lock = RunLock::acquire(dir)?;
    // What `hmas resume DIR` needs to continue, and what a second start must agree with.
    let plan = json!({
        "speeds": speeds,
        "robust": robust.map(|p| p.display().to_string()),
        "config": cfg.to_toml_string(),
    });
    let plan_path = dir.join(PLAN);
    if plan_path.exists() {
        let old: Value = serde_json::from_str(&std::fs::read_to_string(&plan_path)?)
            .with_context(|| format!("{} is not valid JSON", plan_path.display()))?;
        if old != plan {
            bail!(
                "{} holds a schedule with other speeds, config or --robust: continue it with \
                 `hmas resume {}`, or give another --out",
                dir.display(),
                dir.display()
            );
        }
    } else {
        crate::checkpoint::write_atomic(
            &plan_path,
            serde_json::to_string_pretty(&plan)?.as_bytes(),
        )?;
    }
    let m = payloads(&cfg.model);
    let mut weights = Vec::new();
    for &v in speeds {
        let sub = dir.join(format!("v{v}"));
        weights.push(ga_run(
            over(&cfg, &[v], &m),
            &sub,
            exec,
            &format!("breakpoint {v} km/h"),
        )?);
    }
    let robust_w = match robust {
        Some(d) => crate::commands::load_weights(d)?,
        None => ga_run(
            over(&cfg, speeds, &m),
            &dir.join("robust"),
            exec,
            "the robust gain",
        )?,
    };
    let design = Evaluator::from_config(&cfg.model).map_err(|e| anyhow!("{e}"))?;
    let gain = |w: &Weights, what: &str| -> Result<Mat<f64>> {
        Ok(design
            .lqr(w)
            .map_err(|e| anyhow!("{what}: the Riccati solve failed: {e}"))?
            .k)
    };
    let gains = speeds
        .iter()
        .zip(&weights)
        .map(|(v, w)| gain(w, &format!("breakpoint {v} km/h")))
        .collect::<Result<Vec<_>>>()?;
    let k_robust = gain(&robust_w, "the robust gain")?;
    let schedule = Schedule::new(speeds.to_vec(), gains).map_err(|e| anyhow!("{e}"))?;
    let road = cfg.model.conditions()[0];
    let checks = checks(&cfg.model, &schedule, &k_robust, &m, &road).map_err(|e| anyhow!("{e}"))?;
    let doc = schedule_json(&schedule, &weights, &robust_w, &k_robust, &m, &checks);
    let text = serde_json::to_string_pretty(&doc)? + "\n";
    crate::checkpoint::write_atomic(&dir.join(SCHEDULE), text.as_bytes())?;
    crate::checkpoint::write_atomic(&dir.join("schedule.m"), matlab(&schedule).as_bytes())?;
    crate::checkpoint::write_atomic(&dir.join("schedule-k.npy"), &npy(&schedule))?;
    let fig = figure(&schedule, &m, &checks);
    let png = write_figure(dir, &fig)
        .map_err(|e| anyhow!("drawing the schedule: {e}"))?
        .1;
    let table = checks_table(&checks);
    println!("{table}");
    let md = format!(
        "# hmas gain schedule\n\n- breakpoints {speeds:?} km/h, payloads {m:?} kg, road G_d(n0) \
         {:.3e} m³\n- breakpoint runs in `v<speed>/`, the robust gain {}\n- `schedule.json`, \
         `schedule.m`, `schedule-k.npy` ([breakpoint][4][{}])\n\n## Checks\n\nH at every \
         breakpoint and midpoint for every payload: the interpolated schedule, the single robust \
         gain over every breakpoint × payload, and the lower and upper breakpoints' own gains \
         (`-`: that gain does not stabilise the plant there). `stable`: the schedule stabilises \
         the plant there and, at a midpoint, at 9 speeds inside its interval.\n\n```text\n{table}```\n\n\
         ![H over speed]({})\n",
        road.g_d_n0,
        match robust {
            Some(d) => format!("from `{}`", d.display()),
            None => "in `robust/`".into(),
        },
        schedule.gains[0].ncols(),
        png.file_name().and_then(|f| f.to_str()).unwrap_or("schedule-h.png"),
    );
    crate::checkpoint::write_atomic(&dir.join("report.md"), md.as_bytes())?;
    eprintln!(
        "schedule in {} (schedule.json, schedule.m, schedule-k.npy, report.md)",
        dir.display()
    );
    Ok(())
}

fn opt(h: Option<f64>) -> Value {
    h.map_or(Value::Null, |v| json!(v))
}

pub fn schedule_json(
    s: &Schedule,
    weights: &[Weights],
    robust_w: &Weights,
    k_robust: &Mat<f64>,
    payloads: &[f64],
    checks: &[Check],
) -> Value {
    json!({
        "speeds": s.speeds,
        "payloads": payloads,
        "interpolation": "K(v) = K_i + (v - v_i)/(v_{i+1} - v_i) (K_{i+1} - K_i) element by element; held at the nearest end outside [v_1, v_k]; u = -K(v) x",
        "states": state_names_of(s.gains[0].ncols()),
        "controls": CONTROL_NAMES.to_vec(),
        "k": s.gains.iter().map(report::mat_json).collect::<Vec<_>>(),
        "weights": weights.iter().map(report::weights_json).collect::<Vec<_>>(),
        "robust": { "weights": report::weights_json(robust_w), "k": report::mat_json(k_robust) },
        "checks": checks.iter().map(|c| json!({
            "v_kmh": c.v_kmh,
            "payload": c.payload,
            "stable": c.stable,
            "h_schedule": opt(c.h_schedule),
            "h_robust": opt(c.h_robust),
            "h_lower": opt(c.h_lower),
            "h_upper": opt(c.h_upper),
        })).collect::<Vec<_>>(),
    })
}

fn matlab(s: &Schedule) -> String {
    let mut out = String::from(
        "% hmas gain schedule: u = -K(v) x, K(v) interpolated linearly between the breakpoints\n\
         % (element by element), held at the nearest end outside. K(:,:,i) is the gain at speeds(i).\n",
    );
    out.push_str(&format!(
        "speeds = [{}];  % km/h\n",
        s.speeds
            .iter()
            .map(|v| format!("{v}"))
            .collect::<Vec<_>>()
            .join(" ")
    ));
    let names: Vec<String> = state_names_of(s.gains[0].ncols())
        .iter()
        .map(|n| format!("'{n}'"))
        .collect();
    out.push_str(&format!("states = {{{}}};\n", names.join(", ")));
    for (i, k) in s.gains.iter().enumerate() {
        out.push_str(&format!("K(:,:,{}) = [\n", i + 1));
        for r in 0..k.nrows() {
            out.push_str("  ");
            for c in 0..k.ncols() {
                out.push_str(&format!("{:.17e} ", k[(r, c)]));
            }
            out.push_str(";\n");
        }
        out.push_str("];\n");
    }
    out.push_str(
        "% K at speed v: Kv = reshape(interp1(speeds, reshape(K, [], numel(speeds))', \
         min(max(v, speeds(1)), speeds(end)))', size(K, 1), size(K, 2));\n",
    );
    out
}

fn npy(s: &Schedule) -> Vec<u8> {
    let (r, c) = (s.gains[0].nrows(), s.gains[0].ncols());
    let data: Vec<f64> = s
        .gains
        .iter()
        .flat_map(|k| (0..r).flat_map(move |i| (0..c).map(move |j| k[(i, j)])))
        .collect();
    npy_array("<f8", &[s.gains.len(), r, c], &f64_bytes(&data))
}

fn checks_table(checks: &[Check]) -> String {
    let cell = |h: Option<f64>| h.map_or("-".to_string(), |v| format!("{v:.4}"));
    let mut out = format!(
        "{:>8} {:>9} {:>7} {:>11} {:>11} {:>11} {:>11}\n",
        "v km/h", "payload", "stable", "H schedule", "H robust", "H lower", "H upper"
    );
    for c in checks {
        out.push_str(&format!(
            "{:>8} {:>9} {:>7} {:>11} {:>11} {:>11} {:>11}\n",
            c.v_kmh,
            c.payload,
            if c.stable { "yes" } else { "NO" },
            cell(c.h_schedule),
            cell(c.h_robust),
            cell(c.h_lower),
            cell(c.h_upper)
        ));
    }
    out
}

fn figure(s: &Schedule, payloads: &[f64], checks: &[Check]) -> Figure {
    let mut series = Vec::new();
    for &m in payloads {
        let at: Vec<&Check> = checks.iter().filter(|c| c.payload == m).collect();
        let line = |get: &dyn Fn(&Check) -> Option<f64>| -> Vec<(f64, f64)> {
            at.iter()
                .filter_map(|c| get(c).map(|h| (c.v_kmh, h)))
                .collect()
        };
        series.push((format!("schedule, +{m} kg"), line(&|c| c.h_schedule)));
        series.push((format!("robust gain, +{m} kg"), line(&|c| c.h_robust)));
        for (i, v) in s.speeds.iter().enumerate() {
            series.push((
                format!("{v} km/h gain, +{m} kg"),
                line(&|c| c.h_breakpoints[i]),
            ));
        }
    }
    let per = 2 + s.speeds.len();
    Figure {
        file_stem: "schedule-h".into(),
        title: format!(
            "H over speed: the schedule, the robust gain and each breakpoint's gain{}",
            if payloads.len() == 2 {
                " (thin: the second payload)"
            } else {
                ""
            }
        ),
        x_label: "speed (km/h)".into(),
        y_label: "H".into(),
        axes: Axes::Linear,
        band: None,
        series,
        thin_from: (payloads.len() == 2).then_some(per),
    }
}

/// The file of a schedule directory that says how it was started.
pub const PLAN: &str = "schedule-plan.json";

/// Continues the schedule in `dir` as it was started.
pub fn resume(dir: &Path, exec: &ExecOptions) -> Result<()> {
    let path = dir.join(PLAN);
    let plan: Value = serde_json::from_str(&std::fs::read_to_string(&path)?)
        .with_context(|| format!("{} is not valid JSON", path.display()))?;
    let speeds: Vec<f64> = serde_json::from_value(plan["speeds"].clone())
        .with_context(|| format!("{}: `speeds`", path.display()))?;
    let config = plan["config"]
        .as_str()
        .ok_or_else(|| anyhow!("{}: no `config`", path.display()))?;
    let cfg = RunConfig::from_toml_str(config)?;
    let robust = plan["robust"].as_str().map(PathBuf::from);
    run(cfg, &speeds, dir, robust.as_deref(), exec)
}

/// The default directory of a schedule.
pub fn default_dir() -> PathBuf {
    crate::commands::run::default_dir_named("schedule", 0)
}
