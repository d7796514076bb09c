//! Fixed-order fused products: every entry of A·B is one chain of fused multiply-adds over k in
//! increasing order, starting from +0. `f64::mul_add` rounds once per step by definition, so the
//! result is the same bit for bit on every machine; the build with the `fma` target feature
//! (chosen at run time) only makes it fast. This is also exactly what faer's small-matrix
//! kernels compute on an FMA-capable x86-64 CPU, so these products reproduce the results that
//! were published when faer computed them — without faer's choice of kernel by CPU.

use faer::{Mat, MatRef};

/// C = A·B, A m×k, B k×n.
pub fn product(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    assert_eq!(a.ncols(), b.nrows(), "product: inner dimensions differ");
    let (m, k, n) = (a.nrows(), a.ncols(), b.ncols());
    let av = super::to_colmajor(a);
    let bv = super::to_colmajor(b);
    let mut c = vec![0.0f64; m * n];
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has FMA (checked just above).
            unsafe { product_fma(&mut c, &av, &bv, m, k, n) };
            return super::from_colmajor(&c, m, n);
        }
    }
    product_body(&mut c, &av, &bv, m, k, n);
    super::from_colmajor(&c, m, n)
}

/// C = Aᵀ·B without forming Aᵀ (A k×m).
pub fn product_tn(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    product(a.transpose(), b)
}

/// Column-major C += A·B; for each (i, j) the k terms are fused in increasing order.
#[inline(always)]
fn product_body(c: &mut [f64], a: &[f64], b: &[f64], m: usize, k: usize, n: usize) {
    for j in 0..n {
        let cj = &mut c[j * m..(j + 1) * m];
        for l in 0..k {
            let blj = b[l + j * k];
            let al = &a[l * m..(l + 1) * m];
            for i in 0..m {
                cj[i] = al[i].mul_add(blj, cj[i]);
            }
        }
    }
}

/// [`product_body`] compiled with hardware FMA.
///
/// # Safety
/// The CPU must support FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma")]
unsafe fn product_fma(c: &mut [f64], a: &[f64], b: &[f64], m: usize, k: usize, n: usize) {
    product_body(c, a, b, m, k, n)
}

/// Forces the portable build (libm's `fma`), to show that both builds agree.
#[cfg(test)]
fn product_portable(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> Mat<f64> {
    let (m, k, n) = (a.nrows(), a.ncols(), b.ncols());
    let mut c = vec![0.0f64; m * n];
    product_body(
        &mut c,
        &super::to_colmajor(a),
        &super::to_colmajor(b),
        m,
        k,
        n,
    );
    super::from_colmajor(&c, m, n)
}

/// Lower Cholesky factor L of a symmetric positive definite matrix (L Lᵀ = A; only the lower
/// triangle of `a` is read), left-looking: a_ij − Σ_k l_ik l_jk fused in increasing k, then
/// the column, diagonal included, times 1/√d_jj. `None` if a pivot is not positive and finite.
pub fn cholesky_lower(a: MatRef<'_, f64>) -> Option<Mat<f64>> {
    let n = a.nrows();
    assert_eq!(n, a.ncols(), "cholesky: the matrix must be square");
    let mut l = Mat::<f64>::zeros(n, n);
    for j in 0..n {
        for i in j..n {
            let mut s = a[(i, j)];
            for k in 0..j {
                s = (-l[(j, k)]).mul_add(l[(i, k)], s);
            }
            l[(i, j)] = s;
        }
        let d = l[(j, j)];
        if !(d > 0.0) || !d.is_finite() {
            return None;
        }
        let inv = d.sqrt().recip();
        for i in j..n {
            l[(i, j)] *= inv;
        }
    }
    Some(l)
}

/// Eigenvalues of a small symmetric matrix (lower triangle read) by the cyclic Jacobi method:
/// plain loops in a fixed order, so the same on every machine. For the 4×4 positive-definiteness
/// decision on R, not for large matrices.
pub fn symmetric_eigenvalues(a: MatRef<'_, f64>) -> Vec<f64> {
    let n = a.nrows();
    let mut m = Mat::from_fn(n, n, |i, j| if i >= j { a[(i, j)] } else { a[(j, i)] });
    for _sweep in 0..100 {
        let mut off = 0.0;
        for j in 0..n {
            for i in j + 1..n {
                off += m[(i, j)] * m[(i, j)];
            }
        }
        let diag: f64 = (0..n).map(|i| m[(i, i)] * m[(i, i)]).sum();
        if off <= f64::EPSILON * f64::EPSILON * diag || off == 0.0 {
            break;
        }
        for p in 0..n {
            for q in p + 1..n {
                let apq = m[(q, p)];
                if apq == 0.0 {
                    continue;
                }
                let theta = (m[(q, q)] - m[(p, p)]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let t = if theta == 0.0 { 1.0 } else { t };
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..n {
                    let (mkp, mkq) = (m[(k, p)], m[(k, q)]);
                    m[(k, p)] = c * mkp - s * mkq;
                    m[(k, q)] = s * mkp + c * mkq;
                }
                for k in 0..n {
                    let (mpk, mqk) = (m[(p, k)], m[(q, k)]);
                    m[(p, k)] = c * mpk - s * mqk;
                    m[(q, k)] = s * mpk + c * mqk;
                }
            }
        }
    }
    (0..n).map(|i| m[(i, i)]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::test_rng::lcg;
    use faer::Side;

    fn rand_mat(r: usize, c: usize, next: &mut impl FnMut() -> f64) -> Mat<f64> {
        Mat::from_fn(r, c, |_, _| next())
    }

    #[test]
    fn both_builds_and_faer_agree_bit_for_bit_on_fitness_shapes() {
        let mut seed = 42u64;
        let mut wild = move || {
            let u = lcg(&mut seed);
            u * 10f64.powi((((u + 0.5) * 1e6) as i32) % 7)
        };
        for (m, k, n) in [
            (22, 11, 22),
            (4, 11, 4),
            (22, 11, 4),
            (22, 4, 22),
            (11, 4, 22),
            (15, 22, 22),
            (22, 22, 8),
        ] {
            for _ in 0..10 {
                let a = rand_mat(m, k, &mut wild);
                let b = rand_mat(k, n, &mut wild);
                let fast = product(a.as_ref(), b.as_ref());
                let slow = product_portable(a.as_ref(), b.as_ref());
                let at = a.transpose().to_owned();
                let tn = product_tn(at.as_ref(), b.as_ref());
                for i in 0..m {
                    for j in 0..n {
                        assert_eq!(fast[(i, j)].to_bits(), slow[(i, j)].to_bits());
                        assert_eq!(fast[(i, j)].to_bits(), tn[(i, j)].to_bits());
                    }
                }
                // faer on an FMA machine computes the same chain (how the published numbers
                // were made); elsewhere only closeness is expected.
                let f = &a * &b;
                let fma = std::arch::is_x86_feature_detected!("fma");
                for i in 0..m {
                    for j in 0..n {
                        let (x, y) = (fast[(i, j)], f[(i, j)]);
                        if fma {
                            assert_eq!(x.to_bits(), y.to_bits(), "{m}×{k}×{n} ({i},{j})");
                        } else {
                            assert!((x - y).abs() <= 1e-12 * (x.abs() + y.abs() + 1e-300));
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn cholesky_and_eigenvalues_match_their_definitions() {
        let mut seed = 7u64;
        let mut next = move || lcg(&mut seed) + 0.5;
        for _ in 0..50 {
            let d = rand_mat(11, 4, &mut next);
            let mut r = d.transpose() * &d;
            for i in 0..4 {
                r[(i, i)] += 10f64.powf(6.0 * next());
            }
            let l = cholesky_lower(r.as_ref()).unwrap();
            let llt = &l * l.transpose();
            for i in 0..4 {
                for j in 0..4 {
                    assert!((llt[(i, j)] - r[(i, j)]).abs() <= 1e-12 * r[(i, i)].max(r[(j, j)]));
                }
                for j in i + 1..4 {
                    assert_eq!(l[(i, j)], 0.0);
                }
            }
            if std::arch::is_x86_feature_detected!("fma") {
                let f = r.llt(Side::Lower).unwrap().L().to_owned();
                for i in 0..4 {
                    for j in 0..=i {
                        assert_eq!(l[(i, j)].to_bits(), f[(i, j)].to_bits());
                    }
                }
            }
            let mut ev = symmetric_eigenvalues(r.as_ref());
            let mut fe = r.self_adjoint_eigenvalues(Side::Lower).unwrap();
            ev.sort_by(f64::total_cmp);
            fe.sort_by(f64::total_cmp);
            for (x, y) in ev.iter().zip(&fe) {
                assert!((x - y).abs() <= 1e-12 * fe[3], "{ev:?} vs {fe:?}");
            }
        }
        let not_pd = Mat::from_fn(2, 2, |i, j| if i == j { 1.0 } else { 2.0 });
        assert!(cholesky_lower(not_pd.as_ref()).is_none());
        let ev = symmetric_eigenvalues(not_pd.as_ref());
        assert!(
            ev.iter().any(|&e| (e + 1.0).abs() < 1e-14)
                && ev.iter().any(|&e| (e - 3.0).abs() < 1e-14)
        );
    }
}
