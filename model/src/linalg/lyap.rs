//! Bartels–Stewart solution of the continuous Lyapunov equation Aᵀ X + X A = F from the real
//! Schur form A = Z T Zᵀ (the Newton–Kleinman steps of the Riccati solver need one per step).
//! The quasi-triangular equation Tᵀ Y + Y T = Zᵀ F Z is solved block by block (LAPACK dtrsyl
//! is the model), each 1×1/2×2 block pair a Kronecker system of order ≤ 4.

use super::dense::{dot, mul, mul_nt, mul_tn, Cm};
use super::schur::RealSchur;
use super::{from_colmajor, to_colmajor, LinalgError};
use faer::{Mat, MatRef};

/// Diagonal block starts and sizes of a quasi-upper-triangular matrix (column-major n×n).
pub fn blocks(t: &[f64], n: usize) -> Vec<(usize, usize)> {
    let mut out = Vec::with_capacity(n);
    let mut i = 0;
    while i < n {
        if i + 1 < n && t[(i + 1) + i * n] != 0.0 {
            out.push((i, 2));
            i += 2;
        } else {
            out.push((i, 1));
            i += 1;
        }
    }
    out
}

/// Size of T that the small solves measure their pivots against.
fn pivot_scale(t: &[f64]) -> f64 {
    t.iter()
        .fold(0.0f64, |m, v| m.max(v.abs()))
        .max(f64::MIN_POSITIVE)
}

/// Solves Tᵀ Y + Y T = F for quasi-upper-triangular T (column-major), in place of F.
pub fn solve_quasi_triangular(t: &[f64], n: usize, f: &mut [f64]) -> Result<(), LinalgError> {
    let bl = blocks(t, n);
    let tt = |i: usize, j: usize| t[i + j * n];
    let scale = pivot_scale(t);
    for &(k0, p) in &bl {
        for &(l0, q) in &bl {
            // rhs = F_kl − Σ_{i<k0} T_{i,k}ᵀ Y_{i,l} − Σ_{j<l0} Y_{k,j} T_{j,l}
            let mut rhs = [0.0f64; 4];
            for a in 0..p {
                for b in 0..q {
                    let (r, c) = (k0 + a, l0 + b);
                    let mut s = f[r + c * n];
                    for i in 0..k0 {
                        s -= tt(i, r) * f[i + c * n];
                    }
                    for j in 0..l0 {
                        s -= f[r + j * n] * tt(j, c);
                    }
                    rhs[a + b * p] = s;
                }
            }
            // Kronecker system (I_q ⊗ T_kkᵀ + T_llᵀ ⊗ I_p) vec(Y) = vec(rhs), order p·q.
            let m = p * q;
            let mut mat = kron_block(&tt, k0, l0, p, q);
            let y = solve_small(&mut mat, &mut rhs, m, scale)?;
            for a in 0..p {
                for b in 0..q {
                    f[(k0 + a) + (l0 + b) * n] = y[a + b * p];
                }
            }
        }
    }
    Ok(())
}

/// [`solve_quasi_triangular`] for symmetric F (Y is then symmetric): only the blocks on and
/// above the diagonal are solved, each mirrored at once, so that both sums of the right-hand
/// side run over contiguous columns. About half the work; Y is exactly symmetric.
pub fn solve_quasi_triangular_sym(t: &[f64], n: usize, f: &mut [f64]) -> Result<(), LinalgError> {
    let bl = blocks(t, n);
    let tt = |i: usize, j: usize| t[i + j * n];
    let scale = pivot_scale(t);
    for (kb, &(k0, p)) in bl.iter().enumerate() {
        for &(l0, q) in &bl[kb..] {
            // rhs = F_kl − Σ_{i<k0} T_{i,k}ᵀ Y_{i,l} − Σ_{j<l0} Y_{k,j} T_{j,l}, with
            // Y_{k,j} = Y_{j,k}ᵀ read from column k (solved or mirrored already).
            let mut rhs = [0.0f64; 4];
            for a in 0..p {
                for b in 0..q {
                    let (r, c) = (k0 + a, l0 + b);
                    let s = f[r + c * n]
                        - dot(&t[r * n..r * n + k0], &f[c * n..c * n + k0])
                        - dot(&f[r * n..r * n + l0], &t[c * n..c * n + l0]);
                    rhs[a + b * p] = s;
                }
            }
            let m = p * q;
            let mut mat = kron_block(&tt, k0, l0, p, q);
            let y = solve_small(&mut mat, &mut rhs, m, scale)?;
            for a in 0..p {
                for b in 0..q {
                    let v = y[a + b * p];
                    f[(k0 + a) + (l0 + b) * n] = v;
                    f[(l0 + b) + (k0 + a) * n] = v;
                }
            }
        }
    }
    Ok(())
}

/// Gaussian elimination with complete pivoting on an m×m system (m ≤ 4).
fn solve_small(
    mat: &mut [[f64; 4]; 4],
    rhs: &mut [f64; 4],
    m: usize,
    scale: f64,
) -> Result<[f64; 4], LinalgError> {
    let mut perm = [0usize, 1, 2, 3];
    for k in 0..m {
        let (mut pi, mut pj, mut best) = (k, k, 0.0);
        for i in k..m {
            for j in k..m {
                if mat[i][j].abs() > best {
                    best = mat[i][j].abs();
                    pi = i;
                    pj = j;
                }
            }
        }
        // Only a pivot at the level of rounding of the largest entry squared counts as singular:
        // a slow closed-loop pole (λ_i + λ_j ≈ −1e-3) next to fast ones (|T| ≈ 1e13) is a
        // legitimate, well-posed case, and the caller checks the result (Newton's residual).
        if best <= f64::EPSILON * f64::EPSILON * scale || !best.is_finite() {
            return Err(LinalgError::SingularSylvester);
        }
        mat.swap(k, pi);
        rhs.swap(k, pi);
        for row in mat.iter_mut() {
            row.swap(k, pj);
        }
        perm.swap(k, pj);
        for i in k + 1..m {
            let l = mat[i][k] / mat[k][k];
            for j in k..m {
                mat[i][j] -= l * mat[k][j];
            }
            rhs[i] -= l * rhs[k];
        }
    }
    let mut z = [0.0f64; 4];
    for k in (0..m).rev() {
        let mut s = rhs[k];
        for j in k + 1..m {
            s -= mat[k][j] * z[j];
        }
        z[k] = s / mat[k][k];
    }
    let mut y = [0.0f64; 4];
    for k in 0..m {
        y[perm[k]] = z[k];
    }
    Ok(y)
}

/// Solves Aᵀ X + X A = F for symmetric F given the real Schur form of A, in place of the
/// column-major F (n×n): F ← Zᵀ F Z, the symmetric quasi-triangular solve, F ← Z Y Zᵀ (symmetrised).
pub fn lyapunov_in_place(schur: &RealSchur, f: &mut [f64]) -> Result<(), LinalgError> {
    let n = schur.n;
    let z = Cm {
        r: n,
        c: n,
        v: schur.z.clone(),
    };
    let fm = Cm {
        r: n,
        c: n,
        v: f.to_vec(),
    };
    let mut ft = mul_tn(&z, &mul(&fm, &z));
    ft.symmetrize();
    solve_quasi_triangular_sym(&schur.t, n, &mut ft.v)?;
    let mut y = mul_nt(&mul(&z, &ft), &z);
    y.symmetrize();
    f.copy_from_slice(&y.v);
    Ok(())
}

/// Solves Aᵀ X + X A = F given the real Schur form of A.
pub fn lyapunov(schur: &RealSchur, f: MatRef<'_, f64>) -> Result<Mat<f64>, LinalgError> {
    let n = schur.n;
    let z = from_colmajor(&schur.z, n, n);
    let ft = z.transpose() * f * &z;
    let mut fv = to_colmajor(ft.as_ref());
    solve_quasi_triangular(&schur.t, n, &mut fv)?;
    let y = from_colmajor(&fv, n, n);
    Ok(&z * y * z.transpose())
}

/// The p·q × p·q matrix (I_q ⊗ T_kkᵀ + T_llᵀ ⊗ I_p) of one block of a Bartels–Stewart sweep
/// (p, q ≤ 2), with `tt(i, j)` = T[i, j].
fn kron_block(
    tt: &impl Fn(usize, usize) -> f64,
    k0: usize,
    l0: usize,
    p: usize,
    q: usize,
) -> [[f64; 4]; 4] {
    let mut mat = [[0.0f64; 4]; 4];
    for b in 0..q {
        for a in 0..p {
            let row = a + b * p;
            for a2 in 0..p {
                mat[row][a2 + b * p] += tt(k0 + a2, k0 + a);
            }
            for b2 in 0..q {
                mat[row][a + b2 * p] += tt(l0 + b2, l0 + b);
            }
        }
    }
    mat
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::schur::real_schur;

    use crate::linalg::test_rng::lcg;

    #[test]
    fn lyapunov_residual_on_random_stable_matrices() {
        let mut s = 7u64;
        for n in [1usize, 2, 3, 5, 8, 22] {
            let a = Mat::from_fn(n, n, |i, j| {
                lcg(&mut s) + if i == j { -(n as f64) } else { 0.0 }
            });
            let q = Mat::from_fn(n, n, |_, _| lcg(&mut s));
            let q = &q * q.transpose();
            let sch = real_schur(&to_colmajor(a.as_ref()), n).unwrap();
            let x = lyapunov(&sch, q.as_ref()).unwrap();
            let r = a.transpose() * &x + &x * &a - &q;
            assert!(
                r.norm_l2() < 1e-12 * q.norm_l2().max(1.0),
                "n={n}: {}",
                r.norm_l2()
            );
            let asym = (&x - x.transpose()).norm_l2();
            assert!(asym < 1e-12 * x.norm_l2(), "n={n}");
        }
    }

    #[test]
    fn symmetric_solver_matches_the_general_one() {
        let mut s = 17u64;
        for n in [1usize, 2, 3, 6, 13, 22] {
            // Stable, with complex pairs (rotation blocks) and a wide spread of rates.
            let a = Mat::from_fn(n, n, |i, j| {
                lcg(&mut s)
                    + if i == j {
                        -(1.0 + i as f64).powi(3)
                    } else if j == i + 1 && i % 3 == 0 {
                        5.0 * (1.0 + i as f64)
                    } else if i == j + 1 && j % 3 == 0 {
                        -5.0 * (1.0 + j as f64)
                    } else {
                        0.0
                    }
            });
            let q = Mat::from_fn(n, n, |_, _| lcg(&mut s));
            let q = &q + q.transpose();
            let sch = real_schur(&to_colmajor(a.as_ref()), n).unwrap();
            let general = lyapunov(&sch, q.as_ref()).unwrap();
            let mut fv = to_colmajor(q.as_ref());
            lyapunov_in_place(&sch, &mut fv).unwrap();
            let sym = from_colmajor(&fv, n, n);
            let e = (&sym - &general).norm_l2();
            assert!(e < 1e-13 * general.norm_l2().max(1.0), "n={n}: {e:e}");
            assert_eq!(sym, sym.transpose(), "n={n}: exactly symmetric");
            let r = a.transpose() * &sym + &sym * &a - &q;
            assert!(r.norm_l2() < 1e-12 * q.norm_l2(), "n={n}: {}", r.norm_l2());
        }
    }

    #[test]
    fn singular_lyapunov_is_an_error() {
        // A has eigenvalues ±1: λ_i + λ_j = 0 makes the equation singular.
        let a = Mat::from_fn(2, 2, |i, j| {
            if i == j {
                if i == 0 {
                    1.0
                } else {
                    -1.0
                }
            } else {
                0.0
            }
        });
        let sch = real_schur(&to_colmajor(a.as_ref()), 2).unwrap();
        let q = Mat::<f64>::identity(2, 2);
        assert_eq!(
            lyapunov(&sch, q.as_ref()).unwrap_err(),
            LinalgError::SingularSylvester
        );
    }
}
