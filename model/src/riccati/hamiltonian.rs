//! The Schur route: symplectic balancing, the ordered real Schur form of the Hamiltonian and
//! X = U₂₁U₁₁⁻¹ through a pivoted LU with a condition check.

#![allow(clippy::needless_range_loop)]

use super::*;

/// Symplectic diagonal balancing (powers of two) of H = [[Â, −G], [−Q̂, −Âᵀ]]: scaling d_i
/// by f multiplies Â's column i and Q̂'s row/column i by f and divides Â's row i and G's
/// row/column i by f; iterate until the two sides balance (Parlett–Reinsch, Benner 2001).
///
/// Every d_i is a power of two, so d_i/d_j and 1/(d_i d_j) are exact, and the divisions of
/// [`symplectic_balance_reference`] become products with exact reciprocals of the absolute
/// entries, taken once: the same bits, without a division per entry and sweep. Should a d_i
/// leave the range where its reciprocal is exact, the reference does the whole balancing.
pub(super) fn symplectic_balance(a: &Cm, g: &Cm, q: &Cm) -> Vec<f64> {
    const LIMIT: f64 = 1e150;
    let n = a.r;
    // Column i of |Â| and |Q̂| and row i of |Â| and |G|, each contiguous.
    let abs = |m: &Cm| m.v.iter().map(|v| v.abs()).collect::<Vec<f64>>();
    let abs_t = |m: &Cm| {
        (0..n * n)
            .map(|k| m.v[(k / n) + (k % n) * n].abs())
            .collect::<Vec<f64>>()
    };
    let (a_col, q_col, a_row, g_row) = (abs(a), abs(q), abs_t(a), abs_t(g));
    let mut d = vec![1.0f64; n];
    let mut inv = vec![1.0f64; n];
    for _sweep in 0..60 {
        let mut changed = false;
        for i in 0..n {
            let mut c = 0.0; // scales with f
            let mut r = 0.0; // scales with 1/f
            let (di, ii) = (d[i], inv[i]);
            let (ac, qc) = (&a_col[i * n..(i + 1) * n], &q_col[i * n..(i + 1) * n]);
            let (ar, gr) = (&a_row[i * n..(i + 1) * n], &g_row[i * n..(i + 1) * n]);
            for j in 0..n {
                let (dj, ij) = (d[j], inv[j]);
                if j != i {
                    c += ac[j] * di * ij;
                    r += ar[j] * dj * ii;
                }
                c += qc[j] * di * dj;
                r += gr[j] * (ii * ij);
            }
            if c == 0.0 || r == 0.0 || !c.is_finite() || !r.is_finite() {
                continue;
            }
            let (e, f) = nearest_power_of_two((r / c).sqrt());
            if e == 0.0 {
                continue;
            }
            if c * f + r / f < 0.95 * (c + r) {
                d[i] *= f;
                if !(d[i] < LIMIT && d[i] > 1.0 / LIMIT) {
                    return symplectic_balance_reference(a, g, q);
                }
                inv[i] = 1.0 / d[i];
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    d
}

/// (round(log₂ f), 2^that) exactly as libm's log2, round and pow give them for f > 0 (the
/// balancing's scaling step), from the exponent bits: log₂ f rounds up when the mantissa is
/// above √2. Within a few ulps of that midpoint libm's own rounding of E + log₂ m decides, so
/// there (and for zero, subnormal or non-finite f) this asks libm.
pub(super) fn nearest_power_of_two(f: f64) -> (f64, f64) {
    let bits = f.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i64;
    if f > 0.0 && biased > 0 && biased < 0x7ff {
        let m = f64::from_bits((bits & ((1u64 << 52) - 1)) | (1023u64 << 52));
        let e0 = biased - 1023;
        // log₂ m − ½ ≈ (m − √2)/(√2 ln 2); the sum E + log₂ m is rounded at ulp(|E|).
        if (m - std::f64::consts::SQRT_2).abs() > (e0.abs() as f64 + 1.0) * 1e-15 {
            let e = e0 + i64::from(m > std::f64::consts::SQRT_2);
            if (-1022..=1023).contains(&e) {
                // round(−0.4) is −0: a value below 1 that rounds to the exponent 0.
                let ef = if e == 0 && f < 1.0 { -0.0 } else { e as f64 };
                return (ef, f64::from_bits(((e + 1023) as u64) << 52));
            }
        }
    }
    let e = crate::math::log2(f).round();
    (e, crate::math::pow(2.0, e))
}

/// [`symplectic_balance`] as written first: the definition its fast form must equal bit for bit
/// (tested), and its fallback for extreme scalings.
pub(super) fn symplectic_balance_reference(a: &Cm, g: &Cm, q: &Cm) -> Vec<f64> {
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
            let e = crate::math::log2(f).round();
            if e == 0.0 {
                continue;
            }
            let f = crate::math::pow(2.0, e);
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
pub(super) fn hamiltonian_solution(a: &Cm, g: &Cm, q: &Cm) -> Result<Cm, CareError> {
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

/// LU factorisation with partial pivoting, P A = L U (L unit lower, both stored in `lu`).
pub(super) struct Lu {
    pub(super) lu: Cm,
    pub(super) perm: Vec<usize>,
}

impl Lu {
    pub(super) fn new(a: &Cm) -> Lu {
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
    pub(super) fn inverse(&self) -> Cm {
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
    pub(super) fn solve_transpose(&self, b: &Cm) -> Cm {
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
