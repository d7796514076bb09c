//! Continuous algebraic Riccati equation with cross term (SPEC §4):
//!
//!   Aᵀ X + X A − (X B + N) R⁻¹ (Bᵀ X + Nᵀ) + Q = 0,   K = R⁻¹ (Bᵀ X + Nᵀ).
//!
//! Route (made robust for weights spanning 15 decades):
//! 1. Cholesky R = L Lᵀ removes R and the cross term: Â = A − B̂ N̂ᵀ, G = B̂ B̂ᵀ, Q̂ = Q − N̂ N̂ᵀ
//!    with B̂ = B L⁻ᵀ, N̂ = N L⁻ᵀ.
//! 2. Symplectic diagonal balancing (a state scaling x = D x̂ by powers of two) so that the
//!    Hamiltonian's rows and columns have comparable norms; without it this model's weight box
//!    fails almost everywhere.
//! 3. The structure-preserving doubling algorithm (SDA) on the n×n blocks: products and one
//!    Gauss–Jordan inverse per step, 10–20 steps, several times faster than a 2n×2n QR
//!    iteration. Accepted only if it converged with E_k → 0 and its residual is below 1e-10;
//!    otherwise (about 2 % of the weight box, and every case on the imaginary axis) Laub's
//!    Hamiltonian Schur method: real Schur form with the n stable eigenvalues reordered first;
//!    exactly n must be stable, and U₁₁ of the stable basis must be well conditioned;
//!    X = U₂₁ U₁₁⁻¹. The typed errors come from this route.
//! 4. Newton–Kleinman steps with the Benner–Byers exact line search polish X to rounding.
//! 5. The relative residual is measured in the original (A, B, Q, R, N); closed-loop stability,
//!    symmetry and finiteness are checked. Any failure is a typed error, never a panic.
//!
//! Results are bitwise reproducible across machines: the products and the inverse use wider
//! vectors where the CPU has them, but with the same roundings in the same order (see
//! `linalg::dense`).

use crate::linalg::dense::{axpy, dot, gauss_jordan_inverse, gemm_acc, mul, mul_nt, mul_tn, Cm};
use crate::linalg::schur::{eigenvalues_only, real_schur};
use crate::linalg::{all_finite, fro, lyap, symmetrize, LinalgError};
use faer::{Mat, MatRef, Side};

/// A stabilising solution and its checks.
#[derive(Debug, Clone)]
pub struct CareSolution {
    /// The stabilising solution X (n×n, symmetric).
    pub x: Mat<f64>,
    /// The optimal gain K (m×n), u = −K x.
    pub k: Mat<f64>,
    /// Eigenvalues (re, im) of A − B K.
    pub closed_loop_poles: Vec<(f64, f64)>,
    /// ‖Res(X)‖_F / (‖Q‖_F + 2‖AᵀX‖_F + ‖(XB+N) R⁻¹ (BᵀX+Nᵀ)‖_F) in the original data.
    pub residual: f64,
    /// What float64 rounding of X alone makes of that residual:
    /// eps ‖2|Aᵀ||X| + 2|X||B||K| + |N||K| + |Q|‖_F over the same denominator.
    pub residual_floor: f64,
    /// Newton–Kleinman steps taken after the doubling or Schur solve.
    pub newton_steps: usize,
    /// Which method gave the solution before the Newton–Kleinman steps.
    pub route: CareRoute,
    /// Doubling steps taken (also when the doubling result was then rejected).
    pub doubling_steps: usize,
}

/// The method behind a [`CareSolution`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CareRoute {
    /// Structure-preserving doubling (the fast route).
    Doubling,
    /// Hamiltonian real Schur form (the fallback, and the only route with
    /// `CareOptions::doubling = false`).
    Schur,
}

impl CareRoute {
    pub fn name(self) -> &'static str {
        match self {
            CareRoute::Doubling => "doubling",
            CareRoute::Schur => "schur",
        }
    }
}

/// Why no stabilising solution was returned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CareError {
    #[error("dimension mismatch: {0}")]
    Dimension(String),
    #[error("{0} has non-finite entries")]
    NotFinite(&'static str),
    #[error("{0} is not symmetric (relative asymmetry {1:.2e})")]
    NotSymmetric(&'static str, f64),
    #[error("R is singular (smallest eigenvalue of the Jacobi-scaled R is {0:.3e}): every control input needs a positive weight")]
    SingularR(f64),
    #[error("R is not positive definite (smallest eigenvalue of the Jacobi-scaled R is {0:.3e})")]
    RNotPositiveDefinite(f64),
    #[error("the Hamiltonian has eigenvalues on or near the imaginary axis ({stable} of {n} stable, min |Re λ| = {min_re:.3e}): a mode on the imaginary axis is uncontrollable or unobservable")]
    ImaginaryAxis {
        stable: usize,
        n: usize,
        min_re: f64,
    },
    #[error("(A, B) is not stabilisable: the stable invariant subspace has a singular first block (rcond {0:.3e}); an unstable mode is uncontrollable")]
    NotStabilizable(f64),
    #[error("the Schur decomposition failed: {0}")]
    Schur(#[from] LinalgError),
    #[error("the solution does not stabilise A − BK (max Re of the closed-loop poles {0:.3e})")]
    Unstable(f64),
    #[error("the solution is not accurate: relative residual {0:.3e} above the tolerance {1:.1e}")]
    Residual(f64, f64),
}

impl From<crate::linalg::schur::SchurError> for CareError {
    fn from(e: crate::linalg::schur::SchurError) -> Self {
        CareError::Schur(e.into())
    }
}

impl CareError {
    /// A short machine-readable reason.
    pub fn code(&self) -> &'static str {
        match self {
            CareError::Dimension(_) => "dimension",
            CareError::NotFinite(_) => "not_finite",
            CareError::NotSymmetric(..) => "not_symmetric",
            CareError::SingularR(_) => "singular_r",
            CareError::RNotPositiveDefinite(_) => "r_not_positive_definite",
            CareError::ImaginaryAxis { .. } => "imaginary_axis",
            CareError::NotStabilizable(_) => "not_stabilizable",
            CareError::Schur(_) => "schur_failed",
            CareError::Unstable(_) => "unstable",
            CareError::Residual(..) => "residual",
        }
    }
}

/// Solver settings.
#[derive(Debug, Clone, Copy)]
pub struct CareOptions {
    /// Accept a solution whose relative residual is at most this.
    pub tolerance: f64,
    /// At most this many Newton–Kleinman steps.
    pub max_newton: usize,
    /// Refine only a solution whose residual is above this multiple of its rounding floor.
    /// Measured on 400 weight sets drawn from the box [1, 1e15]: below 100× the floor a Newton
    /// step changed K by at most 1e-9 (relative) and H by less than the stationary quadrature's
    /// own error; above it, steps matter (up to 3e-5 in K). 0 refines every solution.
    pub refine_above_floor: f64,
    /// Symplectic diagonal balancing of the Hamiltonian.
    pub balance: bool,
    /// Compute the closed-loop poles and reject a non-stabilising K. Only a caller that checks
    /// the stability of A − BK itself (the stationary evaluator, from its Schur form) turns
    /// this off; `closed_loop_poles` is then empty.
    pub check_poles: bool,
    /// Try the doubling algorithm first (false: the Hamiltonian Schur route only).
    pub doubling: bool,
}

impl Default for CareOptions {
    fn default() -> Self {
        CareOptions {
            tolerance: 1e-9,
            max_newton: 3,
            refine_above_floor: 100.0,
            balance: true,
            check_poles: true,
            doubling: true,
        }
    }
}

/// Solves the CARE with the default options.
pub fn care(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    n: Option<MatRef<'_, f64>>,
) -> Result<CareSolution, CareError> {
    care_with(a, b, q, r, n, CareOptions::default())
}

/// Solves the CARE.
pub fn care_with(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    n_cross: Option<MatRef<'_, f64>>,
    opt: CareOptions,
) -> Result<CareSolution, CareError> {
    let n = a.nrows();
    let m = b.ncols();
    check_dims(a, b, q, r, n_cross)?;
    for (name, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        if !all_finite(mat) {
            return Err(CareError::NotFinite(name));
        }
    }
    if let Some(nc) = n_cross {
        if !all_finite(nc) {
            return Err(CareError::NotFinite("N"));
        }
    }
    let q = symmetric_copy("Q", q)?;
    let r = symmetric_copy("R", r)?;
    check_r(&r)?;
    // Everything below works on small column-major matrices with plain loops: at this size
    // (n = 22, m = 4) the generic faer calls cost more in allocation and dispatch than in flops.
    let a = Cm::from_ref(a);
    let b = Cm::from_ref(b);
    let nc = n_cross.map_or_else(|| Cm::zeros(n, m), Cm::from_ref);
    let q = Cm::from_ref(q.as_ref());

    // 1. Cholesky of R and elimination of R and N.
    let l = Cm::from_ref(
        r.llt(Side::Lower)
            .map_err(|_| CareError::RNotPositiveDefinite(0.0))?
            .L(),
    );
    // B̂ = B L⁻ᵀ  ⇔  L B̂ᵀ = Bᵀ.
    let bh = solve_lower(&l, &b.t()).t();
    let nh = solve_lower(&l, &nc.t()).t();
    let ah = a.sub(&mul_nt(&bh, &nh));
    let g = mul_nt(&bh, &bh);
    let mut qh = q.sub(&mul_nt(&nh, &nh));
    qh.symmetrize();

    // 2. Balancing: x = D x̂; Â ← D⁻¹ Â D, G ← D⁻¹ G D⁻¹, Q̂ ← D Q̂ D.
    let d = if opt.balance {
        symplectic_balance(&ah, &g, &qh)
    } else {
        vec![1.0; n]
    };
    let as_ = Cm::from_fn(n, n, |i, j| ah[(i, j)] * d[j] / d[i]);
    let gs = Cm::from_fn(n, n, |i, j| g[(i, j)] / (d[i] * d[j]));
    let qs = Cm::from_fn(n, n, |i, j| qh[(i, j)] * d[i] * d[j]);

    // 3. Doubling (or, when it does not converge cleanly or its residual is poor, the
    //    Hamiltonian Schur route), back in the original coordinates: X = D⁻¹ X̂ D⁻¹.
    let gain = |x: &Cm| {
        // K = R⁻¹ (Bᵀ X + Nᵀ) = L⁻ᵀ L⁻¹ (Bᵀ X + Nᵀ).
        let rhs = mul_tn(&b, x).add(&nc.t());
        solve_upper_t(&l, &solve_lower(&l, &rhs))
    };
    let unbalance = |xs: &Cm| {
        let mut x = Cm::from_fn(n, n, |i, j| xs[(i, j)] / (d[i] * d[j]));
        x.symmetrize();
        x
    };
    let mut doubling_steps = 0;
    let doubled = if opt.doubling {
        doubling_solution(&as_, &gs, &qs, &mut doubling_steps)
    } else {
        None
    };
    let mut accepted = None;
    if let Some(xs) = doubled {
        let x = unbalance(&xs);
        let k = gain(&x);
        let res = Residual::new(&a, &b, &q, &nc, &x, &k);
        if res.relative() <= DOUBLING_ACCEPT {
            accepted = Some((x, k, res));
        }
    }
    let route = if accepted.is_some() {
        CareRoute::Doubling
    } else {
        CareRoute::Schur
    };
    let (mut x, mut k, mut res) = match accepted {
        Some(t) => t,
        None => {
            let x = unbalance(&hamiltonian_solution(&as_, &gs, &qs)?);
            let k = gain(&x);
            let res = Residual::new(&a, &b, &q, &nc, &x, &k);
            (x, k, res)
        }
    };
    let mut rel = res.relative();
    let mut floor = rounding_floor(&a, &b, &q, &nc, &x, &k, res.den);

    // 4. Newton–Kleinman with line search. The residual is formed from the original data (no
    //    cancellation in Q − N R⁻¹ Nᵀ), the Lyapunov equation is solved in the balanced
    //    coordinates, where it is well scaled: D Res D is the balanced residual.
    let mut steps = 0;
    for it in 0..opt.max_newton {
        // A first step unless the residual is already near its floor; more only while it is
        // above 1e-13 (a Newton step from there changes K by less than 1e-10, and each one
        // costs a Schur form and a Lyapunov solve).
        if !(rel > 1e-15) || !(rel > opt.refine_above_floor * floor) || (it > 0 && rel < 1e-13) {
            break;
        }
        let acl = a.sub(&mul(&b, &k));
        let acl_s = Cm::from_fn(n, n, |i, j| acl[(i, j)] * d[j] / d[i]);
        let sch = real_schur(&acl_s.v, n)?;
        if sch.eigenvalues().iter().any(|e| e.0 >= 0.0) {
            break; // Newton–Kleinman needs a stabilising iterate
        }
        let mut delta = Cm::from_fn(n, n, |i, j| -res.res[(i, j)] * d[i] * d[j]);
        if lyap::lyapunov_in_place(&sch, &mut delta.v).is_err() {
            break;
        }
        for j in 0..n {
            for i in 0..n {
                delta[(i, j)] /= d[i] * d[j];
            }
        }
        let bd = mul_tn(&bh, &delta); // B̂ᵀ Δ, so Δ G Δ = (B̂ᵀΔ)ᵀ (B̂ᵀΔ)
        let v = mul_tn(&bd, &bd);
        let t = line_search(&res.res, &v);
        let mut x_new = Cm::from_fn(n, n, |i, j| x[(i, j)] + delta[(i, j)] * t);
        x_new.symmetrize();
        let k_new = gain(&x_new);
        let res_new = Residual::new(&a, &b, &q, &nc, &x_new, &k_new);
        let rel_new = res_new.relative();
        if !(rel_new < rel) {
            break;
        }
        steps += 1;
        x = x_new;
        k = k_new;
        res = res_new;
        rel = rel_new;
    }
    if !x.all_finite() {
        return Err(CareError::NotFinite("X"));
    }
    if !k.all_finite() {
        return Err(CareError::NotFinite("K"));
    }
    // 5. Checks in the original data.
    let mut poles = Vec::new();
    if opt.check_poles {
        let acl = a.sub(&mul(&b, &k));
        poles = eigenvalues_only(&acl.v, n)?;
        let max_re = poles.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        if max_re >= 0.0 {
            return Err(CareError::Unstable(max_re));
        }
    }
    let residual = rel;
    if steps > 0 {
        floor = rounding_floor(&a, &b, &q, &nc, &x, &k, res.den);
    }
    // The residual cannot be evaluated below its rounding floor in float64: a solution at
    // that floor is as accurate as the data allow.
    let tol = opt.tolerance.max(100.0 * floor);
    if !(residual <= tol) {
        return Err(CareError::Residual(residual, tol));
    }
    Ok(CareSolution {
        x: x.to_mat(),
        k: k.to_mat(),
        closed_loop_poles: poles,
        residual,
        residual_floor: floor,
        newton_steps: steps,
        route,
        doubling_steps,
    })
}

fn check_dims(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    nc: Option<MatRef<'_, f64>>,
) -> Result<(), CareError> {
    let n = a.nrows();
    let m = b.ncols();
    let err = |s: String| Err(CareError::Dimension(s));
    if a.ncols() != n || n == 0 {
        return err(format!(
            "A must be square and non-empty, got {}×{}",
            a.nrows(),
            a.ncols()
        ));
    }
    if b.nrows() != n || m == 0 {
        return err(format!(
            "B must be {n}×m with m ≥ 1, got {}×{}",
            b.nrows(),
            b.ncols()
        ));
    }
    if q.nrows() != n || q.ncols() != n {
        return err(format!(
            "Q must be {n}×{n}, got {}×{}",
            q.nrows(),
            q.ncols()
        ));
    }
    if r.nrows() != m || r.ncols() != m {
        return err(format!(
            "R must be {m}×{m}, got {}×{}",
            r.nrows(),
            r.ncols()
        ));
    }
    if let Some(nc) = nc {
        if nc.nrows() != n || nc.ncols() != m {
            return err(format!(
                "N must be {n}×{m}, got {}×{}",
                nc.nrows(),
                nc.ncols()
            ));
        }
    }
    Ok(())
}

fn symmetric_copy(name: &'static str, m: MatRef<'_, f64>) -> Result<Mat<f64>, CareError> {
    let mut s = m.to_owned();
    let asym = fro((m - m.transpose()).as_ref());
    let scale = fro(m).max(f64::MIN_POSITIVE);
    if asym > 1e-10 * scale {
        return Err(CareError::NotSymmetric(name, asym / scale));
    }
    symmetrize(&mut s);
    Ok(s)
}

/// R must be symmetric positive definite; judged after Jacobi scaling so that weights spanning
/// many decades on the diagonal are not mistaken for singularity.
fn check_r(r: &Mat<f64>) -> Result<(), CareError> {
    let m = r.nrows();
    for i in 0..m {
        if r[(i, i)] == 0.0 {
            return Err(CareError::SingularR(0.0));
        }
        if r[(i, i)] < 0.0 {
            return Err(CareError::RNotPositiveDefinite(r[(i, i)]));
        }
    }
    let s: Vec<f64> = (0..m).map(|i| r[(i, i)].sqrt()).collect();
    let rs = Mat::from_fn(m, m, |i, j| r[(i, j)] / (s[i] * s[j]));
    let ev = rs
        .self_adjoint_eigenvalues(Side::Lower)
        .map_err(|_| CareError::RNotPositiveDefinite(f64::NAN))?;
    let min = ev.iter().copied().fold(f64::INFINITY, f64::min);
    if min.abs() <= 1e2 * m as f64 * f64::EPSILON {
        return Err(CareError::SingularR(min));
    }
    if min < 0.0 {
        return Err(CareError::RNotPositiveDefinite(min));
    }
    Ok(())
}

/// Solves L Y = B for lower-triangular L.
fn solve_lower(l: &Cm, b: &Cm) -> Cm {
    let (m, c) = (l.r, b.c);
    let mut y = b.clone();
    for col in 0..c {
        for i in 0..m {
            let mut s = y[(i, col)];
            for k in 0..i {
                s -= l[(i, k)] * y[(k, col)];
            }
            y[(i, col)] = s / l[(i, i)];
        }
    }
    y
}

/// Solves Lᵀ Y = B for lower-triangular L.
fn solve_upper_t(l: &Cm, b: &Cm) -> Cm {
    let (m, c) = (l.r, b.c);
    let mut y = b.clone();
    for col in 0..c {
        for i in (0..m).rev() {
            let mut s = y[(i, col)];
            for k in i + 1..m {
                s -= l[(k, i)] * y[(k, col)];
            }
            y[(i, col)] = s / l[(i, i)];
        }
    }
    y
}

/// Symplectic diagonal balancing (powers of two) of H = [[Â, −G], [−Q̂, −Âᵀ]]: scaling d_i
/// by f multiplies Â's column i and Q̂'s row/column i by f and divides Â's row i and G's
/// row/column i by f; iterate until the two sides balance (Parlett–Reinsch, Benner 2001).
fn symplectic_balance(a: &Cm, g: &Cm, q: &Cm) -> Vec<f64> {
    let n = a.r;
    let mut d = vec![1.0f64; n];
    for _sweep in 0..60 {
        let mut changed = false;
        for i in 0..n {
            let mut c = 0.0; // scales with f
            let mut r = 0.0; // scales with 1/f
            let di = d[i];
            for j in 0..n {
                let dj = d[j];
                if j != i {
                    c += (a[(j, i)] * di / dj).abs();
                    r += (a[(i, j)] * dj / di).abs();
                }
                c += (q[(j, i)] * di * dj).abs();
                r += (g[(i, j)] / (di * dj)).abs();
            }
            if c == 0.0 || r == 0.0 || !c.is_finite() || !r.is_finite() {
                continue;
            }
            let f = (r / c).sqrt();
            let e = f.log2().round();
            if e == 0.0 {
                continue;
            }
            let f = 2f64.powf(e);
            if c * f + r / f < 0.95 * (c + r) {
                d[i] *= f;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    d
}

/// X = U₂₁ U₁₁⁻¹ from the ordered real Schur form of the Hamiltonian.
fn hamiltonian_solution(a: &Cm, g: &Cm, q: &Cm) -> Result<Cm, CareError> {
    let n = a.r;
    let nn = 2 * n;
    let h = Cm::from_fn(nn, nn, |i, j| match (i < n, j < n) {
        (true, true) => a[(i, j)],
        (true, false) => -g[(i, j - n)],
        (false, true) => -q[(i - n, j)],
        (false, false) => -a[(j - n, i - n)],
    });
    let mut sch = real_schur(&h.v, nn)?;
    let ev = sch.eigenvalues();
    let hnorm = h.fro();
    let min_re = ev.iter().map(|e| e.0.abs()).fold(f64::INFINITY, f64::min);
    let stable = ev.iter().filter(|e| e.0 < 0.0).count();
    if stable != n || min_re <= 1e2 * nn as f64 * f64::EPSILON * hnorm {
        return Err(CareError::ImaginaryAxis {
            stable,
            n: nn,
            min_re,
        });
    }
    let lead = sch.reorder(|re, _| re < 0.0)?;
    if lead != n {
        return Err(CareError::ImaginaryAxis {
            stable: lead,
            n: nn,
            min_re,
        });
    }
    let z = &sch.z;
    let u11 = Cm::from_fn(n, n, |i, j| z[i + j * nn]);
    let u21 = Cm::from_fn(n, n, |i, j| z[(i + n) + j * nn]);
    let lu = Lu::new(&u11);
    let inv = lu.inverse();
    let rcond = 1.0 / (u11.norm1() * inv.norm1());
    if !(rcond > 1e3 * f64::EPSILON) || !inv.all_finite() {
        let rcond = if rcond.is_finite() { rcond } else { 0.0 };
        return Err(CareError::NotStabilizable(rcond));
    }
    // X U₁₁ = U₂₁  ⇔  U₁₁ᵀ Xᵀ = U₂₁ᵀ.
    let mut x = lu.solve_transpose(&u21.t()).t();
    x.symmetrize();
    if !x.all_finite() {
        return Err(CareError::NotFinite("X"));
    }
    Ok(x)
}

/// The doubling iteration stops when an update changes H by less than this (relative,
/// Frobenius): the convergence is quadratic, so the next change would be ~1e-18 ...
const DOUBLING_TOL: f64 = 1e-9;
/// ... and only once ‖E_k‖_F is below this: E_k → 0 is what makes the limit the stabilising
/// solution (near the imaginary axis H may stall while E does not vanish). With 1e-6 instead
/// of 1e-4 every draw of the measurement below took half a step more for the same K.
const DOUBLING_E: f64 = 1e-4;
/// A doubling solution whose relative residual in the original data is above this goes to the
/// Schur route instead (accurate ones are ~1e-15; Newton–Kleinman polishes in between).
const DOUBLING_ACCEPT: f64 = 1e-10;
/// The Cayley shift γ = DOUBLING_GAMMA ‖Â‖_F / √n (balanced coordinates). Measured on 300 draws
/// from the weight box (`cargo run --release -p hmas-worker --example care_routes 300`, with
/// ‖E‖ < 1e-6 then), factor: mean doubling steps / draws sent to the Schur route /
/// Newton–Kleinman steps in all / worst K difference to the Schur route: 0.03: 17.4 / 30 / 187 /
/// 2e-10; 0.1: 16.4 / 6 / 131 / 1e-9; 0.3: 16.1 / 5 / 50 / 1e-9; 1: 16.9 / 3 / 25 / 5e-9 (the
/// Schur route alone: 137 Newton steps). The Bryson design takes 11 steps at 0.1 and 0.3, 12 at
/// 1 (10 with ‖E‖ < 1e-4).
const DOUBLING_GAMMA: f64 = 0.3;
/// At most this many doubling steps (the weight box needs 10–20).
const DOUBLING_MAX: usize = 40;

/// The stabilising solution of Âᵀ X + X Â − X G X + Q̂ = 0 by the structure-preserving doubling
/// algorithm (SDA; Chu, Fan, Lin 2005), in the balanced coordinates, or `None` when it does not
/// converge cleanly (the caller then uses the Hamiltonian Schur route).
///
/// Why: the Schur route spends most of its time in the 44×44 QR iteration, whose bulge-chasing
/// updates of three rows at a time run far below the machine's arithmetic rate; doubling works
/// on 22×22 blocks only, in products and one inverse per step, at a few times that rate. The
/// Cayley transform of shift γ turns the Hamiltonian into a symplectic pencil in standard form
/// ([[E₀, 0], [−H₀, I]], [[I, G₀], [0, E₀ᵀ]]); each step squares it (its eigenvalues, the images
/// (λ+γ)/(λ−γ) of the stable ones inside the unit disc, are squared), and
///   E₀ = I + 2γ W⁻ᵀ, G₀ = 2γ A_γ⁻¹ G W⁻¹, H₀ = 2γ W⁻¹ Q̂ A_γ⁻¹,
///   with A_γ = Â − γI, W = A_γᵀ + Q̂ A_γ⁻¹ G;
///   M = I + G_k H_k,  E_{k+1} = E_k M⁻¹ E_k,  G_{k+1} = G_k + E_k M⁻¹ G_k E_kᵀ,
///   H_{k+1} = H_k + E_kᵀ H_k M⁻¹ E_k  → X
/// (H_k here is the doubling iterate, not the Hamiltonian), quadratically, with E_k → 0, for any
/// γ > 0 when the Hamiltonian has no imaginary-axis eigenvalues. For Q̂ ⪰ 0, G_k and H_k stay
/// positive semidefinite and M is never singular; otherwise a singular M is refused and the Schur
/// route takes over. On the imaginary axis (an uncontrollable or unobservable mode) E_k does not
/// vanish: no convergence within [`DOUBLING_MAX`] steps, and the Schur route reports the reason.
/// Close to the axis the two routes can differ: doubling converges while
/// |Re λ| ≳ 1e-11 γ and then returns the stabilising solution, with its small margin, where the
/// Schur route's margin test (min |Re λ| > 200 n ε ‖Hamiltonian‖) would refuse.
fn doubling_solution(a: &Cm, g: &Cm, q: &Cm, steps: &mut usize) -> Option<Cm> {
    let n = a.r;
    let gamma = DOUBLING_GAMMA * a.fro() / (n as f64).sqrt();
    if !(gamma > 0.0 && gamma.is_finite()) {
        return None;
    }
    let eye = Cm::from_fn(n, n, |i, j| if i == j { 1.0 } else { 0.0 });
    let ag = Cm::from_fn(n, n, |i, j| a[(i, j)] - if i == j { gamma } else { 0.0 });
    let ainv = inverse(&ag)?;
    let z1 = mul(&ainv, g); // A_γ⁻¹ G
    let mut w = ag.t();
    gemm_acc(&mut w.v, &q.v, n, n, &z1.v, n);
    let winv = inverse(&w)?;
    let two_g = 2.0 * gamma;
    let e = Cm::from_fn(n, n, |i, j| eye[(i, j)] + two_g * winv[(j, i)]);
    let mut gk = mul(&z1, &winv);
    let mut hk = mul(&mul(&winv, q), &ainv);
    gk.v.iter_mut().for_each(|v| *v *= two_g);
    hk.v.iter_mut().for_each(|v| *v *= two_g);
    gk.symmetrize();
    hk.symmetrize();
    // One set of buffers for all steps (allocation was a tenth of the time).
    let buf = || Cm::zeros(n, n);
    let (mut m, mut y1, mut et, mut t) = (buf(), buf(), buf(), buf());
    let (mut h_new, mut y2, mut u, mut g_new, mut e_new) = (buf(), buf(), buf(), buf(), buf());
    let mut e = e;
    let product = |c: &mut Cm, a: &Cm, b: &Cm| {
        c.v.fill(0.0);
        gemm_acc(&mut c.v, &a.v, n, n, &b.v, n);
    };
    for step in 1..=DOUBLING_MAX {
        *steps = step;
        // M = I + G H, inverted in place.
        m.v.copy_from_slice(&eye.v);
        gemm_acc(&mut m.v, &gk.v, n, n, &hk.v, n);
        if !gauss_jordan_inverse(&mut m.v, n, 0.0) {
            return None;
        }
        product(&mut y1, &m, &e); // M⁻¹ E
        for j in 0..n {
            for i in 0..n {
                et[(j, i)] = e[(i, j)];
            }
        }
        // H + Eᵀ (H M⁻¹ E).
        product(&mut t, &hk, &y1);
        h_new.v.copy_from_slice(&hk.v);
        gemm_acc(&mut h_new.v, &et.v, n, n, &t.v, n);
        h_new.symmetrize();
        if !h_new.all_finite() {
            return None;
        }
        let diff: f64 = h_new
            .v
            .iter()
            .zip(&hk.v)
            .map(|(x, y)| (x - y) * (x - y))
            .sum();
        let norm: f64 = h_new.v.iter().map(|x| x * x).sum();
        let e_norm: f64 = e.v.iter().map(|x| x * x).sum::<f64>().sqrt();
        std::mem::swap(&mut hk, &mut h_new);
        // (Squared: a zero H, for Q̂ = 0, converges at once instead of giving 0/0.)
        if diff <= DOUBLING_TOL * DOUBLING_TOL * norm && e_norm < DOUBLING_E {
            return Some(hk);
        }
        // G + (E M⁻¹ G) Eᵀ, then E M⁻¹ E.
        product(&mut y2, &m, &gk);
        product(&mut u, &e, &y2);
        g_new.v.copy_from_slice(&gk.v);
        gemm_acc(&mut g_new.v, &u.v, n, n, &et.v, n);
        g_new.symmetrize();
        product(&mut e_new, &e, &y1);
        std::mem::swap(&mut gk, &mut g_new);
        std::mem::swap(&mut e, &mut e_new);
    }
    None
}

/// A⁻¹ by Gauss–Jordan elimination, or `None` for a zero or non-finite pivot or result. No
/// relative pivot threshold: the matrices of the weight box are badly scaled but invertible, and
/// a doubling result is judged by its residual, not by how it was reached.
fn inverse(a: &Cm) -> Option<Cm> {
    let mut inv = a.clone();
    gauss_jordan_inverse(&mut inv.v, a.r, 0.0).then_some(inv)
}

/// LU factorisation with partial pivoting, P A = L U (L unit lower, both stored in `lu`).
struct Lu {
    lu: Cm,
    perm: Vec<usize>,
}

impl Lu {
    fn new(a: &Cm) -> Lu {
        let n = a.r;
        let mut lu = a.clone();
        let mut perm: Vec<usize> = (0..n).collect();
        for k in 0..n {
            let mut p = k;
            let mut best = lu[(k, k)].abs();
            for i in k + 1..n {
                if lu[(i, k)].abs() > best {
                    best = lu[(i, k)].abs();
                    p = i;
                }
            }
            if p != k {
                perm.swap(p, k);
                for j in 0..n {
                    let t = lu[(p, j)];
                    lu[(p, j)] = lu[(k, j)];
                    lu[(k, j)] = t;
                }
            }
            let piv = lu[(k, k)];
            if piv == 0.0 {
                continue; // singular: the inverse becomes non-finite and is rejected
            }
            for i in k + 1..n {
                lu[(i, k)] /= piv;
            }
            for j in k + 1..n {
                let f = lu[(k, j)];
                if f != 0.0 {
                    let (head, tail) = lu.v.split_at_mut(j * n);
                    let lcol = &head[k * n + k + 1..k * n + n];
                    axpy(-f, lcol, &mut tail[k + 1..n]);
                }
            }
        }
        Lu { lu, perm }
    }

    /// A⁻¹, column by column from A A⁻¹ = I.
    fn inverse(&self) -> Cm {
        let n = self.lu.r;
        let mut e = Cm::zeros(n, n);
        for (i, &p) in self.perm.iter().enumerate() {
            e[(i, p)] = 1.0; // P I
        }
        for c in 0..n {
            let col = &mut e.v[c * n..(c + 1) * n];
            // L y = P e_c, then U x = y.
            for k in 0..n {
                let yk = col[k];
                for i in k + 1..n {
                    col[i] -= self.lu[(i, k)] * yk;
                }
            }
            for k in (0..n).rev() {
                col[k] /= self.lu[(k, k)];
                let xk = col[k];
                for i in 0..k {
                    col[i] -= self.lu[(i, k)] * xk;
                }
            }
        }
        e
    }

    /// Solves Aᵀ Y = B: Uᵀ Lᵀ P Y = B.
    fn solve_transpose(&self, b: &Cm) -> Cm {
        let n = self.lu.r;
        let mut y = Cm::zeros(n, b.c);
        let mut w = vec![0.0; n];
        for c in 0..b.c {
            w.copy_from_slice(&b.v[c * n..(c + 1) * n]);
            // Uᵀ w' = w (forward).
            for i in 0..n {
                let s = w[i] - dot(&self.lu.v[i * n..i * n + i], &w[..i]);
                w[i] = s / self.lu[(i, i)];
            }
            // Lᵀ w'' = w' (backward, unit diagonal).
            for i in (0..n).rev() {
                let s = dot(&self.lu.v[i * n + i + 1..(i + 1) * n], &w[i + 1..]);
                w[i] -= s;
            }
            // Y = Pᵀ w''.
            for (i, &p) in self.perm.iter().enumerate() {
                y[(p, c)] = w[i];
            }
        }
        y
    }
}

/// Res(X) = AᵀX + XA − (XB + N) K + Q (symmetrised) and the denominator of the relative
/// residual of NOTES.md, ‖Q‖ + 2‖AᵀX‖ + ‖(XB+N)K‖, from one evaluation of AᵀX and (XB+N)K.
struct Residual {
    res: Cm,
    den: f64,
}

impl Residual {
    fn new(a: &Cm, b: &Cm, q: &Cm, nc: &Cm, x: &Cm, k: &Cm) -> Residual {
        let n = a.r;
        let ax = mul_tn(a, x);
        let quad = mul(&mul(x, b).add(nc), k);
        let mut res = Cm::from_fn(n, n, |i, j| {
            ax[(i, j)] + ax[(j, i)] - quad[(i, j)] + q[(i, j)]
        });
        res.symmetrize();
        let den = (q.fro() + 2.0 * ax.fro() + quad.fro()).max(f64::MIN_POSITIVE);
        Residual { res, den }
    }

    /// ‖Res‖_F / denominator.
    fn relative(&self) -> f64 {
        self.res.fro() / self.den
    }
}

/// The relative residual of NOTES.md in the original data, for a given X and K.
pub fn original_residual(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    nc: MatRef<'_, f64>,
    x: &Mat<f64>,
    k: &Mat<f64>,
) -> f64 {
    let (a, b, q, nc) = (
        Cm::from_ref(a),
        Cm::from_ref(b),
        Cm::from_ref(q),
        Cm::from_ref(nc),
    );
    let (x, k) = (Cm::from_ref(x.as_ref()), Cm::from_ref(k.as_ref()));
    Residual::new(&a, &b, &q, &nc, &x, &k).relative()
}

/// eps ‖2|Aᵀ||X| + 2|X||B||K| + |N||K| + |Q|‖_F / denominator.
fn rounding_floor(a: &Cm, b: &Cm, q: &Cm, nc: &Cm, x: &Cm, k: &Cm, den: f64) -> f64 {
    let (aa, ab, an, aq) = (a.abs(), b.abs(), nc.abs(), q.abs());
    let (ax, ak) = (x.abs(), k.abs());
    let t1 = mul_tn(&aa, &ax);
    let t2 = mul(&mul(&ax, &ab), &ak);
    let t3 = mul(&an, &ak);
    let n = a.r;
    let m = Cm::from_fn(n, n, |i, j| {
        t1[(i, j)] * 2.0 + t2[(i, j)] * 2.0 + t3[(i, j)] + aq[(i, j)]
    });
    f64::EPSILON * m.fro() / den
}

/// Benner–Byers: t minimising ‖(1−t) F − t² V‖²_F on [0, 2].
fn line_search(f: &Cm, v: &Cm) -> f64 {
    let (mut alpha, mut beta, mut gamma) = (0.0, 0.0, 0.0);
    for (fi, vi) in f.v.iter().zip(&v.v) {
        alpha += fi * fi;
        beta += fi * vi;
        gamma += vi * vi;
    }
    let obj =
        |t: f64| alpha * (1.0 - t).powi(2) - 2.0 * beta * (1.0 - t) * t * t + gamma * t.powi(4);
    let dobj = |t: f64| {
        -2.0 * alpha * (1.0 - t) - 2.0 * beta * (2.0 * t - 3.0 * t * t) + 4.0 * gamma * t.powi(3)
    };
    let d2obj = |t: f64| 2.0 * alpha - 2.0 * beta * (2.0 - 6.0 * t) + 12.0 * gamma * t * t;
    let mut best = (1.0, obj(1.0));
    for i in 0..=40 {
        let mut t = i as f64 * 0.05;
        for _ in 0..8 {
            let h = d2obj(t);
            if h <= 0.0 {
                break;
            }
            t = (t - dobj(t) / h).clamp(0.0, 2.0);
        }
        let o = obj(t);
        if o < best.1 {
            best = (t, o);
        }
    }
    best.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: &[&[f64]]) -> Mat<f64> {
        Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
    }

    #[test]
    fn scalar_closed_form() {
        let one = m(&[&[1.0]]);
        let s = care(one.as_ref(), one.as_ref(), one.as_ref(), one.as_ref(), None).unwrap();
        assert!((s.x[(0, 0)] - (1.0 + 2f64.sqrt())).abs() < 1e-14);
        assert!((s.closed_loop_poles[0].0 + 2f64.sqrt()).abs() < 1e-14);
    }

    #[test]
    fn double_integrator() {
        // A = [[0,1],[0,0]], B = [0;1], Q = I, R = 1: X = [[√3, 1], [1, √3]].
        let a = m(&[&[0.0, 1.0], &[0.0, 0.0]]);
        let b = m(&[&[0.0], &[1.0]]);
        let q = Mat::<f64>::identity(2, 2);
        let r = m(&[&[1.0]]);
        let s = care(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref(), None).unwrap();
        let r3 = 3f64.sqrt();
        for (i, j, v) in [(0, 0, r3), (0, 1, 1.0), (1, 0, 1.0), (1, 1, r3)] {
            assert!((s.x[(i, j)] - v).abs() < 1e-13, "{i}{j}: {}", s.x[(i, j)]);
        }
        assert!(s.residual < 1e-14);
    }

    #[test]
    fn uncontrollable_unstable_mode_fails() {
        let a = m(&[&[1.0, 0.0], &[0.0, -1.0]]);
        let b = m(&[&[0.0], &[1.0]]);
        let q = Mat::<f64>::identity(2, 2);
        let r = m(&[&[1.0]]);
        let e = care(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref(), None).unwrap_err();
        assert!(
            matches!(
                e,
                CareError::NotStabilizable(_) | CareError::ImaginaryAxis { .. }
            ),
            "{e}"
        );
    }

    #[test]
    fn singular_r_fails() {
        let a = m(&[&[1.0, 0.0], &[0.0, -1.0]]);
        let b = m(&[&[1.0, 1.0], &[1.0, 1.0]]);
        let q = Mat::<f64>::identity(2, 2);
        let r = m(&[&[1.0, 1.0], &[1.0, 1.0]]);
        let e = care(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref(), None).unwrap_err();
        assert_eq!(e.code(), "singular_r", "{e}");
        let r0 = m(&[&[1.0, 0.0], &[0.0, 0.0]]);
        assert_eq!(
            care(a.as_ref(), b.as_ref(), q.as_ref(), r0.as_ref(), None)
                .unwrap_err()
                .code(),
            "singular_r"
        );
    }

    #[test]
    fn doubling_and_schur_routes_agree_on_the_model() {
        use crate::config::{Config, N_WEIGHTS};
        use crate::control::{LqrDesign, REFERENCE_DESIGN};
        use crate::model::Plant;
        let plant = Plant::from_config(&Config::default()).unwrap();
        let design = LqrDesign::new(&plant);
        let bryson = crate::compare::bryson_for(&Config::default()).unwrap();
        let mut sets = vec![bryson, REFERENCE_DESIGN];
        let mut seed = 0x5DEECE66Du64;
        for _ in 0..12 {
            sets.push(std::array::from_fn::<f64, N_WEIGHTS, _>(|_| {
                10f64.powf(15.0 * (crate::linalg::test_rng::lcg(&mut seed) + 0.5))
            }));
        }
        let mut doubled = 0;
        for (i, w) in sets.iter().enumerate() {
            let (q, r, n) = design.weighting(w);
            let solve = |doubling| {
                care_with(
                    plant.a.as_ref(),
                    plant.b_u.as_ref(),
                    q.as_ref(),
                    r.as_ref(),
                    Some(n.as_ref()),
                    CareOptions {
                        doubling,
                        ..Default::default()
                    },
                )
                .unwrap_or_else(|e| panic!("set {i}: {e}"))
            };
            let (fast, schur) = (solve(true), solve(false));
            assert_eq!(schur.route, CareRoute::Schur);
            assert_eq!(schur.doubling_steps, 0);
            if fast.route == CareRoute::Doubling {
                doubled += 1;
                assert!(fast.doubling_steps > 0);
            }
            let dk = (&fast.k - &schur.k).norm_l2() / schur.k.norm_l2();
            let dx = (&fast.x - &schur.x).norm_l2() / schur.x.norm_l2();
            assert!(dk < 1e-8 && dx < 1e-8, "set {i}: K {dk:e}, X {dx:e}");
            assert!(fast.closed_loop_poles.iter().all(|p| p.0 < 0.0), "set {i}");
        }
        // The two reference designs and most random draws go the fast way.
        assert!(
            doubled >= 10,
            "only {doubled} of {} by doubling",
            sets.len()
        );
    }

    #[test]
    fn scalar_case_by_doubling() {
        let one = m(&[&[1.0]]);
        let s = care(one.as_ref(), one.as_ref(), one.as_ref(), one.as_ref(), None).unwrap();
        assert_eq!(s.route, CareRoute::Doubling);
        assert!((s.x[(0, 0)] - (1.0 + 2f64.sqrt())).abs() < 1e-14);
    }
}
