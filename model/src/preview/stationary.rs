//! The stationary RMS of a loop with preview on the true road (docs/model.md §13): exact delay
//! and coherence, the feedforward driven by the same road.
//!
//! Each track's response is a sum of delayed terms, H(ω) = Σ_g e^{−jω d_g} A_g(ω): the front
//! wheel's (d = 0), the rear wheel's (d = τ), the road ahead's (d = −t_p), each with the
//! feedforward terms of the same delay. Where a panel is narrow against every delay
//! difference the PSD is integrated as it is (one response per node); on a wider panel the PSD
//! splits into the smooth Σ_g |A_g|² and the cross terms 2 Re(e^{jω(d_h − d_g)} A_g A_h*),
//! each integrated against its own oscillation by Filon's rule, as the plain loop's front/rear
//! term is in `crate::stationary`.

use super::{Feedforward, Lanes};
use crate::closed_loop::{ClosedLoop, N_OUT_CL};
use crate::linalg::schur::RealSchur;
use crate::linalg::LinalgError;
use crate::math as m;
use crate::model::N_U;
use crate::road::RoadSpectrum;
use crate::stationary::{
    filon_weights, Integral, Response, Stationary, GAUSS_ORDER, GAUSS_W, GAUSS_X,
};
use std::f64::consts::PI;

/// The terms of one delay: the wheels it drives (0 front, 1 rear) and the feedforward's, each
/// feedforward term k with its source: the true front road (`None`) or the filter's estimate
/// of it as driven by wheel pair p (`Some(p)`, an estimated preview).
struct Group {
    delay: f64,
    wheels: Option<usize>,
    ff: Vec<(usize, Option<usize>)>,
}

/// The filter's front road estimate as the feedforward's source (docs/model.md §11g).
struct Estimate {
    /// (C_r Z) by Schur coordinate: q̂₁'s and q̂₂'s coefficients.
    rows: Vec<[f64; 2]>,
    /// Zᵀ b_v ρ of the sensors, two to a right-hand side (left lanes sensor 2m, right lanes
    /// sensor 2m + 1), so that each pair's one-sided PSD is |·|² with unit density.
    noise: Vec<Vec<[f64; 2]>>,
    /// The noise's groups: each delay of the feedforward's terms and the terms of it; the
    /// group of delay 0 also carries the loop's own response to the noise.
    groups: Vec<(f64, Vec<usize>)>,
}

struct Setup<'a> {
    resp: Response,
    ff: &'a Feedforward,
    /// Zᵀ b_s by Schur coordinate, and d_s by output.
    zs: Vec<[f64; N_U]>,
    ds: Vec<[f64; N_U]>,
    groups: Vec<Group>,
    tau: f64,
    estimate: Option<Estimate>,
    /// With an estimated preview: the outputs' responses to the four forces at the last ω
    /// asked for (see [`Self::forces_at`]).
    forces: std::cell::RefCell<Option<(f64, [Outputs; 2])>>,
}

/// Every output's response, in lanes.
type Outputs = [[f64; 4]; N_OUT_CL];

/// Whether delays `d` and `e` are one group's.
fn near(d: f64, e: f64, tau: f64) -> bool {
    (e - d).abs() <= 1e-12 * tau.max(1e-3)
}

impl<'a> Setup<'a> {
    fn new(
        st: &Stationary,
        cl: &ClosedLoop,
        ff: &'a Feedforward,
        sch: &RealSchur,
    ) -> Result<Self, LinalgError> {
        let tau = st.spectrum.delay();
        let resp = Response::new(cl, sch, tau);
        let n = cl.n_x();
        let z = crate::linalg::from_colmajor(&sch.z, n, n);
        let zs_m = crate::linalg::fma::product_tn(z.as_ref(), cl.b_s.as_ref());
        let zs = (0..n)
            .map(|r| std::array::from_fn(|i| zs_m[(r, i)]))
            .collect();
        let ds = (0..N_OUT_CL)
            .map(|j| std::array::from_fn(|i| cl.d_s[(j, i)]))
            .collect();
        let mut groups = vec![
            Group {
                delay: 0.0,
                wheels: Some(0),
                ff: Vec::new(),
            },
            Group {
                delay: tau,
                wheels: Some(1),
                ff: Vec::new(),
            },
        ];
        // A measured preview's terms act on the true front road at their own delay; an
        // estimated one's on the estimate, whose response to the rear wheels is itself
        // delayed by τ, so each term joins the groups d_k and d_k + τ.
        let sources: &[Option<usize>] = if cl.preview_estimate.is_some() {
            &[Some(0), Some(1)]
        } else {
            &[None]
        };
        for (k, d) in ff.delays().into_iter().enumerate() {
            for &src in sources {
                let d = d + if src == Some(1) { tau } else { 0.0 };
                match groups.iter_mut().find(|g| near(g.delay, d, tau)) {
                    Some(g) => g.ff.push((k, src)),
                    None => groups.push(Group {
                        delay: d,
                        wheels: None,
                        ff: vec![(k, src)],
                    }),
                }
            }
        }
        groups.sort_by(|a, b| a.delay.total_cmp(&b.delay));
        let estimate = match &cl.preview_estimate {
            None => None,
            Some(rows) => Some(Estimate::new(cl, ff, &z, rows, tau)?),
        };
        Ok(Setup {
            resp,
            ff,
            zs,
            ds,
            groups,
            tau,
            estimate,
            forces: std::cell::RefCell::new(None),
        })
    }

    /// The outputs' response (lanes) to the input Σ (wheel part) + B_s F, with the wheel
    /// part's lanes given by `wheel` (re, im) for the front or rear pair, and F in lanes.
    /// `x` is left holding the solution in Schur coordinates.
    #[inline(always)]
    fn respond(
        &self,
        w: f64,
        wheels: &[(usize, f64, f64)],
        f: &Lanes,
        x: &mut Vec<[f64; 4]>,
    ) -> [[f64; 4]; N_OUT_CL] {
        let n = self.zs.len();
        x.clear();
        // A loop, not `extend` over a closure: the closure would not be inlined into the AVX2
        // copy of the integral.
        for r in 0..n {
            let mut v = [0.0; 4];
            for &(p, cr, ci) in wheels {
                let (bl, br) = (self.resp.zb[2 * p][r], self.resp.zb[2 * p + 1][r]);
                v[0] += cr * bl;
                v[1] += ci * bl;
                v[2] += cr * br;
                v[3] += ci * br;
            }
            for (i, zsi) in self.zs[r].iter().enumerate() {
                for l in 0..4 {
                    v[l] += zsi * f[i][l];
                }
            }
            x.push(v);
        }
        let mut y = self.resp.respond(w, x);
        for (j, yj) in y.iter_mut().enumerate() {
            for &(p, cr, ci) in wheels {
                let (dl, dr) = (self.resp.d[j][2 * p], self.resp.d[j][2 * p + 1]);
                yj[0] += cr * dl;
                yj[1] += ci * dl;
                yj[2] += cr * dr;
                yj[3] += ci * dr;
            }
            for (i, dsi) in self.ds[j].iter().enumerate() {
                for l in 0..4 {
                    yj[l] += dsi * f[i][l];
                }
            }
        }
        y
    }

    /// The outputs' responses to each force at ω, `[p]` in the lanes of forces 2p and 2p + 1:
    /// an estimated preview's feedforward is an input of its own, applied to the road's and
    /// to every sensor pair's estimate, so one solve per force pair serves them all.
    #[inline(always)]
    fn forces_at(&self, w: f64, x: &mut Vec<[f64; 4]>) -> [Outputs; 2] {
        if let Some((wc, h)) = *self.forces.borrow() {
            if wc == w {
                return h;
            }
        }
        let unit = |p: usize| -> Lanes {
            let mut f = [[0.0; 4]; N_U];
            f[2 * p][0] = 1.0;
            f[2 * p + 1][2] = 1.0;
            f
        };
        let h = [0, 1].map(|p| self.respond(w, &[], &unit(p), x));
        *self.forces.borrow_mut() = Some((w, h));
        h
    }

    /// The wheels' response and, with an estimated preview, the estimate's (of q̂₁, q̂₂, in
    /// the same lanes).
    #[inline(always)]
    fn respond_wheels(
        &self,
        w: f64,
        wheels: &[(usize, f64, f64)],
        x: &mut Vec<[f64; 4]>,
    ) -> ([[f64; 4]; N_OUT_CL], [[f64; 4]; 2]) {
        let y = self.respond(w, wheels, &[[0.0; 4]; N_U], x);
        let q = self.estimate.as_ref().map_or([[0.0; 4]; 2], |e| e.of(x));
        (y, q)
    }

    /// The whole response of each output at ω (both tracks, in lanes).
    #[inline(always)]
    fn total(&self, w: f64, x: &mut Vec<[f64; 4]>) -> [[f64; 4]; N_OUT_CL] {
        // Front wheels undelayed, rear wheels e^{−jωτ}.
        let (s, c) = m::sin_cos(-w * self.tau);
        let wheels = [(0, 1.0, 0.0), (1, c, s)];
        if self.estimate.is_none() {
            let f = self.ff.combined_at(w, x);
            return self.respond(w, &wheels, &f, x);
        }
        // u_ff = F(ω) q̂_f(ω): the estimate does not depend on u_ff (docs/model.md §11g), so
        // the wheels' solve gives it, and the feedforward is a second input.
        let (mut y, q) = self.respond_wheels(w, &wheels, x);
        let f = compose(&self.ff.combined_at(w, x), &q);
        add_to(&mut y, &through(&self.forces_at(w, x), &f));
        y
    }

    /// A_g(ω) of every group.
    #[inline(always)]
    fn groups_at(&self, w: f64, x: &mut Vec<[f64; 4]>) -> Vec<[[f64; 4]; N_OUT_CL]> {
        // Each wheel pair's own response, and (estimated preview) the estimate it drives.
        // Loops, not iterator closures: those would not be inlined into the AVX2 copy.
        let mut pairs: Vec<(Outputs, [[f64; 4]; 2])> = Vec::new();
        if self.estimate.is_some() {
            for p in 0..2 {
                pairs.push(self.respond_wheels(w, &[(p, 1.0, 0.0)], x));
            }
        }
        let terms = self.ff.terms_at(w, x);
        let mut out = Vec::with_capacity(self.groups.len());
        for g in &self.groups {
            out.push({
                let mut f = [[0.0; 4]; N_U];
                for &(k, src) in &g.ff {
                    let t = match src {
                        Some(p) => compose(&terms[k], &pairs[p].1),
                        None => terms[k],
                    };
                    for i in 0..N_U {
                        for l in 0..4 {
                            f[i][l] += t[i][l];
                        }
                    }
                }
                if self.estimate.is_none() {
                    let wheel = g.wheels.map(|p| (p, 1.0, 0.0));
                    self.respond(w, wheel.as_slice(), &f, x)
                } else {
                    let mut y = match g.wheels {
                        Some(p) => pairs[p].0,
                        None => [[0.0; 4]; N_OUT_CL],
                    };
                    if !g.ff.is_empty() {
                        add_to(&mut y, &through(&self.forces_at(w, x), &f));
                    }
                    y
                }
            });
        }
        out
    }

    /// Σ over groups of the squared feedthrough at ω → ∞, per output. An estimate is a
    /// strictly proper function of the road, so an estimated preview adds none.
    fn feedthrough_at_infinity(&self) -> [f64; N_OUT_CL] {
        let inf = self.ff.at_infinity();
        let mut out = [0.0; N_OUT_CL];
        for g in &self.groups {
            let mut f = [[0.0; 2]; N_U];
            for &(k, src) in &g.ff {
                if src.is_some() {
                    continue;
                }
                for i in 0..N_U {
                    f[i][0] += inf[k][i][0];
                    f[i][1] += inf[k][i][1];
                }
            }
            for (j, o) in out.iter_mut().enumerate() {
                for track in 0..2 {
                    let mut d = g
                        .wheels
                        .map(|p| self.resp.d[j][2 * p + track])
                        .unwrap_or(0.0);
                    for i in 0..N_U {
                        d += self.ds[j][i] * f[i][track];
                    }
                    *o += d * d;
                }
            }
        }
        out
    }

    /// The sensor noise's response through the estimated preview at ω, per sensor pair: the
    /// loop's own response (what the Lyapunov equation of `crate::lqg::noise_moments`
    /// already counts) and, by the noise groups of [`Estimate::groups`], the responses
    /// whose PSD is the whole noise part with the feedforward.
    #[allow(clippy::type_complexity)]
    #[inline(always)]
    fn noise_at(
        &self,
        e: &Estimate,
        w: f64,
        x: &mut Vec<[f64; 4]>,
    ) -> Vec<([[f64; 4]; N_OUT_CL], Vec<[[f64; 4]; N_OUT_CL]>)> {
        let terms = self.ff.terms_at(w, x);
        e.noise
            .iter()
            .map(|zv| {
                x.clear();
                x.extend(zv.iter().map(|&[a, b]| [a, 0.0, b, 0.0]));
                let own = self.resp.respond(w, x);
                let q = e.of(x);
                let groups = e
                    .groups
                    .iter()
                    .map(|(d, ks)| {
                        let mut f = [[0.0; 4]; N_U];
                        for &k in ks {
                            let t = compose(&terms[k], &q);
                            for i in 0..N_U {
                                for l in 0..4 {
                                    f[i][l] += t[i][l];
                                }
                            }
                        }
                        let mut y = through(&self.forces_at(w, x), &f);
                        if *d == 0.0 {
                            add_to(&mut y, &own);
                        }
                        y
                    })
                    .collect();
                (own, groups)
            })
            .collect()
    }

    /// What the estimated preview adds to the noise's PSD at ω (panel narrow against the
    /// delays: the responses summed with their phases).
    #[inline(always)]
    fn noise_extra_psd(&self, w: f64, x: &mut Vec<[f64; 4]>) -> [f64; N_OUT_CL] {
        let mut out = [0.0; N_OUT_CL];
        let Some(e) = &self.estimate else {
            return out;
        };
        for (own, groups) in self.noise_at(e, w, x) {
            let mut total = [[0.0; 4]; N_OUT_CL];
            for ((d, _), y) in e.groups.iter().zip(&groups) {
                let (s, c) = m::sin_cos(-w * d);
                for j in 0..N_OUT_CL {
                    let l = rotate4(y[j], c, s);
                    for k in 0..4 {
                        total[j][k] += l[k];
                    }
                }
            }
            let (p1, p0) = (psd_of(&total, 1.0, 0.0), psd_of(&own, 1.0, 0.0));
            for j in 0..N_OUT_CL {
                out[j] += p1[j] - p0[j];
            }
        }
        out
    }
}

impl Estimate {
    fn new(
        cl: &ClosedLoop,
        ff: &Feedforward,
        z: &faer::Mat<f64>,
        rows: &faer::Mat<f64>,
        tau: f64,
    ) -> Result<Self, LinalgError> {
        // The separation that makes the estimate an input of the feedforward and not a loop
        // through the delay: the filter runs on the plant it was designed for (the loop is
        // block triangular and the estimation error does not see the command).
        let Some(noise) = cl.noise.as_ref().filter(|v| v.fixed_block.is_some()) else {
            return Err(LinalgError::NotFinite);
        };
        let n = cl.n_x();
        let cz = crate::linalg::fma::product(rows.as_ref(), z.as_ref());
        let zv = crate::linalg::fma::product_tn(z.as_ref(), noise.b_v.as_ref());
        let p = noise.v.len();
        let rho: Vec<f64> = noise.v.iter().map(|v| (2.0 * v).sqrt()).collect();
        let col = |k: usize, r: usize| if k < p { zv[(r, k)] * rho[k] } else { 0.0 };
        let noise_rhs = (0..p.div_ceil(2))
            .map(|m| (0..n).map(|r| [col(2 * m, r), col(2 * m + 1, r)]).collect())
            .collect();
        let mut groups: Vec<(f64, Vec<usize>)> = vec![(0.0, Vec::new())];
        for (k, d) in ff.delays().into_iter().enumerate() {
            match groups.iter_mut().find(|g| near(g.0, d, tau)) {
                Some(g) => g.1.push(k),
                None => groups.push((d, vec![k])),
            }
        }
        Ok(Estimate {
            rows: (0..n).map(|r| [cz[(0, r)], cz[(1, r)]]).collect(),
            noise: noise_rhs,
            groups,
        })
    }

    /// q̂₁, q̂₂ (lanes) of the solution `x` in Schur coordinates.
    #[inline(always)]
    fn of(&self, x: &[[f64; 4]]) -> [[f64; 4]; 2] {
        let mut q = [[0.0; 4]; 2];
        for (r, xr) in self.rows.iter().zip(x) {
            for a in 0..2 {
                for l in 0..4 {
                    q[a][l] += r[a] * xr[l];
                }
            }
        }
        q
    }
}

/// The feedforward F (by force: its response to the left and right front road, in lanes)
/// acting on the estimates q̂₁, q̂₂ whose lanes are their responses to two sources: the
/// forces' responses to those sources.
#[inline(always)]
fn compose(f: &Lanes, q: &[[f64; 4]; 2]) -> Lanes {
    std::array::from_fn(|i| {
        let mut o = [0.0; 4];
        for (a, qa) in q.iter().enumerate() {
            let (fr, fi) = (f[i][2 * a], f[i][2 * a + 1]);
            for s in 0..2 {
                let (qr, qi) = (qa[2 * s], qa[2 * s + 1]);
                o[2 * s] += fr * qr - fi * qi;
                o[2 * s + 1] += fr * qi + fi * qr;
            }
        }
        o
    })
}

/// The outputs' response to the forces `f` (lanes) from their responses to each force.
#[inline(always)]
fn through(h: &[Outputs; 2], f: &Lanes) -> Outputs {
    std::array::from_fn(|j| {
        let mut o = [0.0; 4];
        for (i, fi) in f.iter().enumerate() {
            let lane = 2 * (i % 2);
            let (hr, hi) = (h[i / 2][j][lane], h[i / 2][j][lane + 1]);
            for s in 0..2 {
                let (fr, fim) = (fi[2 * s], fi[2 * s + 1]);
                o[2 * s] += hr * fr - hi * fim;
                o[2 * s + 1] += hr * fim + hi * fr;
            }
        }
        o
    })
}

#[inline(always)]
fn add_to(y: &mut [[f64; 4]; N_OUT_CL], z: &[[f64; 4]; N_OUT_CL]) {
    for (a, b) in y.iter_mut().zip(z) {
        for l in 0..4 {
            a[l] += b[l];
        }
    }
}

/// Both lanes of `l` times (co + j s).
#[inline(always)]
fn rotate4(l: [f64; 4], co: f64, s: f64) -> [f64; 4] {
    super::rotate(l, co, s)
}

/// g (|L|² + |R|² + 2γ Re L R*) of every output.
#[inline(always)]
fn psd_of(y: &[[f64; 4]; N_OUT_CL], g: f64, coh: f64) -> [f64; N_OUT_CL] {
    std::array::from_fn(|j| {
        let [lr, li, rr, ri] = y[j];
        g * (lr * lr + li * li + rr * rr + ri * ri + 2.0 * coh * (lr * rr + li * ri))
    })
}

/// g [A_L B_L* + A_R B_R* + γ (A_L B_R* + A_R B_L*)] (re, im) of every output.
#[inline(always)]
fn cross_of(
    a: &[[f64; 4]; N_OUT_CL],
    b: &[[f64; 4]; N_OUT_CL],
    g: f64,
    coh: f64,
) -> [(f64, f64); N_OUT_CL] {
    // x y* = (xr yr + xi yi) + j (xi yr − xr yi).
    let dot = |xr: f64, xi: f64, yr: f64, yi: f64| (xr * yr + xi * yi, xi * yr - xr * yi);
    std::array::from_fn(|j| {
        let [alr, ali, arr, ari] = a[j];
        let [blr, bli, brr, bri] = b[j];
        let ll = dot(alr, ali, blr, bli);
        let rr = dot(arr, ari, brr, bri);
        let lr = dot(alr, ali, brr, bri);
        let rl = dot(arr, ari, blr, bli);
        (
            g * (ll.0 + rr.0 + coh * (lr.0 + rl.0)),
            g * (ll.1 + rr.1 + coh * (lr.1 + rl.1)),
        )
    })
}

/// Complex weights of ∫ g(f) e^{jκf} df over the panel c ± h at its Gauss nodes: Filon's
/// where the panel spans more than ≈ a quarter period, else Gauss–Legendre times the phase.
fn oscillatory_weights(kappa: f64, c: f64, h: f64) -> [(f64, f64); GAUSS_ORDER] {
    if kappa * h > 1.5 {
        let fw = filon_weights(kappa * h);
        let (sin, cos) = m::sin_cos(kappa * c);
        std::array::from_fn(|k| {
            let (wr, wi) = fw[k];
            (h * (wr * cos - wi * sin), h * (wr * sin + wi * cos))
        })
    } else {
        std::array::from_fn(|k| {
            let (s, co) = m::sin_cos(kappa * (c + h * GAUSS_X[k]));
            (h * GAUSS_W[k] * co, h * GAUSS_W[k] * s)
        })
    }
}

/// The road's PSD at `f` (Hz) and, with an estimated preview, what the feedforward adds to the
/// noise's (the rest of the noise part is the Lyapunov equation's, outside).
#[inline(always)]
fn plain_psd(setup: &Setup, spec: &RoadSpectrum, f: f64, x: &mut Vec<[f64; 4]>) -> [f64; N_OUT_CL] {
    let y = setup.total(2.0 * PI * f, x);
    let mut p = psd_of(&y, spec.g_q(f), spec.coherence(f / spec.v));
    if setup.estimate.is_some() {
        let e = setup.noise_extra_psd(2.0 * PI * f, x);
        for j in 0..N_OUT_CL {
            p[j] += e[j];
        }
    }
    p
}

/// One node's PSD `p` with weight `wq` into the moments, plain and ISO-weighted by `wt`.
#[inline(always)]
fn add(
    ms: &mut [f64; N_OUT_CL],
    mw: &mut [f64; N_OUT_CL],
    wt: Option<&[f64; N_OUT_CL]>,
    wq: f64,
    p: &[f64; N_OUT_CL],
) {
    for j in 0..N_OUT_CL {
        ms[j] += wq * p[j];
    }
    if let Some(wt) = wt {
        for j in 0..N_OUT_CL {
            mw[j] += wq * (p[j] * wt[j]);
        }
    }
}

/// One Filon node's cross term 2 Re(e^{jκf} C) with complex weight (wr, wi), as [`add`].
#[inline(always)]
fn add_cross(
    ms: &mut [f64; N_OUT_CL],
    mw: &mut [f64; N_OUT_CL],
    wt: Option<&[f64; N_OUT_CL]>,
    (wr, wi): (f64, f64),
    cr: &[(f64, f64); N_OUT_CL],
) {
    for j in 0..N_OUT_CL {
        ms[j] += 2.0 * (wr * cr[j].0 - wi * cr[j].1);
    }
    if let Some(wt) = wt {
        for j in 0..N_OUT_CL {
            mw[j] += 2.0 * (wr * cr[j].0 * wt[j] - wi * cr[j].1 * wt[j]);
        }
    }
}

/// The moments of a loop with preview: the portable copy of [`integrate_body`] or, where the
/// CPU has AVX2, the same body compiled for it.
pub(crate) fn integrate(
    st: &Stationary,
    cl: &ClosedLoop,
    ff: &Feedforward,
    sch: &RealSchur,
    poles: &[(f64, f64)],
    weight: Option<&dyn Fn(f64) -> [f64; N_OUT_CL]>,
) -> Integral {
    #[cfg(target_arch = "x86_64")]
    if crate::linalg::dense::simd::avx2() {
        // SAFETY: `avx2()` checked that the CPU has AVX2.
        return unsafe { wide::integrate(st, cl, ff, sch, poles, weight) };
    }
    integrate_body(st, cl, ff, sch, poles, weight)
}

#[cfg(target_arch = "x86_64")]
mod wide {
    use super::*;

    /// [`super::integrate_body`] compiled for AVX2.
    ///
    /// # Safety
    /// The CPU must support AVX2.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn integrate(
        st: &Stationary,
        cl: &ClosedLoop,
        ff: &Feedforward,
        sch: &RealSchur,
        poles: &[(f64, f64)],
        weight: Option<&dyn Fn(f64) -> [f64; N_OUT_CL]>,
    ) -> Integral {
        integrate_body(st, cl, ff, sch, poles, weight)
    }
}

/// The body of [`integrate`], inlined into a portable and an AVX2 copy with what it calls per
/// node (the solves, the feedforward, the PSD sums): the same operations lane by lane, so both
/// copies give the same bits; the wider registers take a node's four lanes at once.
#[inline(always)]
fn integrate_body(
    st: &Stationary,
    cl: &ClosedLoop,
    ff: &Feedforward,
    sch: &RealSchur,
    poles: &[(f64, f64)],
    weight: Option<&dyn Fn(f64) -> [f64; N_OUT_CL]>,
) -> Integral {
    let setup = Setup::new(st, cl, ff, sch)?;
    let spec = &st.spectrum;
    let bp = st.breakpoints(poles);
    let est = setup.estimate.as_ref();
    let mut x = Vec::with_capacity(cl.n_x());
    let mut ms = [0.0f64; N_OUT_CL];
    let mut mw = [0.0f64; N_OUT_CL];
    let wt_at = |f: f64| weight.map(|g| g(f));
    // Head: the flat rectangle below the grid's start.
    let start = bp[0];
    let head = plain_psd(&setup, spec, start, &mut x);
    add(&mut ms, &mut mw, wt_at(start).as_ref(), start, &head);
    // The delay differences of every pair of groups.
    let pairs: Vec<(usize, usize, f64)> = (0..setup.groups.len())
        .flat_map(|a| (a + 1..setup.groups.len()).map(move |b| (a, b)))
        .map(|(a, b)| {
            let dd = setup.groups[b].delay - setup.groups[a].delay;
            (a, b, 2.0 * PI * dd)
        })
        .collect();
    let kappa_max = pairs.iter().map(|p| p.2).fold(0.0, f64::max);
    // Likewise the noise groups' (estimated preview).
    let noise_pairs: Vec<(usize, usize, f64)> = est.map_or(Vec::new(), |e| {
        (0..e.groups.len())
            .flat_map(|a| (a + 1..e.groups.len()).map(move |b| (a, b)))
            .map(|(a, b)| (a, b, 2.0 * PI * (e.groups[b].0 - e.groups[a].0)))
            .collect()
    });
    for wdw in bp.windows(2) {
        let (a, b) = (wdw[0], wdw[1]);
        let (c, h) = (0.5 * (a + b), 0.5 * (b - a));
        if kappa_max * h > st.filon_above {
            let osc: Vec<[(f64, f64); GAUSS_ORDER]> = pairs
                .iter()
                .map(|p| oscillatory_weights(p.2, c, h))
                .collect();
            let noise_osc: Option<Vec<[(f64, f64); GAUSS_ORDER]>> = est.map(|_| {
                noise_pairs
                    .iter()
                    .map(|p| oscillatory_weights(p.2, c, h))
                    .collect()
            });
            for k in 0..GAUSS_ORDER {
                let f = c + h * GAUSS_X[k];
                let g = spec.g_q(f);
                let coh = spec.coherence(f / spec.v);
                let resp = setup.groups_at(2.0 * PI * f, &mut x);
                let wt = wt_at(f);
                let wq = h * GAUSS_W[k];
                for ag in &resp {
                    add(&mut ms, &mut mw, wt.as_ref(), wq, &psd_of(ag, g, coh));
                }
                for (pi, &(ga, gb, _)) in pairs.iter().enumerate() {
                    let cr = cross_of(&resp[ga], &resp[gb], g, coh);
                    add_cross(&mut ms, &mut mw, wt.as_ref(), osc[pi][k], &cr);
                }
                if let (Some(e), Some(nosc)) = (est, &noise_osc) {
                    // The noise through the estimated preview: its groups' smooth part less
                    // the loop's own (the Lyapunov equation's), and their cross terms.
                    for (own, ng) in setup.noise_at(e, 2.0 * PI * f, &mut x) {
                        let mut p = psd_of(&own, -1.0, 0.0);
                        for a in &ng {
                            let pa = psd_of(a, 1.0, 0.0);
                            for j in 0..N_OUT_CL {
                                p[j] += pa[j];
                            }
                        }
                        add(&mut ms, &mut mw, wt.as_ref(), wq, &p);
                        for (pi, &(ga, gb, _)) in noise_pairs.iter().enumerate() {
                            let cr = cross_of(&ng[ga], &ng[gb], 1.0, 0.0);
                            add_cross(&mut ms, &mut mw, wt.as_ref(), nosc[pi][k], &cr);
                        }
                    }
                }
            }
        } else {
            let (ua, ub) = (m::ln(a), m::ln(b));
            let (mid, half) = (0.5 * (ua + ub), 0.5 * (ub - ua));
            for (xg, wg) in GAUSS_X.iter().zip(GAUSS_W.iter()) {
                let f = m::exp(mid + half * xg);
                let p = plain_psd(&setup, spec, f, &mut x);
                add(&mut ms, &mut mw, wt_at(f).as_ref(), wg * half * f, &p);
            }
        }
    }
    // Tail beyond f_max: the direct feedthrough of the road and of the feedforward.
    let tail = spec.tail_variance(st.f_max);
    let d2 = setup.feedthrough_at_infinity();
    let wt = wt_at(st.f_max);
    for j in 0..N_OUT_CL {
        ms[j] += d2[j] * tail;
        if let Some(wt) = &wt {
            mw[j] += d2[j] * tail * wt[j];
        }
    }
    if let Some(e) = est {
        // The noise through an estimated preview beyond f_max: the estimate falls as 1/ω and
        // the feedforward tends to a constant, so its PSD falls as 1/f² (the cross terms
        // oscillate away): P(f_max) f_max.
        let wm = 2.0 * PI * st.f_max;
        let mut p = [0.0; N_OUT_CL];
        for (own, ng) in setup.noise_at(e, wm, &mut x) {
            let p0 = psd_of(&own, 1.0, 0.0);
            for j in 0..N_OUT_CL {
                p[j] -= p0[j];
            }
            for a in &ng {
                let pa = psd_of(a, 1.0, 0.0);
                for j in 0..N_OUT_CL {
                    p[j] += pa[j];
                }
            }
        }
        for j in 0..N_OUT_CL {
            ms[j] += p[j] * st.f_max;
            if let Some(wt) = &wt {
                mw[j] += p[j] * st.f_max * wt[j];
            }
        }
    }
    if !ms.iter().chain(&mw).all(|v| v.is_finite()) {
        return Err(LinalgError::NotFinite);
    }
    Ok((ms, weight.map(|_| mw)))
}

/// The one-sided PSD of every output at each of `freqs` (Hz).
pub(crate) fn psd(
    st: &Stationary,
    cl: &ClosedLoop,
    ff: &Feedforward,
    sch: &RealSchur,
    freqs: &[f64],
) -> Result<Vec<[f64; N_OUT_CL]>, LinalgError> {
    let setup = Setup::new(st, cl, ff, sch)?;
    let spec = &st.spectrum;
    let mut x = Vec::new();
    Ok(freqs
        .iter()
        .map(|&f| {
            let y = setup.total(2.0 * PI * f, &mut x);
            psd_of(&y, spec.g_q(f), spec.coherence(f / spec.v))
        })
        .collect())
}
