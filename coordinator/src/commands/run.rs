//! `hmas run` and `hmas resume`: a GA run in a directory, evaluated by the scheduler over the
//! links the command line asks for, ending with the tables, figures and `report.md`.

use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use hmas_ga::BatchEvaluator;
use hmas_model::compare::{bryson_for, compare};
use hmas_model::config::{Config, EvaluatorKind, ScenarioKind};
use hmas_model::evaluator::Evaluator;

use crate::backend::{self, ExecOptions};
use crate::checkpoint::{self, Checkpoint};
use crate::config::RunConfig;
use crate::evaluated::RunState;
use crate::lock::RunLock;
use crate::run::Search;
use crate::{report, run};

/// A flag that Ctrl-C, SIGTERM or SIGHUP sets (a second one aborts at once). The run then
/// ends after the last complete generation, shuts its workers down, removes their shared
/// memory, prints the resume command and exits with 130.
/// The flag is one per process (a signal handler can be installed once), so everything that
/// runs after the search (the price of the margin) sees the same Ctrl-C.
pub(crate) fn interrupt_flag() -> std::sync::Arc<std::sync::atomic::AtomicBool> {
    static FLAG: std::sync::OnceLock<std::sync::Arc<std::sync::atomic::AtomicBool>> =
        std::sync::OnceLock::new();
    FLAG.get_or_init(|| {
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
    })
    .clone()
}

/// A new run in `dir` (which must not hold one).
pub fn start(cfg: RunConfig, dir: &Path, exec: &ExecOptions) -> Result<()> {
    let lock = new_run_dir(&cfg, dir)?;
    // The GA starts from random individuals plus the "LQR without GA" design (Bryson's rule).
    let seeds = if cfg.ga.seed_bryson {
        vec![bryson_for(&cfg.model).map_err(|e| anyhow!("{e}"))?]
    } else {
        vec![]
    };
    let seeds: Vec<hmas_ga::Point> = seeds.into_iter().map(|w| cfg.seed_point(w)).collect();
    let state = RunState::new(cfg.ga_settings(), &seeds);
    let ck = Checkpoint {
        config_toml: cfg.to_toml_string(),
        model_hash: cfg.model.model_hash(),
        state,
        build: String::new(),
    };
    if cfg.ga.seed_bryson {
        eprintln!(
            "  generation 0 holds the \"LQR without GA\" (Bryson) design, refined first by a \
             pattern search ({:.0} % of the budget): the best H starts low and the GA then \
             improves on it",
            100.0 * cfg.ga.ls_first
        );
    }
    session(cfg.model, dir, ck, exec, false, lock, finish_ga)
}

/// A directory for a new run (GA or Pareto): locked by this process, refused if it already
/// holds a run, created, with the run's `config.toml`.
pub(crate) fn new_run_dir(cfg: &RunConfig, dir: &Path) -> Result<RunLock> {
    let lock = RunLock::acquire(dir)?;
    if dir.join(run::CHECKPOINT).exists() {
        bail!(
            "{} already holds a run: continue it with `hmas resume {}` or choose another --out",
            dir.display(),
            dir.display()
        );
    }
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    std::fs::write(dir.join(run::CONFIG), cfg.to_toml_string())?;
    Ok(lock)
}

/// A run directory (a directory, or the directory of a checkpoint file).
pub(crate) fn run_dir_of(dir: &Path) -> Result<std::path::PathBuf> {
    let run_dir = if dir.is_dir() {
        dir.to_path_buf()
    } else {
        match dir.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => std::path::PathBuf::from("."),
        }
    };
    if !run_dir.is_dir() {
        bail!(
            "{} is not a run directory: give the --out directory of an `hmas run` or `hmas pareto`",
            dir.display()
        );
    }
    Ok(run_dir)
}

/// Continues (or extends to `generations`) the run in `dir`, bit for bit: a GA run or a
/// Pareto run, as its checkpoint says.
pub fn resume(
    dir: &Path,
    generations: Option<usize>,
    allow_other_build: bool,
    exec: &ExecOptions,
) -> Result<()> {
    let run_dir = run_dir_of(dir)?;
    if run_dir.join(crate::schedule::PLAN).exists() {
        if generations.is_some() {
            bail!("--generations applies to a GA or Pareto run, not to a schedule");
        }
        return crate::schedule::resume(&run_dir, exec);
    }
    let path = run::checkpoint_path(dir);
    let kind = checkpoint::kind(&path).map_err(|e| anyhow!("{e}"))?;
    let lock = RunLock::acquire(&run_dir)?;
    if kind == <crate::pareto::ParetoRun as checkpoint::Stored>::KIND {
        let (ck, cfg) = reopen::<crate::pareto::ParetoRun>(dir, &run_dir, generations)?;
        if done_already(&ck, &run_dir, generations) {
            return Ok(());
        }
        session(
            cfg,
            &run_dir,
            ck,
            exec,
            allow_other_build,
            lock,
            crate::pareto::finish,
        )
    } else {
        let (ck, cfg) = reopen::<RunState>(dir, &run_dir, generations)?;
        if done_already(&ck, &run_dir, generations) {
            // The same exit status as when it finished.
            return match &ck.state.best {
                Some((_, o)) if !o.feasible => Err(InfeasibleBest {
                    violation: o.violation,
                }
                .into()),
                _ => Ok(()),
            };
        }
        session(cfg, &run_dir, ck, exec, allow_other_build, lock, finish_ga)
    }
}

/// A finished run with its report, resumed without `--generations`: nothing to do (its files,
/// the report's integrity lines among them, are left as they are).
fn done_already<S: Search>(ck: &Checkpoint<S>, run_dir: &Path, generations: Option<usize>) -> bool {
    let done = generations.is_none() && ck.state.finished() && run_dir.join("report.md").exists();
    if done {
        eprintln!(
            "{} is finished ({} generations): nothing to do; `hmas resume {} --generations G` \
             extends it",
            run_dir.display(),
            ck.state.rows(),
            run_dir.display()
        );
    }
    done
}

/// A run's checkpoint, checked and extended to `generations`.
fn reopen<S: Search>(
    dir: &Path,
    run_dir: &Path,
    generations: Option<usize>,
) -> Result<(Checkpoint<S>, Config)> {
    let (mut ck, cfg) = run::load::<S>(dir)?;
    if let Some(g) = generations {
        if g < ck.state.rows() {
            bail!(
                "--generations {g} is below the {} generations already done",
                ck.state.rows()
            );
        }
        ck.state
            .set_generations(g)
            .map_err(|e| anyhow!("--generations {g}: {e}"))?;
    }
    if !run_dir.join(run::CONFIG).exists() {
        std::fs::write(run_dir.join(run::CONFIG), &ck.config_toml)?;
    }
    if generations.is_some() || !ck.state.finished() {
        eprintln!(
            "resuming {} at generation {} ({} evaluations done)",
            run_dir.display(),
            ck.state.rows(),
            ck.state.evaluations()
        );
    }
    Ok((ck, cfg))
}

/// What a search does once its generations are done: (config, directory, final checkpoint,
/// evaluator, backend description, integrity lines).
pub(crate) type Finisher<S> =
    fn(&Config, &Path, &Checkpoint<S>, &Evaluator, &str, &[String]) -> Result<()>;

/// One session of a run; `_lock` (this process's hold on the directory) lives until it ends.
/// A run with generations done must be continued by the build that made them (its cached
/// evaluations would mix), unless `allow_other_build`.
pub(crate) fn session<S: Search>(
    cfg: Config,
    dir: &Path,
    mut ck: Checkpoint<S>,
    exec: &ExecOptions,
    allow_other_build: bool,
    _lock: RunLock,
    finisher: Finisher<S>,
) -> Result<()> {
    let evaluator = std::sync::Arc::new(Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?);
    let identity = hmas_model::evaluator::evaluation_identity(&cfg, &evaluator);
    let this = checkpoint::build_identity(&identity);
    if ck.state.rows() > 0 && ck.build != this {
        let was = if ck.build.is_empty() {
            "an unrecorded build"
        } else {
            ck.build.as_str()
        };
        if !allow_other_build {
            bail!(
                "{} was computed by {was}; this is {this}: its cached evaluations would mix \
                 with this build's (the result would not be reproducible). Resume it with the \
                 build that made it, or pass --allow-other-build to continue anyway",
                dir.display()
            );
        }
        eprintln!("hmas: warning: continuing a run of {was} with {this} (--allow-other-build)");
    }
    if ck.build.is_empty() || ck.state.rows() == 0 {
        ck.build = this;
    }
    let interrupt = interrupt_flag();
    let run_cfg = RunConfig::from_toml_str(&ck.config_toml)?;
    let mut be = backend::scheduler(
        &run_cfg,
        dir,
        evaluator.clone(),
        identity,
        exec,
        interrupt.clone(),
    )?;
    eprintln!(
        "hmas {}: {}, {} evaluator on the {} road, {}; writing {}",
        if S::KIND == "GA run" { "run" } else { "pareto" },
        ck.state.describe(),
        cfg.evaluator.kind.name(),
        cfg.evaluator.scenario.name(),
        be.describe(),
        dir.display()
    );
    let backend_name = be.describe();
    let end = run::drive(dir, &mut ck, &mut be, &evaluator, &interrupt)?;
    let integrity = integrity_lines(&be);
    drop(be);
    // The counts on the terminal too: a run that dropped or refused anything says so.
    eprintln!("hmas: integrity: {}", integrity[0]);
    match end {
        run::End::Interrupted => {
            run::persist(dir, &ck, &evaluator).ok();
            eprintln!(
                "interrupted after generation {}: continue with `hmas resume {}`",
                ck.state.generation(),
                dir.display()
            );
            std::process::exit(130);
        }
        run::End::Finished => {
            // Also when a finished run is resumed: the files always match the checkpoint.
            run::persist(dir, &ck, &evaluator)?;
            finisher(&cfg, dir, &ck, &evaluator, &backend_name, &integrity)
        }
    }
}

/// A finished GA run: the summary on the terminal, then the tables, figures and report.
fn finish_ga(
    cfg: &Config,
    dir: &Path,
    ck: &Checkpoint,
    evaluator: &Evaluator,
    backend_name: &str,
    integrity: &[String],
) -> Result<()> {
    let point = ck.state.best_point().expect("finished run has a best");
    let best = point.weights;
    // With tuned filter knobs, the design is the weights and the filter of its knobs: the
    // comparisons, figures and exports after the search are of that design.
    let tuned = run::config_of(cfg, evaluator, &point);
    // A best point whose filter cannot be designed (every candidate failed) still gets its
    // report: with the configured filter, and the reason on the terminal.
    let tuned_ev = run::evaluator_of(evaluator, &point).unwrap_or_else(|e| {
        eprintln!("hmas: warning: the best point's tuned filter: {e:#}");
        evaluator.clone()
    });
    let (cfg, evaluator) = (&tuned, &tuned_ev);
    let o = ck.state.best.as_ref().expect("best").1 .0;
    eprintln!(
        "done: best H = {:.4} ({}; passive = {}), {} evaluations, {:.1} s",
        o.h,
        if o.feasible { "feasible" } else { "infeasible" },
        cfg.fitness.passive_h(),
        ck.state.evaluations,
        ck.state.elapsed_s
    );
    if let Some(line) = crate::report::tie_line(&ck.state.settings.tie) {
        eprintln!("  {line}");
    }
    let knobs = run::tuned_of(evaluator, &point);
    if !knobs.is_empty() {
        let list: Vec<String> = knobs
            .iter()
            .map(|(k, v)| format!("{} = {v:.4e}", k.name()))
            .collect();
        eprintln!("  tuned filter ([sensing] tune): {}", list.join(", "));
    }
    let st = &ck.state;
    if st.generation + 1 < st.settings.ga.generations {
        eprintln!(
            "  stopped after {} of {} generations: the budget of {} evaluations \
             (population × generations; the pattern-search steps count in it) was spent",
            st.generation + 1,
            st.settings.ga.generations,
            st.settings.budget
        );
    }
    let failures = finish(cfg, dir, ck, evaluator, backend_name, integrity, &best)?;
    println!("results in {} (report.md, plots/)", dir.display());
    if !failures.is_empty() {
        bail!(
            "the search finished and best.json, history.csv and report.md are written, \
             but steps after it failed (listed in report.md):\n  {}",
            failures.join("\n  ")
        );
    }
    if !o.feasible {
        return Err(InfeasibleBest {
            violation: o.violation,
        }
        .into());
    }
    Ok(())
}

/// A finished search whose best design violates its constraints: every file is written, and
/// `hmas` exits with status 2 so that a script can tell (docs/usage.md).
#[derive(Debug, thiserror::Error)]
#[error(
    "the best design is infeasible (constraint violation {violation:.4}): its caps or limits \
     cannot all be met; report.md says which indices are over their caps"
)]
pub struct InfeasibleBest {
    pub violation: f64,
}

/// The tables, figures and `report.md` of a finished search. A step that fails (a
/// comparison whose Bryson or Skyhook design does not solve, a figure) does not stop the
/// others: it becomes a line of the returned list and of the report's "What failed" section,
/// with the implausible config values that may explain it. Only failing to write the report
/// itself is an error.
fn finish(
    cfg: &Config,
    dir: &Path,
    ck: &Checkpoint,
    evaluator: &Evaluator,
    backend_name: &str,
    integrity: &[String],
    best: &hmas_model::control::Weights,
) -> Result<Vec<String>> {
    // With a margin requirement, what it costs: the same search without it (it starts from
    // the run's own config, ck's, as the run did).
    let margin_price = match crate::margin_price::price(ck, dir) {
        Ok(Some(p)) => crate::margin_price::lines(&p),
        Ok(None) => Vec::new(),
        Err(e) => vec![format!(
            "the price of the margin could not be computed: {e:#}"
        )],
    };
    for l in &margin_price {
        eprintln!("  {l}");
    }
    let mut failures = Vec::new();
    let mut note = |what: &str, e: String| failures.push(format!("{what}: {e}"));
    let mut tables: Vec<String> = Vec::new();
    let mut searched = None;
    for (scenario, kind) in [
        (cfg.evaluator.scenario, cfg.evaluator.kind),
        (ScenarioKind::Bump, EvaluatorKind::Time),
    ] {
        match compare(cfg, scenario, kind, Some(best)) {
            Ok(c) => {
                let table = report::comparison_table_titled(&c, "LQR (GA)");
                // The first that succeeds is the one printed.
                if tables.is_empty() {
                    println!("{table}");
                }
                tables.push(table);
                if tables.len() == 1 && scenario == cfg.evaluator.scenario {
                    searched = Some(c);
                }
            }
            Err(e) => note(
                &format!("the {} comparison ({})", scenario.name(), kind.name()),
                e.to_string(),
            ),
        }
    }
    let scenarios = [ScenarioKind::Random, ScenarioKind::Bump];
    let extra = ("LQR (GA)".to_string(), *best);
    let mut figs = match super::plot::make_plots(
        cfg,
        &scenarios,
        Some(&extra),
        &ck.state.history,
        &dir.join("plots"),
    ) {
        Ok(f) => f,
        Err(e) => {
            note("the figures", format!("{e:#}"));
            Vec::new()
        }
    };
    let design = match run::best_design(&ck.state, evaluator) {
        Ok(d) => Some(d),
        Err(e) => {
            note("the best design's gain", format!("{e:#}"));
            None
        }
    };
    if let Some(d) = &design {
        match evaluator.design_profile(&d.k) {
            Ok(Some(p)) => {
                let fig = crate::margins_report::margin_figure("LQR (GA)", d.law, &p);
                match crate::plot::write_figure(&dir.join("plots"), &fig) {
                    Ok((_, png)) => figs.push(png),
                    Err(e) => note("the margin figure", e),
                }
            }
            Ok(None) => {}
            Err(e) => note("the margin figure", e.to_string()),
        }
    }
    if !failures.is_empty() {
        let odd = cfg.implausible();
        if !odd.is_empty() {
            failures.push(format!(
                "possible cause, values outside a passenger car's plausible range: {}",
                odd.join("; ")
            ));
        }
    }
    // What the design does, checked against the comparison of the searched scenario.
    let explained = ck
        .state
        .best
        .as_ref()
        .map(|b| report::design_summary(cfg, searched.as_ref(), &b.1 .0))
        .unwrap_or_default();
    for l in &explained {
        eprintln!("  {l}");
    }
    let md = report::run_report(&report::RunSummary {
        dir,
        tables: &tables,
        figures: &figs,
        design: design.as_ref(),
        failures: &failures,
        integrity,
        state: &ck.state,
        config_toml: &ck.config_toml,
        backend: backend_name,
        passive_h: cfg.fitness.passive_h(),
        explained: &explained,
        margin_price,
    });
    checkpoint::write_atomic(&dir.join("report.md"), md.as_bytes())?;
    Ok(failures)
}

/// What the scheduler checked of the workers' results in this session, for the report: always
/// what was dropped or refused (all zero when every evaluation ran in this process), so that a
/// report without losses says so rather than staying silent; then the re-evaluations and the
/// events.
pub(crate) fn integrity_lines(be: &crate::scheduler::Scheduler) -> Vec<String> {
    let st = be.stats();
    let mut out = vec![format!(
        "{} candidate(s) lost (recorded as failed); {} evaluated by the coordinator after their \
         attempts ran out; {} answer(s) refused or dropped ({} inconsistent); {} worker(s) \
         evicted ({} for repeated bad answers, {} for no answer); {} account(s) banned for the \
         run, {} registration(s) of banned accounts refused",
        st.lost_candidates,
        st.rescued,
        st.ignored_answers,
        st.malformed_answers,
        st.strike_evictions + st.timeouts + st.mismatches,
        st.strike_evictions,
        st.timeouts,
        st.links.accounts_banned,
        st.links.banned_refused,
    )];
    if st.verified > 0 || !be.integrity_log().is_empty() {
        out.push(format!(
            "{} result(s) of worker processes re-evaluated by the coordinator (each worker's \
             first 20, every would-be best, a random sample{}), {} differed",
            st.verified,
            if st.verified_untrusted > 0 {
                format!(", and all {} of untrusted accounts", st.verified_untrusted)
            } else {
                String::new()
            },
            st.mismatches,
        ));
    }
    out.extend(be.integrity_log().iter().cloned());
    out
}

/// `runs/seed-<seed>-<unix time>`.
pub fn default_dir(seed: u64) -> std::path::PathBuf {
    default_dir_named("seed", seed)
}

/// `runs/<what>-<seed>-<unix time>`.
pub fn default_dir_named(what: &str, seed: u64) -> std::path::PathBuf {
    let t = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    std::path::PathBuf::from(format!("runs/{what}-{seed}-{t}"))
}
