//! Householder reduction to upper Hessenberg form (`dgehd2` + `dorghr`).

#![allow(clippy::needless_range_loop)]

use super::*;

// ---------------------------------------------------------------------------
// Hessenberg reduction
// ---------------------------------------------------------------------------

/// Householder reduction to upper Hessenberg form, `A = Q H Qᵀ`
/// (unblocked `dgehd2`, then `Q` formed by backward accumulation as in
/// `dorghr`/`dorg2r`, which costs 4/3 n³ instead of 2 n³).
///
/// Returns `(H, Q)`, column-major, with exact zeros below the subdiagonal.
///
/// # Panics
/// If `a.len() != n * n` (a programming error; [`real_schur`] checks this
/// and returns an error instead).
pub fn hessenberg(a: &[f64], n: usize) -> (Vec<f64>, Vec<f64>) {
    hessenberg_impl(a, n, true)
}

/// [`hessenberg`]; with `want_q = false` the returned `Q` is empty (not formed).
pub(super) fn hessenberg_impl(a: &[f64], n: usize, want_q: bool) -> (Vec<f64>, Vec<f64>) {
    assert_eq!(a.len(), n * n, "hessenberg: a.len() must be n*n");
    let mut h = a.to_vec();
    let mut q = Vec::new();
    if want_q {
        q = vec![0.0; n * n];
        for i in 0..n {
            q[i + i * n] = 1.0;
        }
    }
    if n < 3 {
        return (h, q);
    }
    let mut taus = vec![0.0; n - 2];
    let mut v = vec![0.0; n];
    let mut w = vec![0.0; n];
    for i in 0..n - 2 {
        // Reflector annihilating H(i+2.., i); v = [1; H(i+2.., i)] stored in place.
        let tau = {
            let col = &mut h[i * n + i + 1..(i + 1) * n];
            let (alpha, x) = col.split_first_mut().expect("non-empty");
            let (beta, tau) = larfg(*alpha, x);
            *alpha = beta;
            tau
        };
        taus[i] = tau;
        if tau == 0.0 {
            continue;
        }
        let m = n - i - 1;
        v[0] = 1.0;
        v[1..m].copy_from_slice(&h[i * n + i + 2..(i + 1) * n]);
        let v = &v[..m];
        // Right: H(0..n, i+1..n) ← H (I − tau v vᵀ); w = H v via column axpys.
        w.iter_mut().for_each(|x| *x = 0.0);
        for (k, &vk) in v.iter().enumerate() {
            axpy(vk, &h[(i + 1 + k) * n..(i + 2 + k) * n], &mut w);
        }
        for (k, &vk) in v.iter().enumerate() {
            axpy(-(tau * vk), &w, &mut h[(i + 1 + k) * n..(i + 2 + k) * n]);
        }
        // Left: H(i+1..n, i+1..n) ← (I − tau v vᵀ) H.
        larfx_left(&mut h, n, i + 1, i + 1, m, v, tau);
    }
    // Q = H_0 H_1 ... H_{n-3}, accumulated from the back so that each
    // reflector only touches the trailing block it acts on.
    for i in (0..n - 2).rev() {
        let tau = taus[i];
        if tau == 0.0 || !want_q {
            continue;
        }
        let m = n - i - 1;
        v[0] = 1.0;
        v[1..m].copy_from_slice(&h[i * n + i + 2..(i + 1) * n]);
        larfx_left(&mut q, n, i + 1, i + 1, m, &v[..m], tau);
    }
    for j in 0..n {
        for r in j + 2..n {
            h[r + j * n] = 0.0;
        }
    }
    (h, q)
}
