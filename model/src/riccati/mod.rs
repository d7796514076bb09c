//! Continuous algebraic Riccati equation with cross term (docs/model.md §8):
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
use crate::linalg::fma::{cholesky_lower, symmetric_eigenvalues};
use crate::linalg::schur::{eigenvalues_only, real_schur};
use crate::linalg::{all_finite, fro, lyap, symmetrize, LinalgError};
use faer::{Mat, MatRef};

mod doubling;
mod hamiltonian;
mod residual;
#[cfg(test)]
mod tests;

use doubling::*;
use hamiltonian::*;
pub use residual::original_residual;
use residual::*;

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
    /// Kleinman's iteration from X = 0 (only with `CareOptions::kleinman_fallback`, after the
    /// other routes failed).
    Kleinman,
}

impl CareRoute {
    pub fn name(self) -> &'static str {
        match self {
            CareRoute::Doubling => "doubling",
            CareRoute::Schur => "schur",
            CareRoute::Kleinman => "kleinman",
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
    /// The design solved, but its road-preview feedforward could not be formed.
    #[error("the road-preview feedforward of the design failed: {0}")]
    Preview(String),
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
            CareError::Preview(_) => "preview_failed",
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
    /// When the doubling and Schur routes fail and Â is stable, try Kleinman's iteration
    /// from X = 0 before reporting their error. Off for the LQR (its failures are the GA's
    /// penalised designs, and reproducibility needs the same route choice as before); on for
    /// the Kalman filter, whose Hamiltonian is badly scaled when the sensors are accurate.
    pub kleinman_fallback: bool,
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
            kleinman_fallback: false,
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
    care_impl(a, b, q, r, n_cross, opt, None)
}

/// Solves the CARE by Kleinman's iteration from the stabilising gain `k0` (m × n), then the
/// same polish and checks. Why: a continuation (the solution of a nearby, better conditioned
/// problem as the start) reaches solutions whose Hamiltonian the other routes cannot split.
pub fn care_from(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    n_cross: Option<MatRef<'_, f64>>,
    k0: MatRef<'_, f64>,
    opt: CareOptions,
) -> Result<CareSolution, CareError> {
    if k0.nrows() != b.ncols() || k0.ncols() != a.nrows() || !all_finite(k0) {
        return Err(CareError::Dimension(
            "the starting gain must be a finite m × n matrix".into(),
        ));
    }
    care_impl(a, b, q, r, n_cross, opt, Some(k0))
}

#[allow(clippy::too_many_arguments)]
fn care_impl(
    a: MatRef<'_, f64>,
    b: MatRef<'_, f64>,
    q: MatRef<'_, f64>,
    r: MatRef<'_, f64>,
    n_cross: Option<MatRef<'_, f64>>,
    opt: CareOptions,
    start: Option<MatRef<'_, f64>>,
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
        cholesky_lower(r.as_ref())
            .ok_or(CareError::RNotPositiveDefinite(0.0))?
            .as_ref(),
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
    let finish = |(x, k, res): (Cm, Cm, Residual), route: CareRoute, doubling_steps: usize| {
        let data = Refine {
            a: &a,
            b: &b,
            q: &q,
            nc: &nc,
            bh: &bh,
            d: &d,
        };
        polish_and_check(data, &gain, (x, k, res), route, doubling_steps, opt)
    };
    // The balanced solution from Kleinman's iteration, in the original coordinates.
    let kleinman = |k0: Option<&Cm>| {
        // K̂ = B̂ᵀ X = Lᵀ K in the R-free data, then K̂ D in the balanced ones.
        let k0h = k0.map(|k0| {
            let lk = mul_tn(&l, k0);
            Cm::from_fn(m, n, |i, j| lk[(i, j)] * d[j])
        });
        let bs = Cm::from_fn(n, m, |i, j| bh[(i, j)] / d[i]);
        kleinman_iteration(&as_, &bs, &qs, k0h.as_ref()).map(|xs| {
            let x = unbalance(&xs);
            let k = gain(&x);
            let res = Residual::new(&a, &b, &q, &nc, &x, &k);
            (x, k, res)
        })
    };
    if let Some(k0) = start {
        let first = kleinman(Some(&Cm::from_ref(k0))).ok_or(CareError::Unstable(0.0))?;
        return finish(first, CareRoute::Kleinman, 0);
    }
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
    let first = match accepted {
        Some(t) => finish(t, CareRoute::Doubling, doubling_steps),
        None => hamiltonian_solution(&as_, &gs, &qs).and_then(|xs| {
            let x = unbalance(&xs);
            let k = gain(&x);
            let res = Residual::new(&a, &b, &q, &nc, &x, &k);
            finish((x, k, res), CareRoute::Schur, doubling_steps)
        }),
    };
    match first {
        Err(e) if opt.kleinman_fallback => match kleinman(None) {
            Some(t) => finish(t, CareRoute::Kleinman, doubling_steps).map_err(|_| e),
            None => Err(e),
        },
        r => r,
    }
}

/// The original data and the scaling that the Newton–Kleinman polish works with.
struct Refine<'a> {
    a: &'a Cm,
    b: &'a Cm,
    q: &'a Cm,
    nc: &'a Cm,
    bh: &'a Cm,
    d: &'a [f64],
}

/// Steps 4 and 5: Newton–Kleinman polish of a first solution, then the checks.
fn polish_and_check(
    data: Refine<'_>,
    gain: &dyn Fn(&Cm) -> Cm,
    (mut x, mut k, mut res): (Cm, Cm, Residual),
    route: CareRoute,
    doubling_steps: usize,
    opt: CareOptions,
) -> Result<CareSolution, CareError> {
    let Refine { a, b, q, nc, bh, d } = data;
    let n = a.r;
    let mut rel = res.relative();
    let mut floor = rounding_floor(a, b, q, nc, &x, &k, res.den);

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
        let acl = a.sub(&mul(b, &k));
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
        let bd = mul_tn(bh, &delta); // B̂ᵀ Δ, so Δ G Δ = (B̂ᵀΔ)ᵀ (B̂ᵀΔ)
        let v = mul_tn(&bd, &bd);
        let t = line_search(&res.res, &v);
        let mut x_new = Cm::from_fn(n, n, |i, j| x[(i, j)] + delta[(i, j)] * t);
        x_new.symmetrize();
        let k_new = gain(&x_new);
        let res_new = Residual::new(a, b, q, nc, &x_new, &k_new);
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
        let acl = a.sub(&mul(b, &k));
        poles = eigenvalues_only(&acl.v, n)?;
        let max_re = poles.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        if max_re >= 0.0 {
            return Err(CareError::Unstable(max_re));
        }
    }
    let residual = rel;
    if steps > 0 {
        floor = rounding_floor(a, b, q, nc, &x, &k, res.den);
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

/// Kleinman's iteration in the balanced, R-free data (A, B with G = B Bᵀ, Q) from the
/// stabilising gain `k0` (`None`: K = 0, which needs A stable): X_{i+1} solves
/// (A − B K_i)ᵀ X + X (A − B K_i) = −(Q + K_iᵀ K_i), K_{i+1} = Bᵀ X_{i+1}. Every iterate
/// stabilises and the sequence decreases monotonically to the stabilising solution,
/// quadratically at the end. Why a fallback: it never forms the Hamiltonian, whose eigenvalue
/// and accuracy tests are relative to the whole 2n×2n matrix and fail when a slow closed-loop
/// pole sits next to very fast ones (the Kalman filter of accurate sensors). `None` when an
/// iterate does not stabilise (rounding has broken the theory's guarantee) or a solve fails.
fn kleinman_iteration(a: &Cm, b: &Cm, q: &Cm, k0: Option<&Cm>) -> Option<Cm> {
    let n = a.r;
    let mut k = k0.cloned().unwrap_or_else(|| Cm::zeros(b.c, n));
    let mut x_prev: Option<Cm> = None;
    for _ in 0..80 {
        let acl = a.sub(&mul(b, &k));
        let sch = real_schur(&acl.v, n).ok()?;
        if sch.eigenvalues().iter().any(|e| !(e.0 < 0.0)) {
            return None;
        }
        let ktk = mul_tn(&k, &k);
        let mut f = Cm::from_fn(n, n, |i, j| -(q[(i, j)] + ktk[(i, j)]));
        f.symmetrize();
        lyap::lyapunov_in_place(&sch, &mut f.v).ok()?;
        if !f.all_finite() {
            return None;
        }
        k = mul_tn(b, &f);
        let settled = x_prev
            .as_ref()
            .is_some_and(|xp| f.sub(xp).fro() <= 1e-14 * f.fro());
        x_prev = Some(f);
        if settled {
            break;
        }
    }
    // Not settled to 1e-14 within 80 steps, the last iterate may still pass the residual check.
    x_prev
}

pub(super) fn check_dims(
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

pub(super) fn symmetric_copy(
    name: &'static str,
    m: MatRef<'_, f64>,
) -> Result<Mat<f64>, CareError> {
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
pub(super) fn check_r(r: &Mat<f64>) -> Result<(), CareError> {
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
    let ev = symmetric_eigenvalues(rs.as_ref());
    if ev.iter().any(|e| !e.is_finite()) {
        return Err(CareError::RNotPositiveDefinite(f64::NAN));
    }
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
pub(super) fn solve_lower(l: &Cm, b: &Cm) -> Cm {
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
pub(super) fn solve_upper_t(l: &Cm, b: &Cm) -> Cm {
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
