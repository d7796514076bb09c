//! `hmas simulate`: a design's sampled loop run as the car runs it (SPEC §17 timing), on a
//! random road that it writes as a record (or on a record given), so that an FMU or a C test
//! bench can be run on the same road and compared with hmas's own run.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use hmas_model::ecu::EcuRun;
use hmas_model::model::CONTROL_NAMES;
use hmas_model::road::{RandomRoad, RoadSpectrum};

use super::export::{controller_export, load, What};
use crate::export_controller::SampleRate;

/// The road of a run: generated, or read from a record.
pub struct Road {
    pub seconds: f64,
    pub seed: u64,
    pub file: Option<PathBuf>,
}

/// Ticks a run may have (10 million: about 80 minutes at 2 kHz).
const MAX_TICKS: usize = 10_000_000;

/// The header of a road record.
const ROAD_HEADER: &str = "t,road_q1,road_q2,road_q3,road_q4";

/// The header of a road record for a controller with road preview: the heights ahead of the
/// front axle that it reads at each tick follow the wheels' four.
const ROAD_AHEAD_HEADER: &str = "t,road_q1,road_q2,road_q3,road_q4,road_ahead_1,road_ahead_2";

pub fn run(
    run_dir: &Path,
    design: Option<crate::pareto::FrontPick>,
    rate: SampleRate,
    road: Road,
    allow_unstable: bool,
    out: &Path,
) -> Result<()> {
    let loaded = load(run_dir, design)?;
    let what = What {
        controller: true,
        plant: false,
        sample_rate: Some(rate),
        allow_unstable,
    };
    let x = controller_export(&loaded, &what)?;
    let ecu = x.ecu.as_ref().expect("a sample rate was given");
    let dt = ecu.dt;
    let vehicle = crate::ecu_fmu::vehicle_of(&loaded, dt)?;
    let mut road_from = road
        .file
        .as_ref()
        .map(|p| format!("the record {}", p.display()))
        .unwrap_or_default();
    // With preview the controller reads the road t_p ahead of the front axle at each tick.
    let previews = ecu.n_road() > 0;
    let ahead_s = ecu.preview.as_ref().map_or(0.0, |p| p.ahead);
    let (q, ahead) = match &road.file {
        Some(p) => read_road(p, dt, previews)?,
        None => {
            if !(road.seconds.is_finite() && road.seconds > 0.0) {
                bail!("--seconds {}: a positive duration in s", road.seconds);
            }
            let steps = (road.seconds / dt).round() as usize;
            if !(1..=MAX_TICKS).contains(&steps) {
                bail!(
                    "--seconds {} at {} Hz is {steps} ticks: between 1 and {MAX_TICKS}",
                    road.seconds,
                    1.0 / dt
                );
            }
            let cfg = &loaded.cfg;
            let conds = cfg.conditions();
            let c0 = conds[0];
            road_from = format!(
                "random, seed {}, at {} km/h with G_d(n0) {:.3e} m³ (condition 1 of {})",
                road.seed,
                c0.v_kmh,
                c0.g_d_n0,
                conds.len()
            );
            let spectrum = RoadSpectrum::from_config(&cfg.for_condition(&c0), c0.v_kmh / 3.6);
            let realisation = RandomRoad::generate(spectrum, dt, steps, road.seed);
            // The road ahead: the same realisation t_p further on (periodic over n_fft > 2 steps,
            // and the first steps samples are those of a record without preview).
            let more = if previews {
                ((ahead_s / dt).ceil() as usize + 1).min(realisation.n_fft - steps - 1)
            } else {
                0
            };
            let mut q = realisation.samples(steps + more).q;
            let ahead = if previews {
                hmas_model::ecu::road_ahead(&q, steps, ahead_s, dt)
                    .ok_or_else(|| anyhow!("the road record is too short for the look-ahead"))?
            } else {
                Vec::new()
            };
            q.truncate(steps);
            (q, ahead)
        }
    };
    let run = hmas_model::ecu::run_road(ecu, &vehicle, &x.inputs(), &q, &ahead)
        .map_err(|e| anyhow!("{e}"))?;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let road_path = out.join("road.csv");
    if road.file.is_none() {
        write(&road_path, &road_csv(&q, &ahead, dt))?;
    }
    let names: Vec<String> = CONTROL_NAMES
        .iter()
        .map(|s| s.to_string())
        .chain(vehicle.names.iter().cloned())
        .collect();
    write(&out.join("sampled.csv"), &run_csv(&run, &names))?;
    let units: Vec<&str> = ["N"; 4]
        .into_iter()
        .chain(vehicle.units.iter().copied())
        .collect();
    println!(
        "sampled loop at {} Hz, {} ticks ({} s), from rest, no sensor noise:",
        1.0 / dt,
        q.len(),
        q.len() as f64 * dt
    );
    // What the numbers are of: the road, the plant (the design plant, whatever the road's
    // condition), and how stable the loop is.
    println!("road: {road_from}");
    if let (Some(p), Some(r)) = (&ecu.preview, &x.preview) {
        if previews {
            println!(
                "road preview ({}): the controller reads road_ahead_1, road_ahead_2 (the road {} \
                 s ahead of the front axle) at each tick, the rear wheels' road from a ring of {} \
                 ticks (tau = {} s); the feedforward leaves the loop and its margins as they are",
                r.mode.name(),
                p.ahead,
                p.len(),
                p.tau
            );
        } else {
            println!(
                "road preview ({}): the controller takes the front road from its filter's \
                 estimate at each tick and the rear wheels' road from a ring of {} ticks of it \
                 (tau = {} s); the feedforward leaves the loop and its margins as they are",
                r.mode.name(),
                p.len(),
                p.tau
            );
        }
    }
    println!(
        "vehicle: the design plant ({} kg on board), {} states",
        loaded.cfg.fitness.design_payload, vehicle.n
    );
    if let Some((p, c)) = x.sampled.first() {
        println!(
            "loop on the design plant ({p} kg): spectral radius {:.6} ({}), multiloop disk \
             margin {}",
            c.loop_radius,
            if c.stable() { "stable" } else { "UNSTABLE" },
            crate::margins_report::alpha_text(c.margins.alpha())
        );
    }
    println!("{:<10} {:>14}  unit", "signal", "RMS");
    for ((n, u), r) in names.iter().zip(&units).zip(run.rms()) {
        println!("{n:<10} {r:>14.6e}  {u}");
    }
    Ok(())
}

fn write(p: &Path, text: &str) -> Result<()> {
    std::fs::write(p, text).with_context(|| format!("cannot write {}", p.display()))?;
    eprintln!("wrote {}", p.display());
    Ok(())
}

/// A road record: t and the four heights per tick, each value in its shortest exact form;
/// with preview (`ahead` not empty) the two heights ahead of the front axle too.
fn road_csv(q: &[[f64; 4]], ahead: &[[f64; 2]], dt: f64) -> String {
    let header = if ahead.is_empty() {
        ROAD_HEADER
    } else {
        ROAD_AHEAD_HEADER
    };
    let mut s = format!("{header}\n");
    for (k, r) in q.iter().enumerate() {
        let _ = write!(
            s,
            "{:e},{:e},{:e},{:e},{:e}",
            k as f64 * dt,
            r[0],
            r[1],
            r[2],
            r[3]
        );
        if let Some(a) = ahead.get(k) {
            let _ = write!(s, ",{:e},{:e}", a[0], a[1]);
        }
        s.push('\n');
    }
    s
}

fn run_csv(run: &EcuRun, names: &[String]) -> String {
    let mut s = format!("t,{}\n", names.join(","));
    for (k, (u, o)) in run.u.iter().zip(&run.out).enumerate() {
        let _ = write!(s, "{:e}", k as f64 * run.dt);
        for v in u.iter().chain(o) {
            let _ = write!(s, ",{v:e}");
        }
        s.push('\n');
    }
    s
}

/// A road record: the four heights under the wheels per tick, and the two ahead of the front
/// axle (empty without preview).
type Record = (Vec<[f64; 4]>, Vec<[f64; 2]>);

/// Reads a road record, checking its header, its values and its tick; with `previews` it must
/// carry the road heights ahead too (the columns `hmas simulate` writes for such a design).
fn read_road(p: &Path, dt: f64, previews: bool) -> Result<Record> {
    let text =
        std::fs::read_to_string(p).with_context(|| format!("cannot read {}", p.display()))?;
    let mut lines = text.lines();
    let header = if previews {
        ROAD_AHEAD_HEADER
    } else {
        ROAD_HEADER
    };
    let cols = header.split(',').count();
    if lines.next().map(str::trim) != Some(header) {
        bail!(
            "{}: not a road record {}(its first line must be `{header}`, as hmas simulate writes)",
            p.display(),
            if previews {
                "of a design with road preview "
            } else {
                ""
            }
        );
    }
    let mut q = Vec::new();
    let mut ahead = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let v: Vec<f64> = line
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| anyhow!("{} line {}: {e}", p.display(), i + 2))?;
        if v.len() != cols || !v.iter().all(|x| x.is_finite()) {
            bail!(
                "{} line {}: {} finite numbers (t and {} heights in m) expected",
                p.display(),
                i + 2,
                ["five", "seven"][usize::from(previews)],
                ["four", "six"][usize::from(previews)]
            );
        }
        let t = q.len() as f64 * dt;
        if (v[0] - t).abs() > 1e-9 * t.max(1.0) {
            bail!(
                "{} line {}: t = {} but the tick at {} Hz puts it at {t}: record the road at \
                 the controller's rate",
                p.display(),
                i + 2,
                v[0],
                1.0 / dt
            );
        }
        if v[1..].iter().any(|h| h.abs() > 1.0) {
            bail!(
                "{} line {}: a road height beyond 1 m (a unit slip? heights are in m)",
                p.display(),
                i + 2
            );
        }
        q.push([v[1], v[2], v[3], v[4]]);
        if previews {
            ahead.push([v[5], v[6]]);
        }
        if q.len() > MAX_TICKS {
            bail!("{}: more than {MAX_TICKS} ticks", p.display());
        }
    }
    if q.is_empty() {
        bail!("{}: no samples", p.display());
    }
    Ok((q, ahead))
}
