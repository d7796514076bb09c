//! A Pareto run (`hmas pareto`, SPEC §12): NSGA-II over the same scheduler, checkpoint and run
//! directory as the GA, leaving `front.json` (the feasible non-dominated designs of every
//! evaluation), `history.csv` (hypervolume per generation), figures and `report.md`.
//!
//! The objectives are computed here, in the coordinator, from each verified outcome (the
//! workers return the same outcomes as for the GA): `Objectify` turns the scheduler's
//! outcomes into the NSGA-II's.

use std::path::Path;

use anyhow::{anyhow, bail, Result};
use hmas_ga::pareto::{knee, MultiScored, ParetoState};
use hmas_ga::{BatchError, BatchEvaluator};
use hmas_model::config::{Config, N_OUT};
use hmas_model::evaluator::Evaluator;
use hmas_model::model::{CONTROL_NAMES, OUTPUT_NAMES};
use hmas_model::objectives::ObjectiveSpec;
use serde::{Deserialize, Serialize};
use serde_json::{json, Value};

use crate::backend::ExecOptions;
use crate::checkpoint::{self, Checkpoint, Stored};
use crate::config::RunConfig;
use crate::evaluated::Evaluated;
use crate::export::Design;
use crate::plot::{Axes, Figure};
use crate::report;
use crate::run::{self, Search, HISTORY};

pub const FRONT: &str = "front.json";
/// A GA design to mark in the figures (`hmas pareto --ga DIR` copies its weights here).
pub const GA_DESIGN: &str = "ga-design.json";

/// An outcome with its objectives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParetoEvaluated {
    pub outcome: Evaluated,
    pub objectives: Vec<f64>,
}

impl MultiScored for ParetoEvaluated {
    fn objectives(&self) -> &[f64] {
        &self.objectives
    }
    /// 0 when feasible; an infeasible design with no measured violation (unstable, a failed
    /// solve) counts as the worst.
    fn violation(&self) -> f64 {
        let o = &self.outcome;
        if o.feasible {
            0.0
        } else if o.violation > 0.0 && o.violation.is_finite() {
            o.violation
        } else {
            f64::INFINITY
        }
    }
}

/// The scheduler's outcomes with their objectives.
struct Objectify<'a> {
    inner: &'a mut dyn BatchEvaluator<Evaluated>,
    spec: &'a ObjectiveSpec,
}

impl BatchEvaluator<ParetoEvaluated> for Objectify<'_> {
    fn evaluate_batch(
        &mut self,
        generation: u32,
        points: &[hmas_ga::Point],
    ) -> Result<Vec<ParetoEvaluated>, BatchError> {
        Ok(self
            .inner
            .evaluate_batch(generation, points)?
            .into_iter()
            .map(|o| ParetoEvaluated {
                objectives: self.spec.objectives(&o),
                outcome: o,
            })
            .collect())
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

/// A Pareto run's state: the NSGA-II state and the objectives it was started with.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ParetoRun {
    pub state: ParetoState<ParetoEvaluated>,
    pub spec: ObjectiveSpec,
}

impl Stored for ParetoRun {
    const MAGIC: &'static [u8; 8] = b"HMASPRTO";
    const KIND: &'static str = "Pareto run";
    fn check(&self) -> Result<(), String> {
        self.state.check()?;
        if self.spec.names.len() != self.state.reference.len()
            || self.spec.reference != self.state.reference
        {
            return Err("inconsistent state: objectives and reference point".into());
        }
        Ok(())
    }
}

impl Search for ParetoRun {
    fn step(
        &mut self,
        eval: &mut dyn BatchEvaluator<Evaluated>,
        elapsed_s: f64,
    ) -> Result<(), BatchError> {
        let tie = self.state.settings.tie.clone();
        let mut guarded = run::TieGuard {
            inner: eval,
            tie: &tie,
        };
        let mut e = Objectify {
            inner: &mut guarded,
            spec: &self.spec,
        };
        self.state.step(&mut e, elapsed_s)
    }
    fn finished(&self) -> bool {
        self.state.finished()
    }
    fn rows(&self) -> usize {
        self.state.history.len()
    }
    fn planned(&self) -> usize {
        self.state.settings.pareto.generations
    }
    fn generation(&self) -> usize {
        self.state.generation
    }
    fn evaluations(&self) -> u64 {
        self.state.evaluations
    }
    fn elapsed_s(&self) -> f64 {
        self.state.elapsed_s
    }
    fn set_elapsed_s(&mut self, s: f64) {
        self.state.elapsed_s = s;
    }
    fn describe(&self) -> String {
        let p = &self.state.settings.pareto;
        format!(
            "NSGA-II {} × {} generations, seed {}, objectives {}{}",
            p.population,
            p.generations,
            p.seed,
            self.spec.names.join(", "),
            if self.state.settings.tie.is_tied() {
                ", left/right weights tied"
            } else {
                ""
            }
        )
    }
    fn progress(&self) -> String {
        let Some(r) = self.state.history.last() else {
            return String::new();
        };
        format!(
            "hypervolume {:.5}  front {}  feasible {:.0}%",
            r.hypervolume,
            r.front_size,
            100.0 * r.feasible_fraction
        )
    }
    fn files(&self, ev: &Evaluator) -> Result<Vec<(&'static str, Vec<u8>)>> {
        let mut out = vec![(HISTORY, history_csv(self).into_bytes())];
        if !self.state.archive.is_empty() {
            let mut text = serde_json::to_string_pretty(&front_json(self, ev, false))?;
            text.push('\n');
            out.push((FRONT, text.into_bytes()));
        }
        Ok(out)
    }
    fn matches(&self, run: &RunConfig) -> bool {
        let mut expected = run.pareto_settings();
        let _ = expected.set_generations(self.state.settings.pareto.generations);
        expected == self.state.settings && run.objective_spec().ok().as_ref() == Some(&self.spec)
    }
    fn set_generations(&mut self, generations: usize) -> Result<(), String> {
        self.state
            .settings
            .set_generations(generations)
            .map_err(|e| e.to_string())
    }
}

fn history_csv(r: &ParetoRun) -> String {
    let mut s =
        String::from("generation,hypervolume,front_size,feasible_fraction,evaluations,elapsed_s\n");
    for h in &r.state.history {
        s.push_str(&format!(
            "{},{},{},{},{},{:.3}\n",
            h.generation,
            h.hypervolume,
            h.front_size,
            h.feasible_fraction,
            h.evaluations,
            h.elapsed_s
        ));
    }
    s
}

/// One design of the front, in file order.
pub struct FrontDesign<'a> {
    pub point: hmas_ga::Point,
    pub outcome: &'a ParetoEvaluated,
}

/// The archive in front.json's order: by the first objective, then the next ones (ties by
/// discovery); and the knee's position in that order.
pub fn front_designs(r: &ParetoRun) -> (Vec<FrontDesign<'_>>, Option<usize>) {
    let mut idx: Vec<usize> = (0..r.state.archive.len()).collect();
    let obj = |i: usize| &r.state.archive[i].outcome.objectives;
    idx.sort_by(|&a, &b| {
        obj(a)
            .iter()
            .zip(obj(b))
            .map(|(x, y)| x.total_cmp(y))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
            .then(a.cmp(&b))
    });
    let designs: Vec<FrontDesign> = idx
        .iter()
        .map(|&i| FrontDesign {
            point: r.state.point(&r.state.archive[i].genes),
            outcome: &r.state.archive[i].outcome,
        })
        .collect();
    let objs: Vec<Vec<f64>> = designs
        .iter()
        .map(|d| d.outcome.objectives.clone())
        .collect();
    (designs, knee(&objs))
}

fn named(v: &[f64; N_OUT]) -> Value {
    Value::Object(
        OUTPUT_NAMES
            .iter()
            .zip(v)
            .map(|(k, x)| ((*k).to_string(), json!(x)))
            .collect(),
    )
}

/// front.json: objectives' names, reference point, hypervolume and the designs; with
/// `margins` (the finished run's file) each design's stability margins too.
pub fn front_json(r: &ParetoRun, ev: &Evaluator, margins: bool) -> Value {
    let (designs, knee) = front_designs(r);
    let list: Vec<Value> = designs
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let o = &d.outcome.outcome;
            let mut v = json!({
                "index": i,
                "weights": report::weights_json(&d.point.weights),
                "objectives": d.outcome.objectives,
                "ratios": named(&o.ratios),
                "rms": named(&o.rms),
                "force_rms": o.force_rms.to_vec(),
                "h": o.h,
                "feasible": o.feasible,
                "knee": Some(i) == knee,
            });
            let tuned = run::tuned_of(ev, &d.point);
            if !tuned.is_empty() {
                v["filter"] = report::filter_json(&tuned);
            }
            if margins {
                let solved = run::evaluator_of(ev, &d.point).and_then(|e| {
                    Design::solve(&e, &d.point.weights, o).map_err(|x| anyhow!("{x}"))
                });
                match solved {
                    Ok(des) => crate::export::merge_margins(&mut v, &des),
                    Err(e) => v["margins_error"] = json!(format!("{e:#}")),
                }
            }
            v
        })
        .collect();
    let mut v = json!({
        "objectives": r.spec.names,
        "reference_point": r.spec.reference,
        "hypervolume": r.state.hypervolume,
        "generation": r.state.generation,
        "evaluations": r.state.evaluations,
        "seed": r.state.settings.pareto.seed,
        "knee": knee,
        "designs": list,
    });
    if r.state.settings.tie.is_tied() {
        v["tied_weights"] = json!(report::tied_names(&r.state.settings.tie));
    }
    v
}

/// `hmas pareto`: a new Pareto run in `dir`; `ga` marks a GA run's best design in the figures.
pub fn start(cfg: RunConfig, dir: &Path, exec: &ExecOptions, ga: Option<&Path>) -> Result<()> {
    // A bad --ga is refused before the directory is made.
    let ga_design = ga.map(crate::commands::load_design).transpose()?;
    let lock = crate::commands::run::new_run_dir(&cfg, dir)?;
    if let Some(d) = ga_design {
        let mut v = report::weights_json(&d.weights);
        if !d.filter.is_empty() {
            v["filter"] = report::filter_json(&d.filter);
        }
        let text = serde_json::to_string_pretty(&v)?;
        std::fs::write(dir.join(GA_DESIGN), text + "\n")?;
    }
    let spec = cfg.objective_spec()?;
    let seeds = if cfg.pareto.seed_bryson {
        let b = hmas_model::compare::bryson_for(&cfg.model).map_err(|e| anyhow!("{e}"))?;
        spec.seeds(&b, cfg.pareto.seed_decades)
    } else {
        vec![]
    };
    let seeds: Vec<hmas_ga::Point> = seeds.into_iter().map(|w| cfg.seed_point(w)).collect();
    let state = ParetoState::new(cfg.pareto_settings(), spec.reference.clone(), &seeds);
    let ck = Checkpoint {
        config_toml: cfg.to_toml_string(),
        model_hash: cfg.model.model_hash(),
        state: ParetoRun { state, spec },
        build: String::new(),
    };
    crate::commands::run::session(cfg.model, dir, ck, exec, false, lock, finish)
}

/// The front's design `n` (front.json's numbering) as an exportable design.
/// `--design`: a front design by its number (as in front.json), or `knee`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FrontPick {
    Index(usize),
    Knee,
}

impl std::str::FromStr for FrontPick {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "knee" {
            return Ok(FrontPick::Knee);
        }
        s.parse::<usize>().map(FrontPick::Index).map_err(|_| {
            format!("`{s}`: a design number of the front (0, 1, ... as in front.json) or `knee`")
        })
    }
}

pub fn design(dir: &Path, pick: FrontPick) -> Result<Design> {
    let (ck, cfg) = run::load::<ParetoRun>(dir)?;
    let (designs, knee) = front_designs(&ck.state);
    let n = match pick {
        FrontPick::Index(n) => n,
        FrontPick::Knee => knee.ok_or_else(|| {
            anyhow!(
                "{} has no knee (a front of {} design(s) has none): choose --design N",
                dir.display(),
                designs.len()
            )
        })?,
    };
    let d = designs.get(n).ok_or_else(|| {
        anyhow!(
            "{} has {} front design(s), numbered 0..{}: there is no design {n}",
            dir.display(),
            designs.len(),
            designs.len().saturating_sub(1)
        )
    })?;
    let ev = Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
    let ev = run::evaluator_of(&ev, &d.point)?;
    Design::solve(&ev, &d.point.weights, &d.outcome.outcome)
        .map_err(|e| anyhow!("front design {n} no longer solves: {e}"))
}

/// The designs a report's table shows: the best of each objective and the knee, once each.
fn key_designs(
    designs: &[FrontDesign],
    knee: Option<usize>,
    names: &[String],
) -> Vec<(String, usize)> {
    let mut out: Vec<(String, usize)> = Vec::new();
    for (k, name) in names.iter().enumerate() {
        let best = (0..designs.len()).min_by(|&a, &b| {
            designs[a].outcome.objectives[k]
                .total_cmp(&designs[b].outcome.objectives[k])
                .then(a.cmp(&b))
        });
        if let Some(i) = best {
            out.push((format!("best {name}"), i));
        }
    }
    if let Some(k) = knee {
        out.push(("knee".into(), k));
    }
    // One row per design, its labels joined.
    let mut merged: Vec<(String, usize)> = Vec::new();
    for (label, i) in out {
        match merged.iter_mut().find(|m| m.1 == i) {
            Some(m) => m.0 = format!("{}, {label}", m.0),
            None => merged.push((label, i)),
        }
    }
    merged
}

/// The figures of a front: every pair of objectives with the knee, Bryson's and the GA's
/// designs marked, and the hypervolume over the generations.
fn figures(r: &ParetoRun, marks: &[(String, Vec<f64>)]) -> Vec<Figure> {
    let (designs, knee) = front_designs(r);
    let names = &r.spec.names;
    let m = names.len();
    let mut figs = Vec::new();
    for a in 0..m {
        for b in a + 1..m {
            let pt = |o: &[f64]| (o[a], o[b]);
            let mut series = vec![(
                format!("front ({} designs)", designs.len()),
                designs.iter().map(|d| pt(&d.outcome.objectives)).collect(),
            )];
            if let Some(k) = knee {
                series.push((
                    format!("knee (design {k})"),
                    vec![pt(&designs[k].outcome.objectives)],
                ));
            }
            for (label, o) in marks {
                if o.iter().all(|x| x.is_finite()) {
                    series.push((label.clone(), vec![pt(o)]));
                }
            }
            figs.push(Figure {
                file_stem: format!("front_{}_{}", names[a], names[b]),
                title: format!(
                    "Pareto front: {} against {} (ratios to passive)",
                    names[b], names[a]
                ),
                x_label: names[a].clone(),
                y_label: names[b].clone(),
                axes: Axes::Scatter,
                band: None,
                series,
                thin_from: None,
            });
        }
    }
    figs.push(Figure {
        file_stem: "hypervolume".into(),
        title: "Hypervolume of the front over the generations".into(),
        x_label: "evaluations".into(),
        y_label: "hypervolume".into(),
        axes: Axes::Linear,
        band: None,
        series: vec![(
            "hypervolume".into(),
            r.state
                .history
                .iter()
                .map(|h| (h.evaluations as f64, h.hypervolume))
                .collect(),
        )],
        thin_from: None,
    });
    figs
}

/// A finished Pareto run: the summary, figures and report.md. A figure that fails is listed
/// in the report, not fatal: front.json is already written.
pub fn finish(
    cfg: &Config,
    dir: &Path,
    ck: &Checkpoint<ParetoRun>,
    evaluator: &Evaluator,
    backend_name: &str,
    integrity: &[String],
) -> Result<()> {
    let r = &ck.state;
    let (designs, knee) = front_designs(r);
    let hv = r.state.hypervolume;
    eprintln!(
        "done: {} front designs, hypervolume {:.5} (reference {:?}), {} evaluations, {:.1} s",
        designs.len(),
        hv,
        r.spec.reference,
        r.state.evaluations,
        r.state.elapsed_s
    );
    if let Some(line) = report::tie_line(&r.state.settings.tie) {
        eprintln!("  {line}");
    }
    let mut failures = Vec::new();
    // The finished front.json also states every design's stability margins (once: they are
    // not worth their cost at every generation's checkpoint).
    let mut alphas: Vec<Option<f64>> = vec![None; designs.len()];
    if !r.state.archive.is_empty() {
        let front = front_json(r, evaluator, true);
        // Each design's smallest multiloop α: its worst condition's, else the design plant's.
        for (a, d) in alphas
            .iter_mut()
            .zip(front["designs"].as_array().into_iter().flatten())
        {
            let m = match d.get("margins_worst_condition") {
                Some(w) => w,
                None => &d["margins"],
            };
            *a = m["input"]["multiloop"]["alpha"].as_f64();
        }
        let text = serde_json::to_string_pretty(&front)? + "\n";
        if let Err(e) = crate::checkpoint::write_atomic(&dir.join(FRONT), text.as_bytes()) {
            failures.push(format!("front.json with the margins: {e}"));
        }
    }
    // The designs to mark: Bryson's and, when given, a GA run's best.
    let mut marks: Vec<(String, Vec<f64>)> = Vec::new();
    let lqg = evaluator.law == hmas_model::config::ControlLaw::Lqg;
    match hmas_model::compare::bryson_for(cfg) {
        Ok(w) => marks.push((
            if lqg {
                "Bryson (LQG without GA)".into()
            } else {
                "Bryson (LQR without GA)".into()
            },
            r.spec.objectives(&evaluator.evaluate(&w)),
        )),
        Err(e) => failures.push(format!("the Bryson design: {e}")),
    }
    // An LQG front's knee beside the full-state LQR with the same weights: the price of the
    // sensors in the objectives.
    if let (true, Some(k)) = (lqg, knee) {
        match evaluator.with_law(hmas_model::config::ControlLaw::Lqr) {
            Ok(full) => marks.push((
                format!("the knee (design {k}) as full-state LQR"),
                r.spec.objectives(&full.evaluate(&designs[k].point.weights)),
            )),
            Err(e) => failures.push(format!("the knee as full-state LQR: {e}")),
        }
    }
    let ga_file = dir.join(GA_DESIGN);
    if ga_file.exists() {
        // With the GA design's own filter knobs when it tuned them.
        let ga = crate::commands::load_design(&ga_file).and_then(|d| {
            let mut c = cfg.clone();
            d.apply(&mut c);
            let ev = if d.filter.is_empty() {
                evaluator.clone()
            } else {
                Evaluator::from_config(&c).map_err(|e| anyhow!("{e}"))?
            };
            Ok(ev.evaluate(&d.weights))
        });
        match ga {
            Ok(o) => marks.push(("GA design (Eq. 34)".into(), r.spec.objectives(&o))),
            Err(e) => failures.push(format!("{}: {e:#}", ga_file.display())),
        }
    }
    let plots = dir.join("plots");
    let mut files = Vec::new();
    if let Err(e) = std::fs::create_dir_all(&plots) {
        failures.push(format!("cannot create {}: {e}", plots.display()));
    } else {
        for f in figures(r, &marks) {
            match crate::plot::write_figure(&plots, &f) {
                Ok((_, png)) => files.push(png),
                Err(e) => failures.push(format!("figure {}: {e}", f.file_stem)),
            }
        }
    }
    if let Some(k) = knee {
        let o = &designs[k].outcome;
        eprintln!(
            "  knee: design {k}, objectives {}",
            r.spec
                .names
                .iter()
                .zip(&o.objectives)
                .map(|(n, v)| format!("{n} {v:.4}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let md = report_md(
        dir,
        ck,
        &designs,
        knee,
        &marks,
        &files,
        &failures,
        integrity,
        backend_name,
        &alphas,
    );
    checkpoint::write_atomic(&dir.join("report.md"), md.as_bytes())?;
    println!(
        "results in {} (front.json, report.md, plots/)",
        dir.display()
    );
    if !failures.is_empty() {
        bail!(
            "the search finished and front.json, history.csv and report.md are written, but \
             steps after it failed (listed in report.md):\n  {}",
            failures.join("\n  ")
        );
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn report_md(
    dir: &Path,
    ck: &Checkpoint<ParetoRun>,
    designs: &[FrontDesign],
    knee: Option<usize>,
    marks: &[(String, Vec<f64>)],
    figures: &[std::path::PathBuf],
    failures: &[String],
    integrity: &[String],
    backend: &str,
    alphas: &[Option<f64>],
) -> String {
    let r = &ck.state;
    let p = &r.state.settings.pareto;
    let names = &r.spec.names;
    let mut md = String::from("# hmas Pareto report\n\n");
    md.push_str(&format!(
        "- NSGA-II, seed {}, population {}, {} generations run of {}, {} evaluations\n",
        p.seed,
        p.population,
        r.state.history.len(),
        p.generations,
        r.state.evaluations
    ));
    md.push_str(&format!(
        "- wall time {:.1} s, evaluation by {backend}\n",
        r.state.elapsed_s
    ));
    if let Some(line) = report::tie_line(&r.state.settings.tie) {
        md.push_str(&format!("- {line}\n"));
    }
    md.push_str(&format!(
        "- objectives (mean ratio to passive of each group, minimised): {}\n",
        p.objectives
            .iter()
            .zip(names)
            .map(|(g, n)| format!("{n} = [{}]", g.join(", ")))
            .collect::<Vec<_>>()
            .join("; ")
    ));
    md.push_str(&format!(
        "- front: {} feasible non-dominated designs of all evaluated; hypervolume {:.5} against \
         the reference point ({})\n\n",
        designs.len(),
        r.state.hypervolume,
        r.spec
            .reference
            .iter()
            .map(|x| format!("{x}"))
            .collect::<Vec<_>>()
            .join(", ")
    ));
    report::section(&mut md, "## What failed\n\n", failures);
    report::section(&mut md, "## Integrity\n\n", integrity);
    md.push_str(
        "## Key designs of the front\n\nRatios to passive (below 1 = better than passive); \
         force RMS per corner in N; α: the smallest multiloop disk margin at the plant input \
         over the conditions (≥ 2/3 meets ±6 dB, ±36.9° at all four actuators at once). Export \
         one with `hmas export DIR --design N`.\n\n",
    );
    md.push_str("| design | role |");
    for n in names {
        md.push_str(&format!(" {n} |"));
    }
    for n in OUTPUT_NAMES {
        md.push_str(&format!(" {n} |"));
    }
    md.push_str(" force RMS (N) | α |\n|---|---|");
    md.push_str(&"---|".repeat(names.len() + N_OUT + 2));
    md.push('\n');
    for (label, i) in key_designs(designs, knee, names) {
        let d = &designs[i];
        let o = &d.outcome.outcome;
        md.push_str(&format!("| {i} | {label} |"));
        for v in &d.outcome.objectives {
            md.push_str(&format!(" {v:.4} |"));
        }
        for v in &o.ratios {
            md.push_str(&format!(" {v:.3} |"));
        }
        md.push_str(&format!(
            " {} | {} |\n",
            o.force_rms
                .iter()
                .map(|f| format!("{f:.0}"))
                .collect::<Vec<_>>()
                .join(" / "),
            alphas
                .get(i)
                .copied()
                .flatten()
                .map_or("n/a".to_string(), |a| format!("{a:.3}"))
        ));
    }
    if !marks.is_empty() {
        md.push_str("\nFor comparison (not on the front unless it says so):\n\n| design |");
        for n in names {
            md.push_str(&format!(" {n} |"));
        }
        md.push_str("\n|---|");
        md.push_str(&"---|".repeat(names.len()));
        md.push('\n');
        for (label, o) in marks {
            md.push_str(&format!("| {label} |"));
            for v in o {
                md.push_str(&format!(" {v:.4} |"));
            }
            md.push('\n');
        }
    }
    if !marks.iter().any(|(label, _)| label.starts_with("GA")) {
        md.push_str(
            "\nTo mark a GA run's design here and in the figures, start the search with \
             `hmas pareto --ga DIR` (DIR: the GA's run directory).\n",
        );
    }
    if let Some(k) = knee {
        let w = designs[k].point.weights;
        md.push_str(&format!(
            "\n## The knee's weights (design {k})\n\n| output | q |\n|---|---|\n"
        ));
        for (j, n) in OUTPUT_NAMES.iter().enumerate() {
            md.push_str(&format!("| {n} | {:.4e} |\n", w[j]));
        }
        md.push_str("\n| control | r |\n|---|---|\n");
        for (i, n) in CONTROL_NAMES.iter().enumerate() {
            md.push_str(&format!("| {n} | {:.4e} |\n", w[N_OUT + i]));
        }
    }
    md.push_str("\n## Figures\n\n");
    for f in figures {
        let rel = f.strip_prefix(dir).unwrap_or(f);
        let name = f.file_stem().and_then(|x| x.to_str()).unwrap_or("figure");
        md.push_str(&format!("![{name}]({})\n\n", rel.display()));
    }
    md.push_str("## Configuration\n\n```toml\n");
    md.push_str(&ck.config_toml);
    md.push_str("```\n");
    md
}
