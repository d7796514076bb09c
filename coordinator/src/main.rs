//! `hmas`: the command-line front end. A thin shell: parse, load, call the library, print.

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand};
use faer::Mat;
use hmas::compare::compare;
use hmas::config::{Config, EvaluatorKind, ScenarioKind, DEFAULT_CONFIG};
use hmas::evaluator::Evaluator;
use hmas::riccati::care;
use hmas_coordinator::export::{self, Design, Format};
use hmas_coordinator::report;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(
    name = "hmas",
    version,
    about = "Active air-suspension design for hub-motor EVs: 11-DOF model, LQR, GA"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Option<Cmd>,
}

#[derive(Subcommand)]
enum Cmd {
    /// Print the complete default configuration (units and sources in comments).
    Config,
    /// Compare passive, Skyhook, LQR without GA (and LQR with --weights): Tables 3 and 4.
    Compare {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Default: both scenarios.
        #[arg(long, value_enum)]
        scenario: Option<Scenario>,
        /// Default: the config's evaluator on the random road; the bump is always time domain.
        #[arg(long, value_enum)]
        evaluator: Option<Kind>,
        /// A weights file {"q": [11 values], "r": [4 values]}.
        #[arg(long)]
        weights: Option<PathBuf>,
        #[arg(long)]
        json: bool,
    },
    /// The LQR gain K (4×22), X and the closed-loop poles for a weights file.
    Gain {
        #[arg(long)]
        weights: PathBuf,
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long, value_enum, default_value = "json")]
        format: Format,
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Solve a continuous algebraic Riccati equation from a JSON file {"a","b","q","r","n"?}.
    Care {
        #[arg(long)]
        input: PathBuf,
        #[arg(long)]
        json: bool,
    },
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Scenario {
    Random,
    Bump,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum Kind {
    Time,
    Stationary,
}

fn main() {
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("hmas: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        None => {
            bail!("give a command, e.g. `hmas compare` (see `hmas --help`)")
        }
        Some(Cmd::Config) => {
            print!("{DEFAULT_CONFIG}");
            Ok(())
        }
        Some(Cmd::Compare {
            config,
            scenario,
            evaluator,
            weights,
            json,
        }) => cmd_compare(
            config.as_deref(),
            scenario,
            evaluator,
            weights.as_deref(),
            json,
        ),
        Some(Cmd::Gain {
            weights,
            config,
            format,
            out,
        }) => cmd_gain(&weights, config.as_deref(), format, out),
        Some(Cmd::Care { input, json }) => cmd_care(&input, json),
    }
}

fn load_config(path: Option<&Path>) -> Result<Config> {
    match path {
        Some(p) => Config::load(p).map_err(|e| anyhow!("{e}")),
        None => Ok(Config::default()),
    }
}

fn load_weights(path: &Path) -> Result<hmas::control::Weights> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read weights {}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not valid JSON", path.display()))?;
    report::parse_weights(&v).map_err(|e| anyhow!("{}: {e}", path.display()))
}

fn cmd_compare(
    config: Option<&Path>,
    scenario: Option<Scenario>,
    evaluator: Option<Kind>,
    weights: Option<&Path>,
    json: bool,
) -> Result<()> {
    let cfg = load_config(config)?;
    let w = weights.map(load_weights).transpose()?;
    let scenarios = match scenario {
        Some(Scenario::Random) => vec![ScenarioKind::Random],
        Some(Scenario::Bump) => vec![ScenarioKind::Bump],
        None => vec![ScenarioKind::Random, ScenarioKind::Bump],
    };
    let mut docs = Vec::new();
    for sc in scenarios {
        let kind = match (sc, evaluator) {
            (ScenarioKind::Bump, Some(Kind::Stationary)) => {
                bail!("the stationary evaluator applies to the random road only; use --evaluator time")
            }
            (ScenarioKind::Bump, _) => EvaluatorKind::Time,
            (_, Some(Kind::Time)) => EvaluatorKind::Time,
            (_, Some(Kind::Stationary)) => EvaluatorKind::Stationary,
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

fn cmd_gain(
    weights: &Path,
    config: Option<&Path>,
    format: Format,
    out: Option<PathBuf>,
) -> Result<()> {
    let cfg = load_config(config)?;
    let w = load_weights(weights)?;
    let ev = Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
    let sol = ev
        .lqr(&w)
        .map_err(|e| anyhow!("Riccati solve failed: {e}"))?;
    let outcome = ev.evaluate(&w);
    let design = Design {
        weights: w,
        k: sol.k.clone(),
        x: sol.x.clone(),
        poles: sol.closed_loop_poles.clone(),
        residual: sol.residual,
        rms: Some((outcome.rms, outcome.ratios, outcome.force_rms)),
        h: Some(outcome.h),
    };
    emit(&design, format, out)
}

fn emit(design: &Design, format: Format, out: Option<PathBuf>) -> Result<()> {
    let bytes = export::render(design, format);
    match out {
        Some(p) => {
            std::fs::write(&p, &bytes).with_context(|| format!("cannot write {}", p.display()))?;
            eprintln!("wrote {}", p.display());
        }
        None => {
            if format == Format::Npy {
                bail!("the npy format is binary: give --out FILE.npy");
            }
            use std::io::Write;
            std::io::stdout().write_all(&bytes)?;
        }
    }
    Ok(())
}

fn json_matrix(v: &serde_json::Value, name: &str) -> Result<Mat<f64>> {
    let rows = v
        .get(name)
        .ok_or_else(|| anyhow!("missing `{name}` (a row-major array of arrays)"))?
        .as_array()
        .ok_or_else(|| anyhow!("`{name}` must be an array of rows"))?;
    if rows.is_empty() {
        bail!("`{name}` is empty");
    }
    let mut data = Vec::new();
    let mut cols = None;
    for (i, r) in rows.iter().enumerate() {
        let r = r
            .as_array()
            .ok_or_else(|| anyhow!("`{name}[{i}]` must be an array"))?;
        if *cols.get_or_insert(r.len()) != r.len() {
            bail!(
                "`{name}` is ragged: row {i} has {} entries, row 0 has {}",
                r.len(),
                cols.unwrap()
            );
        }
        for (j, x) in r.iter().enumerate() {
            data.push(
                x.as_f64()
                    .ok_or_else(|| anyhow!("`{name}[{i}][{j}]` is not a number"))?,
            );
        }
    }
    let c = cols.unwrap_or(0);
    Ok(Mat::from_fn(rows.len(), c, |i, j| data[i * c + j]))
}

fn cmd_care(input: &Path, json: bool) -> Result<()> {
    let text = std::fs::read_to_string(input)
        .with_context(|| format!("cannot read {}", input.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not valid JSON", input.display()))?;
    let a = json_matrix(&v, "a")?;
    let b = json_matrix(&v, "b")?;
    let q = json_matrix(&v, "q")?;
    let r = json_matrix(&v, "r")?;
    let n = match v.get("n") {
        Some(x) if !x.is_null() => Some(json_matrix(&v, "n")?),
        _ => None,
    };
    let sol = care(
        a.as_ref(),
        b.as_ref(),
        q.as_ref(),
        r.as_ref(),
        n.as_ref().map(|m| m.as_ref()),
    )
    .map_err(|e| anyhow!("no stabilising solution: {e} [{}]", e.code()))?;
    if json {
        let doc = serde_json::json!({
            "x": report::mat_json(&sol.x),
            "k": report::mat_json(&sol.k),
            "residual": sol.residual,
            "closed_loop_poles": report::poles_json(&sol.closed_loop_poles),
            "newton_steps": sol.newton_steps,
        });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    } else {
        let show = |name: &str, m: &Mat<f64>| {
            println!("{name} ({}×{}):", m.nrows(), m.ncols());
            for i in 0..m.nrows() {
                let row: Vec<String> = (0..m.ncols())
                    .map(|j| format!("{:>14.6e}", m[(i, j)]))
                    .collect();
                println!("  {}", row.join(" "));
            }
        };
        show("X", &sol.x);
        show("K", &sol.k);
        println!(
            "relative residual: {:.3e}  (Newton–Kleinman steps: {})",
            sol.residual, sol.newton_steps
        );
        println!("closed-loop poles (A − BK):");
        for (re, im) in &sol.closed_loop_poles {
            println!("  {re:>14.6e} {im:+14.6e}i");
        }
    }
    Ok(())
}
