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
use crate::stationary::{filon_weights, Response, Stationary, GAUSS_ORDER, GAUSS_W, GAUSS_X};
use std::f64::consts::PI;

/// The terms of one delay: the wheels it drives (0 front, 1 rear) and the feedforward's.
struct Group {
    delay: f64,
    wheels: Option<usize>,
    ff: Vec<usize>,
}

struct Setup<'a> {
    resp: Response,
    ff: &'a Feedforward,
    /// Zᵀ b_s by Schur coordinate, and d_s by output.
    zs: Vec<[f64; N_U]>,
    ds: Vec<[f64; N_U]>,
    groups: Vec<Group>,
    tau: f64,
}

impl<'a> Setup<'a> {
    fn new(st: &Stationary, cl: &ClosedLoop, ff: &'a Feedforward, sch: &RealSchur) -> Self {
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
        for (k, d) in ff.delays().into_iter().enumerate() {
            match groups
                .iter_mut()
                .find(|g| (g.delay - d).abs() <= 1e-12 * tau.max(1e-3))
            {
                Some(g) => g.ff.push(k),
                None => groups.push(Group {
                    delay: d,
                    wheels: None,
                    ff: vec![k],
                }),
            }
        }
        groups.sort_by(|a, b| a.delay.total_cmp(&b.delay));
        Setup {
            resp,
            ff,
            zs,
            ds,
            groups,
            tau,
        }
    }

    /// The outputs' response (lanes) to the input Σ (wheel part) + B_s F, with the wheel
    /// part's lanes given by `wheel` (re, im) for the front or rear pair, and F in lanes.
    fn respond(
        &self,
        w: f64,
        wheels: &[(usize, f64, f64)],
        f: &Lanes,
        x: &mut Vec<[f64; 4]>,
    ) -> [[f64; 4]; N_OUT_CL] {
        let n = self.zs.len();
        x.clear();
        x.extend((0..n).map(|r| {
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
            v
        }));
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

    /// The whole response of each output at ω (both tracks, in lanes).
    fn total(&self, w: f64, x: &mut Vec<[f64; 4]>) -> [[f64; 4]; N_OUT_CL] {
        let f = self.ff.combined_at(w, x);
        // Front wheels undelayed, rear wheels e^{−jωτ}.
        let (s, c) = m::sin_cos(-w * self.tau);
        self.respond(w, &[(0, 1.0, 0.0), (1, c, s)], &f, x)
    }

    /// A_g(ω) of every group.
    fn groups_at(&self, w: f64, x: &mut Vec<[f64; 4]>) -> Vec<[[f64; 4]; N_OUT_CL]> {
        let terms = self.ff.terms_at(w, x);
        self.groups
            .iter()
            .map(|g| {
                let mut f = [[0.0; 4]; N_U];
                for &k in &g.ff {
                    for i in 0..N_U {
                        for l in 0..4 {
                            f[i][l] += terms[k][i][l];
                        }
                    }
                }
                let wheels: Vec<(usize, f64, f64)> =
                    g.wheels.iter().map(|&p| (p, 1.0, 0.0)).collect();
                self.respond(w, &wheels, &f, x)
            })
            .collect()
    }

    /// Σ over groups of the squared feedthrough at ω → ∞, per output.
    fn feedthrough_at_infinity(&self) -> [f64; N_OUT_CL] {
        let inf = self.ff.at_infinity();
        let mut out = [0.0; N_OUT_CL];
        for g in &self.groups {
            let mut f = [[0.0; 2]; N_U];
            for &k in &g.ff {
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
}

/// g (|L|² + |R|² + 2γ Re L R*) of every output.
fn psd_of(y: &[[f64; 4]; N_OUT_CL], g: f64, coh: f64) -> [f64; N_OUT_CL] {
    std::array::from_fn(|j| {
        let [lr, li, rr, ri] = y[j];
        g * (lr * lr + li * li + rr * rr + ri * ri + 2.0 * coh * (lr * rr + li * ri))
    })
}

/// g [A_L B_L* + A_R B_R* + γ (A_L B_R* + A_R B_L*)] (re, im) of every output.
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

#[allow(clippy::type_complexity)]
pub(crate) fn integrate(
    st: &Stationary,
    cl: &ClosedLoop,
    ff: &Feedforward,
    sch: &RealSchur,
    poles: &[(f64, f64)],
    weight: Option<&dyn Fn(f64) -> [f64; N_OUT_CL]>,
) -> Result<([f64; N_OUT_CL], Option<[f64; N_OUT_CL]>), LinalgError> {
    let setup = Setup::new(st, cl, ff, sch);
    let spec = &st.spectrum;
    let bp = st.breakpoints(poles);
    let mut x = Vec::with_capacity(cl.n_x());
    let mut ms = [0.0f64; N_OUT_CL];
    let mut mw = [0.0f64; N_OUT_CL];
    let wt_at = |f: f64| weight.map(|g| g(f));
    let plain_psd = |f: f64, x: &mut Vec<[f64; 4]>| {
        let y = setup.total(2.0 * PI * f, x);
        psd_of(&y, spec.g_q(f), spec.coherence(f / spec.v))
    };
    let add = |ms: &mut [f64; N_OUT_CL],
               mw: &mut [f64; N_OUT_CL],
               f: f64,
               wq: f64,
               p: &[f64; N_OUT_CL]| {
        for j in 0..N_OUT_CL {
            ms[j] += wq * p[j];
        }
        if let Some(wt) = wt_at(f) {
            for j in 0..N_OUT_CL {
                mw[j] += wq * (p[j] * wt[j]);
            }
        }
    };
    // Head: the flat rectangle below the grid's start.
    let start = bp[0];
    let head = plain_psd(start, &mut x);
    add(&mut ms, &mut mw, start, start, &head);
    // The delay differences of every pair of groups.
    let pairs: Vec<(usize, usize, f64)> = (0..setup.groups.len())
        .flat_map(|a| (a + 1..setup.groups.len()).map(move |b| (a, b)))
        .map(|(a, b)| {
            let dd = setup.groups[b].delay - setup.groups[a].delay;
            (a, b, 2.0 * PI * dd)
        })
        .collect();
    let kappa_max = pairs.iter().map(|p| p.2).fold(0.0, f64::max);
    for wdw in bp.windows(2) {
        let (a, b) = (wdw[0], wdw[1]);
        let (c, h) = (0.5 * (a + b), 0.5 * (b - a));
        if kappa_max * h > st.filon_above {
            let osc: Vec<[(f64, f64); GAUSS_ORDER]> = pairs
                .iter()
                .map(|p| oscillatory_weights(p.2, c, h))
                .collect();
            for k in 0..GAUSS_ORDER {
                let f = c + h * GAUSS_X[k];
                let g = spec.g_q(f);
                let coh = spec.coherence(f / spec.v);
                let resp = setup.groups_at(2.0 * PI * f, &mut x);
                let wt = wt_at(f);
                let wq = h * GAUSS_W[k];
                for ag in &resp {
                    let p = psd_of(ag, g, coh);
                    for j in 0..N_OUT_CL {
                        ms[j] += wq * p[j];
                    }
                    if let Some(wt) = &wt {
                        for j in 0..N_OUT_CL {
                            mw[j] += wq * (p[j] * wt[j]);
                        }
                    }
                }
                for (pi, &(ga, gb, _)) in pairs.iter().enumerate() {
                    let (wr, wi) = osc[pi][k];
                    let cr = cross_of(&resp[ga], &resp[gb], g, coh);
                    for j in 0..N_OUT_CL {
                        ms[j] += 2.0 * (wr * cr[j].0 - wi * cr[j].1);
                    }
                    if let Some(wt) = &wt {
                        for j in 0..N_OUT_CL {
                            mw[j] += 2.0 * (wr * cr[j].0 * wt[j] - wi * cr[j].1 * wt[j]);
                        }
                    }
                }
            }
        } else {
            let (ua, ub) = (m::ln(a), m::ln(b));
            let (mid, half) = (0.5 * (ua + ub), 0.5 * (ub - ua));
            for (xg, wg) in GAUSS_X.iter().zip(GAUSS_W.iter()) {
                let f = m::exp(mid + half * xg);
                let p = plain_psd(f, &mut x);
                add(&mut ms, &mut mw, f, wg * half * f, &p);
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
) -> Vec<[f64; N_OUT_CL]> {
    let setup = Setup::new(st, cl, ff, sch);
    let spec = &st.spectrum;
    let mut x = Vec::new();
    freqs
        .iter()
        .map(|&f| {
            let y = setup.total(2.0 * PI * f, &mut x);
            psd_of(&y, spec.g_q(f), spec.coherence(f / spec.v))
        })
        .collect()
}
