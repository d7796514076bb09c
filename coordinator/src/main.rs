//! `hmas`: the command-line front end. A thin shell: parse, load, call the library, print.

use anyhow::{anyhow, bail, Context, Result};
use clap::{Parser, Subcommand};
use faer::Mat;
use hmas::compare::{bryson_for, compare};
use hmas::config::{Config, EvaluatorKind, ScenarioKind, DEFAULT_CONFIG};
use hmas::evaluator::Evaluator;
use hmas::riccati::care;
use hmas_coordinator::batch::{BatchEvaluator, InProcess};
use hmas_coordinator::checkpoint::{self, Checkpoint};
use hmas_coordinator::export::{self, Design, Format};
use hmas_coordinator::ga::{GaSettings, GaState};
use hmas_coordinator::pool::{Pool, PoolConfig};
use hmas_coordinator::remote::RemoteConfig;
use hmas_coordinator::{report, run};
use std::path::{Path, PathBuf};

mod plots;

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
    /// Run the GA (the paper's 100 × 200 on the embedded defaults) with a local worker pool.
    Run {
        #[arg(long)]
        config: Option<PathBuf>,
        #[command(flatten)]
        exec: Exec,
        /// Run directory (default runs/seed-<seed>-<unix time>).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        seed: Option<u64>,
        #[arg(long)]
        population: Option<usize>,
        #[arg(long)]
        generations: Option<usize>,
    },
    /// Continue (or extend with --generations) a checkpointed run.
    Resume {
        dir: PathBuf,
        #[arg(long)]
        generations: Option<usize>,
        #[command(flatten)]
        exec: Exec,
    },
    /// Time histories and PSDs of the compared controllers (SVG + PNG), and GA convergence.
    Plot {
        #[arg(long)]
        config: Option<PathBuf>,
        /// Default: both scenarios.
        #[arg(long, value_enum)]
        scenario: Option<Scenario>,
        /// Add "LQR (weights)" from a weights file.
        #[arg(long, conflicts_with = "run")]
        weights: Option<PathBuf>,
        /// Add "LQR (GA)" and the convergence plots from a run directory.
        #[arg(long)]
        run: Option<PathBuf>,
        /// Default: DIR/plots with --run, else ./plots.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Export the best design of a run: K (labelled), Q, R, X, poles and the RMS table.
    Export {
        /// Run directory or checkpoint file.
        run: PathBuf,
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

/// Where evaluations run: in-process, local worker processes, remote workers over NATS.
#[derive(Clone, clap::Args)]
struct Exec {
    /// Local worker processes (iceoryx2). 0 = in-process threads, or remote workers only with
    /// --nats. Default: the number of cores.
    #[arg(long)]
    workers: Option<usize>,
    /// Seconds before a worker that holds work without answering counts as hung.
    #[arg(long, default_value_t = 30.0)]
    eval_timeout: f64,
    /// Also let remote workers (`hmas-worker --nats URL`) join through this NATS server.
    #[arg(long, value_name = "URL", env = "HMAS_NATS_URL")]
    nats: Option<String>,
    /// Subject prefix of this run on the NATS server (distinct for concurrent runs).
    #[arg(long, default_value = hmas_proto::nats::DEFAULT_SUBJECT, requires = "nats")]
    nats_subject: String,
    /// Seconds without a heartbeat after which a remote worker is lost.
    #[arg(long, default_value_t = 3.0, requires = "nats")]
    heartbeat_timeout: f64,
    #[command(flatten)]
    auth: hmas_proto::nats::NatsAuth,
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
    // iceoryx2 warns once per process that no config file exists; IOX2_LOG_LEVEL overrides.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    // Candidates are evaluated side by side; faer must not split small products across threads.
    faer::set_global_parallelism(faer::Par::Seq);
    let cli = Cli::parse();
    if let Err(e) = run(cli) {
        eprintln!("hmas: error: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.cmd {
        // No subcommand = `hmas run` with its defaults (and the environment's HMAS_NATS_*).
        None => run(Cli::parse_from(["hmas", "run"])),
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
        Some(Cmd::Run {
            config,
            exec,
            out,
            seed,
            population,
            generations,
        }) => {
            let mut cfg = load_config(config.as_deref())?;
            if let Some(s) = seed {
                cfg.ga.seed = s;
            }
            if let Some(p) = population {
                cfg.ga.population = p;
            }
            if let Some(g) = generations {
                cfg.ga.generations = g;
            }
            cfg.validate().map_err(|e| anyhow!("{e}"))?;
            let dir = out.unwrap_or_else(|| {
                let t = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_secs())
                    .unwrap_or(0);
                PathBuf::from(format!("runs/seed-{}-{t}", cfg.ga.seed))
            });
            cmd_run(cfg, &dir, &exec)
        }
        Some(Cmd::Resume {
            dir,
            generations,
            exec,
        }) => cmd_resume(&dir, generations, &exec),
        Some(Cmd::Plot {
            config,
            scenario,
            weights,
            run: run_dir,
            out,
        }) => {
            let scenarios = match scenario {
                Some(Scenario::Random) => vec![ScenarioKind::Random],
                Some(Scenario::Bump) => vec![ScenarioKind::Bump],
                None => vec![ScenarioKind::Random, ScenarioKind::Bump],
            };
            let (cfg, extra, history) = match &run_dir {
                Some(d) => {
                    let (ck, cfg) = run::load(d)?;
                    let w = ck
                        .state
                        .best_weights()
                        .ok_or_else(|| anyhow!("the run has no result yet"))?;
                    (
                        cfg,
                        Some(("LQR (GA)".to_string(), w)),
                        ck.state.history.clone(),
                    )
                }
                None => {
                    let cfg = load_config(config.as_deref())?;
                    let w = weights.as_deref().map(load_weights).transpose()?;
                    (cfg, w.map(|w| ("LQR (weights)".to_string(), w)), Vec::new())
                }
            };
            let out = out.unwrap_or_else(|| match &run_dir {
                Some(d) => d.join("plots"),
                None => PathBuf::from("plots"),
            });
            let files = plots::make_plots(&cfg, &scenarios, extra.as_ref(), &history, &out)?;
            for f in files {
                println!("{}", f.display());
            }
            Ok(())
        }
        Some(Cmd::Export { run, format, out }) => {
            let (ck, cfg) = hmas_coordinator::run::load(&run)?;
            let ev = Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
            let d = hmas_coordinator::run::best_design(&ck.state, &ev)?;
            emit(&d, format, out)
        }
    }
}

fn default_workers() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}

/// The evaluation backend: in-process threads (0), or the pool of local iceoryx2 worker
/// processes, with remote NATS workers when `--nats` is given.
fn backend(
    cfg: &Config,
    dir: &Path,
    evaluator: std::sync::Arc<Evaluator>,
    exec: &Exec,
    interrupt: &std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> Result<Box<dyn BatchEvaluator>> {
    let workers = exec.workers.unwrap_or_else(default_workers);
    if workers == 0 && exec.nats.is_none() {
        return Ok(Box::new(InProcess::new(evaluator, default_workers())));
    }
    let secs = |s: f64, what: &str| {
        std::time::Duration::try_from_secs_f64(s)
            .ok()
            .filter(|d| !d.is_zero())
            .ok_or_else(|| anyhow!("--{what} must be a positive number of seconds, got {s}"))
    };
    let remote = match &exec.nats {
        Some(url) => Some(RemoteConfig {
            subject: exec.nats_subject.clone(),
            lost_after: secs(exec.heartbeat_timeout, "heartbeat-timeout")?,
            ..RemoteConfig::new(url.clone(), exec.auth.clone(), cfg.to_toml_string())
        }),
        None => None,
    };
    let opts = PoolConfig {
        eval_timeout: secs(exec.eval_timeout, "eval-timeout")?,
        worker_log_dir: Some(dir.to_path_buf()),
        remote,
        ..PoolConfig::default()
    };
    let pool =
        Pool::spawn(&dir.join(run::CONFIG), cfg.model_hash(), workers, opts).map_err(|e| {
            anyhow!(
                "cannot start the worker pool: {e} (or use --workers 0 for in-process evaluation)"
            )
        })?;
    let flag = pool.interrupt_flag();
    let watch = interrupt.clone();
    std::thread::spawn(move || loop {
        if watch.load(std::sync::atomic::Ordering::SeqCst) {
            flag.store(true, std::sync::atomic::Ordering::SeqCst);
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    });
    Ok(Box::new(pool))
}

fn interrupt_flag() -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    let flag = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let f = flag.clone();
    let _ = ctrlc::set_handler(move || {
        if f.swap(true, std::sync::atomic::Ordering::SeqCst) {
            std::process::exit(130);
        }
        eprintln!(
            "\ninterrupt: finishing with the last complete generation (Ctrl-C again to abort)"
        );
    });
    flag
}

fn cmd_run(cfg: Config, dir: &Path, exec: &Exec) -> Result<()> {
    if dir.join(run::CHECKPOINT).exists() {
        bail!(
            "{} already holds a run: continue it with `hmas resume {}` or choose another --out",
            dir.display(),
            dir.display()
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::write(dir.join(run::CONFIG), cfg.to_toml_string())?;
    // The GA starts from random individuals plus the "LQR without GA" design (Bryson's rule).
    let seeds = if cfg.ga.seed_bryson {
        vec![bryson_for(&cfg).map_err(|e| anyhow!("{e}"))?]
    } else {
        vec![]
    };
    let state = GaState::new(GaSettings::from_config(&cfg), &seeds);
    let ck = Checkpoint {
        config_toml: cfg.to_toml_string(),
        model_hash: cfg.model_hash(),
        state,
    };
    session(cfg, dir, ck, exec)
}

fn cmd_resume(dir: &Path, generations: Option<usize>, exec: &Exec) -> Result<()> {
    let (mut ck, cfg) = run::load(dir)?;
    let dir = if dir.is_dir() {
        dir.to_path_buf()
    } else {
        dir.parent().map(Path::to_path_buf).unwrap_or_default()
    };
    if let Some(g) = generations {
        if g < ck.state.history.len() {
            bail!(
                "--generations {g} is below the {} generations already done",
                ck.state.history.len()
            );
        }
        ck.state.settings.set_generations(g);
    }
    if !dir.join(run::CONFIG).exists() {
        std::fs::write(dir.join(run::CONFIG), &ck.config_toml)?;
    }
    eprintln!(
        "resuming {} at generation {} ({} evaluations done)",
        dir.display(),
        ck.state.history.len(),
        ck.state.evaluations
    );
    session(cfg, &dir, ck, exec)
}

fn session(cfg: Config, dir: &Path, mut ck: Checkpoint, exec: &Exec) -> Result<()> {
    let interrupt = interrupt_flag();
    let evaluator = std::sync::Arc::new(Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?);
    let mut be = backend(&cfg, dir, evaluator.clone(), exec, &interrupt)?;
    let s = &ck.state.settings;
    eprintln!(
        "hmas run: {} × {} generations, seed {}, {} evaluator on the {} road, {}; writing {}",
        s.ga.population,
        s.ga.generations,
        s.ga.seed,
        cfg.evaluator.kind.name(),
        cfg.evaluator.scenario.name(),
        be.describe(),
        dir.display()
    );
    let backend_name = be.describe();
    let end = run::drive(dir, &mut ck, be.as_mut(), &evaluator, &interrupt)?;
    drop(be);
    match end {
        run::End::Interrupted => {
            run::persist(dir, &ck, &evaluator).ok();
            eprintln!(
                "interrupted after generation {}: continue with `hmas resume {}`",
                ck.state.generation,
                dir.display()
            );
            std::process::exit(130);
        }
        run::End::Finished => {
            let best = ck.state.best_weights().expect("finished run has a best");
            let o = ck.state.best.as_ref().expect("best").1;
            eprintln!(
                "done: best H = {:.4} ({}), {} evaluations, {:.1} s",
                o.h,
                if o.feasible { "feasible" } else { "infeasible" },
                ck.state.evaluations,
                ck.state.elapsed_s
            );
            let c = compare(
                &cfg,
                cfg.evaluator.scenario,
                cfg.evaluator.kind,
                Some(&best),
            )
            .map_err(|e| anyhow!("{e}"))?;
            let table = report::comparison_table_titled(&c, "LQR (GA)");
            println!("{table}");
            let bump = compare(&cfg, ScenarioKind::Bump, EvaluatorKind::Time, Some(&best))
                .map_err(|e| anyhow!("{e}"))?;
            let bump_table = report::comparison_table_titled(&bump, "LQR (GA)");
            let scenarios = [ScenarioKind::Random, ScenarioKind::Bump];
            let extra = ("LQR (GA)".to_string(), best);
            let figs = plots::make_plots(
                &cfg,
                &scenarios,
                Some(&extra),
                &ck.state.history,
                &dir.join("plots"),
            )?;
            let design = run::best_design(&ck.state, &evaluator)?;
            let md = report::run_report(&report::RunSummary {
                dir,
                tables: &[table, bump_table],
                figures: &figs,
                design: &design,
                state: &ck.state,
                config_toml: &ck.config_toml,
                backend: &backend_name,
            });
            checkpoint::write_atomic(&dir.join("report.md"), md.as_bytes())?;
            println!("results in {} (report.md, plots/)", dir.display());
        }
    }
    Ok(())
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
            "route": sol.route.name(),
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
            "relative residual: {:.3e}  ({} route, Newton–Kleinman steps: {})",
            sol.residual,
            sol.route.name(),
            sol.newton_steps
        );
        println!("closed-loop poles (A − BK):");
        for (re, im) in &sol.closed_loop_poles {
            println!("  {re:>14.6e} {im:+14.6e}i");
        }
    }
    Ok(())
}
