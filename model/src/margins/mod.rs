//! Stability margins (docs/model.md §14): symmetric disk margins of the loop broken at the
//! forces the plant receives (and, for an output-feedback design, at its measurements).
//!
//! With L the loop transfer (negative feedback), S = (I + L)⁻¹ and M = S − I/2
//! (= (I − L)(I + L)⁻¹/2):
//! - the multiloop margin α = 1 / max_ω μ(M(jω)), μ bounded from above by the optimal diagonal
//!   scaling min_D σ̄(D M D⁻¹), so the reported α is never optimistic at the frequencies
//!   evaluated; every gain in [(2 − α)/(2 + α), (2 + α)/(2 − α)] with every phase within
//!   ±2 atan(α/2), in all channels at once, keeps the loop stable;
//! - the unstructured bound 1 / max σ̄(M) (any full complex perturbation);
//! - loop at a time: channel i broken, the others closed, m_i = M_ii (S_ii = 1/(1 + l_i)).
//!
//! The maximum over frequency: ω = 0 exactly, a log grid over the poles' range (a tenth of the
//! slowest to ten times the fastest), points across every lightly damped pole of the loop and
//! of its closed loop, then a golden-section refinement around the largest local maxima. The
//! expensive scaling is optimised only where the cheap balanced (Osborne) bound can exceed the
//! running maximum.

pub mod cplx;
pub mod design;
pub mod response;

use crate::linalg::schur::eigenvalues_only;
use crate::linalg::to_colmajor;
use crate::lqg::Controller;
use cplx::{
    balanced_frobenius_all, mu_upper, osborne, osborne_sweeps, sigma_max_scaled_value,
    sigma_max_value, Cmat, C,
};
use faer::Mat;
pub use response::{LoopSystem, Modal, Response, Transfer};
use std::f64::consts::PI;

/// The usual requirement for a vehicle loop: ±6 dB and ±36.9° at every input at once.
pub const VEHICLE_ALPHA: f64 = 2.0 / 3.0;

/// One disk margin and where it is smallest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Margin {
    /// The disk size α (0 for an unstable loop).
    pub alpha: f64,
    /// The frequency of the worst case, Hz (NaN for an unstable loop).
    pub f_hz: f64,
}

impl Margin {
    pub fn unstable() -> Margin {
        Margin {
            alpha: 0.0,
            f_hz: f64::NAN,
        }
    }
    fn of_peak(peak: f64, w: f64) -> Margin {
        if !(peak.is_finite() && peak > 0.0) {
            return Margin {
                alpha: 0.0,
                f_hz: w / (2.0 * PI),
            };
        }
        Margin {
            alpha: 1.0 / peak,
            f_hz: w / (2.0 * PI),
        }
    }
    /// 20 log₁₀((2 + α)/(2 − α)); `None` (infinite) for α ≥ 2.
    pub fn gm_db(&self) -> Option<f64> {
        gm_db(self.alpha)
    }
    /// 2 atan(α/2) in degrees.
    pub fn pm_deg(&self) -> f64 {
        pm_deg(self.alpha)
    }
}

/// The gain margin of a disk of size α, dB (`None`: infinite).
pub fn gm_db(alpha: f64) -> Option<f64> {
    if alpha >= 2.0 {
        None
    } else {
        Some(20.0 * crate::math::log10((2.0 + alpha) / (2.0 - alpha)))
    }
}

/// The phase margin of a disk of size α, degrees.
pub fn pm_deg(alpha: f64) -> f64 {
    (2.0 * crate::math::atan(alpha / 2.0)).to_degrees()
}

/// The margins at one break point.
#[derive(Debug, Clone, PartialEq)]
pub struct Margins {
    pub multiloop: Margin,
    pub unstructured: Margin,
    /// Loop at a time, one per channel (empty when only the multiloop margin was asked for).
    pub loops: Vec<Margin>,
}

impl Margins {
    fn unstable(m: usize, all: bool) -> Margins {
        Margins {
            multiloop: Margin::unstable(),
            unstructured: Margin::unstable(),
            loops: if all {
                vec![Margin::unstable(); m]
            } else {
                Vec::new()
            },
        }
    }
}

/// What to compute.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scope {
    /// What the fitness needs for `min_disk_margin = α_min`: the multiloop α, exact (as the
    /// reports compute it) where it is below α_min, and a guaranteed lower bound ≥ α_min where
    /// the requirement holds (the scaling is optimised only where it can decide).
    Requirement(f64),
    /// Every margin, as tight as the search makes them.
    All,
}

/// Why margins could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MarginError {
    #[error("the loop has non-finite entries")]
    NotFinite,
    #[error("the closed loop's eigenvalues did not converge")]
    Eigen,
    #[error("the controller has a direct term (D ≠ 0); hmas's controllers are strictly proper")]
    DirectTerm,
}

/// The result for one loop: its closed loop's stability and its margins.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopMargins {
    /// Largest real part of the closed-loop poles (continuous) or their spectral radius
    /// (discrete).
    pub stability: f64,
    pub stable: bool,
    pub margins: Margins,
}

/// The disk margins of `sys` (see the module's doc). `modal` is A's decomposition when the
/// caller has it cached (a full-state loop's A is the plant's).
pub fn analyse(
    sys: LoopSystem,
    modal: Option<&Modal>,
    scope: Scope,
) -> Result<LoopMargins, MarginError> {
    analyse_with_poles(sys, modal, scope, None)
}

/// [`analyse`] with `closed`, the eigenvalues of the closed loop A − B C when the caller has
/// them (the stationary response's Schur form of the same matrix): the loop's stability and
/// the grid come from them instead of an eigenvalue problem of its own. A list that cannot be
/// that matrix's (another size, non-finite, another trace) is not used.
pub fn analyse_with_poles(
    sys: LoopSystem,
    modal: Option<&Modal>,
    scope: Scope,
    closed: Option<&[(f64, f64)]>,
) -> Result<LoopMargins, MarginError> {
    analyse_inner(sys, |sys| Response::new(sys, modal), scope, closed)
}

/// [`analyse`] with the response built by `respond` from the loop's state-space form.
pub fn analyse_response(
    sys: LoopSystem,
    respond: impl FnOnce(LoopSystem) -> Response,
    scope: Scope,
) -> Result<LoopMargins, MarginError> {
    analyse_inner(sys, respond, scope, None)
}

/// The margins of `sys` with its response from `respond` and its closed-loop eigenvalues from
/// `closed` when they fit.
fn analyse_inner(
    sys: LoopSystem,
    respond: impl FnOnce(LoopSystem) -> Response,
    scope: Scope,
    closed: Option<&[(f64, f64)]>,
) -> Result<LoopMargins, MarginError> {
    let m = sys.c.nrows();
    let (stability, ready) = prepare(sys, respond, closed)?;
    let Some((resp, ws)) = ready else {
        return Ok(LoopMargins {
            stability,
            stable: false,
            margins: Margins::unstable(m, scope == Scope::All),
        });
    };
    let sweep = Sweep::new(&resp, &ws)?;
    let margins = sweep.margins(scope)?;
    Ok(LoopMargins {
        stability,
        stable: true,
        margins,
    })
}

/// The loop's stability (the largest real part of its poles, or spectral radius when
/// sampled) and, when it is stable, its response and the frequency grid of the search.
type Prepared = (f64, Option<(Response, Vec<f64>)>);

fn prepare(
    sys: LoopSystem,
    respond: impl FnOnce(LoopSystem) -> Response,
    closed: Option<&[(f64, f64)]>,
) -> Result<Prepared, MarginError> {
    let n = sys.a.nrows();
    if !(crate::linalg::all_finite(sys.a.as_ref())
        && crate::linalg::all_finite(sys.b.as_ref())
        && crate::linalg::all_finite(sys.c.as_ref()))
    {
        return Err(MarginError::NotFinite);
    }
    let discrete = sys.dt > 0.0;
    let acl = &sys.a - &sys.b * &sys.c;
    let cl = match closed {
        Some(p) if handed_poles_fit(p, &acl) => p.to_vec(),
        _ => eigenvalues_only(&to_colmajor(acl.as_ref()), n).map_err(|_| MarginError::Eigen)?,
    };
    let stability = if discrete {
        cl.iter()
            .map(|(re, im)| crate::math::hypot(*re, *im))
            .fold(0.0, f64::max)
    } else {
        cl.iter().map(|e| e.0).fold(f64::NEG_INFINITY, f64::max)
    };
    let stable = if discrete {
        stability < 1.0
    } else {
        stability < 0.0
    };
    if !stable {
        return Ok((stability, None));
    }
    let resp = respond(sys);
    let open: Vec<(f64, f64)> = match resp.poles() {
        Some(p) => p.iter().map(|z| (z.re, z.im)).collect(),
        None => eigenvalues_only(&to_colmajor(resp.sys.a.as_ref()), n)
            .map_err(|_| MarginError::Eigen)?,
    };
    let ws = grid(&open, &cl, resp.sys.dt);
    Ok((stability, Some((resp, ws))))
}

/// Whether `poles` can be the eigenvalues of `acl`: as many, finite, and summing to its trace
/// (to 1e-8 of Σ|λ| + Σ|a_ii|; a backward-stable eigenvalue problem is off by ~n ε ‖A‖). A
/// list of another matrix would misplace the grid and could miss a narrow peak.
fn handed_poles_fit(poles: &[(f64, f64)], acl: &Mat<f64>) -> bool {
    let n = acl.nrows();
    if poles.len() != n || !poles.iter().all(|z| z.0.is_finite() && z.1.is_finite()) {
        return false;
    }
    let trace: f64 = (0..n).map(|i| acl[(i, i)]).sum();
    let sum: f64 = poles.iter().map(|z| z.0).sum();
    let imag: f64 = poles.iter().map(|z| z.1).sum();
    let scale: f64 = poles
        .iter()
        .map(|z| crate::math::hypot(z.0, z.1))
        .sum::<f64>()
        + (0..n).map(|i| acl[(i, i)].abs()).sum::<f64>();
    (sum - trace).abs() <= 1e-8 * scale && imag.abs() <= 1e-8 * scale
}

/// One frequency of a margin profile (for a figure): the multiloop disk margin
/// α(ω) = 1/μ_ub(M(jω)) and each loop's α_i(ω) = 1/|M_ii(jω)|. The margins of [`analyse`] are
/// the minima of these over ω (found there by refinement between grid points).
#[derive(Debug, Clone, PartialEq)]
pub struct ProfilePoint {
    pub f_hz: f64,
    pub multiloop: f64,
    pub loops: Vec<f64>,
}

/// The margins of a stable loop over the frequency grid of [`analyse`] (ω > 0, or up to π/T
/// for a sampled loop); `Ok(None)` for an unstable loop, which has no margin to draw.
pub fn profile_response(
    sys: LoopSystem,
    respond: impl FnOnce(LoopSystem) -> Response,
) -> Result<Option<Vec<ProfilePoint>>, MarginError> {
    let Some((resp, ws)) = prepare(sys, respond, None)?.1 else {
        return Ok(None);
    };
    let out = ws
        .iter()
        .filter(|w| **w > 0.0)
        .filter_map(|&w| m_of(resp.at(w)).map(|m| (w, m)))
        .map(|(w, m)| {
            let (mu, _) = mu_upper(&m, &osborne(&m));
            ProfilePoint {
                f_hz: w / (2.0 * PI),
                multiloop: 1.0 / mu,
                loops: (0..m.m).map(|i| 1.0 / m.at(i, i).abs()).collect(),
            }
        })
        .collect();
    Ok(Some(out))
}

/// M = (I + L)⁻¹ − I/2; `None` when I + L is singular (a closed-loop pole on the point).
/// I + L is formed and eliminated in L's storage.
fn m_of(l: Cmat) -> Option<Cmat> {
    let m = l.m;
    let mut ipl = l;
    for i in 0..m {
        ipl.v[i * m + i] += C::ONE;
    }
    let mut s = ipl.into_inverse()?;
    for i in 0..m {
        s.v[i * m + i].re -= 0.5;
    }
    s.is_finite().then_some(s)
}

/// The frequencies (rad/s) at which M is evaluated: ω = 0, a log grid of 24 points per decade
/// from a tenth of the slowest pole to ten times the fastest (to π/T for a sampled loop, which
/// is included), and across every pole with a resonance: its damped frequency and ±σ/4, ±σ/2,
/// ±σ, ±2σ around it (σ its decay rate), so that no peak of half-width σ falls between points.
/// A sampled loop's poles z map to s = ln z / T.
pub fn grid(open: &[(f64, f64)], closed: &[(f64, f64)], dt: f64) -> Vec<f64> {
    let to_s = |(re, im): (f64, f64)| -> (f64, f64) {
        if dt > 0.0 {
            let r = crate::math::hypot(re, im);
            if r == 0.0 {
                return (f64::NEG_INFINITY, 0.0);
            }
            (crate::math::ln(r) / dt, im.atan2(re) / dt)
        } else {
            (re, im)
        }
    };
    let n_open = open.len();
    let poles: Vec<(f64, f64)> = open.iter().chain(closed).map(|p| to_s(*p)).collect();
    let w_top = if dt > 0.0 { PI / dt } else { f64::INFINITY };
    let mags: Vec<f64> = poles
        .iter()
        .filter(|p| p.0.is_finite())
        .map(|p| crate::math::hypot(p.0, p.1))
        .filter(|m| *m > 0.0 && m.is_finite())
        .collect();
    let lo = mags.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = mags.iter().copied().fold(0.0, f64::max);
    let (lo, hi) = if mags.is_empty() {
        (1e-3, 1e4)
    } else {
        ((0.1 * lo).max(1e-9), (10.0 * hi).min(w_top))
    };
    let hi = hi.max(lo * 10.0).min(w_top);
    let mut ws = vec![0.0];
    let per_decade = 16.0;
    let decades = crate::math::log10(hi / lo);
    let count = (decades * per_decade).ceil().max(1.0) as usize;
    for i in 0..=count {
        ws.push(lo * crate::math::pow(10.0, decades * i as f64 / count as f64));
    }
    for (i, (re, im)) in poles.iter().enumerate() {
        if !re.is_finite() {
            continue;
        }
        let wd = im.abs();
        let sigma = re.abs();
        // M peaks where I + L is nearly singular: at the closed loop's resonances. Near an
        // open-loop pole L is large and M tends to −I/2, so three points mark it.
        let offsets: &[f64] = if i < n_open {
            &[-1.0, 0.0, 1.0]
        } else {
            &[-2.0, -1.0, -0.5, -0.25, 0.0, 0.25, 0.5, 1.0, 2.0]
        };
        if wd > 0.0 && sigma < wd {
            for k in offsets {
                ws.push(wd + k * sigma);
            }
        } else {
            ws.push(crate::math::hypot(*re, *im));
        }
    }
    if dt > 0.0 {
        ws.push(w_top);
    }
    ws.retain(|w| w.is_finite() && *w >= 0.0 && *w <= w_top);
    ws.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    ws.dedup_by(|a, b| (*a - *b).abs() <= 1e-12 * b.abs().max(1e-300));
    ws
}

/// M over the grid, and the searches for its maxima.
struct Sweep<'a> {
    resp: &'a Response,
    ws: Vec<f64>,
    ms: Vec<Cmat>,
    /// Cross-checked at the worst point: modal and direct responses agree.
    checked: std::cell::Cell<bool>,
}

impl<'a> Sweep<'a> {
    fn new(resp: &'a Response, ws: &[f64]) -> Result<Self, MarginError> {
        let mut ms = Vec::with_capacity(ws.len());
        let mut kept = Vec::with_capacity(ws.len());
        // A point on an undamped pole of L itself (L infinite, M = −I/2 in the limit) says
        // nothing; it is left out. None left is an error.
        for (&w, l) in ws.iter().zip(resp.at_many(ws)) {
            if let Some(m) = m_of(l) {
                ms.push(m);
                kept.push(w);
            }
        }
        if ms.is_empty() {
            return Err(MarginError::NotFinite);
        }
        Ok(Sweep {
            resp,
            ws: kept,
            ms,
            checked: std::cell::Cell::new(false),
        })
    }

    fn m_at(&self, w: f64) -> Option<Cmat> {
        m_of(self.resp.at(w))
    }

    fn margins(&self, scope: Scope) -> Result<Margins, MarginError> {
        let floor = match scope {
            Scope::Requirement(a) if a > 0.0 => 1.0 / a,
            _ => 0.0,
        };
        let multiloop = self.multiloop(floor)?;
        if scope != Scope::All {
            return Ok(Margins {
                multiloop,
                unstructured: Margin::unstable(),
                loops: Vec::new(),
            });
        }
        let unstructured = self.peak(sigma_max_value);
        let loops = (0..self.resp.m)
            .map(|i| self.peak(move |m| m.at(i, i).abs()))
            .collect();
        Ok(Margins {
            multiloop,
            unstructured,
            loops,
        })
    }

    /// The largest value of `f(M(ω))`: the grid, then the top local maxima refined.
    fn peak(&self, f: impl Fn(&Cmat) -> f64) -> Margin {
        let vals: Vec<f64> = self.ms.iter().map(&f).collect();
        let (mut best, mut wbest) = (f64::NEG_INFINITY, 0.0);
        for i in top_local_maxima(&vals, 3) {
            let (lo, hi) = self.bracket(i);
            let (v, w) = golden_max(lo, hi, |w| self.m_at(w).map_or(f64::INFINITY, |m| f(&m)));
            let (v, w) = if vals[i] >= v {
                (vals[i], self.ws[i])
            } else {
                (v, w)
            };
            if v > best {
                best = v;
                wbest = w;
            }
        }
        Margin::of_peak(best, wbest)
    }

    fn bracket(&self, i: usize) -> (f64, f64) {
        let lo = if i == 0 { self.ws[0] } else { self.ws[i - 1] };
        let hi = if i + 1 == self.ws.len() {
            self.ws[i]
        } else {
            self.ws[i + 1]
        };
        (lo, hi)
    }

    /// max μ_ub(M(ω)): optimise the scaling only where the balanced bound can beat the running
    /// maximum (in decreasing order of that bound), then refine the largest local maxima with
    /// the scaling of their grid point held, and optimise it again at the refined frequency.
    /// With `floor` > 0 (a requirement μ ≤ floor), points whose cheap bound is below it are
    /// not optimised: the result is exact above the floor and a valid bound below it.
    fn multiloop(&self, floor: f64) -> Result<Margin, MarginError> {
        let n = self.ws.len();
        // The cheapest bound first: ‖D M D⁻¹‖_F ≥ σ̄(D M D⁻¹) ≥ μ_ub with a short balancing; then
        // σ̄ with that scaling; the optimisation only where both can beat the running maximum.
        let cheap: Vec<f64> = balanced_frobenius_all(&self.ms, 2);
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| {
            cheap[b]
                .partial_cmp(&cheap[a])
                .unwrap_or(std::cmp::Ordering::Equal)
        });
        let mut vals: Vec<f64> = cheap.clone();
        let mut scal: Vec<Option<Vec<f64>>> = vec![None; n];
        let mut best = 0.0f64;
        let mut wbest = 0.0;
        // Below the floor a point is not optimised, but its bound still counts.
        let mut bound = (0.0f64, 0.0);
        for &i in &order {
            if cheap[i] <= best {
                break;
            }
            if cheap[i] <= floor {
                if cheap[i] > bound.0 {
                    bound = (cheap[i], self.ws[i]);
                }
                continue;
            }
            let d = osborne(&self.ms[i]);
            let balanced = sigma_max_scaled_value(&self.ms[i], &d);
            vals[i] = balanced;
            if balanced <= best {
                continue;
            }
            let (mu, d) = mu_upper(&self.ms[i], &d);
            let mu = mu.min(balanced);
            vals[i] = mu;
            scal[i] = Some(d);
            if mu > best {
                best = mu;
                wbest = self.ws[i];
            }
        }
        // Local maxima among the optimised points (the others are below the running maximum).
        let optimised: Vec<f64> = (0..n)
            .map(|i| {
                if scal[i].is_some() {
                    vals[i]
                } else {
                    f64::NEG_INFINITY
                }
            })
            .collect();
        for i in top_local_maxima(&optimised, 3) {
            let Some(d) = scal[i].clone() else { continue };
            let (lo, hi) = self.bracket(i);
            let (_, w) = golden_max(lo, hi, |w| {
                self.m_at(w)
                    .map_or(f64::INFINITY, |m| sigma_max_scaled_value(&m, &d))
            });
            let Some(mw) = self.m_at(w) else {
                return Ok(Margin::of_peak(f64::INFINITY, w));
            };
            let (mu, _) = mu_upper(&mw, &d);
            if mu > best {
                best = mu;
                wbest = w;
            }
        }
        if bound.0 > best {
            // Every optimised point is below the floor's cheap bounds: refine the largest
            // cheap bound too, so that a peak between grid points cannot hide under the floor.
            let i = self.ws.iter().position(|w| *w == bound.1).unwrap_or(0);
            let d = osborne_sweeps(&self.ms[i], 2);
            let (lo, hi) = self.bracket(i);
            let (v, w) = golden_max(lo, hi, |w| {
                self.m_at(w)
                    .map_or(f64::INFINITY, |m| m.scaled_frobenius(&d))
            });
            // The loose bound may cross the floor where μ does not: decide it there.
            let v = match self.m_at(w) {
                Some(mw) if v > floor => {
                    let d = osborne(&mw);
                    v.min(mu_upper(&mw, &d).0)
                }
                _ => v,
            };
            best = bound.0.max(v);
            wbest = if v > bound.0 { w } else { bound.1 };
        }
        self.check_at(wbest)?;
        Ok(Margin::of_peak(best, wbest))
    }

    /// The modal response against a dense solve at the worst frequency: an eigenvector basis
    /// that lost accuracy shows here.
    fn check_at(&self, w: f64) -> Result<(), MarginError> {
        if !self.resp.is_modal() || self.checked.get() {
            return Ok(());
        }
        let a = self.resp.at(w);
        let b = self.resp.direct_at(w);
        let scale = b.v.iter().map(|z| z.abs()).fold(1.0, f64::max);
        let diff =
            a.v.iter()
                .zip(&b.v)
                .map(|(x, y)| (*x - *y).abs())
                .fold(0.0, f64::max);
        if !(diff <= 1e-7 * scale) {
            return Err(MarginError::NotFinite);
        }
        self.checked.set(true);
        Ok(())
    }
}

/// The indices of the `k` largest local maxima of `v` (ends included).
fn top_local_maxima(v: &[f64], k: usize) -> Vec<usize> {
    let n = v.len();
    let mut idx: Vec<usize> = (0..n)
        .filter(|&i| {
            v[i].is_finite() && (i == 0 || v[i] >= v[i - 1]) && (i + 1 == n || v[i] >= v[i + 1])
        })
        .collect();
    idx.sort_by(|&a, &b| v[b].partial_cmp(&v[a]).unwrap_or(std::cmp::Ordering::Equal));
    idx.truncate(k);
    idx
}

/// The maximum of `f` on [lo, hi] by golden-section search (on log ω where lo > 0).
fn golden_max(lo: f64, hi: f64, f: impl Fn(f64) -> f64) -> (f64, f64) {
    if !(hi > lo) {
        return (f(lo), lo);
    }
    let log = lo > 0.0;
    let (to, from) = (
        |x: f64, log: bool| if log { crate::math::ln(x) } else { x },
        |x: f64, log: bool| if log { crate::math::exp(x) } else { x },
    );
    let (mut a, mut b) = (to(lo, log), to(hi, log));
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut x1 = b - g * (b - a);
    let mut x2 = a + g * (b - a);
    let mut f1 = f(from(x1, log));
    let mut f2 = f(from(x2, log));
    for _ in 0..30 {
        if f1 < f2 {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + g * (b - a);
            f2 = f(from(x2, log));
        } else {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - g * (b - a);
            f1 = f(from(x1, log));
        }
        // 1e-5 of a bracket that starts at about a tenth of a decade: the value of a smooth
        // maximum is then exact to ~1e-10.
        if (b - a).abs() <= 1e-5 * (if log { 1.0 } else { hi }) {
            break;
        }
    }
    if f1 >= f2 {
        (f1, from(x1, log))
    } else {
        (f2, from(x2, log))
    }
}

/// The full-state loop K (sI − A)⁻¹ B_u, broken at the forces the plant receives.
pub fn state_feedback(a: &Mat<f64>, b_u: &Mat<f64>, k: &Mat<f64>) -> LoopSystem {
    LoopSystem {
        a: a.clone(),
        b: b_u.clone(),
        c: k.clone(),
        dt: 0.0,
    }
}

/// The plant as the controller sees it: x' = A x + B_u u, y = C_m x + D_m u (continuous, or
/// the zero-order hold Φ, Γ with `dt` > 0).
#[derive(Debug, Clone)]
pub struct SensedPlant {
    pub a: Mat<f64>,
    pub b_u: Mat<f64>,
    pub c_m: Mat<f64>,
    pub d_m: Mat<f64>,
    pub dt: f64,
}

/// The margins of the output-feedback loop of `p` and `ctrl`, at the plant input or at the
/// measurements, with L evaluated as the product of the controller's and the plant's
/// transfers (each in its own modal form; `plant_modal` is the plant's (A, B_u) when cached).
pub fn output_feedback_analysis(
    p: &SensedPlant,
    ctrl: &Controller,
    at_output: bool,
    plant_modal: Option<&Modal>,
    scope: Scope,
    closed: Option<&[(f64, f64)]>,
) -> Result<LoopMargins, MarginError> {
    let (sys, g1, g2) = output_feedback_series(p, ctrl, at_output, plant_modal)?;
    analyse_inner(sys, |sys| Response::series(sys, g1, g2), scope, closed)
}

/// [`output_feedback_analysis`]'s margins over frequency at the plant input.
pub fn output_feedback_profile(
    p: &SensedPlant,
    ctrl: &Controller,
) -> Result<Option<Vec<ProfilePoint>>, MarginError> {
    let (sys, g1, g2) = output_feedback_series(p, ctrl, false, None)?;
    profile_response(sys, |sys| Response::series(sys, g1, g2))
}

/// The output-feedback loop and its two factors, in the order the loop multiplies them.
fn output_feedback_series(
    p: &SensedPlant,
    ctrl: &Controller,
    at_output: bool,
    plant_modal: Option<&Modal>,
) -> Result<(LoopSystem, Transfer, Transfer), MarginError> {
    let sys = output_feedback(p, ctrl, at_output)?;
    let py = Transfer::new(&p.a, &p.b_u, &p.c_m, &p.d_m, plant_modal);
    let ck = Transfer::new(&ctrl.a, &ctrl.b, &ctrl.c, &ctrl.d, None);
    let (g1, g2) = if at_output { (py, ck) } else { (ck, py) };
    Ok((sys, g1, g2))
}

/// The output-feedback loop −C(s) P_y(s) broken at the plant input (states: plant, then
/// controller), or −P_y(s) C(s) broken at the measurements (controller, then plant).
pub fn output_feedback(
    p: &SensedPlant,
    ctrl: &Controller,
    at_output: bool,
) -> Result<LoopSystem, MarginError> {
    if ctrl.d.col_iter().any(|c| c.iter().any(|v| *v != 0.0)) {
        return Err(MarginError::DirectTerm);
    }
    let n = p.a.nrows();
    let nk = ctrl.a.nrows();
    let bkcm = &ctrl.b * &p.c_m; // nk × n
    let bkdm = &ctrl.b * &p.d_m; // nk × 4
    let nz = n + nk;
    if !at_output {
        let a = Mat::from_fn(nz, nz, |i, j| match (i < n, j < n) {
            (true, true) => p.a[(i, j)],
            (true, false) => 0.0,
            (false, true) => bkcm[(i - n, j)],
            (false, false) => ctrl.a[(i - n, j - n)],
        });
        let b = Mat::from_fn(nz, p.b_u.ncols(), |i, j| {
            if i < n {
                p.b_u[(i, j)]
            } else {
                bkdm[(i - n, j)]
            }
        });
        let c = Mat::from_fn(ctrl.c.nrows(), nz, |i, j| {
            if j < n {
                0.0
            } else {
                -ctrl.c[(i, j - n)]
            }
        });
        return Ok(LoopSystem { a, b, c, dt: p.dt });
    }
    let buck = &p.b_u * &ctrl.c; // n × nk
    let dmck = &p.d_m * &ctrl.c; // p × nk
    let a = Mat::from_fn(nz, nz, |i, j| match (i < nk, j < nk) {
        (true, true) => ctrl.a[(i, j)],
        (true, false) => 0.0,
        (false, true) => buck[(i - nk, j)],
        (false, false) => p.a[(i - nk, j - nk)],
    });
    let b = Mat::from_fn(nz, ctrl.b.ncols(), |i, j| {
        if i < nk {
            ctrl.b[(i, j)]
        } else {
            0.0
        }
    });
    let c = Mat::from_fn(p.c_m.nrows(), nz, |i, j| {
        if j < nk {
            -dmck[(i, j)]
        } else {
            -p.c_m[(i, j - nk)]
        }
    });
    Ok(LoopSystem { a, b, c, dt: p.dt })
}

/// The zero-order hold of x' = A x + B u at `dt`: (Φ, Γ) from one exponential of
/// [[A, B], [0, 0]] dt.
pub fn zoh(a: &Mat<f64>, b: &Mat<f64>, dt: f64) -> (Mat<f64>, Mat<f64>) {
    let n = a.nrows();
    let m = b.ncols();
    let blk = Mat::from_fn(n + m, n + m, |i, j| {
        if i >= n {
            0.0
        } else if j < n {
            a[(i, j)] * dt
        } else {
            b[(i, j - n)] * dt
        }
    });
    let e = crate::linalg::expm::expm(blk.as_ref());
    (
        e.submatrix(0, 0, n, n).to_owned(),
        e.submatrix(0, n, n, m).to_owned(),
    )
}

/// The spectral radius of a square matrix (NaN if its eigenvalues do not converge).
pub fn spectral_radius(a: &Mat<f64>) -> f64 {
    eigenvalues_only(&to_colmajor(a.as_ref()), a.nrows()).map_or(f64::NAN, |e| {
        e.iter()
            .map(|(re, im)| crate::math::hypot(*re, *im))
            .fold(0.0, f64::max)
    })
}

#[cfg(test)]
mod tests;
