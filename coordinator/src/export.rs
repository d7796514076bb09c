//! Export of a designed controller: K (4×22, labelled), Q and R weights, X, the closed-loop
//! poles and optionally an RMS table, as JSON, CSV, NumPy `.npy` or a MATLAB/Octave `.m` file.

use crate::report::{mat_json, poles_json, weights_json};
use faer::Mat;
use hmas_model::config::N_OUT;
use hmas_model::control::Weights;
use hmas_model::model::{CONTROL_NAMES, OUTPUT_NAMES, STATE_NAMES};
use serde_json::{json, Value};

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    Json,
    Csv,
    Npy,
    M,
}

impl Format {
    pub fn extension(self) -> &'static str {
        match self {
            Format::Json => "json",
            Format::Csv => "csv",
            Format::Npy => "npy",
            Format::M => "m",
        }
    }
}

/// Everything exported about one LQR design.
#[derive(Debug, Clone)]
pub struct Design {
    pub weights: Weights,
    pub k: Mat<f64>,
    pub x: Mat<f64>,
    pub poles: Vec<(f64, f64)>,
    pub residual: f64,
    /// Optional RMS values and ratios of the 11 indices, and the force RMS.
    pub rms: Option<([f64; N_OUT], [f64; N_OUT], [f64; 4])>,
    /// Optional H of the design.
    pub h: Option<f64>,
}

impl Design {
    /// The design of `weights` with its evaluated outcome (`outcome` from the evaluator, or
    /// the one a run stored for them).
    pub fn solve(
        ev: &hmas_model::evaluator::Evaluator,
        weights: &Weights,
        outcome: &hmas_model::evaluator::Outcome,
    ) -> Result<Self, hmas_model::riccati::CareError> {
        let sol = ev.lqr(weights)?;
        Ok(Design {
            weights: *weights,
            k: sol.k.clone(),
            x: sol.x.clone(),
            poles: sol.closed_loop_poles.clone(),
            residual: sol.residual,
            rms: Some((outcome.rms, outcome.ratios, outcome.force_rms)),
            h: Some(outcome.h),
        })
    }
}

pub fn render(d: &Design, format: Format) -> Vec<u8> {
    match format {
        Format::Json => {
            let mut s = serde_json::to_string_pretty(&json_doc(d)).expect("json");
            s.push('\n');
            s.into_bytes()
        }
        Format::Csv => csv(&d.k).into_bytes(),
        Format::Npy => npy(&d.k),
        Format::M => matlab(d).into_bytes(),
    }
}

pub fn json_doc(d: &Design) -> Value {
    let mut v = json!({
        "weights": weights_json(&d.weights),
        "states": STATE_NAMES.to_vec(),
        "controls": CONTROL_NAMES.to_vec(),
        "k": mat_json(&d.k),
        "x": mat_json(&d.x),
        "closed_loop_poles": poles_json(&d.poles),
        "care_residual": d.residual,
        "control_law": "u = -K x",
    });
    if let Some((rms, ratios, force)) = &d.rms {
        v["indices"] = json!(OUTPUT_NAMES.to_vec());
        v["rms"] = json!(rms.to_vec());
        v["ratios"] = json!(ratios.to_vec());
        v["force_rms"] = json!(force.to_vec());
    }
    if let Some(h) = d.h {
        v["h"] = json!(h);
    }
    v
}

/// K with a header row of state names and a first column of control names.
pub fn csv(k: &Mat<f64>) -> String {
    let mut s = String::from("control");
    for n in STATE_NAMES {
        s.push(',');
        s.push_str(n);
    }
    s.push('\n');
    for i in 0..k.nrows() {
        s.push_str(CONTROL_NAMES[i]);
        for j in 0..k.ncols() {
            s.push_str(&format!(",{:.17e}", k[(i, j)]));
        }
        s.push('\n');
    }
    s
}

/// K as a NumPy .npy file (format 1.0, little-endian float64, C order).
pub fn npy(k: &Mat<f64>) -> Vec<u8> {
    let header = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, {}), }}",
        k.nrows(),
        k.ncols()
    );
    // magic (6) + version (2) + header length (2) + header, padded with spaces and a newline
    // to a multiple of 64 bytes.
    let unpadded = 10 + header.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    let mut h = header.into_bytes();
    h.extend(std::iter::repeat_n(b' ', pad));
    h.push(b'\n');
    let mut out = Vec::with_capacity(10 + h.len() + 8 * k.nrows() * k.ncols());
    out.extend_from_slice(b"\x93NUMPY");
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(&h);
    for i in 0..k.nrows() {
        for j in 0..k.ncols() {
            out.extend_from_slice(&k[(i, j)].to_le_bytes());
        }
    }
    out
}

fn m_matrix(name: &str, m: &Mat<f64>) -> String {
    let mut s = format!("{name} = [\n");
    for i in 0..m.nrows() {
        s.push_str("  ");
        for j in 0..m.ncols() {
            s.push_str(&format!("{:.17e} ", m[(i, j)]));
        }
        s.push_str(";\n");
    }
    s.push_str("];\n");
    s
}

/// A MATLAB/Octave script defining K, Q, R, X and the poles.
pub fn matlab(d: &Design) -> String {
    let mut s = String::from("% hmas LQR design: u = -K*x\n");
    s.push_str(&format!("% states:   {}\n", STATE_NAMES.join(" ")));
    s.push_str(&format!("% controls: {}\n", CONTROL_NAMES.join(" ")));
    s.push_str(&format!(
        "% outputs (Q order): {}\n",
        OUTPUT_NAMES.join(" ")
    ));
    s.push_str(&m_matrix("K", &d.k));
    let list = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:.17e}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    s.push_str(&format!("Q = diag([{}]);\n", list(&d.weights[..N_OUT])));
    s.push_str(&format!("R = diag([{}]);\n", list(&d.weights[N_OUT..])));
    s.push_str(&m_matrix("X", &d.x));
    s.push_str("poles = [\n");
    for (re, im) in &d.poles {
        s.push_str(&format!("  {re:.17e} + {im:.17e}i;\n"));
    }
    s.push_str("];\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn npy_header_is_aligned_and_data_little_endian() {
        let k = Mat::from_fn(4, 22, |i, j| (i * 22 + j) as f64);
        let b = npy(&k);
        assert_eq!(&b[..6], b"\x93NUMPY");
        let hl = u16::from_le_bytes([b[8], b[9]]) as usize;
        assert_eq!((10 + hl) % 64, 0);
        assert_eq!(b.len(), 10 + hl + 8 * 88);
        let last = f64::from_le_bytes(b[b.len() - 8..].try_into().unwrap());
        assert_eq!(last, 87.0);
    }

    #[test]
    fn csv_is_labelled() {
        let k = Mat::from_fn(4, 22, |_, _| 1.5);
        let c = csv(&k);
        let lines: Vec<&str> = c.lines().collect();
        assert_eq!(lines.len(), 5);
        assert!(lines[0].starts_with("control,z_s,phi,theta"));
        assert!(lines[1].starts_with("F_u1,1.5"));
        assert_eq!(lines[1].split(',').count(), 23);
    }
}
