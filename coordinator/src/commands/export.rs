//! `hmas export`: the best design of a GA run, or design N of a Pareto run's front, in a
//! format other tools read.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Result};
use hmas_model::evaluator::Evaluator;

use super::emit;
use crate::checkpoint::Stored;
use crate::export::Format;
use crate::pareto::ParetoRun;

/// What `hmas export` writes besides the format: the LQR design, or (`controller`) the
/// controller from the sensors to the forces, discretised at `sample_rate` Hz when given.
pub struct What {
    pub controller: bool,
    pub sample_rate: Option<crate::export_controller::SampleRate>,
    /// Write a sampled controller whose loop is unstable.
    pub allow_unstable: bool,
}

pub fn run(
    run_dir: &Path,
    design: Option<usize>,
    format: Format,
    out: Option<PathBuf>,
    what: What,
) -> Result<()> {
    if what.sample_rate.is_some() && !what.controller {
        bail!("--sample-rate discretises the controller: use it with --controller");
    }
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
    if !what.controller {
        return emit(&d, format, out);
    }
    let mut cfg = if pareto {
        crate::run::load::<ParetoRun>(run_dir)?.1
    } else {
        crate::run::load::<crate::evaluated::RunState>(run_dir)?.1
    };
    // The filter of a design with tuned knobs is built from its values.
    for (k, v) in &d.filter {
        cfg.sensing.set(*k, *v);
    }
    let ev = Evaluator::from_config(&cfg).map_err(|e| anyhow!("{e}"))?;
    let x = crate::export_controller::ControllerExport::new(
        &ev,
        d,
        what.sample_rate,
        what.allow_unstable,
    )?;
    for w in &x.warnings {
        eprintln!("warning: {w}");
    }
    for l in &x.rate_search {
        eprintln!("sample-rate auto: {l}");
    }
    let bytes = crate::export_controller::render(&x, format)?;
    super::write_out(&bytes, format, out)
}
