//! `hmas export`: the best design of a GA run, or design N of a Pareto run's front, in a
//! format other tools read.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use hmas_model::evaluator::Evaluator;

use super::emit;
use crate::checkpoint::Stored;
use crate::export::Format;
use crate::pareto::ParetoRun;

/// What `hmas export` writes besides the format: the LQR design, or (`controller`) the
/// controller from the sensors to the forces, discretised at `sample_rate` Hz when given.
pub struct What {
    pub controller: bool,
    /// The vehicle (the design plant) as C or an FMU instead of the design.
    pub plant: bool,
    pub sample_rate: Option<crate::export_controller::SampleRate>,
    /// Write a sampled controller whose loop is unstable.
    pub allow_unstable: bool,
}

pub fn run(
    run_dir: &Path,
    design: Option<crate::pareto::FrontPick>,
    format: Format,
    out: Option<PathBuf>,
    what: What,
) -> Result<()> {
    let car_code = matches!(format, Format::C | Format::Fmu);
    if what.plant && what.controller {
        bail!("--plant writes the vehicle, --controller the controller: one at a time");
    }
    if what.sample_rate.is_some() && !what.controller && !what.plant {
        bail!("--sample-rate discretises the controller: use it with --controller");
    }
    if what.plant && !car_code {
        bail!(
            "--plant writes the vehicle as C or an FMU (--format c or fmu); its matrices are in \
             the design's own export (`hmas export {}` in json, npz or m)",
            run_dir.display()
        );
    }
    if what.controller && car_code && what.sample_rate.is_none() {
        bail!(
            "--format {} is the sampled controller an ECU runs: give --sample-rate HZ (or auto)",
            format.extension()
        );
    }
    let loaded = load(run_dir, design)?;
    if !what.controller && !what.plant {
        return emit(&loaded.design, format, out);
    }
    if what.plant {
        // The vehicle steps any step; the one of its DefaultExperiment (and precomputed) is
        // the controller's tick when given.
        use crate::export_controller::SampleRate;
        let dt = match what.sample_rate {
            Some(SampleRate::Hz(r)) => 1.0 / r,
            Some(SampleRate::Auto) => controller_export(&loaded, &what)?
                .ecu
                .map_or(1e-3, |e| e.dt),
            None => 1e-3,
        };
        return write_vehicle(&loaded, dt, format, out);
    }
    let x = controller_export(&loaded, &what)?;
    match format {
        Format::C => {
            let files = crate::ecu_c::controller(&x)?;
            write_c(&files, out)
        }
        Format::Fmu => {
            let files = crate::ecu_c::controller(&x)?;
            let bytes = crate::fmu::build(&files, &crate::ecu_fmu::controller_spec(&x)?)?;
            write_fmu(&bytes, out)
        }
        _ => {
            let bytes = crate::export_controller::render(&x, format)?;
            super::write_out(&bytes, format, out)
        }
    }
}

/// A run's design and the configuration it was found with (the filter of a design with tuned
/// knobs built from its values).
pub struct Loaded {
    pub design: crate::export::Design,
    pub cfg: hmas_model::config::Config,
}

/// Loads the best design of a GA run, or design N of a Pareto run.
pub fn load(run_dir: &Path, design: Option<crate::pareto::FrontPick>) -> Result<Loaded> {
    let kind = crate::checkpoint::kind(&crate::run::checkpoint_path(run_dir))
        .map_err(|e| anyhow!("{e}"))?;
    let pareto = kind == ParetoRun::KIND;
    let d = match (pareto, design) {
        (true, Some(n)) => crate::pareto::design(run_dir, n)?,
        (true, None) => bail!(
            "{} is a Pareto run: choose a design of its front with --design N (numbered from 0 \
             as in front.json; report.md lists the key ones)",
            run_dir.display()
        ),
        (false, Some(_)) => bail!(
            "{} is a GA run: it has one best design; --design N is for Pareto runs",
            run_dir.display()
        ),
        (false, None) => {
            let (ck, cfg) = crate::run::load::<crate::evaluated::RunState>(run_dir)?;
            let ev = Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
            crate::run::best_design(&ck.state, &ev)?
        }
    };
    let mut cfg = if pareto {
        crate::run::load::<ParetoRun>(run_dir)?.1
    } else {
        crate::run::load::<crate::evaluated::RunState>(run_dir)?.1
    };
    for (k, v) in &d.filter {
        cfg.sensing.set(*k, *v);
    }
    Ok(Loaded { design: d, cfg })
}

/// The controller of a loaded design, checked (and its warnings said).
pub fn controller_export(
    l: &Loaded,
    what: &What,
) -> Result<crate::export_controller::ControllerExport> {
    if !l.cfg.control.preview.is_none() && what.sample_rate.is_none() {
        bail!(
            "this design previews the road ([control] preview = \"{}\"): its controller runs the \
             preview's delay line at a sample rate, so give --sample-rate HZ (or auto). The \
             design's own export (`--format json`) holds K and the continuous preview kernel",
            l.cfg.control.preview.name()
        );
    }
    let ev = Evaluator::from_config(&l.cfg).map_err(|e| anyhow!("{e}"))?;
    let x = crate::export_controller::ControllerExport::new(
        &ev,
        hmas_proto::hex(&l.cfg.model_hash()[..8]),
        l.design.clone(),
        what.sample_rate,
        what.allow_unstable,
    )?;
    for w in &x.warnings {
        eprintln!("warning: {w}");
    }
    for l in &x.rate_search {
        eprintln!("sample-rate auto: {l}");
    }
    Ok(x)
}

fn write_vehicle(l: &Loaded, dt: f64, format: Format, out: Option<PathBuf>) -> Result<()> {
    let v = crate::ecu_fmu::vehicle_of(l, dt)?;
    let identity = crate::ecu_fmu::vehicle_identity(l, &v);
    let files = crate::ecu_c::vehicle(&v, &identity);
    match format {
        Format::C => write_c(&files, out),
        _ => {
            let bytes = crate::fmu::build(&files, &crate::ecu_fmu::vehicle_spec(l, &v, &identity))?;
            write_fmu(&bytes, out)
        }
    }
}

/// The two C files into the directory `out`.
fn write_c(files: &crate::ecu_c::CFiles, out: Option<PathBuf>) -> Result<()> {
    let Some(dir) = out else {
        bail!(
            "--format c writes {0}.h and {0}.c: give --out DIR (a directory)",
            files.stem
        );
    };
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    for (ext, text) in [("h", &files.header), ("c", &files.source)] {
        let p = dir.join(format!("{}.{ext}", files.stem));
        std::fs::write(&p, text).with_context(|| format!("cannot write {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

fn write_fmu(bytes: &[u8], out: Option<PathBuf>) -> Result<()> {
    let Some(p) = out else {
        bail!("--format fmu writes a file: give --out FILE.fmu");
    };
    crate::fmu::write(bytes, &p)
}
