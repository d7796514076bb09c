//! The structure-preserving doubling algorithm (the first route) and its acceptance tests.

#![allow(clippy::needless_range_loop)]

use super::*;

/// The doubling iteration stops when an update changes H by less than this (relative,
/// Frobenius): the convergence is quadratic, so the next change would be ~1e-18 ...
pub(super) const DOUBLING_TOL: f64 = 1e-9;
/// ... and only once ‖E_k‖_F is below this: E_k → 0 is what makes the limit the stabilising
/// solution (near the imaginary axis H may stall while E does not vanish). With 1e-6 instead
/// of 1e-4 every draw of the measurement below took half a step more for the same K.
pub(super) const DOUBLING_E: f64 = 1e-4;
/// A doubling solution whose relative residual in the original data is above this goes to the
/// Schur route instead (accurate ones are ~1e-15; Newton–Kleinman polishes in between).
pub(super) const DOUBLING_ACCEPT: f64 = 1e-10;
/// The Cayley shift γ = DOUBLING_GAMMA ‖Â‖_F / √n (balanced coordinates). Measured on 300 draws
/// from the weight box (`cargo run --release -p hmas-worker --example care_routes 300`, with
/// ‖E‖ < 1e-6 then), factor: mean doubling steps / draws sent to the Schur route /
/// Newton–Kleinman steps in all / worst K difference to the Schur route: 0.03: 17.4 / 30 / 187 /
/// 2e-10; 0.1: 16.4 / 6 / 131 / 1e-9; 0.3: 16.1 / 5 / 50 / 1e-9; 1: 16.9 / 3 / 25 / 5e-9 (the
/// Schur route alone: 137 Newton steps). The Bryson design takes 11 steps at 0.1 and 0.3, 12 at
/// 1 (10 with ‖E‖ < 1e-4).
pub(super) const DOUBLING_GAMMA: f64 = 0.3;
/// At most this many doubling steps (the weight box needs 10–20).
pub(super) const DOUBLING_MAX: usize = 40;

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
pub(super) fn doubling_solution(a: &Cm, g: &Cm, q: &Cm, steps: &mut usize) -> Option<Cm> {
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
        let diff = sum_sq_diff(&h_new.v, &hk.v);
        let norm = sum_sq(&h_new.v);
        let e_norm = sum_sq(&e.v).sqrt();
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

/// Σ (x_i − y_i)² in eight interleaved partial sums, added up at the end: one running sum is a
/// chain of dependent additions, several times slower than the products around it. These sums
/// feed only the convergence test, where the order of the additions does not matter.
fn sum_sq_diff(x: &[f64], y: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let (xc, yc) = (x.chunks_exact(8), y.chunks_exact(8));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (a, b) in xc.zip(yc) {
        for l in 0..8 {
            acc[l] += (a[l] - b[l]) * (a[l] - b[l]);
        }
    }
    for (l, (a, b)) in xr.iter().zip(yr).enumerate() {
        acc[l] += (a - b) * (a - b);
    }
    acc.iter().sum()
}

/// Σ x_i², as [`sum_sq_diff`].
fn sum_sq(x: &[f64]) -> f64 {
    let mut acc = [0.0f64; 8];
    let xc = x.chunks_exact(8);
    let xr = xc.remainder();
    for a in xc {
        for l in 0..8 {
            acc[l] += a[l] * a[l];
        }
    }
    for (l, a) in xr.iter().enumerate() {
        acc[l] += a * a;
    }
    acc.iter().sum()
}

/// A⁻¹ by Gauss–Jordan elimination, or `None` for a zero or non-finite pivot or result. No
/// relative pivot threshold: the matrices of the weight box are badly scaled but invertible, and
/// a doubling result is judged by its residual, not by how it was reached.
pub(super) fn inverse(a: &Cm) -> Option<Cm> {
    let mut inv = a.clone();
    gauss_jordan_inverse(&mut inv.v, a.r, 0.0).then_some(inv)
}
