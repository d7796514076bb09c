//! Reordering: swapping adjacent diagonal blocks (`dlasy2`, `dlaexc`, `dtrexc`).

#![allow(clippy::needless_range_loop)]

use super::*;

// ---------------------------------------------------------------------------
// dlasy2
// ---------------------------------------------------------------------------

/// Port of `dlasy2` with LTRANL = LTRANR = false: solves the tiny Sylvester
/// equation `TL X + isgn X TR = scale B` (orders `n1, n2 ∈ {1, 2}`) by
/// Gaussian elimination with complete pivoting, perturbing tiny pivots to
/// `smin` and scaling the right-hand side to avoid overflow.
///
/// Matrices are 2×2 column-major arrays (`[m11, m21, m12, m22]`); returns
/// `(scale, X, xnorm, perturbed)`.
pub(super) fn lasy2(
    isgn: f64,
    n1: usize,
    n2: usize,
    tl: &[f64; 4],
    tr: &[f64; 4],
    b: &[f64; 4],
) -> (f64, [f64; 4], f64, bool) {
    const LOCU12: [usize; 4] = [2, 3, 0, 1];
    const LOCL21: [usize; 4] = [1, 0, 3, 2];
    const LOCU22: [usize; 4] = [3, 2, 1, 0];
    const XSWPIV: [bool; 4] = [false, false, true, true];
    const BSWPIV: [bool; 4] = [false, true, false, true];
    let eps = ULP;
    let smlnum = SAFMIN / eps;
    let sgn = isgn;
    let mut info = false;
    let mut x = [0.0f64; 4];
    // Element accessors (column-major 2×2).
    let g = |m: &[f64; 4], r: usize, c: usize| m[r + 2 * c];

    if n1 == 1 && n2 == 1 {
        let mut tau1 = g(tl, 0, 0) + sgn * g(tr, 0, 0);
        let mut bet = tau1.abs();
        if bet <= smlnum {
            tau1 = smlnum;
            bet = smlnum;
            info = true;
        }
        let mut scale = 1.0;
        let gam = g(b, 0, 0).abs();
        if smlnum * gam > bet {
            scale = 1.0 / gam;
        }
        x[0] = (g(b, 0, 0) * scale) / tau1;
        return (scale, x, x[0].abs(), info);
    }

    if n1 + n2 == 3 {
        // 1×2 or 2×1: an equivalent 2×2 linear system.
        let mut tmp = [0.0f64; 4];
        let mut btmp = [0.0f64; 2];
        let smin;
        if n1 == 1 {
            // TL11 [X11 X12] + isgn [X11 X12] TR = [B11 B12]
            smin = (eps
                * g(tl, 0, 0)
                    .abs()
                    .max(g(tr, 0, 0).abs())
                    .max(g(tr, 0, 1).abs())
                    .max(g(tr, 1, 0).abs())
                    .max(g(tr, 1, 1).abs()))
            .max(smlnum);
            tmp[0] = g(tl, 0, 0) + sgn * g(tr, 0, 0);
            tmp[3] = g(tl, 0, 0) + sgn * g(tr, 1, 1);
            tmp[1] = sgn * g(tr, 0, 1);
            tmp[2] = sgn * g(tr, 1, 0);
            btmp[0] = g(b, 0, 0);
            btmp[1] = g(b, 0, 1);
        } else {
            // TL [X11; X21] + isgn [X11; X21] TR11 = [B11; B21]
            smin = (eps
                * g(tr, 0, 0)
                    .abs()
                    .max(g(tl, 0, 0).abs())
                    .max(g(tl, 0, 1).abs())
                    .max(g(tl, 1, 0).abs())
                    .max(g(tl, 1, 1).abs()))
            .max(smlnum);
            tmp[0] = g(tl, 0, 0) + sgn * g(tr, 0, 0);
            tmp[3] = g(tl, 1, 1) + sgn * g(tr, 0, 0);
            tmp[1] = g(tl, 1, 0);
            tmp[2] = g(tl, 0, 1);
            btmp[0] = g(b, 0, 0);
            btmp[1] = g(b, 1, 0);
        }
        // Solve the 2×2 system with complete pivoting (IDAMAX: first max).
        let mut ipiv = 0;
        for k in 1..4 {
            if tmp[k].abs() > tmp[ipiv].abs() {
                ipiv = k;
            }
        }
        let mut u11 = tmp[ipiv];
        if u11.abs() <= smin {
            info = true;
            u11 = smin;
        }
        let u12 = tmp[LOCU12[ipiv]];
        let l21 = tmp[LOCL21[ipiv]] / u11;
        let mut u22 = tmp[LOCU22[ipiv]] - u12 * l21;
        let xswap = XSWPIV[ipiv];
        let bswap = BSWPIV[ipiv];
        if u22.abs() <= smin {
            info = true;
            u22 = smin;
        }
        if bswap {
            let temp = btmp[1];
            btmp[1] = btmp[0] - l21 * temp;
            btmp[0] = temp;
        } else {
            btmp[1] -= l21 * btmp[0];
        }
        let mut scale = 1.0;
        if (2.0 * smlnum) * btmp[1].abs() > u22.abs() || (2.0 * smlnum) * btmp[0].abs() > u11.abs()
        {
            scale = 0.5 / btmp[0].abs().max(btmp[1].abs());
            btmp[0] *= scale;
            btmp[1] *= scale;
        }
        let mut x2 = [0.0f64; 2];
        x2[1] = btmp[1] / u22;
        x2[0] = btmp[0] / u11 - (u12 / u11) * x2[1];
        if xswap {
            x2.swap(0, 1);
        }
        x[0] = x2[0];
        let xnorm;
        if n1 == 1 {
            x[2] = x2[1]; // X(1,2)
            xnorm = x[0].abs() + x[2].abs();
        } else {
            x[1] = x2[1]; // X(2,1)
            xnorm = x[0].abs().max(x[1].abs());
        }
        return (scale, x, xnorm, info);
    }

    // 2×2: equivalent 4×4 system, complete pivoting.
    let mut smin = g(tr, 0, 0)
        .abs()
        .max(g(tr, 0, 1).abs())
        .max(g(tr, 1, 0).abs())
        .max(g(tr, 1, 1).abs());
    smin = smin
        .max(g(tl, 0, 0).abs())
        .max(g(tl, 0, 1).abs())
        .max(g(tl, 1, 0).abs())
        .max(g(tl, 1, 1).abs());
    smin = (eps * smin).max(smlnum);
    // t16[r][c], row-major here for readability.
    let mut t16 = [[0.0f64; 4]; 4];
    t16[0][0] = g(tl, 0, 0) + sgn * g(tr, 0, 0);
    t16[1][1] = g(tl, 1, 1) + sgn * g(tr, 0, 0);
    t16[2][2] = g(tl, 0, 0) + sgn * g(tr, 1, 1);
    t16[3][3] = g(tl, 1, 1) + sgn * g(tr, 1, 1);
    t16[0][1] = g(tl, 0, 1);
    t16[1][0] = g(tl, 1, 0);
    t16[2][3] = g(tl, 0, 1);
    t16[3][2] = g(tl, 1, 0);
    t16[0][2] = sgn * g(tr, 1, 0);
    t16[1][3] = sgn * g(tr, 1, 0);
    t16[2][0] = sgn * g(tr, 0, 1);
    t16[3][1] = sgn * g(tr, 0, 1);
    let mut btmp = [g(b, 0, 0), g(b, 1, 0), g(b, 0, 1), g(b, 1, 1)];
    let mut jpiv = [0usize; 4];
    for i in 0..3 {
        let mut xmax = 0.0;
        let (mut ipsv, mut jpsv) = (i, i);
        for ip in i..4 {
            for jp in i..4 {
                if t16[ip][jp].abs() >= xmax {
                    xmax = t16[ip][jp].abs();
                    ipsv = ip;
                    jpsv = jp;
                }
            }
        }
        if ipsv != i {
            t16.swap(ipsv, i);
            btmp.swap(ipsv, i);
        }
        if jpsv != i {
            for row in t16.iter_mut() {
                row.swap(jpsv, i);
            }
        }
        jpiv[i] = jpsv;
        if t16[i][i].abs() < smin {
            info = true;
            t16[i][i] = smin;
        }
        for j in i + 1..4 {
            t16[j][i] /= t16[i][i];
            btmp[j] -= t16[j][i] * btmp[i];
            for k in i + 1..4 {
                t16[j][k] -= t16[j][i] * t16[i][k];
            }
        }
    }
    if t16[3][3].abs() < smin {
        info = true;
        t16[3][3] = smin;
    }
    let mut scale = 1.0;
    if (0..4).any(|k| (8.0 * smlnum) * btmp[k].abs() > t16[k][k].abs()) {
        scale = 0.125 / btmp.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        btmp.iter_mut().for_each(|v| *v *= scale);
    }
    let mut tmp = [0.0f64; 4];
    for i in 0..4 {
        let k = 3 - i;
        let temp = 1.0 / t16[k][k];
        tmp[k] = btmp[k] * temp;
        for j in k + 1..4 {
            tmp[k] -= (temp * t16[k][j]) * tmp[j];
        }
    }
    for i in 0..3 {
        let k = 2 - i;
        if jpiv[k] != k {
            tmp.swap(k, jpiv[k]);
        }
    }
    x[0] = tmp[0];
    x[1] = tmp[1];
    x[2] = tmp[2];
    x[3] = tmp[3];
    let xnorm = (tmp[0].abs() + tmp[2].abs()).max(tmp[1].abs() + tmp[3].abs());
    (scale, x, xnorm, info)
}

// ---------------------------------------------------------------------------
// dlaexc / dtrexc
// ---------------------------------------------------------------------------

/// Port of `dlaexc` with WANTQ = true: swaps the adjacent diagonal blocks
/// `T11` (order `n1`, starting at row `j1`) and `T22` (order `n2`) of the
/// quasi-triangular `t` by an orthogonal similarity, updating `z`.
///
/// For swaps involving a 2×2 block the Sylvester equation
/// `T11 X − X T22 = scale T12` is solved with `dlasy2`, the swap is first
/// performed on a local copy, and it is rejected (`Err(())`, `t` and `z`
/// untouched) if LAPACK's weak stability test fails: the entries that should
/// become zero exceed `max(10 eps ‖D‖_max, smlnum)`. In addition the strong
/// test of `dtgex2` is applied (the swapped block transformed back must
/// reproduce the original block to `max(20 eps ‖D‖_F, smlnum)`), which
/// guards against an inaccurate `X` that the weak test would not see.
pub(super) fn laexc(
    t: &mut [f64],
    z: &mut [f64],
    n: usize,
    j1: usize,
    n1: usize,
    n2: usize,
) -> Result<(), ()> {
    if n == 0 || n1 == 0 || n2 == 0 || j1 + n1 + n2 > n {
        return Ok(());
    }
    let j2 = j1 + 1;
    let j3 = j1 + 2;
    let j4 = j1 + 3;
    let ix = |r: usize, c: usize| r + c * n;

    if n1 == 1 && n2 == 1 {
        // Swap two 1×1 blocks with a single rotation.
        let t11 = t[ix(j1, j1)];
        let t22 = t[ix(j2, j2)];
        let (cs, sn, _) = lartg(t[ix(j1, j2)], t22 - t11);
        if j3 < n {
            rot_rows(t, n, j1, j2, j3..n, cs, sn);
        }
        rot_cols(t, n, j1, j2, j1, cs, sn);
        t[ix(j1, j1)] = t22;
        t[ix(j2, j2)] = t11;
        rot_cols(z, n, j1, j2, n, cs, sn);
        return Ok(());
    }

    // Copy the diagonal block of order n1+n2 to the local 4×4 array d.
    let nd = n1 + n2;
    let mut d = [0.0f64; 16];
    for c in 0..nd {
        for r in 0..nd {
            d[r + 4 * c] = t[ix(j1 + r, j1 + c)];
        }
    }
    let d0 = d;
    let dnorm = d.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let dnorm_f = d.iter().map(|v| v * v).sum::<f64>().sqrt();
    let eps = ULP;
    let smlnum = SAFMIN / eps;
    let thresh = (10.0 * eps * dnorm).max(smlnum);
    let thresh_strong = (20.0 * eps * dnorm_f).max(smlnum);

    // Solve T11 X − X T22 = scale T12.
    let mut tl = [0.0f64; 4];
    let mut tr = [0.0f64; 4];
    let mut b = [0.0f64; 4];
    for c in 0..n1 {
        for r in 0..n1 {
            tl[r + 2 * c] = d[r + 4 * c];
        }
    }
    for c in 0..n2 {
        for r in 0..n2 {
            tr[r + 2 * c] = d[n1 + r + 4 * (n1 + c)];
        }
    }
    for c in 0..n2 {
        for r in 0..n1 {
            b[r + 2 * c] = d[r + 4 * (n1 + c)];
        }
    }
    let (scale, x, _xnorm, _perturbed) = lasy2(-1.0, n1, n2, &tl, &tr, &b);
    let xg = |r: usize, c: usize| x[r + 2 * c];

    // Strong test: transform the swapped block back and compare.
    let strong_ok = |back: &[f64; 16]| -> bool {
        let mut s = 0.0;
        for k in 0..16 {
            let e = back[k] - d0[k];
            s += e * e;
        }
        let r = s.sqrt();
        r.is_finite() && r <= thresh_strong
    };

    match (n1, n2) {
        (1, 2) => {
            // Reflector H with (scale, X11, X12) H = (0, 0, *).
            let mut u = [scale, xg(0, 0), xg(0, 1)];
            let (_beta, tau) = larfg(u[2], &mut u[..2]);
            u[2] = 1.0;
            let t11 = t[ix(j1, j1)];
            // Perform the swap provisionally on d.
            larfx_left(&mut d, 4, 0, 0, 3, &u, tau);
            larfx_right3(&mut d, 4, 3, 0, &u, tau);
            // Weak test.
            if d[2].abs().max(d[2 + 4].abs()).max((d[2 + 8] - t11).abs()) > thresh {
                return Err(());
            }
            let mut back = d;
            back[2] = 0.0;
            back[2 + 4] = 0.0;
            back[2 + 8] = t11;
            larfx_left(&mut back, 4, 0, 0, 3, &u, tau);
            larfx_right3(&mut back, 4, 3, 0, &u, tau);
            if !strong_ok(&back) {
                return Err(());
            }
            // Accept: apply to the whole of T and Z.
            larfx_left(t, n, j1, j1, n - j1, &u, tau);
            larfx_right3(t, n, j2 + 1, j1, &u, tau);
            t[ix(j3, j1)] = 0.0;
            t[ix(j3, j2)] = 0.0;
            t[ix(j3, j3)] = t11;
            larfx_right3(z, n, n, j1, &u, tau);
        }
        (2, 1) => {
            // Reflector H with H (−X11, −X21, scale)ᵀ = (*, 0, 0)ᵀ.
            let mut u = [-xg(0, 0), -xg(1, 0), scale];
            let (_beta, tau) = larfg(u[0], &mut u[1..]);
            u[0] = 1.0;
            let t33 = t[ix(j3, j3)];
            larfx_left(&mut d, 4, 0, 0, 3, &u, tau);
            larfx_right3(&mut d, 4, 3, 0, &u, tau);
            if d[1].abs().max(d[2].abs()).max((d[0] - t33).abs()) > thresh {
                return Err(());
            }
            let mut back = d;
            back[1] = 0.0;
            back[2] = 0.0;
            back[0] = t33;
            larfx_left(&mut back, 4, 0, 0, 3, &u, tau);
            larfx_right3(&mut back, 4, 3, 0, &u, tau);
            if !strong_ok(&back) {
                return Err(());
            }
            larfx_right3(t, n, j3 + 1, j1, &u, tau);
            larfx_left(t, n, j1, j2, n - j1 - 1, &u, tau);
            t[ix(j1, j1)] = t33;
            t[ix(j2, j1)] = 0.0;
            t[ix(j3, j1)] = 0.0;
            larfx_right3(z, n, n, j1, &u, tau);
        }
        _ => {
            // (2, 2): reflectors H1, H2 with
            // H2 H1 [−X; scale I] = [*; 0].
            let mut u1 = [-xg(0, 0), -xg(1, 0), scale];
            let (_b1, tau1) = larfg(u1[0], &mut u1[1..]);
            u1[0] = 1.0;
            let temp = -tau1 * (xg(0, 1) + u1[1] * xg(1, 1));
            let mut u2 = [-temp * u1[1] - xg(1, 1), -temp * u1[2], scale];
            let (_b2, tau2) = larfg(u2[0], &mut u2[1..]);
            u2[0] = 1.0;
            larfx_left(&mut d, 4, 0, 0, 4, &u1, tau1);
            larfx_right3(&mut d, 4, 4, 0, &u1, tau1);
            larfx_left(&mut d, 4, 1, 0, 4, &u2, tau2);
            larfx_right3(&mut d, 4, 4, 1, &u2, tau2);
            if d[2]
                .abs()
                .max(d[2 + 4].abs())
                .max(d[3].abs())
                .max(d[3 + 4].abs())
                > thresh
            {
                return Err(());
            }
            let mut back = d;
            back[2] = 0.0;
            back[2 + 4] = 0.0;
            back[3] = 0.0;
            back[3 + 4] = 0.0;
            larfx_left(&mut back, 4, 1, 0, 4, &u2, tau2);
            larfx_right3(&mut back, 4, 4, 1, &u2, tau2);
            larfx_left(&mut back, 4, 0, 0, 4, &u1, tau1);
            larfx_right3(&mut back, 4, 4, 0, &u1, tau1);
            if !strong_ok(&back) {
                return Err(());
            }
            larfx_left(t, n, j1, j1, n - j1, &u1, tau1);
            larfx_right3(t, n, j4 + 1, j1, &u1, tau1);
            larfx_left(t, n, j2, j1, n - j1, &u2, tau2);
            larfx_right3(t, n, j4 + 1, j2, &u2, tau2);
            t[ix(j3, j1)] = 0.0;
            t[ix(j3, j2)] = 0.0;
            t[ix(j4, j1)] = 0.0;
            t[ix(j4, j2)] = 0.0;
            larfx_right3(z, n, n, j1, &u1, tau1);
            larfx_right3(z, n, n, j2, &u2, tau2);
        }
    }

    if n2 == 2 {
        // Standardise the new 2×2 block T11.
        standardize_block(t, z, n, j1);
    }
    if n1 == 2 {
        // Standardise the new 2×2 block T22.
        standardize_block(t, z, n, j1 + n2);
    }
    Ok(())
}

/// Upward half of `dtrexc` (COMPQ = 'V'): moves the diagonal block starting
/// at row `ifst` up to row `ilst < ifst` by a sequence of adjacent swaps,
/// handling 2×2 blocks that split into two 1×1 blocks along the way.
/// Returns `Err(here)` (the current position of the block) if a swap was
/// rejected; `t`/`z` then hold a valid, partially reordered Schur form.
pub(super) fn trexc_up(
    t: &mut [f64],
    z: &mut [f64],
    n: usize,
    ifst: usize,
    ilst: usize,
) -> Result<(), usize> {
    let sub = |t: &[f64], r: usize| t[r + (r - 1) * n] != 0.0; // T(r, r-1) ≠ 0
    let mut ifst = ifst;
    if ifst > 0 && sub(t, ifst) {
        ifst -= 1;
    }
    let mut nbf = if ifst + 1 < n && sub(t, ifst + 1) {
        2
    } else {
        1
    };
    let mut ilst = ilst;
    if ilst > 0 && sub(t, ilst) {
        ilst -= 1;
    }
    if ifst <= ilst {
        return Ok(());
    }
    let mut here = ifst;
    loop {
        if nbf == 1 || nbf == 2 {
            // Current block is 1×1 or 2×2: swap it with the block above.
            let nbnext = if here >= 2 && sub(t, here - 1) { 2 } else { 1 };
            laexc(t, z, n, here - nbnext, nbnext, nbf).map_err(|_| here)?;
            here -= nbnext;
            // Test if the 2×2 block broke into two 1×1 blocks.
            if nbf == 2 && !sub(t, here + 1) {
                nbf = 3;
            }
        } else {
            // Current block consists of two 1×1 blocks, each of which must be
            // swapped individually.
            let mut nbnext = if here >= 2 && sub(t, here - 1) { 2 } else { 1 };
            laexc(t, z, n, here - nbnext, nbnext, 1).map_err(|_| here)?;
            if nbnext == 1 {
                // Swap two 1×1 blocks, no problems possible.
                let _ = laexc(t, z, n, here, nbnext, 1);
                here -= 1;
            } else {
                // Recompute nbnext in case the 2×2 block split.
                if !sub(t, here) {
                    nbnext = 1;
                }
                if nbnext == 2 {
                    laexc(t, z, n, here - 1, 2, 1).map_err(|_| here)?;
                } else {
                    let _ = laexc(t, z, n, here, 1, 1);
                    let _ = laexc(t, z, n, here - 1, 1, 1);
                }
                here -= 2;
            }
        }
        if here <= ilst {
            return Ok(());
        }
    }
}
