//! Tests of the Schur routines against their LAPACK definitions and invariants.
use super::*;

use crate::linalg::test_rng::lcg;

/// Random, graded, nearly defective, Hamiltonian-like and badly scaled test matrices.
fn test_matrices() -> Vec<(String, usize, Vec<f64>)> {
    let mut s = 11u64;
    let mut out = Vec::new();
    for n in [1usize, 2, 3, 4, 7, 12, 22, 31, 44] {
        let a: Vec<f64> = (0..n * n).map(|_| lcg(&mut s)).collect();
        out.push((format!("random {n}"), n, a));
        // Graded over 12 decades.
        let g: Vec<f64> = (0..n * n)
            .map(|k| lcg(&mut s) * 10f64.powf(12.0 * ((k % n) as f64 - (k / n) as f64) / n as f64))
            .collect();
        out.push((format!("graded {n}"), n, g));
        // A Jordan-like block plus a tiny perturbation (close eigenvalues).
        let j: Vec<f64> = (0..n * n)
            .map(|k| {
                let (r, c) = (k % n, k / n);
                (if c == r + 1 {
                    1.0
                } else if r == c {
                    -0.5
                } else {
                    0.0
                }) + 1e-10 * lcg(&mut s)
            })
            .collect();
        out.push((format!("jordan {n}"), n, j));
        for scale in [1e-160, 1e160] {
            let t: Vec<f64> = (0..n * n).map(|_| scale * lcg(&mut s)).collect();
            out.push((format!("scaled {scale:e} {n}"), n, t));
        }
    }
    // Hamiltonian [[A, -G], [-Q, -Aᵀ]] of order 44 with stiff A.
    let n = 22;
    let a: Vec<f64> = (0..n * n)
        .map(|k| lcg(&mut s) * if k % (n + 1) == 0 { 1e3 } else { 1.0 })
        .collect();
    let mut h = vec![0.0; 4 * n * n];
    for j in 0..n {
        for i in 0..n {
            h[i + j * 2 * n] = a[i + j * n];
            h[(i + n) + (j + n) * 2 * n] = -a[j + i * n];
            let gq = if i == j { 1.0 } else { 0.0 };
            h[i + (j + n) * 2 * n] = -gq;
            h[(i + n) + j * 2 * n] = -1e4 * gq;
        }
    }
    out.push(("hamiltonian 44".into(), 2 * n, h));
    out
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

#[test]
fn real_schur_is_an_orthogonal_similarity() {
    for (name, n, a) in test_matrices() {
        let s = real_schur(&a, n).unwrap_or_else(|e| panic!("{name}: {e}"));
        let (t, z) = (&s.t, &s.z);
        // Zᵀ Z = I.
        let mut worst: f64 = 0.0;
        for i in 0..n {
            for j in 0..n {
                let d: f64 = (0..n).map(|k| z[k + i * n] * z[k + j * n]).sum();
                worst = worst.max((d - if i == j { 1.0 } else { 0.0 }).abs());
            }
        }
        assert!(
            worst < 1e-13 * n.max(1) as f64,
            "{name}: orthogonality {worst:e}"
        );
        // Z T Zᵀ = A.
        let mut zt = vec![0.0; n * n];
        for j in 0..n {
            for k in 0..n {
                for i in 0..n {
                    zt[i + j * n] += z[i + k * n] * t[k + j * n];
                }
            }
        }
        let mut err: f64 = 0.0;
        for j in 0..n {
            for i in 0..n {
                let v: f64 = (0..n).map(|k| zt[i + k * n] * z[j + k * n]).sum();
                err = err.max((v - a[i + j * n]).abs());
            }
        }
        let scale = max_abs(&a).max(f64::MIN_POSITIVE);
        assert!(
            err <= 1e-13 * n as f64 * scale,
            "{name}: backward error {:e}",
            err / scale
        );
        // Quasi-triangular with standardised 2×2 blocks.
        for j in 0..n {
            for i in j + 2..n {
                assert_eq!(t[i + j * n], 0.0, "{name}: T({i},{j})");
            }
        }
        for k in 0..n.saturating_sub(1) {
            if t[k + 1 + k * n] != 0.0 {
                assert_eq!(t[k + k * n], t[k + 1 + (k + 1) * n], "{name}: block {k}");
                assert!(
                    t[k + (k + 1) * n] * t[k + 1 + k * n] < 0.0,
                    "{name}: block {k}"
                );
                if k + 2 < n {
                    assert_eq!(t[k + 2 + (k + 1) * n], 0.0, "{name}: adjacent blocks");
                }
            }
        }
    }
}

/// Greedy matching of two eigenvalue lists; the largest distance relative to `scale`.
fn eig_distance(a: &[(f64, f64)], b: &[(f64, f64)], scale: f64) -> f64 {
    assert_eq!(a.len(), b.len());
    let mut used = vec![false; b.len()];
    let mut worst: f64 = 0.0;
    for x in a {
        let (k, d) = b
            .iter()
            .enumerate()
            .filter(|(k, _)| !used[*k])
            .map(|(k, y)| (k, (x.0 - y.0).hypot(x.1 - y.1)))
            .fold(
                (usize::MAX, f64::INFINITY),
                |m, c| if c.1 < m.1 { c } else { m },
            );
        used[k] = true;
        worst = worst.max(d / scale);
    }
    worst
}

#[test]
fn eigenvalues_only_agree_with_the_schur_form() {
    for (name, n, a) in test_matrices() {
        let full = real_schur(&a, n).unwrap().eigenvalues();
        let only = eigenvalues_only(&a, n).unwrap_or_else(|e| panic!("{name}: {e}"));
        let scale = max_abs(&a).max(f64::MIN_POSITIVE) * n as f64;
        // Eigenvalues are only as well determined as their condition allows: the Jordan
        // block's cluster spreads like (1e-10)^(1/n); the others agree to rounding.
        let tol = if name.starts_with("jordan") {
            1e-1
        } else {
            1e-11
        };
        let d = eig_distance(&full, &only, scale);
        assert!(d < tol, "{name}: eigenvalues differ by {d:e}");
        // Conjugate pairs are adjacent, (re, +im) first.
        let mut k = 0;
        while k < n {
            if only[k].1 != 0.0 {
                assert!(
                    only[k].1 > 0.0 && only[k + 1] == (only[k].0, -only[k].1),
                    "{name}"
                );
                k += 2;
            } else {
                k += 1;
            }
        }
    }
}

#[test]
fn eigenvalues_only_rejects_bad_input() {
    assert_eq!(eigenvalues_only(&[], 0), Err(SchurError::Empty));
    assert_eq!(
        eigenvalues_only(&[1.0; 3], 2),
        Err(SchurError::DimensionMismatch {
            expected: 4,
            got: 3
        })
    );
    assert_eq!(
        eigenvalues_only(&[1.0, f64::NAN, 0.0, 1.0], 2),
        Err(SchurError::NotFinite)
    );
}

#[test]
fn safe_hypot_matches_hypot() {
    let mut s = 5u64;
    for _ in 0..10_000 {
        let e1 = (lcg(&mut s) * 1300.0) as i32;
        let e2 = (lcg(&mut s) * 1300.0) as i32;
        let a = lcg(&mut s) * 2f64.powi(e1);
        let b = lcg(&mut s) * 2f64.powi(e2);
        let (h, r) = (safe_hypot(a, b), a.hypot(b));
        assert!(
            (h - r).abs() <= 2.0 * f64::EPSILON * r,
            "{a:e} {b:e}: {h:e} vs {r:e}"
        );
    }
    assert_eq!(safe_hypot(0.0, 0.0), 0.0);
    assert_eq!(safe_hypot(3.0, 4.0), 5.0);
    assert!(safe_hypot(f64::NAN, 1.0).is_nan());
    assert_eq!(safe_hypot(f64::INFINITY, 1.0), f64::INFINITY);
}
