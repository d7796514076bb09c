//! The Francis double-shift QR iteration on a Hessenberg matrix (`dlahqr`).

#![allow(clippy::needless_range_loop)]

use super::*;

// ---------------------------------------------------------------------------
// dlahqr
// ---------------------------------------------------------------------------

/// Port of `dlahqr` with WANTT = WANTZ = true, ILO = 1, IHI = N: Francis
/// double-shift implicit QR on the upper Hessenberg `h`, accumulating the
/// transformations into `z`. On success `h` holds the real Schur form with
/// standardised 2×2 blocks. On failure returns the 0-based index `i` of the
/// last row of the unconverged active block.
///
/// Kept from LAPACK: the Ahues–Kressner/Tisseur "conservative" small
/// subdiagonal test, the search for two consecutive small subdiagonals to
/// start the bulge early, exceptional shifts after 10 (top-based) and 20
/// (bottom-based) iterations without deflation, the underflow-safe
/// `H(K,K-1)*(1-T1)` update and the iteration budget `30*max(10,NH)` per
/// deflation.
///
/// With `want = false` (LAPACK's WANTT = WANTZ = false) only the eigenvalues are wanted: the
/// transformations are applied to the active block alone, `z` is not referenced, and on success
/// only the diagonal blocks of `h` are meaningful (2×2 blocks standardised).
pub(super) fn lahqr(n: usize, h: &mut [f64], z: &mut [f64], want: bool) -> Result<(), usize> {
    const DAT1: f64 = 3.0 / 4.0;
    const DAT2: f64 = -0.4375;
    const KEXSH: usize = 10;
    if n <= 1 {
        return Ok(());
    }
    // Clear out the trash.
    for j in 0..n.saturating_sub(3) {
        h[j + 2 + j * n] = 0.0;
        h[j + 3 + j * n] = 0.0;
    }
    if n >= 3 {
        h[(n - 1) + (n - 3) * n] = 0.0;
    }
    let nh = n;
    let smlnum = SAFMIN * (nh as f64 / ULP);
    let itmax = 30 * nh.max(10);
    let mut kdefl = 0usize;
    let idx = |r: usize, c: usize| r + c * n;

    let mut i = n - 1;
    loop {
        let mut l = 0usize;
        let mut converged = false;
        for _its in 0..=itmax {
            // Look for a single small subdiagonal element.
            let mut k = i;
            while k > l {
                let hkk1 = h[idx(k, k - 1)].abs();
                if hkk1 <= smlnum {
                    break;
                }
                let mut tst = h[idx(k - 1, k - 1)].abs() + h[idx(k, k)].abs();
                if tst == 0.0 {
                    if k >= 2 {
                        tst += h[idx(k - 1, k - 2)].abs();
                    }
                    if k + 1 < n {
                        tst += h[idx(k + 1, k)].abs();
                    }
                }
                // Conservative small subdiagonal deflation criterion due to
                // Ahues & Kressner (2004).
                if hkk1 <= ULP * tst {
                    let hk1k = h[idx(k - 1, k)].abs();
                    let ab = hkk1.max(hk1k);
                    let ba = hkk1.min(hk1k);
                    let hkk = h[idx(k, k)].abs();
                    let dif = (h[idx(k - 1, k - 1)] - h[idx(k, k)]).abs();
                    let aa = hkk.max(dif);
                    let bb = hkk.min(dif);
                    let s = aa + ab;
                    if ba * (ab / s) <= smlnum.max(ULP * (bb * (aa / s))) {
                        break;
                    }
                }
                k -= 1;
            }
            l = k;
            if l > 0 {
                // H(L,L-1) is negligible.
                h[idx(l, l - 1)] = 0.0;
            }
            // Rows/columns the transformations act on: all of H for the Schur form,
            // the active block alone for eigenvalues only.
            let (i1, i2) = if want { (0, n - 1) } else { (l, i) };
            // Exit if a submatrix of order 1 or 2 has split off.
            if l + 1 >= i {
                converged = true;
                break;
            }
            kdefl += 1;

            // Shifts.
            let (mut h11, mut h12, mut h21, mut h22);
            if kdefl.is_multiple_of(2 * KEXSH) {
                // Exceptional shift (bottom).
                let s = h[idx(i, i - 1)].abs() + h[idx(i - 1, i - 2)].abs();
                h11 = DAT1 * s + h[idx(i, i)];
                h12 = DAT2 * s;
                h21 = s;
                h22 = h11;
            } else if kdefl.is_multiple_of(KEXSH) {
                // Exceptional shift (top).
                let s = h[idx(l + 1, l)].abs() + h[idx(l + 2, l + 1)].abs();
                h11 = DAT1 * s + h[idx(l, l)];
                h12 = DAT2 * s;
                h21 = s;
                h22 = h11;
            } else {
                // Francis double shift (2nd degree generalised Rayleigh quotient).
                h11 = h[idx(i - 1, i - 1)];
                h21 = h[idx(i, i - 1)];
                h12 = h[idx(i - 1, i)];
                h22 = h[idx(i, i)];
            }
            let s = h11.abs() + h12.abs() + h21.abs() + h22.abs();
            let (rt1r, rt1i, rt2r, rt2i);
            if s == 0.0 {
                rt1r = 0.0;
                rt1i = 0.0;
                rt2r = 0.0;
                rt2i = 0.0;
            } else {
                h11 /= s;
                h21 /= s;
                h12 /= s;
                h22 /= s;
                let tr = (h11 + h22) / 2.0;
                let det = (h11 - tr) * (h22 - tr) - h12 * h21;
                let rtdisc = det.abs().sqrt();
                if det >= 0.0 {
                    // Complex conjugate shifts.
                    rt1r = tr * s;
                    rt2r = rt1r;
                    rt1i = rtdisc * s;
                    rt2i = -rt1i;
                } else {
                    // Real shifts (use only one of them, twice).
                    let r1 = tr + rtdisc;
                    let r2 = tr - rtdisc;
                    let r = if (r1 - h22).abs() <= (r2 - h22).abs() {
                        r1
                    } else {
                        r2
                    };
                    rt1r = r * s;
                    rt2r = rt1r;
                    rt1i = 0.0;
                    rt2i = 0.0;
                }
            }

            // Look for two consecutive small subdiagonal elements.
            let mut v = [0.0f64; 3];
            let mut m = i - 2;
            loop {
                let h21s0 = h[idx(m + 1, m)];
                let hmm = h[idx(m, m)];
                let s = (hmm - rt2r).abs() + rt2i.abs() + h21s0.abs();
                let h21s = h21s0 / s;
                v[0] =
                    h21s * h[idx(m, m + 1)] + (hmm - rt1r) * ((hmm - rt2r) / s) - rt1i * (rt2i / s);
                v[1] = h21s * (hmm + h[idx(m + 1, m + 1)] - rt1r - rt2r);
                v[2] = h21s * h[idx(m + 2, m + 1)];
                let s = v[0].abs() + v[1].abs() + v[2].abs();
                if s > 0.0 && s.is_finite() {
                    v.iter_mut().for_each(|x| *x /= s);
                } else {
                    // Cannot happen for an unreduced block barring extreme
                    // underflow; fall back to a harmless (identity) sweep start.
                    v = [1.0, 0.0, 0.0];
                }
                if m == l {
                    break;
                }
                let h00 = h[idx(m, m - 1)].abs() * (v[1].abs() + v[2].abs());
                let h01 = ULP
                    * v[0].abs()
                    * (h[idx(m - 1, m - 1)].abs() + hmm.abs() + h[idx(m + 1, m + 1)].abs());
                if h00 <= h01 {
                    break;
                }
                m -= 1;
            }

            // Double-shift QR step: chase the bulge from row m to row i.
            for k in m..i {
                let nr = 3.min(i - k + 1);
                if k > m {
                    for r in 0..nr {
                        v[r] = h[idx(k + r, k - 1)];
                    }
                }
                let (beta, t1) = larfg(v[0], &mut v[1..nr]);
                v[0] = beta;
                if k > m {
                    h[idx(k, k - 1)] = v[0];
                    h[idx(k + 1, k - 1)] = 0.0;
                    if k + 1 < i {
                        h[idx(k + 2, k - 1)] = 0.0;
                    }
                } else if m > l {
                    // Use this instead of H(K,K-1) = -H(K,K-1) to avoid a bug
                    // when v(2) and v(3) underflow.
                    h[idx(k, k - 1)] *= 1.0 - t1;
                }
                let v2 = v[1];
                let t2 = t1 * v2;
                if nr == 3 {
                    let v3 = v[2];
                    let t3 = t1 * v3;
                    // Apply G from the left to rows k..k+2, columns k..=i2.
                    for col in h.chunks_exact_mut(n).take(i2 + 1).skip(k) {
                        let c = &mut col[k..k + 3];
                        let sum = c[0] + v2 * c[1] + v3 * c[2];
                        c[0] -= sum * t1;
                        c[1] -= sum * t2;
                        c[2] -= sum * t3;
                    }
                    // Apply G from the right to columns k..k+2, rows i1..=min(k+3,i).
                    let rows = (k + 3).min(i) + 1;
                    let (a, b, c) = three_cols(h, n, k, rows);
                    refl3(&mut a[i1..], &mut b[i1..], &mut c[i1..], v2, v3, t1, t2, t3);
                    if want {
                        // Accumulate into Z.
                        let (a, b, c) = three_cols(z, n, k, n);
                        refl3(a, b, c, v2, v3, t1, t2, t3);
                    }
                } else if nr == 2 {
                    for col in h.chunks_exact_mut(n).take(i2 + 1).skip(k) {
                        let c = &mut col[k..k + 2];
                        let sum = c[0] + v2 * c[1];
                        c[0] -= sum * t1;
                        c[1] -= sum * t2;
                    }
                    let (a, b) = two_cols(h, n, k, i + 1);
                    refl2(&mut a[i1..], &mut b[i1..], v2, t1, t2);
                    if want {
                        let (a, b) = two_cols(z, n, k, n);
                        refl2(a, b, v2, t1, t2);
                    }
                }
            }
        }
        if !converged {
            return Err(i);
        }
        if l + 1 == i {
            // A pair has converged: standardise the 2×2 block (dlanv2) and
            // apply the rotation to the rest of H and to Z.
            if want {
                standardize_block(h, z, n, i - 1);
            } else {
                let j = i - 1;
                let r = lanv2(
                    h[idx(j, j)],
                    h[idx(j, j + 1)],
                    h[idx(j + 1, j)],
                    h[idx(i, i)],
                );
                h[idx(j, j)] = r.a;
                h[idx(j, j + 1)] = r.b;
                h[idx(j + 1, j)] = r.c;
                h[idx(i, i)] = r.d;
            }
        }
        // Reset the deflation counter and continue with the leading block.
        kdefl = 0;
        if l == 0 {
            return Ok(());
        }
        i = l - 1;
    }
}

/// Apply a 3-element reflector `I − t [1 v2 v3]ᵀ[1 v2 v3]` from the right to
/// three equally long column slices (the vectorisable inner loop of `dlahqr`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) fn refl3(
    a: &mut [f64],
    b: &mut [f64],
    c: &mut [f64],
    v2: f64,
    v3: f64,
    t1: f64,
    t2: f64,
    t3: f64,
) {
    let len = a.len();
    let (b, c) = (&mut b[..len], &mut c[..len]);
    for r in 0..len {
        let sum = a[r] + v2 * b[r] + v3 * c[r];
        a[r] -= sum * t1;
        b[r] -= sum * t2;
        c[r] -= sum * t3;
    }
}

/// Two-element counterpart of [`refl3`].
#[inline(always)]
pub(super) fn refl2(a: &mut [f64], b: &mut [f64], v2: f64, t1: f64, t2: f64) {
    let len = a.len();
    let b = &mut b[..len];
    for r in 0..len {
        let sum = a[r] + v2 * b[r];
        a[r] -= sum * t1;
        b[r] -= sum * t2;
    }
}
