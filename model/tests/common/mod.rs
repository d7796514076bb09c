//! What the reference tests share: reading the committed fixtures.

#![allow(dead_code)]

use faer::Mat;
use serde_json::Value;

/// A fixture of `tests/fixtures/`.
pub fn fixture(name: &str) -> Value {
    let path = format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"));
    serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap()
}

/// A matrix stored as a list of rows.
pub fn mat(v: &Value) -> Mat<f64> {
    let rows = v.as_array().unwrap();
    let c = rows[0].as_array().unwrap().len();
    Mat::from_fn(rows.len(), c, |i, j| rows[i][j].as_f64().unwrap())
}

/// Relative Frobenius difference of `a` from `b`.
pub fn rel(a: &Mat<f64>, b: &Mat<f64>) -> f64 {
    (a - b).norm_l2() / b.norm_l2().max(f64::MIN_POSITIVE)
}

/// The preview's own part of signal `j` (an index below 11, a force from 11 on), sampled and
/// continuous: the loop is linear, so the ECU run with preview minus the one without, tick by
/// tick, against the same difference of the continuous trajectories. The two RMS and their
/// relative difference, over the first `ticks` samples.
pub fn preview_part(
    with_ecu: &hmas_model::ecu::EcuRun,
    free_ecu: &hmas_model::ecu::EcuRun,
    with: &hmas_model::timedomain::Trajectory,
    without: &hmas_model::timedomain::Trajectory,
    j: usize,
    ticks: usize,
) -> (f64, f64, f64) {
    let sampled = |r: &hmas_model::ecu::EcuRun, k: usize| {
        if j < 11 {
            r.out[k][j]
        } else {
            r.u[k][j - 11]
        }
    };
    let (mut a, mut b) = (0.0, 0.0);
    for k in 0..ticks {
        let x = sampled(with_ecu, k) - sampled(free_ecu, k);
        let y = with.y[k][j] - without.y[k][j];
        a += x * x;
        b += y * y;
    }
    let n = ticks.max(1) as f64;
    (
        (a / n).sqrt(),
        (b / n).sqrt(),
        (a.sqrt() / b.sqrt() - 1.0).abs(),
    )
}
