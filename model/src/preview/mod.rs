//! Road preview (SPEC §19, docs/model.md §13): a feedforward from the road ahead, beside the
//! ordinary feedback u = −K x.
//!
//! The rear wheels meet the front wheels' road τ = (l_f + l_r)/v later; with a look-ahead t_p
//! the front wheels' road is known t_p before they reach it too. The LQR on the car augmented
//! with any linear model of that road keeps the car's K (the road states are not controllable
//! by u) and adds u_ff = −R̃⁻¹ (Bᵀ g + N_q q̂), where g(t) = ∫₀^∞ e^{A_clᵀσ} W q̂(t+σ) dσ is the
//! costate's road part, q̂ the road expected over the future and W = X E + CᵀQ D_q − Kᵀ N_q
//! how the road enters the dynamics and the weighted outputs (N_q = D_uᵀ Q D_q). The front
//! track is the controller's first-order ISO track (section 11.2: E[q(t+s)] = e^{−αs} q(t),
//! α = 2π n₀₀ v), left and right independent; the rear is the front delayed by τ exactly.
//! With M = A_clᵀ, E_T = e^{M T} and G = −(M − αI)⁻¹ W, the feedforward from the front
//! heights q_f is, in the frequency domain,
//!
//!   u_ff(jω) = Σ_k e^{−jω d_k} F_k(ω) q_f(jω),  F_k(ω) = −R̃⁻¹ [c_k + Bᵀ (M + jωI)⁻¹ y_k],
//!
//! with three terms (d, c, y): (−t_p, Bᵀ(E_p G_f + E_{p+τ} G_r), E_p W_f + E_{p+τ} W_r),
//! (0, N_f, −W_f) and (τ, N_r, −W_r) (f, r: the front and rear columns); with t_p = 0 the first
//! two merge. This is the exact-delay design: what the chain of Padé sections of [`chain`]
//! converges to, and what hmas evaluates and exports. In the time domain the same
//! feedforward is a kernel over the road samples ahead ([`Taps`]).

pub mod chain;
pub mod stationary;

use crate::config::{PreviewMode, N_OUT};
use crate::control::Weights;
use crate::linalg::expm::expm;
use crate::linalg::fma::{product, product_tn};
use crate::linalg::schur::real_schur;
use crate::linalg::{from_colmajor, to_colmajor, LinalgError};
use crate::math as m;
use crate::model::{Plant, N_U, N_Y};
use crate::riccati::CareSolution;
use faer::linalg::solvers::Solve;
use faer::Mat;
use std::f64::consts::PI;

/// What the controller knows of the road at one speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreviewRoad {
    pub mode: PreviewMode,
    /// Rear-axle delay τ = (l_f + l_r)/v, s.
    pub tau: f64,
    /// Look-ahead before the front axle t_p, s (0 for wheelbase preview).
    pub ahead: f64,
    /// The controller's road model: E[q(t+s)] = e^{−α s} q(t), α = 2π n₀₀ v, 1/s.
    pub alpha: f64,
}

impl PreviewRoad {
    /// The preview of `mode` at speed `v` (m/s) for a car of wheelbase `wheelbase` (m) on a
    /// road of `n_00` (1/m). `None` for no preview; an error names a speed that makes the
    /// preview meaningless.
    pub fn new(
        mode: PreviewMode,
        ahead_s: f64,
        v: f64,
        wheelbase: f64,
        n_00: f64,
    ) -> Result<Option<Self>, String> {
        if mode == PreviewMode::None {
            return Ok(None);
        }
        if !(v.is_finite() && v > 0.1) {
            return Err(format!(
                "road preview needs a speed above 0.1 m/s (got {v} m/s): the rear wheels would never reach the front wheels' road; set preview = \"none\" for this condition"
            ));
        }
        let ahead = match mode {
            PreviewMode::Ahead => ahead_s,
            _ => 0.0,
        };
        Ok(Some(PreviewRoad {
            mode,
            tau: wheelbase / v,
            ahead,
            alpha: 2.0 * PI * n_00 * v,
        }))
    }
}

/// The parts of an LQR design that its preview feedforward needs, independent of the road.
#[derive(Debug, Clone)]
pub struct PreviewBase {
    /// M = A_clᵀ of the design plant.
    m: Mat<f64>,
    /// B_u.
    b: Mat<f64>,
    /// W (n × 4) and N_q (4 × 4), front columns first.
    w: Mat<f64>,
    n_q: Mat<f64>,
    /// R̃⁻¹ (4 × 4).
    rinv: Mat<f64>,
    /// The Schur form of A_cl = Z T Zᵀ: T column-major, its diagonal blocks top to bottom, and
    /// Zᵀ B_u by row.
    t: Vec<f64>,
    z: Mat<f64>,
    blocks: Vec<(usize, usize)>,
    zb: Vec<[f64; N_U]>,
}

impl PreviewBase {
    /// From the design plant, the weights and their checked LQR solution.
    pub fn new(plant: &Plant, w: &Weights, sol: &CareSolution) -> Result<Self, LinalgError> {
        let n = plant.n_x();
        let (q, r) = (&w[..N_OUT], &w[N_OUT..]);
        let e = plant.b_w.subcols(0, 4).to_owned();
        let d_q = plant.d_w.subcols(0, 4).to_owned();
        // Q D_q and Q D_u (Q diagonal).
        let qdq = Mat::from_fn(N_Y, 4, |i, j| q[i] * d_q[(i, j)]);
        let qdu = Mat::from_fn(N_Y, N_U, |i, j| q[i] * plant.d_u[(i, j)]);
        let n_q = product_tn(plant.d_u.as_ref(), qdq.as_ref());
        let mut rt = product_tn(plant.d_u.as_ref(), qdu.as_ref());
        for (i, ri) in r.iter().enumerate() {
            rt[(i, i)] += ri;
        }
        let rinv = rt.partial_piv_lu().solve(Mat::<f64>::identity(N_U, N_U));
        let k = &sol.k;
        let w_mat = product(sol.x.as_ref(), e.as_ref())
            + product_tn(plant.c.as_ref(), qdq.as_ref())
            - product_tn(k.as_ref(), n_q.as_ref());
        let a_cl = &plant.a - product(plant.b_u.as_ref(), k.as_ref());
        let sch = real_schur(&to_colmajor(a_cl.as_ref()), n).map_err(LinalgError::from)?;
        let z = from_colmajor(&sch.z, n, n);
        let zb_m = product_tn(z.as_ref(), plant.b_u.as_ref());
        let zb = (0..n)
            .map(|i| std::array::from_fn(|j| zb_m[(i, j)]))
            .collect();
        let blocks = crate::linalg::lyap::blocks(&sch.t, n);
        let base = PreviewBase {
            m: a_cl.transpose().to_owned(),
            b: plant.b_u.clone(),
            w: w_mat,
            n_q,
            rinv,
            t: sch.t,
            z,
            blocks,
            zb,
        };
        let finite = [&base.w, &base.n_q, &base.rinv]
            .iter()
            .all(|x| crate::linalg::all_finite(x.as_ref()));
        if !finite {
            return Err(LinalgError::NotFinite);
        }
        Ok(base)
    }

    pub fn n_x(&self) -> usize {
        self.m.nrows()
    }

    /// The exact-delay feedforward of this design on `road`.
    pub fn feedforward(&self, road: &PreviewRoad) -> Result<Feedforward, LinalgError> {
        let n = self.n_x();
        let col = |mat: &Mat<f64>, j0: usize| mat.subcols(j0, 2).to_owned();
        let (w_f, w_r) = (col(&self.w, 0), col(&self.w, 2));
        let (n_f, n_r) = (col(&self.n_q, 0), col(&self.n_q, 2));
        // G = −(M − αI)⁻¹ W: the road beyond the preview, as the road model expects it.
        let shifted = Mat::from_fn(n, n, |i, j| {
            self.m[(i, j)] - if i == j { road.alpha } else { 0.0 }
        });
        let g = -shifted.partial_piv_lu().solve(&self.w);
        let (g_f, g_r) = (col(&g, 0), col(&g, 2));
        let e_p = expm((&self.m * road.ahead).as_ref());
        let e_pt = expm((&self.m * (road.ahead + road.tau)).as_ref());
        let bt = |x: &Mat<f64>| product_tn(self.b.as_ref(), x.as_ref());
        let mut terms = Vec::with_capacity(3);
        let beyond =
            bt(&(product(e_p.as_ref(), g_f.as_ref()) + product(e_pt.as_ref(), g_r.as_ref())));
        let y_ahead = product(e_p.as_ref(), w_f.as_ref()) + product(e_pt.as_ref(), w_r.as_ref());
        if road.ahead > 0.0 {
            terms.push((-road.ahead, beyond.clone(), y_ahead));
            terms.push((0.0, n_f.clone(), -&w_f));
        } else {
            // t_p = 0: the W_f parts cancel.
            terms.push((0.0, &beyond + &n_f, product(e_pt.as_ref(), w_r.as_ref())));
        }
        terms.push((road.tau, n_r.clone(), -&w_r));
        let terms: Vec<Term> = terms
            .into_iter()
            .map(|(delay, c, y)| {
                let zy = product_tn(self.z.as_ref(), y.as_ref());
                Term {
                    delay,
                    c: std::array::from_fn(|i| [c[(i, 0)], c[(i, 1)]]),
                    zy: (0..n).map(|r| [zy[(r, 0)], 0.0, zy[(r, 1)], 0.0]).collect(),
                }
            })
            .collect();
        let ok = terms.iter().all(|t| {
            t.c.iter()
                .flatten()
                .chain(t.zy.iter().flatten())
                .all(|v| v.is_finite())
        });
        if !ok {
            return Err(LinalgError::NotFinite);
        }
        Ok(Feedforward {
            road: *road,
            kind: Kind::Exact(Box::new(Exact {
                base: self.clone(),
                terms,
                kernel: Kernel {
                    w_f,
                    w_r,
                    n_f,
                    n_r,
                    beyond,
                },
            })),
        })
    }
}

/// One term e^{−jω d} F(ω) of the exact feedforward: F = −R̃⁻¹ [c + Bᵀ (M + jωI)⁻¹ y].
#[derive(Debug, Clone)]
struct Term {
    delay: f64,
    /// c (4 × 2) by force.
    c: [[f64; 2]; N_U],
    /// Zᵀ y by Schur coordinate, in the lanes (left re, left im, right re, right im).
    zy: Vec<[f64; 4]>,
}

/// What the time-domain kernel needs of the exact design.
#[derive(Debug, Clone)]
struct Kernel {
    w_f: Mat<f64>,
    w_r: Mat<f64>,
    n_f: Mat<f64>,
    n_r: Mat<f64>,
    /// Bᵀ (E_p G_f + E_{p+τ} G_r): the road beyond the preview, on q_f(t + t_p).
    beyond: Mat<f64>,
}

#[derive(Debug, Clone)]
struct Exact {
    base: PreviewBase,
    terms: Vec<Term>,
    kernel: Kernel,
}

#[derive(Debug, Clone)]
enum Kind {
    Exact(Box<Exact>),
    Chain(Box<chain::ChainFeedforward>),
}

/// The preview feedforward of one design on one road: u_ff = F(q_f ahead). The lanes of every
/// frequency response are (left re, left im, right re, right im): the response to the left and
/// the right front track.
#[derive(Debug, Clone)]
pub struct Feedforward {
    pub road: PreviewRoad,
    kind: Kind,
}

/// F_k(ω) of every force, in lanes.
pub type Lanes = [[f64; 4]; N_U];

impl Feedforward {
    /// The delays d_k of the terms (relative to the front wheels; −t_p is ahead).
    pub fn delays(&self) -> Vec<f64> {
        match &self.kind {
            Kind::Exact(e) => e.terms.iter().map(|t| t.delay).collect(),
            Kind::Chain(_) => vec![-self.road.ahead],
        }
    }

    /// F_k(ω) of each term at ω (rad/s).
    #[inline(always)]
    pub fn terms_at(&self, w: f64, x: &mut Vec<[f64; 4]>) -> Vec<Lanes> {
        match &self.kind {
            Kind::Exact(e) => {
                // A loop, not a closure: it would not be inlined into the AVX2 copy.
                let mut out = Vec::with_capacity(e.terms.len());
                for t in &e.terms {
                    x.clear();
                    x.extend_from_slice(&t.zy);
                    out.push(e.apply(w, &t.c, [1.0, 0.0], x));
                }
                out
            }
            Kind::Chain(c) => vec![c.at(w)],
        }
    }

    /// u_ff(jω)/q_f(jω) = Σ_k e^{−jω d_k} F_k(ω), one solve for all terms.
    #[inline(always)]
    pub fn combined_at(&self, w: f64, x: &mut Vec<[f64; 4]>) -> Lanes {
        match &self.kind {
            Kind::Exact(e) => {
                let n = e.base.n_x();
                x.clear();
                x.resize(n, [0.0; 4]);
                let mut c = [[0.0; 4]; N_U];
                for t in &e.terms {
                    let (s, co) = m::sin_cos(-w * t.delay);
                    for (xr, zr) in x.iter_mut().zip(&t.zy) {
                        // e^{−jωd} (zy_L, zy_R), zy real.
                        xr[0] += co * zr[0];
                        xr[1] += s * zr[0];
                        xr[2] += co * zr[2];
                        xr[3] += s * zr[2];
                    }
                    for i in 0..N_U {
                        c[i][0] += co * t.c[i][0];
                        c[i][1] += s * t.c[i][0];
                        c[i][2] += co * t.c[i][1];
                        c[i][3] += s * t.c[i][1];
                    }
                }
                e.apply_lanes(w, &c, x)
            }
            Kind::Chain(c) => {
                let f = c.at(w);
                let (s, co) = m::sin_cos(w * self.road.ahead);
                f.map(|l| rotate(l, co, s))
            }
        }
    }

    /// F_k(∞) of each term (real, by force: left, right): the direct feedthrough of the road
    /// ahead into the command.
    pub fn at_infinity(&self) -> Vec<[[f64; 2]; N_U]> {
        match &self.kind {
            Kind::Exact(e) => e
                .terms
                .iter()
                .map(|t| {
                    std::array::from_fn(|i| {
                        let row = |l: usize| {
                            (0..N_U)
                                .map(|j| e.base.rinv[(i, j)] * t.c[j][l])
                                .sum::<f64>()
                        };
                        [-row(0), -row(1)]
                    })
                })
                .collect(),
            Kind::Chain(c) => vec![c.at_infinity()],
        }
    }

    /// The kernel of this feedforward over road samples `dt` apart (time domain, exact
    /// design only).
    pub fn taps(&self, dt: f64) -> Result<Taps, LinalgError> {
        match &self.kind {
            Kind::Exact(e) => e.taps(&self.road, dt),
            Kind::Chain(_) => Err(LinalgError::NotFinite),
        }
    }
}

/// (a + jb)(co + j s) on both lanes.
#[inline(always)]
fn rotate(l: [f64; 4], co: f64, s: f64) -> [f64; 4] {
    [
        l[0] * co - l[1] * s,
        l[0] * s + l[1] * co,
        l[2] * co - l[3] * s,
        l[2] * s + l[3] * co,
    ]
}

impl Exact {
    /// −R̃⁻¹ [c·phase + Bᵀ (M + jωI)⁻¹ y] with Zᵀ y in `x` (overwritten) and c real.
    #[inline(always)]
    fn apply(&self, w: f64, c: &[[f64; 2]; N_U], phase: [f64; 2], x: &mut [[f64; 4]]) -> Lanes {
        let mut lanes: Lanes = [[0.0; 4]; N_U];
        for (l, ci) in lanes.iter_mut().zip(c) {
            *l = [
                ci[0] * phase[0],
                ci[0] * phase[1],
                ci[1] * phase[0],
                ci[1] * phase[1],
            ];
        }
        self.apply_lanes(w, &lanes, x)
    }

    /// −R̃⁻¹ [c + (Zᵀ B)ᵀ (Tᵀ + jωI)⁻¹ x] for c and x in lanes.
    #[inline(always)]
    fn apply_lanes(&self, w: f64, c: &Lanes, x: &mut [[f64; 4]]) -> Lanes {
        self.solve_transposed(w, x);
        let mut s = *c;
        for (zb, xr) in self.base.zb.iter().zip(x.iter()) {
            for i in 0..N_U {
                for l in 0..4 {
                    s[i][l] += zb[i] * xr[l];
                }
            }
        }
        let rinv = &self.base.rinv;
        // Loops, not `array::from_fn`: its closure would not be inlined into the AVX2 copy.
        let mut out = [[0.0; 4]; N_U];
        for (i, oi) in out.iter_mut().enumerate() {
            for (l, o) in oi.iter_mut().enumerate() {
                *o = -(0..N_U).map(|j| rinv[(i, j)] * s[j][l]).sum::<f64>();
            }
        }
        out
    }

    /// (Tᵀ + jωI) v = x in place: Tᵀ is lower quasi-triangular, so top block first; a solved
    /// block moves its part to the rows below.
    #[inline(always)]
    fn solve_transposed(&self, w: f64, x: &mut [[f64; 4]]) {
        let t = &self.base.t;
        let n = self.base.n_x();
        for &(k, size) in &self.base.blocks {
            if size == 1 {
                // v = r / (t + jω) = r (t − jω) / (t² + ω²).
                let tk = t[k + k * n];
                let den = 1.0 / (tk * tk + w * w);
                let (pr, pi) = (tk * den, -w * den);
                let r = x[k];
                x[k] = [
                    r[0] * pr - r[1] * pi,
                    r[0] * pi + r[1] * pr,
                    r[2] * pr - r[3] * pi,
                    r[2] * pi + r[3] * pr,
                ];
            } else {
                // T_kk = [[a, b], [c, d]]: (T_kkᵀ + s) = [[a + s, c], [b, d + s]], s = jω.
                let (a, c) = (t[k + k * n], t[k + 1 + k * n]);
                let (b, d) = (t[k + (k + 1) * n], t[k + 1 + (k + 1) * n]);
                // det = (a + s)(d + s) − bc = (ad − bc − ω²) + jω(a + d).
                let (dr, di) = (a * d - b * c - w * w, w * (a + d));
                let mm = 1.0 / (dr * dr + di * di);
                let (p, q) = (dr * mm, -di * mm);
                let (r0, r1) = (x[k], x[k + 1]);
                for lane in [0, 2] {
                    let (u0, v0, u1, v1) = (r0[lane], r0[lane + 1], r1[lane], r1[lane + 1]);
                    // n0 = (d + s) r0 − c r1, n1 = (a + s) r1 − b r0.
                    let (n0r, n0i) = (d * u0 - w * v0 - c * u1, d * v0 + w * u0 - c * v1);
                    let (n1r, n1i) = (a * u1 - w * v1 - b * u0, a * v1 + w * u1 - b * v0);
                    x[k][lane] = n0r * p - n0i * q;
                    x[k][lane + 1] = n0r * q + n0i * p;
                    x[k + 1][lane] = n1r * p - n1i * q;
                    x[k + 1][lane + 1] = n1r * q + n1i * p;
                }
            }
            // Rows below: r_i −= (Tᵀ)_{i,col} v_col = T_{col,i} v_col.
            for col in k..k + size {
                let v = x[col];
                for i in k + size..n {
                    let tci = t[col + i * n];
                    for l in 0..4 {
                        x[i][l] -= tci * v[l];
                    }
                }
            }
        }
    }

    /// The kernel over samples `dt` apart: the road between samples is linear (the time
    /// domain's first-order hold), so each interval's integral against e^{Mσ} is exact.
    fn taps(&self, road: &PreviewRoad, dt: f64) -> Result<Taps, LinalgError> {
        let k = &self.kernel;
        let nf = (road.ahead / dt).floor() as usize + 2;
        let nr = ((road.ahead + road.tau) / dt).floor() as usize + 2;
        let mut front = vec![Mat::<f64>::zeros(N_U, 2); nf];
        let mut rear = vec![Mat::<f64>::zeros(N_U, 2); nr];
        let phi = expm((&self.base.m * dt).as_ref());
        // ∫₀^T Bᵀ e^{Mσ} Y q(t + σ) dσ over the samples.
        let integral = |y: &Mat<f64>, horizon: f64, taps: &mut Vec<Mat<f64>>| {
            let (ga, gb) = hold_integrals(&self.base.m, y, dt);
            let (full_a, full_b) = (gb.clone(), &ga - &gb);
            let whole = (horizon / dt).floor() as usize;
            let rest = horizon - whole as f64 * dt;
            let mut left = self.base.b.transpose().to_owned(); // Bᵀ e^{M i dt}
            for i in 0..whole {
                taps[i] += product(left.as_ref(), full_a.as_ref());
                taps[i + 1] += product(left.as_ref(), full_b.as_ref());
                left = product(left.as_ref(), phi.as_ref());
            }
            if rest > 1e-12 * dt {
                let (pa, pb) = hold_integrals(&self.base.m, y, rest);
                let s = rest / dt;
                let moment = (&pa - &pb) * s; // ∫₀^rest e^{Ms} (s/dt) ds Y
                taps[whole] += product(left.as_ref(), (&pa - &moment).as_ref());
                taps[whole + 1] += product(left.as_ref(), moment.as_ref());
            }
        };
        integral(&k.w_f, road.ahead, &mut front);
        integral(&k.w_r, road.ahead + road.tau, &mut rear);
        // The point terms: the road beyond the preview at q_f(t + t_p), and the direct ones.
        let whole = (road.ahead / dt).floor() as usize;
        let s = road.ahead / dt - whole as f64;
        front[whole] += &k.beyond * (1.0 - s);
        front[whole + 1] += &k.beyond * s;
        front[0] += &k.n_f;
        rear[0] += &k.n_r;
        let fin = |taps: Vec<Mat<f64>>| -> Vec<[[f64; 2]; N_U]> {
            taps.iter()
                .map(|t| {
                    let g = -product(self.base.rinv.as_ref(), t.as_ref());
                    std::array::from_fn(|i| [g[(i, 0)], g[(i, 1)]])
                })
                .collect()
        };
        let taps = Taps {
            dt,
            front: fin(front),
            rear: fin(rear),
        };
        if !taps
            .front
            .iter()
            .chain(&taps.rear)
            .flatten()
            .flatten()
            .all(|v| v.is_finite())
        {
            return Err(LinalgError::NotFinite);
        }
        Ok(taps)
    }
}

/// ∫₀ʰ e^{Ms} ds Y and ∫₀ʰ e^{Ms} (h − s)/h ds Y, from one exponential of
/// [[M h, Y h, 0], [0, 0, I], [0, 0, 0]].
fn hold_integrals(mm: &Mat<f64>, y: &Mat<f64>, h: f64) -> (Mat<f64>, Mat<f64>) {
    let n = mm.nrows();
    let r = y.ncols();
    let big = n + 2 * r;
    let mut blk = Mat::<f64>::zeros(big, big);
    for i in 0..n {
        for j in 0..n {
            blk[(i, j)] = mm[(i, j)] * h;
        }
        for j in 0..r {
            blk[(i, n + j)] = y[(i, j)] * h;
        }
    }
    for j in 0..r {
        blk[(n + j, n + r + j)] = 1.0;
    }
    let e = expm(blk.as_ref());
    (
        e.submatrix(0, n, n, r).to_owned(),
        e.submatrix(0, n + r, n, r).to_owned(),
    )
}

/// The feedforward over road samples: u_ff[k] = Σ_i front[i] (q₁, q₂)[k + i] + Σ_i rear[i]
/// (q₃, q₄)[k + i], by force (left, right).
#[derive(Debug, Clone)]
pub struct Taps {
    pub dt: f64,
    pub front: Vec<[[f64; 2]; N_U]>,
    pub rear: Vec<[[f64; 2]; N_U]>,
}

impl Taps {
    /// How many samples beyond k the kernel reads.
    pub fn horizon(&self) -> usize {
        self.front.len().max(self.rear.len())
    }

    /// u_ff at sample k of `q` (which must reach k + horizon − 1).
    pub fn at(&self, q: &[[f64; 4]], k: usize) -> [f64; N_U] {
        let mut u = [0.0; N_U];
        for (i, t) in self.front.iter().enumerate() {
            let s = q[k + i];
            for f in 0..N_U {
                u[f] += t[f][0] * s[0] + t[f][1] * s[1];
            }
        }
        for (i, t) in self.rear.iter().enumerate() {
            let s = q[k + i];
            for f in 0..N_U {
                u[f] += t[f][0] * s[2] + t[f][1] * s[3];
            }
        }
        u
    }
}

#[cfg(test)]
mod tests;
