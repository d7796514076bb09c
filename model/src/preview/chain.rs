//! The preview design on a finite road model (SPEC §19): each front track the first-order
//! ISO track, its delays by a chain of Padé(6,6) sections, and the feedforward gain K_r from
//! the Sylvester equation M X_r + X_r A_r + W C_r = 0 (M = A_clᵀ), K_r = R̃⁻¹ (Bᵀ X_r + N_q C_r).
//!
//! This is the textbook route (the LQR of the car augmented with the road model), kept to check
//! the exact-delay design of the parent module: as the sections get shorter its feedforward and
//! every RMS converge to the exact one, and for a short chain K_r equals the augmented CARE's.
//! A single high-order Padé would not do: it is accurate only well below the stator/rotor
//! modes near 80–90 Hz, which a chain of short sections resolves.

use super::{Lanes, PreviewBase, PreviewRoad};
use crate::linalg::fma::{product, product_tn};
use crate::linalg::LinalgError;
use crate::model::N_U;
use faer::linalg::solvers::Solve;
use faer::Mat;
use rustfft::num_complex::Complex64 as C;

/// Padé order of one section.
pub const ORDER: usize = 6;

/// A Padé(6,6) approximant of e^{−x}, realised in x (delay 1) with a balanced companion
/// form: (A, B, C, D), A 6×6.
#[derive(Debug, Clone)]
pub struct Section {
    pub a: [[f64; ORDER]; ORDER],
    pub b: [f64; ORDER],
    pub c: [f64; ORDER],
    pub d: f64,
}

impl Section {
    /// D(x) = Σ c_k x^k with c_k = (2p − k)! p! / ((2p)! k! (p − k)!), N(x) = D(−x): the
    /// companion form of N/D (monic), with state i scaled by γ^{−i}, γ = a₀^{1/p}, which brings
    /// the companion's entries from 1..6.7e5 to about 1..42.
    pub fn pade() -> Section {
        let p = ORDER;
        let fact = |k: usize| (1..=k).map(|i| i as f64).product::<f64>();
        let c: Vec<f64> = (0..=p)
            .map(|k| fact(2 * p - k) * fact(p) / (fact(2 * p) * fact(k) * fact(p - k)))
            .collect();
        let a: Vec<f64> = (0..p).map(|k| c[k] / c[p]).collect();
        // N − D (monic): −2 a_k on the odd powers; D₁ = (−1)^p = 1.
        let beta: Vec<f64> = (0..p)
            .map(|k| if k % 2 == 1 { -2.0 * a[k] } else { 0.0 })
            .collect();
        let g = a[0].powf(1.0 / p as f64);
        // z_i = γ^{−i} x_i: ż_i = γ z_{i+1}; ż_{p−1} = −Σ a_k γ^{k−p+1} z_k + γ^{−(p−1)} u;
        // y = Σ β_k γ^k z_k + u.
        let mut am = [[0.0; ORDER]; ORDER];
        for i in 0..p - 1 {
            am[i][i + 1] = g;
        }
        for k in 0..p {
            am[p - 1][k] = -a[k] * g.powi(k as i32 - (p as i32 - 1));
        }
        let mut b = [0.0; ORDER];
        b[p - 1] = g.powi(-(p as i32 - 1));
        let cv = std::array::from_fn(|k| beta[k] * g.powi(k as i32));
        Section {
            a: am,
            b,
            c: cv,
            d: if p.is_multiple_of(2) { 1.0 } else { -1.0 },
        }
    }

    /// (s_state, P) at s = jω for a section of delay `t`: the state's response to a unit
    /// input, (jωI − A/t)⁻¹ B/t, and the section's transfer P = C s_state + D.
    pub fn response(&self, w: f64, t: f64) -> ([C; ORDER], C) {
        let mut m: Vec<Vec<C>> = (0..ORDER)
            .map(|i| {
                (0..ORDER)
                    .map(|j| {
                        let diag = if i == j {
                            C::new(0.0, w)
                        } else {
                            C::new(0.0, 0.0)
                        };
                        diag - C::new(self.a[i][j] / t, 0.0)
                    })
                    .collect()
            })
            .collect();
        let mut rhs: Vec<C> = self.b.iter().map(|b| C::new(b / t, 0.0)).collect();
        // Gaussian elimination with partial pivoting (6×6).
        for col in 0..ORDER {
            let piv = (col..ORDER)
                .max_by(|&i, &j| m[i][col].norm().total_cmp(&m[j][col].norm()))
                .expect("rows");
            m.swap(col, piv);
            rhs.swap(col, piv);
            for r in col + 1..ORDER {
                let f = m[r][col] / m[col][col];
                for c in col..ORDER {
                    let v = m[col][c];
                    m[r][c] -= f * v;
                }
                let v = rhs[col];
                rhs[r] -= f * v;
            }
        }
        let mut x = [C::new(0.0, 0.0); ORDER];
        for i in (0..ORDER).rev() {
            let mut s = rhs[i];
            for j in i + 1..ORDER {
                s -= m[i][j] * x[j];
            }
            x[i] = s / m[i][i];
        }
        let p = x
            .iter()
            .zip(&self.c)
            .fold(C::new(self.d, 0.0), |acc, (xi, ci)| acc + xi * *ci);
        (x, p)
    }
}

/// The controller's road model of one track: the source p (the road t_p ahead of the front
/// axle, or at the front axle), then `ahead` sections of t_p/ahead each (to the front wheel)
/// and `rear` sections of τ/rear each (to the rear wheel).
#[derive(Debug, Clone)]
pub struct TrackModel {
    pub section: Section,
    pub ahead: usize,
    pub rear: usize,
    pub t_ahead: f64,
    pub t_rear: f64,
    pub alpha: f64,
}

impl TrackModel {
    /// `per_tau` sections per τ, and as many of about the same length over t_p.
    pub fn new(road: &PreviewRoad, per_tau: usize) -> TrackModel {
        let rear = per_tau.max(1);
        let ahead = if road.ahead > 0.0 {
            ((per_tau as f64 * road.ahead / road.tau).ceil() as usize).max(1)
        } else {
            0
        };
        TrackModel {
            section: Section::pade(),
            ahead,
            rear,
            t_ahead: if ahead > 0 {
                road.ahead / ahead as f64
            } else {
                0.0
            },
            t_rear: road.tau / rear as f64,
            alpha: road.alpha,
        }
    }

    /// States of one track: p and ORDER per section.
    pub fn n(&self) -> usize {
        1 + ORDER * (self.ahead + self.rear)
    }

    /// (A_t, C_t): the track's dynamics (the source's white driving noise aside) and its two
    /// outputs, the road at the front wheel (row 0) and at the rear wheel (row 1).
    pub fn matrices(&self) -> (Mat<f64>, Mat<f64>) {
        let n = self.n();
        let mut a = Mat::<f64>::zeros(n, n);
        let mut c = Mat::<f64>::zeros(2, n);
        a[(0, 0)] = -self.alpha;
        // The current section's input as a row over the states: first the source p.
        let mut y = vec![0.0; n];
        y[0] = 1.0;
        if self.ahead == 0 {
            for j in 0..n {
                c[(0, j)] = y[j];
            }
        }
        let s = &self.section;
        for j in 0..self.ahead + self.rear {
            let t = if j < self.ahead {
                self.t_ahead
            } else {
                self.t_rear
            };
            let o = 1 + ORDER * j;
            for r in 0..ORDER {
                for q in 0..ORDER {
                    a[(o + r, o + q)] = s.a[r][q] / t;
                }
                for (q, yq) in y.iter().enumerate() {
                    a[(o + r, q)] += s.b[r] / t * yq;
                }
            }
            // The section's output C s + D y_in.
            let mut next: Vec<f64> = y.iter().map(|v| v * s.d).collect();
            for r in 0..ORDER {
                next[o + r] += s.c[r];
            }
            y = next;
            if j + 1 == self.ahead {
                for q in 0..n {
                    c[(0, q)] = y[q];
                }
            }
        }
        for q in 0..n {
            c[(1, q)] = y[q];
        }
        (a, c)
    }

    /// The track's states at jω for a unit p, [1; s₁; …].
    pub fn states_at(&self, w: f64) -> Vec<C> {
        let mut out = vec![C::new(1.0, 0.0)];
        let mut y = C::new(1.0, 0.0);
        let segs = [(self.ahead, self.t_ahead), (self.rear, self.t_rear)];
        for (count, t) in segs {
            if count == 0 {
                continue;
            }
            let (s, p) = self.section.response(w, t);
            for _ in 0..count {
                out.extend(s.iter().map(|v| v * y));
                y *= p;
            }
        }
        out
    }
}

/// The road model of both tracks: (A_r, C_r) with C_r's rows the four wheels' road heights
/// (front left, front right, rear left, rear right), left track's states first.
pub fn road_model(track: &TrackModel) -> (Mat<f64>, Mat<f64>) {
    let (a, c) = track.matrices();
    let n = track.n();
    let ar = Mat::from_fn(2 * n, 2 * n, |i, j| match (i < n, j < n) {
        (true, true) => a[(i, j)],
        (false, false) => a[(i - n, j - n)],
        _ => 0.0,
    });
    let cr = Mat::from_fn(4, 2 * n, |i, j| {
        // Rows: wheel 1 (FL) = left front, 2 (FR) = right front, 3 (RL), 4 (RR).
        let (track_right, row) = (i % 2 == 1, i / 2);
        match (track_right, j < n) {
            (false, true) => c[(row, j)],
            (true, false) => c[(row, j - n)],
            _ => 0.0,
        }
    });
    (ar, cr)
}

/// The preview feedforward of a design on the chain model: u_ff = −K_r r.
#[derive(Debug, Clone)]
pub struct ChainFeedforward {
    pub track: TrackModel,
    /// K_r (4 × 2 n_t), left track's columns first.
    pub k_r: Mat<f64>,
    /// X_r of the Sylvester equation (n × 2 n_t).
    pub x_r: Mat<f64>,
}

impl ChainFeedforward {
    /// Solves M X_r + X_r A_r + W C_r = 0 by column blocks (A_r is block lower triangular:
    /// each section depends on the ones before it), each block a small Kronecker system.
    pub fn design(
        base: &PreviewBase,
        road: &PreviewRoad,
        per_tau: usize,
    ) -> Result<ChainFeedforward, LinalgError> {
        let track = TrackModel::new(road, per_tau);
        let (ar, cr) = road_model(&track);
        let n = base.n_x();
        let nr = ar.nrows();
        let wc = product(base.w.as_ref(), cr.as_ref());
        let mut x = Mat::<f64>::zeros(n, nr);
        // Column blocks: per track the source, then each section.
        let nt = track.n();
        let mut blocks = Vec::new();
        for t in 0..2 {
            blocks.push((t * nt, 1));
            for j in 0..track.ahead + track.rear {
                blocks.push((t * nt + 1 + ORDER * j, ORDER));
            }
        }
        for &(c0, b) in blocks.iter().rev() {
            // R = −(W C_r)_j − X_{later} A_r[later, j].
            let mut rhs = Mat::from_fn(n, b, |i, j| -wc[(i, c0 + j)]);
            let later = c0 + b;
            if later < nr {
                let xa = product(
                    x.subcols(later, nr - later),
                    ar.submatrix(later, c0, nr - later, b),
                );
                rhs -= xa;
            }
            let big = Mat::from_fn(n * b, n * b, |r, c| {
                let (bc, i) = (r / n, r % n);
                let (bcp, ip) = (c / n, c % n);
                let mut v = if bc == bcp { base.m[(i, ip)] } else { 0.0 };
                if i == ip {
                    v += ar[(c0 + bcp, c0 + bc)];
                }
                v
            });
            let vec = Mat::from_fn(n * b, 1, |r, _| rhs[(r % n, r / n)]);
            let sol = big.partial_piv_lu().solve(&vec);
            for r in 0..n * b {
                x[(r % n, c0 + r / n)] = sol[(r, 0)];
            }
        }
        if !crate::linalg::all_finite(x.as_ref()) {
            return Err(LinalgError::NotFinite);
        }
        let k_r = product(
            base.rinv.as_ref(),
            (product_tn(base.b.as_ref(), x.as_ref()) + product(base.n_q.as_ref(), cr.as_ref()))
                .as_ref(),
        );
        Ok(ChainFeedforward { track, k_r, x_r: x })
    }

    /// F(ω) = −K_r r(ω) from each track's source p (the road t_p ahead), in lanes.
    pub fn at(&self, w: f64) -> Lanes {
        let s = self.track.states_at(w);
        let nt = self.track.n();
        std::array::from_fn(|i| {
            let mut l = C::new(0.0, 0.0);
            let mut r = C::new(0.0, 0.0);
            for (j, sj) in s.iter().enumerate() {
                l -= sj * self.k_r[(i, j)];
                r -= sj * self.k_r[(i, nt + j)];
            }
            [l.re, l.im, r.re, r.im]
        })
    }

    /// F(∞): only the source p feeds through.
    pub fn at_infinity(&self) -> [[f64; 2]; N_U] {
        let nt = self.track.n();
        std::array::from_fn(|i| [-self.k_r[(i, 0)], -self.k_r[(i, nt)]])
    }
}

impl super::Feedforward {
    /// The feedforward of `base` on `road` from the chain of `per_tau` Padé sections per τ
    /// (frequency domain only: for checks of the exact design).
    pub fn chain(
        base: &PreviewBase,
        road: &PreviewRoad,
        per_tau: usize,
    ) -> Result<super::Feedforward, LinalgError> {
        Ok(super::Feedforward {
            road: *road,
            kind: super::Kind::Chain(Box::new(ChainFeedforward::design(base, road, per_tau)?)),
        })
    }
}
