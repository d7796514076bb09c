//! `hmas export DIR --controller`: the design as the controller a car runs, from the
//! measurements of `[sensing]` to the four commanded forces (SPEC §11): continuous, and for an
//! ECU sampling at `--sample-rate` discretised by zero-order hold; with K, L and the filter's
//! design data. Pure formatting of what the model computes.

use anyhow::{anyhow, bail, Result};
use hmas_model::evaluator::Evaluator;
use hmas_model::lqg::{Controller, Filter};
use hmas_model::model::{state_names_of, CONTROL_NAMES};
use serde_json::{json, Value};

use crate::export::{m_matrix, m_names, Design, Format};
use crate::report::mat_json;

/// The controller of a design: the filter of the run's sensing (designed as the run's
/// evaluator does) and the continuous and, with a sample rate, discrete systems.
pub struct ControllerExport {
    pub design: Design,
    pub filter: Filter,
    pub continuous: Controller,
    pub discrete: Option<Controller>,
    /// Whether the run tuned the weights with the filter in the loop.
    pub tuned_with: &'static str,
}

impl ControllerExport {
    pub fn new(ev: &Evaluator, design: Design, sample_rate: Option<f64>) -> Result<Self> {
        let tuned_with = ev.law.name();
        let lqg = ev
            .with_law(hmas_model::config::ControlLaw::Lqg)
            .map_err(|e| anyhow!("{e}"))?;
        let filter = (**lqg.filter.as_ref().expect("designed by with_law")).clone();
        let continuous = filter.controller(&design.k);
        let discrete = match sample_rate {
            None => None,
            Some(r) if r.is_finite() && r >= 0.1 => Some(
                filter
                    .controller_zoh(&design.k, 1.0 / r)
                    .map_err(|e| anyhow!("discretising at {r} Hz: {e}"))?,
            ),
            Some(r) => {
                bail!("--sample-rate {r}: must be a number of Hz >= 0.1 (an ECU's rate, e.g. 5000)")
            }
        };
        Ok(ControllerExport {
            design,
            filter,
            continuous,
            discrete,
            tuned_with,
        })
    }

    fn inputs(&self) -> Vec<String> {
        self.filter.sensors.iter().map(|s| s.name()).collect()
    }
    fn input_units(&self) -> Vec<&'static str> {
        self.filter.sensors.iter().map(|s| s.unit()).collect()
    }
    fn states(&self) -> Vec<String> {
        let n = self.filter.n_f() - 4;
        state_names_of(n)
            .iter()
            .map(|s| format!("{s}_hat"))
            .chain((1..=4).map(|i| format!("q{i}_hat")))
            .collect()
    }
}

fn system_json(c: &Controller) -> Value {
    json!({ "a": mat_json(&c.a), "b": mat_json(&c.b), "c": mat_json(&c.c), "d": mat_json(&c.d) })
}

pub fn json_doc(x: &ControllerExport) -> Value {
    let f = &x.filter;
    let mut v = json!({
        "kind": "hmas-controller",
        "law": "u = C x_hat + D y (D = 0), the LQR gain acting on a steady-state Kalman filter's estimate",
        "tuned_with": x.tuned_with,
        "inputs": x.inputs(),
        "input_units": x.input_units(),
        "outputs": CONTROL_NAMES,
        "output_units": ["N", "N", "N", "N"],
        "states": x.states(),
        "continuous": system_json(&x.continuous),
        "k": mat_json(&x.design.k),
        "l": mat_json(&f.l),
        "weights": crate::report::weights_json(&x.design.weights),
        "filter": {
            "a_f": mat_json(&f.a_f),
            "b_f": mat_json(&f.b_f),
            "c_m": mat_json(&f.c_m),
            "d_m": mat_json(&f.d_m),
            "p": mat_json(&f.p),
            "noise_intensity": f.v,
            "riccati_residual": f.residual,
            "riccati_route": f.route,
            "slowest_error_pole": f.slowest,
        },
    });
    if let Some(d) = &x.discrete {
        let mut s = system_json(d);
        s["dt"] = json!(d.dt);
        s["sample_rate_hz"] = json!(1.0 / d.dt);
        s["hold"] = json!("zero-order hold of the command and the measurements");
        v["discrete"] = s;
    }
    v
}

/// A MATLAB/Octave script: `ss(Ak, Bk, Ck, Dk)` is the controller from the measurements to the
/// forces; with a sample rate, `ss(Akd, Bkd, Ckd, Dkd, dt)` the ECU's.
pub fn matlab(x: &ControllerExport) -> String {
    let mut s = String::from(
        "% hmas output-feedback controller (LQG): from the measurements y to the forces u\n\
         %   dxh/dt = Ak xh + Bk y,  u = Ck xh + Dk y\n\
         % xh: the Kalman filter's estimate of the plant state and the four road heights.\n\
         % K: the LQR gain on the estimate; L: the filter gain.\n",
    );
    s.push_str(&format!("% weights tuned with: {}\n", x.tuned_with));
    s.push_str(&m_names("inputs", &x.inputs()));
    s.push_str(&m_names("outputs", &CONTROL_NAMES));
    s.push_str(&m_names("states", &x.states()));
    for (name, m) in [
        ("Ak", &x.continuous.a),
        ("Bk", &x.continuous.b),
        ("Ck", &x.continuous.c),
        ("Dk", &x.continuous.d),
        ("K", &x.design.k),
        ("L", &x.filter.l),
        ("Af", &x.filter.a_f),
        ("Bf", &x.filter.b_f),
        ("Cm", &x.filter.c_m),
        ("Dm", &x.filter.d_m),
        ("P", &x.filter.p),
    ] {
        s.push_str(&m_matrix(name, m));
    }
    if let Some(d) = &x.discrete {
        s.push_str(&format!(
            "% discrete (zero-order hold of u and y), sample time dt\ndt = {:.17e};\n",
            d.dt
        ));
        for (name, m) in [("Akd", &d.a), ("Bkd", &d.b), ("Ckd", &d.c), ("Dkd", &d.d)] {
            s.push_str(&m_matrix(name, m));
        }
    }
    s
}

pub fn render(x: &ControllerExport, format: Format) -> Result<Vec<u8>> {
    match format {
        Format::Json => {
            let mut s = serde_json::to_string_pretty(&json_doc(x)).expect("json");
            s.push('\n');
            Ok(s.into_bytes())
        }
        Format::M => Ok(matlab(x).into_bytes()),
        other => bail!("--controller writes json or m, not {}", other.extension()),
    }
}
