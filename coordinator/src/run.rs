//! A run in a directory: the imperative shell around a search's `step` (the GA's or the Pareto
//! search's, each a [`Search`]). After every generation it writes `checkpoint.bin`
//! (atomically) and the search's own files (`history.csv`, `best.json` or `front.json`), so a
//! crash or Ctrl-C loses at most the generation in progress.

use crate::checkpoint::{self, Checkpoint, Stored};
use crate::config::RunConfig;
use crate::evaluated::{Evaluated, RunState};
use crate::export::Design;
use crate::report;
use anyhow::{anyhow, Context, Result};
use hmas_ga::{BatchError, BatchEvaluator};
use hmas_model::config::{Config, N_OUT};
use hmas_model::evaluator::{Evaluator, Outcome};
use hmas_model::model::OUTPUT_NAMES;
use serde_json::json;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;

pub const CHECKPOINT: &str = "checkpoint.bin";
pub const CONFIG: &str = "config.toml";
pub const HISTORY: &str = "history.csv";
pub const BEST: &str = "best.json";

/// What the run machinery needs of a search state (the GA's [`RunState`], the Pareto run's
/// `ParetoRun`): stepping it, its counters and progress line, the files it leaves, and whether
/// it belongs to a configuration.
pub trait Search: Stored + Send + Sync {
    /// One generation; a transaction (on error the state is unchanged).
    fn step(
        &mut self,
        eval: &mut dyn BatchEvaluator<Evaluated>,
        elapsed_s: f64,
    ) -> Result<(), BatchError>;
    fn finished(&self) -> bool;
    /// Generations recorded (history rows) and planned.
    fn rows(&self) -> usize;
    fn planned(&self) -> usize;
    /// The last completed generation.
    fn generation(&self) -> usize;
    fn evaluations(&self) -> u64;
    fn elapsed_s(&self) -> f64;
    fn set_elapsed_s(&mut self, s: f64);
    /// The search in a few words ("100 × 200 generations, seed 1").
    fn describe(&self) -> String;
    /// The progress line's search-specific part ("best H …" or "hypervolume …").
    fn progress(&self) -> String;
    /// The files written beside the checkpoint after every generation: (name, contents).
    fn files(&self, ev: &Evaluator) -> Result<Vec<(&'static str, Vec<u8>)>>;
    /// Whether the state's settings are the ones `run` gives (up to the generations).
    fn matches(&self, run: &RunConfig) -> bool;
    /// More (or fewer) generations, for `hmas resume --generations`.
    fn set_generations(&mut self, generations: usize) -> Result<(), String>;
}

/// The evaluation behind a search, refusing a batch with a point that breaks the search's
/// tie of the weights (`[ga] tie_left_right`). The searches keep the tie by construction (a
/// tied genome holds only the free weights, `hmas_ga::tie`); this makes any breach an error
/// before a worker sees it, never an asymmetric design in a tied run's results.
pub struct TieGuard<'a> {
    pub inner: &'a mut dyn BatchEvaluator<Evaluated>,
    pub tie: &'a hmas_ga::WeightTie,
}

impl BatchEvaluator<Evaluated> for TieGuard<'_> {
    fn evaluate_batch(
        &mut self,
        generation: u32,
        points: &[hmas_ga::Point],
    ) -> Result<Vec<Evaluated>, BatchError> {
        if let Some(i) = points.iter().position(|p| !self.tie.holds(&p.weights)) {
            return Err(BatchError::Failed(format!(
                "candidate {i} of generation {generation} breaks the left/right tie of the \
                 weights (ga.tie_left_right): {:?}",
                points[i].weights
            )));
        }
        self.inner.evaluate_batch(generation, points)
    }
    fn describe(&self) -> String {
        self.inner.describe()
    }
}

impl Search for RunState {
    fn step(
        &mut self,
        eval: &mut dyn BatchEvaluator<Evaluated>,
        elapsed_s: f64,
    ) -> Result<(), BatchError> {
        let tie = self.settings.tie.clone();
        let mut guarded = TieGuard {
            inner: eval,
            tie: &tie,
        };
        hmas_ga::GaState::step(self, &mut guarded, elapsed_s)
    }
    fn finished(&self) -> bool {
        hmas_ga::GaState::finished(self)
    }
    fn rows(&self) -> usize {
        self.history.len()
    }
    fn planned(&self) -> usize {
        self.settings.ga.generations
    }
    fn generation(&self) -> usize {
        self.generation
    }
    fn evaluations(&self) -> u64 {
        self.evaluations
    }
    fn elapsed_s(&self) -> f64 {
        self.elapsed_s
    }
    fn set_elapsed_s(&mut self, s: f64) {
        self.elapsed_s = s;
    }
    fn describe(&self) -> String {
        let s = &self.settings.ga;
        format!(
            "{} × {} generations, seed {}{}",
            s.population,
            s.generations,
            s.seed,
            if self.settings.tie.is_tied() {
                ", left/right weights tied"
            } else {
                ""
            }
        )
    }
    fn progress(&self) -> String {
        let Some(row) = self.history.last() else {
            return String::new();
        };
        // The mean is over the feasible individuals; with none it does not exist.
        let mean = if row.mean_h.is_finite() {
            format!("{:.3}", row.mean_h)
        } else {
            "n/a".into()
        };
        format!(
            "best H {:.4}  mean H {mean}  feasible {:.0}%",
            row.best_h,
            100.0 * row.feasible_fraction
        )
    }
    fn files(&self, ev: &Evaluator) -> Result<Vec<(&'static str, Vec<u8>)>> {
        let mut out = vec![(HISTORY, history_csv(self).into_bytes())];
        if self.best.is_some() {
            let d = best_design(self, ev);
            let mut text = serde_json::to_string_pretty(&best_json(self, ev, d))?;
            text.push('\n');
            out.push((BEST, text.into_bytes()));
        }
        Ok(out)
    }
    fn matches(&self, run: &RunConfig) -> bool {
        let mut expected = run.ga_settings();
        let _ = expected.set_generations(self.settings.ga.generations);
        expected == self.settings
    }
    fn set_generations(&mut self, generations: usize) -> Result<(), String> {
        self.settings
            .set_generations(generations)
            .map_err(|e| e.to_string())
    }
}

/// How a run session ended.
#[derive(Debug, PartialEq, Eq)]
pub enum End {
    Finished,
    Interrupted,
}

/// The checkpoint path of a run directory or a checkpoint file.
pub fn checkpoint_path(p: &Path) -> PathBuf {
    if p.is_dir() {
        p.join(CHECKPOINT)
    } else {
        p.to_path_buf()
    }
}

/// Loads a checkpoint and checks it against the directory's config.toml when present.
pub fn load<S: Search>(p: &Path) -> Result<(Checkpoint<S>, Config)> {
    let path = checkpoint_path(p);
    let ck: Checkpoint<S> = checkpoint::read(&path).map_err(|e| anyhow!("{e}"))?;
    let run = RunConfig::from_toml_str(&ck.config_toml)
        .map_err(|e| anyhow!("checkpoint's config: {e}"))?;
    // The search settings must be the ones its config gives (up to a resume's --generations).
    if !ck.state.matches(&run) {
        return Err(anyhow!(
            "{}: the search state's settings do not match its stored configuration: the file \
             is inconsistent; restart the run",
            path.display()
        ));
    }
    if run.model.model_hash() != ck.model_hash {
        return Err(anyhow!(
            "{}: the stored config does not match its hash: the file is inconsistent",
            path.display()
        ));
    }
    if let Some(dir) = path.parent() {
        let cfg_file = dir.join(CONFIG);
        if cfg_file.exists() {
            let on_disk = RunConfig::load(&cfg_file)?;
            if on_disk.model.model_hash() != ck.model_hash {
                return Err(anyhow!(
                    "{} differs from the configuration the checkpoint was made with (model hash {} vs {}): \
                     restore it, or start a new run with `hmas run --config {}`",
                    cfg_file.display(),
                    hex(&on_disk.model.model_hash()),
                    hex(&ck.model_hash),
                    cfg_file.display()
                ));
            }
            // The tie defines the genome: a run cannot continue under the other setting.
            let (now, was) = (on_disk.ga.tie_left_right, run.ga.tie_left_right);
            if now != was {
                return Err(anyhow!(
                    "{} sets `ga.tie_left_right = {now}`, but the run in {} was made with \
                     `ga.tie_left_right = {was}` (its designs have {} weight variables, not {}): \
                     restore `tie_left_right = {was}` to resume it, or start a new run with \
                     `hmas run --config {}` (or `hmas pareto`) in another directory",
                    cfg_file.display(),
                    path.display(),
                    run.weight_tie().n_free(),
                    on_disk.weight_tie().n_free(),
                    cfg_file.display()
                ));
            }
        }
    }
    Ok((ck, run.model))
}

/// The first 16 hex digits of a hash, for messages.
pub fn hex(h: &[u8]) -> String {
    hmas_proto::hex(&h[..h.len().min(8)])
}

/// The design of the best individual of a state.
pub fn best_design(state: &RunState, ev: &Evaluator) -> Result<Design> {
    let p = state
        .best_point()
        .ok_or_else(|| anyhow!("the run has no evaluated individual yet"))?;
    let o = state.best.as_ref().expect("best").1;
    let ev = evaluator_of(ev, &p)?;
    Design::solve(&ev, &p.weights, &o).map_err(|e| anyhow!("the best weights no longer solve: {e}"))
}

/// The tuned filter knobs of a point and their values (empty when the run tunes none).
pub fn tuned_of(ev: &Evaluator, p: &hmas_ga::Point) -> Vec<(hmas_model::config::Knob, f64)> {
    ev.tune.iter().copied().zip(p.extra).collect()
}

/// The evaluator of point `p`: `ev` with the filter designed for its tuned knobs.
pub fn evaluator_of(ev: &Evaluator, p: &hmas_ga::Point) -> Result<Evaluator> {
    ev.with_tuned(&p.extra).map_err(|e| anyhow!("{e}"))
}

/// The configuration of point `p`: `cfg` with its tuned knobs' values in `[sensing]`, so
/// that everything built from it (comparisons, figures, exports) uses the design's filter.
pub fn config_of(cfg: &Config, ev: &Evaluator, p: &hmas_ga::Point) -> Config {
    let mut c = cfg.clone();
    for (k, v) in tuned_of(ev, p) {
        c.sensing.set(k, v);
    }
    c
}

/// best.json: the best individual's outcome and weights, and its gain K. When K cannot be
/// rebuilt the file is still written, with `k: null` and the reason, so a failure after the
/// search never loses the search's result.
fn best_json(state: &RunState, ev: &Evaluator, d: Result<Design>) -> serde_json::Value {
    let o = state.best.as_ref().expect("best").1;
    let p = state.best_point().expect("best");
    let w = p.weights;
    let named = |v: &[f64; N_OUT]| -> serde_json::Map<String, serde_json::Value> {
        (0..N_OUT)
            .map(|j| (OUTPUT_NAMES[j].to_string(), json!(v[j])))
            .collect()
    };
    let mut v = json!({
        "h": o.h,
        "fitness": o.fitness,
        "feasible": o.feasible,
        "violation": o.violation,
        "weights": report::weights_json(&w),
        "rms": named(&o.rms),
        "ratios": named(&o.ratios),
        "force_rms": o.force_rms.to_vec(),
        "force_peak": o.force_peak.to_vec(),
        "comfort": named_comfort(&o.comfort),
        "comfort_ratios": named_comfort(&o.comfort_ratios),
        "k": null,
        "states": hmas_model::model::STATE_NAMES.to_vec(),
        "controls": hmas_model::model::CONTROL_NAMES.to_vec(),
        "generation": state.generation,
        "evaluations": state.evaluations,
        "seed": state.settings.ga.seed,
    });
    let tuned = tuned_of(ev, &p);
    if !tuned.is_empty() {
        v["filter"] = report::filter_json(&tuned);
    }
    if state.settings.tie.is_tied() {
        v["tied_weights"] = json!(report::tied_names(&state.settings.tie));
    }
    if let Some(road) = ev.nominal().preview_road {
        // H and every value above include the design's road-preview feedforward.
        v["preview"] = json!({
            "mode": road.mode.name(),
            "ahead_s": road.ahead,
            "tau_s": road.tau,
            "values": "with the preview feedforward (u = -K x + u_ff); the margins are those of K",
        });
        if ev.law == hmas_model::config::ControlLaw::Lqg {
            v["preview"]["values"] = json!(
                "with the preview feedforward (u = -K x_hat + u_ff); the margins are those of the \
                 LQG loop"
            );
        }
        if ev.estimated_preview && ev.law == hmas_model::config::ControlLaw::Lqg {
            v["preview"]["road"] = json!(
                "the Kalman filter's estimate of the front road, and its delay line for the rear"
            );
        }
    }
    match d {
        Ok(d) => {
            v["k"] = report::mat_json(&d.k);
            v["states"] = json!(d.plant.state_names());
            crate::export::merge_margins(&mut v, &d);
            if ev.conditions.len() > 1 {
                if let Ok(evp) = evaluator_of(ev, &p) {
                    let (_, each) = evp.score_weights(&d.weights);
                    if each.len() == ev.conditions.len() {
                        label_conditions(&mut v, ev, &each);
                    }
                }
            }
        }
        Err(e) => v["k_error"] = json!(format!("{e:#}")),
    }
    v
}

/// With several operating conditions, best.json says which number is which: every
/// condition's own values under `conditions`, the aggregate (H, ratios) labelled as such, and the
/// RMS-type values (`rms`, `force_rms`, `force_peak`, `comfort`) as the worst condition's per
/// index, each with the condition it comes from, so that an actuator is sized from the worst
/// case, not from one condition shown as all.
fn label_conditions(v: &mut serde_json::Value, ev: &Evaluator, each: &[Outcome]) {
    let named = |x: &[f64]| -> serde_json::Map<String, serde_json::Value> {
        OUTPUT_NAMES
            .iter()
            .zip(x)
            .map(|(n, x)| (n.to_string(), json!(x)))
            .collect()
    };
    let conds: Vec<serde_json::Value> = ev
        .conditions
        .iter()
        .zip(each)
        .enumerate()
        .map(|(i, (c, o))| {
            json!({
                "condition": i + 1,
                "v_kmh": c.condition.v_kmh,
                "payload": c.condition.payload,
                "g_d_n0": c.condition.g_d_n0,
                "weight": c.condition.weight,
                "h": o.h,
                "feasible": o.feasible,
                "violation": o.violation,
                "rms": named(&o.rms),
                "ratios": named(&o.ratios),
                "force_rms": o.force_rms.to_vec(),
                "force_peak": o.force_peak.to_vec(),
                "comfort": named_comfort(&o.comfort),
            })
        })
        .collect();
    // The largest value over the conditions and where (1-based, as `conditions` numbers them).
    let worst = |f: &dyn Fn(&Outcome) -> f64| -> (f64, usize) {
        let (x, i) = report::worst_of(each, f);
        (x, i + 1)
    };
    let worst_named = |names: &[&str], f: &dyn Fn(&Outcome, usize) -> f64| {
        let mut values = serde_json::Map::new();
        let mut from = serde_json::Map::new();
        for (j, n) in names.iter().enumerate() {
            let (x, c) = worst(&|o| f(o, j));
            values.insert(n.to_string(), json!(x));
            from.insert(n.to_string(), json!(c));
        }
        (values, from)
    };
    let (rms, rms_from) = worst_named(&OUTPUT_NAMES, &|o, j| o.rms[j]);
    let (ratios, ratios_from) = worst_named(&OUTPUT_NAMES, &|o, j| o.ratios[j]);
    let (comfort, comfort_from) =
        worst_named(&hmas_model::comfort::COMFORT_NAMES, &|o, j| o.comfort[j]);
    let force = |f: &dyn Fn(&Outcome, usize) -> f64| -> (Vec<f64>, Vec<usize>) {
        (0..4).map(|i| worst(&|o| f(o, i))).unzip()
    };
    let (force_rms, force_rms_from) = force(&|o, i| o.force_rms[i]);
    let (force_peak, force_peak_from) = force(&|o, i| o.force_peak[i]);
    let n = each.len();
    v["values"] = json!(format!(
        "{n} operating conditions: h, fitness, ratios and comfort_ratios are the aggregate \
         (the {} over the conditions, as the search scored it); rms, force_rms, force_peak and \
         comfort are the worst condition's per index (worst.*_from names it); every \
         condition's own values are under `conditions`",
        format!("{:?}", ev.fitness.aggregate).to_lowercase()
    ));
    v["rms"] = json!(rms);
    v["force_rms"] = json!(force_rms);
    v["force_peak"] = json!(force_peak);
    v["comfort"] = json!(comfort);
    v["worst"] = json!({
        "ratios": ratios,
        "rms_from": rms_from,
        "ratios_from": ratios_from,
        "comfort_from": comfort_from,
        "force_rms_from": force_rms_from,
        "force_peak_from": force_peak_from,
    });
    v["conditions"] = json!(conds);
}

fn history_csv(state: &RunState) -> String {
    let mut s = String::from("generation,best_h,mean_h,feasible_fraction,evaluations,elapsed_s\n");
    for r in &state.history {
        s.push_str(&format!(
            "{},{},{},{},{},{:.3}\n",
            r.generation, r.best_h, r.mean_h, r.feasible_fraction, r.evaluations, r.elapsed_s
        ));
    }
    s
}

/// Writes the run directory's files for the current state.
pub fn persist<S: Search>(dir: &Path, ck: &Checkpoint<S>, ev: &Evaluator) -> Result<()> {
    checkpoint::write(&dir.join(CHECKPOINT), ck).context("writing checkpoint")?;
    for (name, bytes) in ck.state.files(ev)? {
        checkpoint::write_atomic(&dir.join(name), &bytes)
            .with_context(|| format!("writing {name}"))?;
    }
    Ok(())
}

/// Runs generations until the state is finished or `interrupt` is raised. The run directory's
/// files are written by a background thread (see [`Persister`]); every generation is on disk
/// when this returns.
pub fn drive<S: Search>(
    dir: &Path,
    ck: &mut Checkpoint<S>,
    eval: &mut dyn BatchEvaluator<Evaluated>,
    ev: &Evaluator,
    interrupt: &Arc<AtomicBool>,
) -> Result<End> {
    let persister = Persister::<S>::default();
    std::thread::scope(|scope| {
        scope.spawn(|| persister.serve(dir, ev));
        let end = generations(dir, ck, eval, interrupt, &persister);
        let written = persister.finish();
        let end = end?;
        written?;
        Ok(end)
    })
}

/// Writes the run directory's files off the GA's thread, so that the next generation's
/// evaluations overlap the last one's encoding and fsyncs (5–20 ms per generation here, a fifth
/// of a default run's wall time when done in line). Only the newest state matters: one still
/// waiting when a newer one arrives is replaced. Rename-based writes keep every file whole, so
/// a crash leaves the last state that was written.
pub struct Persister<S = RunState> {
    slot: Mutex<Slot<S>>,
    wake: Condvar,
}

impl<S> Default for Persister<S> {
    fn default() -> Self {
        Persister {
            slot: Mutex::new(Slot {
                pending: None,
                busy: false,
                closed: false,
                error: None,
            }),
            wake: Condvar::new(),
        }
    }
}

struct Slot<S> {
    pending: Option<Box<Checkpoint<S>>>,
    busy: bool,
    closed: bool,
    error: Option<String>,
}

impl<S: Search> Persister<S> {
    /// Queues a state to be written; fails if an earlier write failed.
    pub fn submit(&self, ck: &Checkpoint<S>) -> Result<()> {
        let mut slot = self.slot.lock().expect("persister lock");
        if let Some(e) = &slot.error {
            return Err(anyhow!("{e}"));
        }
        slot.pending = Some(Box::new(ck.clone()));
        self.wake.notify_all();
        Ok(())
    }

    /// Waits until the newest queued state is written, stops the writer and reports the first
    /// error.
    pub fn finish(&self) -> Result<()> {
        let mut slot = self.slot.lock().expect("persister lock");
        slot.closed = true;
        self.wake.notify_all();
        while slot.busy || slot.pending.is_some() {
            slot = self.wake.wait(slot).expect("persister lock");
        }
        match &slot.error {
            Some(e) => Err(anyhow!("{e}")),
            None => Ok(()),
        }
    }

    /// The writer loop; returns once `finish` was called and everything queued is written.
    pub fn serve(&self, dir: &Path, ev: &Evaluator) {
        let mut slot = self.slot.lock().expect("persister lock");
        loop {
            if let Some(ck) = slot.pending.take() {
                slot.busy = true;
                drop(slot);
                let r = persist(dir, &ck, ev);
                slot = self.slot.lock().expect("persister lock");
                slot.busy = false;
                if let Err(e) = r {
                    slot.error.get_or_insert(format!("{e:#}"));
                }
                self.wake.notify_all();
            } else if slot.closed {
                return;
            } else {
                slot = self.wake.wait(slot).expect("persister lock");
            }
        }
    }
}

fn generations<S: Search>(
    dir: &Path,
    ck: &mut Checkpoint<S>,
    eval: &mut dyn BatchEvaluator<Evaluated>,
    interrupt: &Arc<AtomicBool>,
    persister: &Persister<S>,
) -> Result<End> {
    let started = Instant::now();
    let base_elapsed = ck.state.elapsed_s();
    let total = ck.state.planned();
    let tty = std::io::stderr().is_terminal();
    let bar = if tty {
        let pb = indicatif::ProgressBar::new(total as u64);
        pb.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} gen {pos}/{len} [{bar:30}] {msg} ETA {eta}",
            )
            .expect("template")
            .progress_chars("=> "),
        );
        pb.set_position(ck.state.rows() as u64);
        Some(pb)
    } else {
        None
    };
    let evals_at_start = ck.state.evaluations();
    loop {
        if ck.state.finished() {
            if let Some(pb) = &bar {
                pb.finish_and_clear();
            }
            return Ok(End::Finished);
        }
        if interrupt.load(Ordering::SeqCst) {
            if let Some(pb) = &bar {
                pb.abandon();
            }
            return Ok(End::Interrupted);
        }
        let elapsed = base_elapsed + started.elapsed().as_secs_f64();
        // `step` is a transaction: after an interrupt `ck` still holds the last complete generation.
        match ck.state.step(eval, elapsed) {
            Ok(()) => {}
            Err(BatchError::Interrupted) => return Ok(End::Interrupted),
            Err(e) => {
                return Err(anyhow!(
                    "evaluation failed: {e}; the last checkpoint is intact: `hmas resume {}`",
                    dir.display()
                ))
            }
        }
        ck.state
            .set_elapsed_s(base_elapsed + started.elapsed().as_secs_f64());
        persister.submit(ck)?;
        let rate = (ck.state.evaluations() - evals_at_start) as f64
            / started.elapsed().as_secs_f64().max(1e-9);
        let msg = format!(
            "{}  {} evals  {:.0} evals/s",
            ck.state.progress(),
            ck.state.evaluations(),
            rate
        );
        match &bar {
            Some(pb) => {
                pb.set_position(ck.state.rows() as u64);
                pb.set_message(msg);
            }
            None => {
                let g = ck.state.generation();
                if g.is_multiple_of(10) || ck.state.finished() {
                    eprintln!("gen {:>4}/{}  {msg}", g, total.saturating_sub(1));
                }
            }
        }
    }
}

/// The ISO 2631-1 values keyed by index name.
pub fn named_comfort(v: &[f64; 4]) -> serde_json::Map<String, serde_json::Value> {
    hmas_model::comfort::COMFORT_NAMES
        .iter()
        .zip(v)
        .map(|(n, x)| ((*n).to_string(), json!(x)))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RunConfig;

    fn sample() -> (Checkpoint, Evaluator) {
        let run = RunConfig::default();
        let ck = Checkpoint {
            config_toml: run.to_toml_string(),
            model_hash: run.model.model_hash(),
            state: RunState::new(run.ga_settings(), &[]),
            build: "test".into(),
        };
        (ck, Evaluator::from_config(&run.model).unwrap())
    }

    /// The newest submitted state is on disk when `finish` returns; a state that cannot be
    /// written is reported by `finish` (and by the next `submit`), not lost silently.
    #[test]
    fn persister_writes_the_newest_state_and_reports_failures() {
        let (mut ck, ev) = sample();
        let dir = std::env::temp_dir().join(format!("hmas-persister-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = Persister::default();
        std::thread::scope(|s| {
            s.spawn(|| p.serve(&dir, &ev));
            for g in 0..5 {
                ck.state.generation = g;
                p.submit(&ck).unwrap();
            }
            p.finish().unwrap();
        });
        let back: Checkpoint = checkpoint::read(&dir.join(CHECKPOINT)).unwrap();
        assert_eq!(back.state.generation, 4);
        std::fs::remove_dir_all(&dir).unwrap();

        let gone = dir.join("does-not-exist");
        let p = Persister::default();
        std::thread::scope(|s| {
            s.spawn(|| p.serve(&gone, &ev));
            p.submit(&ck).unwrap();
            let e = p.finish().unwrap_err().to_string();
            assert!(e.contains("writing checkpoint"), "{e}");
            assert!(p.submit(&ck).is_err());
        });
    }
}
