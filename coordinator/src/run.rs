//! A GA run in a directory: the imperative shell around `RunState::step`. After every
//! generation it writes `checkpoint.bin` (atomically), `history.csv` and `best.json`, so a
//! crash or Ctrl-C loses at most the generation in progress.

use crate::checkpoint::{self, Checkpoint};
use crate::config::RunConfig;
use crate::evaluated::{Evaluated, RunState};
use crate::export::Design;
use crate::report;
use anyhow::{anyhow, Context, Result};
use hmas_ga::BatchEvaluator;
use hmas_model::config::{Config, N_OUT};
use hmas_model::evaluator::Evaluator;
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
pub fn load(p: &Path) -> Result<(Checkpoint, Config)> {
    let path = checkpoint_path(p);
    let ck = checkpoint::read(&path).map_err(|e| anyhow!("{e}"))?;
    let run = RunConfig::from_toml_str(&ck.config_toml)
        .map_err(|e| anyhow!("checkpoint's config: {e}"))?;
    // The GA settings must be the ones its config gives (up to a resume's --generations).
    let mut expected = run.ga_settings();
    let _ = expected.set_generations(ck.state.settings.ga.generations);
    if expected != ck.state.settings {
        return Err(anyhow!(
            "{}: the GA state's settings do not match its stored configuration: the file is \
             inconsistent; restart the run",
            path.display()
        ));
    }
    let cfg = run.model;
    if cfg.model_hash() != ck.model_hash {
        return Err(anyhow!(
            "{}: the stored config does not match its hash: the file is inconsistent",
            path.display()
        ));
    }
    if let Some(dir) = path.parent() {
        let cfg_file = dir.join(CONFIG);
        if cfg_file.exists() {
            let on_disk = RunConfig::load(&cfg_file)?.model;
            if on_disk.model_hash() != ck.model_hash {
                return Err(anyhow!(
                    "{} differs from the configuration the checkpoint was made with (model hash {} vs {}): \
                     restore it, or start a new run with `hmas run --config {}`",
                    cfg_file.display(),
                    hex(&on_disk.model_hash()),
                    hex(&ck.model_hash),
                    cfg_file.display()
                ));
            }
        }
    }
    Ok((ck, cfg))
}

/// The first 16 hex digits of a hash, for messages.
pub fn hex(h: &[u8]) -> String {
    hmas_proto::hex(&h[..h.len().min(8)])
}

/// The design of the best individual of a state.
pub fn best_design(state: &RunState, ev: &Evaluator) -> Result<Design> {
    let w = state
        .best_weights()
        .ok_or_else(|| anyhow!("the run has no evaluated individual yet"))?;
    let o = state.best.as_ref().expect("best").1;
    Design::solve(ev, &w, &o).map_err(|e| anyhow!("the best weights no longer solve: {e}"))
}

/// best.json: the best individual's outcome and weights, and its gain K. When K cannot be
/// rebuilt the file is still written, with `k: null` and the reason, so a failure after the
/// search never loses the search's result.
fn best_json(state: &RunState, d: Result<Design>) -> serde_json::Value {
    let o = state.best.as_ref().expect("best").1;
    let w = state.best_weights().expect("best");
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
        "k": null,
        "states": hmas_model::model::STATE_NAMES.to_vec(),
        "controls": hmas_model::model::CONTROL_NAMES.to_vec(),
        "generation": state.generation,
        "evaluations": state.evaluations,
        "seed": state.settings.ga.seed,
    });
    match d {
        Ok(d) => v["k"] = report::mat_json(&d.k),
        Err(e) => v["k_error"] = json!(format!("{e:#}")),
    }
    v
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
pub fn persist(dir: &Path, ck: &Checkpoint, ev: &Evaluator) -> Result<()> {
    checkpoint::write(&dir.join(CHECKPOINT), ck).context("writing checkpoint")?;
    checkpoint::write_atomic(&dir.join(HISTORY), history_csv(&ck.state).as_bytes())
        .context("writing history")?;
    if ck.state.best.is_some() {
        let d = best_design(&ck.state, ev);
        let mut text = serde_json::to_string_pretty(&best_json(&ck.state, d))?;
        text.push('\n');
        checkpoint::write_atomic(&dir.join(BEST), text.as_bytes()).context("writing best.json")?;
    }
    Ok(())
}

/// Runs generations until the state is finished or `interrupt` is raised. The run directory's
/// files are written by a background thread (see [`Persister`]); every generation is on disk
/// when this returns.
pub fn drive(
    dir: &Path,
    ck: &mut Checkpoint,
    eval: &mut dyn BatchEvaluator<Evaluated>,
    ev: &Evaluator,
    interrupt: &Arc<AtomicBool>,
) -> Result<End> {
    let persister = Persister::default();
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
#[derive(Default)]
pub struct Persister {
    slot: Mutex<Slot>,
    wake: Condvar,
}

#[derive(Default)]
struct Slot {
    pending: Option<Box<Checkpoint>>,
    busy: bool,
    closed: bool,
    error: Option<String>,
}

impl Persister {
    /// Queues a state to be written; fails if an earlier write failed.
    pub fn submit(&self, ck: &Checkpoint) -> Result<()> {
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

fn generations(
    dir: &Path,
    ck: &mut Checkpoint,
    eval: &mut dyn BatchEvaluator<Evaluated>,
    interrupt: &Arc<AtomicBool>,
    persister: &Persister,
) -> Result<End> {
    let started = Instant::now();
    let base_elapsed = ck.state.elapsed_s;
    let total = ck.state.settings.ga.generations;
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
        pb.set_position(ck.state.history.len() as u64);
        Some(pb)
    } else {
        None
    };
    let evals_at_start = ck.state.evaluations;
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
            Err(hmas_ga::BatchError::Interrupted) => return Ok(End::Interrupted),
            Err(e) => {
                return Err(anyhow!(
                    "evaluation failed: {e}; the last checkpoint is intact: `hmas resume {}`",
                    dir.display()
                ))
            }
        }
        ck.state.elapsed_s = base_elapsed + started.elapsed().as_secs_f64();
        persister.submit(ck)?;
        let row = ck.state.history.last().expect("row");
        let rate = (ck.state.evaluations - evals_at_start) as f64
            / started.elapsed().as_secs_f64().max(1e-9);
        // The mean is over the feasible individuals; with none it does not exist.
        let mean = if row.mean_h.is_finite() {
            format!("{:.3}", row.mean_h)
        } else {
            "n/a".into()
        };
        let msg = format!(
            "best H {:.4}  mean H {mean}  feasible {:.0}%  {} evals  {:.0} evals/s",
            row.best_h,
            100.0 * row.feasible_fraction,
            row.evaluations,
            rate
        );
        match &bar {
            Some(pb) => {
                pb.set_position(ck.state.history.len() as u64);
                pb.set_message(msg);
            }
            None => {
                if row.generation.is_multiple_of(10) || ck.state.finished() {
                    eprintln!(
                        "gen {:>4}/{}  {msg}",
                        row.generation,
                        total.saturating_sub(1)
                    );
                }
            }
        }
    }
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
        let back = checkpoint::read(&dir.join(CHECKPOINT)).unwrap();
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
