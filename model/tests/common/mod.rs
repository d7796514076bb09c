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
