//! 2×2 diagonal blocks: their standard form and eigenvalues (`dlanv2`).

#![allow(clippy::needless_range_loop)]

use super::*;

// ---------------------------------------------------------------------------
// dlanv2
// ---------------------------------------------------------------------------

/// Result of [`lanv2`]: the standardised block, its eigenvalues and the
/// rotation.
pub(super) struct Lanv2 {
    pub(super) a: f64,
    pub(super) b: f64,
    pub(super) c: f64,
    pub(super) d: f64,
    pub(super) rt1r: f64,
    pub(super) rt1i: f64,
    pub(super) rt2r: f64,
    pub(super) rt2i: f64,
    pub(super) cs: f64,
    pub(super) sn: f64,
}

/// Port of `dlanv2` (LAPACK ≥ 3.9 version with the scaling loop): Schur
/// factorisation of a real 2×2 non-symmetric matrix in standardised form,
/// `[a b; c d] = [cs −sn; sn cs] [aa bb; cc dd] [cs sn; −sn cs]`, where either
/// `cc = 0` (real eigenvalues) or `aa = dd` and `bb·cc < 0` (complex pair).
pub(super) fn lanv2(a: f64, b: f64, c: f64, d: f64) -> Lanv2 {
    const MULTPL: f64 = 4.0;
    let eps = ULP;
    // SAFMN2 = base^int(log(safmin/eps)/log(base)/2) = 2^-485.
    let safmn2 = 2f64.powi((crate::math::log2(SAFMIN / eps) / 2.0) as i32);
    let safmx2 = 1.0 / safmn2;
    let (mut a, mut b, mut c, mut d) = (a, b, c, d);
    let (cs, sn);
    if c == 0.0 {
        cs = 1.0;
        sn = 0.0;
    } else if b == 0.0 {
        // Swap rows and columns.
        cs = 0.0;
        sn = 1.0;
        std::mem::swap(&mut a, &mut d);
        b = -c;
        c = 0.0;
    } else if (a - d) == 0.0 && sign(1.0, b) != sign(1.0, c) {
        cs = 1.0;
        sn = 0.0;
    } else {
        let mut temp = a - d;
        let mut p = 0.5 * temp;
        let bcmax = b.abs().max(c.abs());
        let bcmis = b.abs().min(c.abs()) * sign(1.0, b) * sign(1.0, c);
        let mut scale = p.abs().max(bcmax);
        let mut z = (p / scale) * p + (bcmax / scale) * bcmis;
        // If z is of the order of the machine accuracy, postpone the
        // decision on the nature of the eigenvalues.
        if z >= MULTPL * eps {
            // Real eigenvalues: compute a and d.
            z = p + sign(scale.sqrt() * z.sqrt(), p);
            a = d + z;
            d -= (bcmax / z) * bcmis;
            let tau = crate::math::hypot(c, z);
            cs = z / tau;
            sn = c / tau;
            b -= c;
            c = 0.0;
        } else {
            // Complex eigenvalues, or real (almost) equal eigenvalues:
            // make the diagonal elements equal.
            let mut count = 0;
            let mut sigma = b + c;
            loop {
                count += 1;
                scale = temp.abs().max(sigma.abs());
                if scale >= safmx2 {
                    sigma *= safmn2;
                    temp *= safmn2;
                    if count <= 20 {
                        continue;
                    }
                }
                if scale <= safmn2 {
                    sigma *= safmx2;
                    temp *= safmx2;
                    if count <= 20 {
                        continue;
                    }
                }
                break;
            }
            p = 0.5 * temp;
            let mut tau = crate::math::hypot(sigma, temp);
            let mut cs1 = (0.5 * (1.0 + sigma.abs() / tau)).sqrt();
            let mut sn1 = -(p / (tau * cs1)) * sign(1.0, sigma);
            // [aa bb; cc dd] = [a b; c d] [cs1 −sn1; sn1 cs1]
            let aa = a * cs1 + b * sn1;
            let bb = -a * sn1 + b * cs1;
            let cc = c * cs1 + d * sn1;
            let dd = -c * sn1 + d * cs1;
            // [a b; c d] = [cs1 sn1; −sn1 cs1] [aa bb; cc dd]
            a = aa * cs1 + cc * sn1;
            b = bb * cs1 + dd * sn1;
            c = -aa * sn1 + cc * cs1;
            d = -bb * sn1 + dd * cs1;
            temp = 0.5 * (a + d);
            a = temp;
            d = temp;
            if c != 0.0 {
                if b != 0.0 {
                    if sign(1.0, b) == sign(1.0, c) {
                        // Real eigenvalues: reduce to upper triangular form.
                        let sab = b.abs().sqrt();
                        let sac = c.abs().sqrt();
                        p = sign(sab * sac, c);
                        tau = 1.0 / (b + c).abs().sqrt();
                        a = temp + p;
                        d = temp - p;
                        b -= c;
                        c = 0.0;
                        let cs2 = sab * tau;
                        let sn2 = sac * tau;
                        let t = cs1 * cs2 - sn1 * sn2;
                        sn1 = cs1 * sn2 + sn1 * cs2;
                        cs1 = t;
                    }
                } else {
                    b = -c;
                    c = 0.0;
                    let t = cs1;
                    cs1 = -sn1;
                    sn1 = t;
                }
            }
            cs = cs1;
            sn = sn1;
        }
    }
    let (rt1i, rt2i) = if c == 0.0 {
        (0.0, 0.0)
    } else {
        let im = b.abs().sqrt() * c.abs().sqrt();
        (im, -im)
    };
    Lanv2 {
        a,
        b,
        c,
        d,
        rt1r: a,
        rt1i,
        rt2r: d,
        rt2i,
        cs,
        sn,
    }
}

/// Standardise the 2×2 diagonal block starting at `j` of the quasi-triangular
/// `t` with `dlanv2` and apply the rotation to the rest of `t` and to `z`
/// (the tail of `dlahqr` and of `dlaexc`).
pub(super) fn standardize_block(t: &mut [f64], z: &mut [f64], n: usize, j: usize) {
    let r = lanv2(
        t[j + j * n],
        t[j + (j + 1) * n],
        t[j + 1 + j * n],
        t[j + 1 + (j + 1) * n],
    );
    t[j + j * n] = r.a;
    t[j + (j + 1) * n] = r.b;
    t[j + 1 + j * n] = r.c;
    t[j + 1 + (j + 1) * n] = r.d;
    if j + 2 < n {
        rot_rows(t, n, j, j + 1, j + 2..n, r.cs, r.sn);
    }
    rot_cols(t, n, j, j + 1, j, r.cs, r.sn);
    rot_cols(z, n, j, j + 1, n, r.cs, r.sn);
    let _ = (r.rt1r, r.rt1i, r.rt2r, r.rt2i);
}
