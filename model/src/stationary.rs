//! Stationary (infinite-horizon) RMS on the random road from the closed loop's frequency
//! response (docs/model.md §9): RMS_j² = ∫ [H(f) S(f) H(f)ᴴ]_jj df with the exact coherence and delay.
//!
//! The left and right tracks drive the front wheels directly and the rear wheels delayed by τ,
//! so each track enters through b_L(ω) = b_1 + b_3 e^{−jωτ} (and likewise right), and
//! S = G_q(f) [[1, γ], [γ, 1]] on (left, right). A_cl is reduced once to real Schur form, so
//! each frequency costs one O(n²) quasi-triangular back substitution. The integral runs over
//! logarithmic panels plus panels scaled to the half-width of every lightly damped pole:
//! Gauss–Legendre in ln f where a panel is narrow against the delay's period 1/τ, Filon's rule
//! for the front/rear cross terms where it is not (see [`Quadrature`]); the tyre-load
//! feedthrough beyond f_max is added in closed form.

use crate::closed_loop::{ClosedLoop, Poles, Rms, N_OUT_CL};
use crate::comfort::weights_squared;
use crate::linalg::fma::{product, product_tn};
use crate::linalg::schur::RealSchur;
use crate::linalg::{from_colmajor, LinalgError};
use crate::math as m;
use crate::road::RoadSpectrum;
use std::f64::consts::PI;

#[cfg(target_arch = "x86_64")]
mod zmm;

#[derive(Debug, Clone)]
pub struct Stationary {
    pub spectrum: RoadSpectrum,
    pub f_min: f64,
    pub f_max: f64,
    pub points_per_decade: usize,
    /// A panel whose half-width spans more than this phase of the rear delay, κh with
    /// κ = 2πτ, is integrated by Filon's rule (see [`Quadrature`]); `f64::INFINITY` turns
    /// that off (only for checks against a dense grid).
    pub filon_above: f64,
}

/// Default of [`Stationary::filon_above`]: a panel wider than ≈ 1.3 periods of e^{jωτ}.
/// Narrower panels keep plain Gauss–Legendre, whose error on e^{jθx} over [−1, 1] is about
/// 2·10⁻¹⁸ θ¹⁶, 10⁻⁸ at θ = 4; a Filon node costs two plain ones (the four wheels apart).
/// On box draws a threshold of 2 (0.6 periods) takes a third more Filon nodes for the same
/// worst error against a dense grid (docs/numerics.md §2, "The grid").
pub const FILON_ABOVE: f64 = 4.0;

/// Nodes of the stationary integral. On a panel narrow against the rear-axle delay's period
/// 1/τ the whole PSD is smooth and Gauss–Legendre in ln f integrates it (`plain`). On a wider
/// panel (above ≈ 20 Hz with the default grid) the PSD carries the cross terms of front and
/// rear wheels, 2 Re(e^{jκf} C(f)) with κ = 2πτ, which oscillate faster than the nodes resolve;
/// there the PSD is split into its smooth part g·S (Gauss–Legendre in f) and g·C, integrated
/// against e^{jκf} exactly for its degree-7 interpolant (Filon's rule, complex weights).
#[derive(Debug, Clone, Default)]
pub struct Quadrature {
    /// Where the grid starts ([`Stationary::lower_limit`]); below it the PSD counts as flat.
    pub start: f64,
    /// (f, weight) of the plain nodes.
    pub plain: Vec<(f64, f64)>,
    /// (f, weight of g·S, complex weight (re, im) of g·C against e^{jκf}) of the Filon nodes.
    pub filon: Vec<(f64, f64, (f64, f64))>,
}

/// One closed loop's values on the grid against a denser one ([`Stationary::grid_error`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridError {
    /// The largest relative RMS error of any index or force.
    pub rms: f64,
    /// The largest relative mean-square error of any index or force.
    pub mean_square: f64,
    /// The grid's nodes, all kinds.
    pub nodes: usize,
    /// How many of them are Filon nodes (each a solve of the four wheels apart).
    pub filon: usize,
}

impl Quadrature {
    pub fn len(&self) -> usize {
        self.plain.len() + self.filon.len()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Stationary {
    /// Where the grid starts: f_min, or a decade below the slowest pole if that is lower.
    /// Below the start the PSD is taken as flat (a rectangle), which holds only well below
    /// every pole: a design with a pole at 1e-3 Hz would otherwise lose 5 % of an index.
    pub fn lower_limit(&self, poles: &[(f64, f64)]) -> f64 {
        let slowest = poles
            .iter()
            .map(|&(re, im)| m::hypot(re, im) / (2.0 * PI))
            .fold(f64::INFINITY, f64::min);
        self.f_min.min(0.1 * slowest).max(1e-6 * self.f_min)
    }

    /// Panel breakpoints for a closed loop with the given poles: a logarithmic set from
    /// [`Self::lower_limit`], plus f_d + σ·{0, ±1.5, ±8} around each lightly damped pole
    /// (σ = |Re λ|/2π is the half-width of its resonance), continued geometrically (30σ, ×4)
    /// while the offset is below f_d/4 — a very sharp resonance's tails are then graded into
    /// the logarithmic panels instead of sitting near a wide panel's edge. Poles at nearly the
    /// same place share one set. (Denser offsets, {1, 3, 8}σ then 20σ × 2.5, take a quarter
    /// more nodes for the same worst error on box draws: docs/numerics.md §2, "The grid".)
    pub fn breakpoints(&self, poles: &[(f64, f64)]) -> Vec<f64> {
        let f_lo = self.lower_limit(poles);
        let decades = m::log10(self.f_max / f_lo);
        let panels = ((decades * self.points_per_decade as f64) / GAUSS_ORDER as f64)
            .ceil()
            .max(1.0) as usize;
        let mut f: Vec<f64> = (0..=panels)
            .map(|i| f_lo * m::pow(10.0, decades * i as f64 / panels as f64))
            .collect();
        let mut res: Vec<(f64, f64)> = poles
            .iter()
            .filter(|p| p.1 > 0.0)
            .map(|&(re, im)| (im / (2.0 * PI), re.abs() / (2.0 * PI)))
            .filter(|&(fd, sigma)| sigma <= 0.3 * fd)
            .collect();
        res.sort_by(|a, b| a.0.partial_cmp(&b.0).expect("finite poles"));
        // Poles at nearly the same frequency and of nearly the same width share breakpoints
        // (the four corners' stator modes); a sharp and a broad one at one frequency do not.
        let mut groups: Vec<(f64, f64)> = Vec::new();
        for (fd, sigma) in res {
            let near = groups.iter_mut().find(|g| {
                (fd - g.0).abs() < 0.25 * g.1.min(sigma) && g.1.max(sigma) < 1.5 * g.1.min(sigma)
            });
            match near {
                Some(g) => g.1 = g.1.min(sigma),
                None => groups.push((fd, sigma)),
            }
        }
        for (fd, sigma) in groups {
            let mut offsets = vec![0.0, 1.5, 8.0];
            let mut c: f64 = 30.0;
            while c * sigma < 0.25 * fd {
                offsets.push(c);
                c *= 4.0;
            }
            for c in offsets {
                for x in [fd - c * sigma, fd + c * sigma] {
                    if x > f_lo && x < self.f_max {
                        f.push(x);
                    }
                }
            }
        }
        f.sort_by(|a, b| a.partial_cmp(b).expect("finite grid"));
        f.dedup_by(|a, b| (*a - *b).abs() <= 1e-9 * b.abs());
        f
    }

    /// Quadrature nodes and weights in f for ∫ P(f) df (see [`Quadrature`]).
    pub fn quadrature(&self, poles: &[(f64, f64)]) -> Quadrature {
        let bp = self.breakpoints(poles);
        let kappa = 2.0 * PI * self.spectrum.delay();
        let mut q = Quadrature {
            start: bp[0],
            ..Quadrature::default()
        };
        for w in bp.windows(2) {
            let (a, b) = (w[0], w[1]);
            let (c, h) = (0.5 * (a + b), 0.5 * (b - a));
            if kappa * h > self.filon_above {
                let filon = filon_weights(kappa * h);
                // e^{jκf} = e^{jκc} e^{jκh x} on f = c + h x.
                let (sin, cos) = m::sin_cos(kappa * c);
                for k in 0..GAUSS_ORDER {
                    let (wr, wi) = filon[k];
                    q.filon.push((
                        c + h * GAUSS_X[k],
                        h * GAUSS_W[k],
                        (h * (wr * cos - wi * sin), h * (wr * sin + wi * cos)),
                    ));
                }
            } else {
                let (ua, ub) = (m::ln(a), m::ln(b));
                let (mid, half) = (0.5 * (ua + ub), 0.5 * (ub - ua));
                for (x, wt) in GAUSS_X.iter().zip(GAUSS_W.iter()) {
                    let f = m::exp(mid + half * x);
                    q.plain.push((f, wt * half * f));
                }
            }
        }
        q
    }

    /// The reference of the grid's accuracy checks: the same spectrum on 2400 points per
    /// decade (100 times the default's) with plain Gauss–Legendre everywhere, so that neither
    /// the node spacing nor Filon's rule is what it is checked against.
    pub fn dense(&self) -> Stationary {
        Stationary {
            points_per_decade: 2400,
            filon_above: f64::INFINITY,
            ..self.clone()
        }
    }

    /// This grid against `dense` (normally [`Self::dense`]) on one closed loop: the test of
    /// the box draws and the `grid_accuracy` example both measure the grid this way.
    pub fn grid_error(
        &self,
        dense: &Stationary,
        cl: &ClosedLoop,
    ) -> Result<GridError, LinalgError> {
        let (a, b) = (self.mean_squares(cl)?, dense.mean_squares(cl)?);
        let (_, poles) = stable_schur(cl)?;
        let quad = self.quadrature(&poles);
        let rel = |f: &dyn Fn(f64) -> f64| {
            (0..a.len())
                .map(|j| (f(a[j]) / f(b[j]) - 1.0).abs())
                .fold(0.0f64, f64::max)
        };
        Ok(GridError {
            rms: rel(&|v| v.sqrt()),
            mean_square: rel(&|v| v),
            nodes: quad.len(),
            filon: quad.filon.len(),
        })
    }

    /// Stationary RMS of the 11 indices and 4 forces (the road's part and, in an LQG loop,
    /// the sensor noise's); an unstable closed loop has none.
    pub fn rms(&self, cl: &ClosedLoop) -> Result<Rms, LinalgError> {
        let rms = Rms::from_mean_squares(&self.mean_squares(cl)?);
        if !rms.is_finite() {
            return Err(LinalgError::NotFinite);
        }
        Ok(rms)
    }

    /// The exact one-sided PSD of every output at each frequency of `freqs` (Hz) due to the
    /// road: the curve whose integral is the road's part of the RMS. An unstable closed loop
    /// has none.
    pub fn psd(&self, cl: &ClosedLoop, freqs: &[f64]) -> Result<Vec<[f64; N_OUT_CL]>, LinalgError> {
        let (sch, _) = stable_schur(cl)?;
        if let Some(ff) = &cl.preview {
            return crate::preview::stationary::psd(self, cl, ff, &sch, freqs);
        }
        let resp = Response::new(cl, &sch, self.spectrum.delay());
        let mut x = Vec::new();
        // Two frequencies per solve, as in the integral.
        let mut out = Vec::with_capacity(freqs.len());
        for pair in freqs.chunks(2) {
            let fb = *pair.get(1).unwrap_or(&pair[0]);
            let psds = resp.output_psds([pair[0], fb], &self.spectrum, &mut x);
            out.extend_from_slice(&psds[..pair.len()]);
        }
        Ok(out)
    }

    /// Mean squares of every output: the road's part and, in an LQG loop, the noise's (the
    /// same noise part as [`Self::moments`], so that an LQG loop's plain values agree bit for
    /// bit too).
    pub fn mean_squares(&self, cl: &ClosedLoop) -> Result<[f64; N_OUT_CL], LinalgError> {
        let (sch, poles) = stable_schur(cl)?;
        let (mut ms, _) = self.integrate(cl, &sch, &poles, None)?;
        if let Some((noise, _)) = crate::lqg::noise_moments(cl, &sch)? {
            for (m, v) in ms.iter_mut().zip(noise) {
                *m += v;
            }
        }
        Ok(ms)
    }

    /// The plain and the ISO 2631-weighted (by [`weights_squared`]) mean squares of every
    /// output from one pass over the quadrature, plus the noise's part in an LQG loop: the
    /// evaluator's RMS and ISO values cost one Schur form and one set of frequency responses.
    /// The plain ones are bit for bit those of [`Self::rms`].
    pub fn moments(&self, cl: &ClosedLoop) -> Result<Moments, LinalgError> {
        self.moments_and_poles(cl).map(|(m, _)| m)
    }

    /// [`Self::moments`] and the closed loop's eigenvalues from the Schur form it computed, so
    /// that a margin of the same loop needs no eigenvalue problem of its own.
    pub fn moments_and_poles(&self, cl: &ClosedLoop) -> Result<(Moments, Poles), LinalgError> {
        let (sch, poles) = stable_schur(cl)?;
        let (plain, weighted) = self.integrate(cl, &sch, &poles, Some(&weights_squared))?;
        let mut out = (plain, weighted.expect("asked for"));
        add_noise(cl, &sch, std::slice::from_mut(&mut out))?;
        Ok((out, poles))
    }

    fn integrate(
        &self,
        cl: &ClosedLoop,
        sch: &RealSchur,
        poles: &[(f64, f64)],
        weight: Option<&dyn Fn(f64) -> [f64; N_OUT_CL]>,
    ) -> Integral {
        if let Some(ff) = &cl.preview {
            return crate::preview::stationary::integrate(self, cl, ff, sch, poles, weight);
        }
        #[cfg(target_arch = "x86_64")]
        if crate::linalg::dense::simd::avx2() {
            // SAFETY: `avx2()` checked that the CPU has AVX2.
            return unsafe { wide::integrate(self, cl, sch, poles, weight) };
        }
        self.integrate_body(cl, sch, poles, weight)
    }

    /// The body of [`Self::integrate`], inlined into a portable and an AVX2 copy: the same
    /// operations lane by lane, so both give the same bits (the wider registers hold two
    /// nodes' right-hand sides, or one Filon node's four wheels).
    #[inline(always)]
    fn integrate_body(
        &self,
        cl: &ClosedLoop,
        sch: &RealSchur,
        poles: &[(f64, f64)],
        weight: Option<&dyn Fn(f64) -> [f64; N_OUT_CL]>,
    ) -> Integral {
        let quad = self.quadrature(poles);
        let resp = Response::new(cl, sch, self.spectrum.delay());
        let mut x = Vec::with_capacity(cl.n_x());
        let mut ms = [0.0f64; N_OUT_CL];
        let mut mw = [0.0f64; N_OUT_CL];
        let wt_at = |f: f64| weight.map(|g| g(f));
        // Below the grid's start the PSD is flat (road) or vanishing (accelerations): a rectangle.
        let head = resp.output_psd(quad.start, &self.spectrum, &mut x);
        let wt = wt_at(quad.start);
        for j in 0..N_OUT_CL {
            ms[j] += head[j] * quad.start;
            if let Some(wt) = &wt {
                mw[j] += head[j] * wt[j] * quad.start;
            }
        }
        for pair in quad.plain.chunks(2) {
            let fb = pair.get(1).unwrap_or(&pair[0]).0;
            let psds = resp.output_psds([pair[0].0, fb], &self.spectrum, &mut x);
            for (&(f, w), p) in pair.iter().zip(&psds) {
                for j in 0..N_OUT_CL {
                    ms[j] += w * p[j];
                }
                if let Some(wt) = wt_at(f) {
                    for j in 0..N_OUT_CL {
                        mw[j] += w * (p[j] * wt[j]);
                    }
                }
            }
        }
        for &(f, w, (wr, wi)) in &quad.filon {
            let (smooth, cross) = resp.split_psd(f, &self.spectrum, &mut x);
            for j in 0..N_OUT_CL {
                let (cr, ci) = cross[j];
                ms[j] += w * smooth[j] + 2.0 * (wr * cr - wi * ci);
            }
            if let Some(wt) = wt_at(f) {
                for j in 0..N_OUT_CL {
                    let (cr, ci) = (cross[j].0 * wt[j], cross[j].1 * wt[j]);
                    mw[j] += w * (smooth[j] * wt[j]) + 2.0 * (wr * cr - wi * ci);
                }
            }
        }
        // Tail beyond f_max: only direct feedthrough of the road survives (|H| → |D|); the
        // coherence has vanished there, and the front/rear cross terms oscillate away.
        let tail = self.spectrum.tail_variance(self.f_max);
        let wt = wt_at(self.f_max);
        for j in 0..N_OUT_CL {
            let d2: f64 = (0..4).map(|i| cl.d[(j, i)] * cl.d[(j, i)]).sum();
            ms[j] += d2 * tail;
            if let Some(wt) = &wt {
                mw[j] += d2 * tail * wt[j];
            }
        }
        if !ms.iter().chain(&mw).all(|v| v.is_finite()) {
            return Err(LinalgError::NotFinite);
        }
        Ok((ms, weight.map(|_| mw)))
    }
}

/// The plain and the weighted mean squares of every output.
pub type Moments = ([f64; N_OUT_CL], [f64; N_OUT_CL]);

/// What a stationary integral gives: every output's plain mean square and, when it was given
/// a weight, the weighted one too; an error when a node's response is not finite.
pub(crate) type Integral = Result<([f64; N_OUT_CL], Option<[f64; N_OUT_CL]>), LinalgError>;

/// The plain and weighted mean squares of one closed loop on several roads (the conditions of
/// one plant: other speeds and roughness, the same evaluator settings), sharing what does not
/// depend on the road: the Schur form, the panels, and at every node the four wheels' frequency
/// responses, from which each road's PSD is a few products (its delay, coherence and G_q). The
/// values agree with [`Stationary::moments`] of each road to rounding (not bit for bit: the
/// single-road path folds the delay into the right-hand side).
pub fn moments_on_roads(
    roads: &[&Stationary],
    cl: &ClosedLoop,
) -> Result<Vec<Moments>, LinalgError> {
    if let Some(ff) = &cl.preview {
        // A feedforward is designed for one road's speed (the evaluator gives each condition
        // its own loop): nothing to share, and only roads of that speed.
        debug_assert!(roads
            .iter()
            .all(|r| (r.spectrum.delay() - ff.road.tau).abs() <= 1e-12 * ff.road.tau));
        return roads.iter().map(|r| r.moments(cl)).collect();
    }
    let (sch, poles) = stable_schur(cl)?;
    #[cfg(target_arch = "x86_64")]
    if crate::linalg::dense::simd::avx2() {
        // SAFETY: `avx2()` checked that the CPU has AVX2.
        return unsafe { wide::moments_on_roads(roads, cl, &sch, &poles) };
    }
    moments_on_roads_body(roads, cl, &sch, &poles)
}

/// The body of [`moments_on_roads`] (portable and AVX2 copies, as for the single road).
#[inline(always)]
fn moments_on_roads_body(
    roads: &[&Stationary],
    cl: &ClosedLoop,
    sch: &RealSchur,
    poles: &[(f64, f64)],
) -> Result<Vec<Moments>, LinalgError> {
    let weight = weights_squared;
    let first = roads[0];
    let bp = first.breakpoints(poles);
    let resp = Response::new(cl, sch, 0.0);
    let mut x = Vec::with_capacity(cl.n_x());
    // The wheel responses at f: (front: H1, H2 in lanes; rear: H3, H4), feedthrough included.
    let mut wheels = |f: f64| resp.wheels(f, &mut x);
    // One road's PSD at f from the wheel responses, with its delay folded in.
    let psd = |st: &Stationary, f: f64, yf: &[[f64; 4]; N_OUT_CL], yr: &[[f64; 4]; N_OUT_CL]| {
        let spec = &st.spectrum;
        let (sin, dc) = m::sin_cos(2.0 * PI * f * spec.delay());
        let ds = -sin;
        let g = spec.g_q(f);
        let coh = spec.coherence(f / spec.v);
        let out: [f64; N_OUT_CL] = std::array::from_fn(|j| {
            let ([f1r, f1i, f2r, f2i], [r3r, r3i, r4r, r4i]) = (yf[j], yr[j]);
            // H_L = H1 + e^{−jωτ} H3, H_R = H2 + e^{−jωτ} H4.
            let (lr, li) = (f1r + dc * r3r - ds * r3i, f1i + dc * r3i + ds * r3r);
            let (rr, ri) = (f2r + dc * r4r - ds * r4i, f2i + dc * r4i + ds * r4r);
            g * (lr * lr + li * li + rr * rr + ri * ri + 2.0 * coh * (lr * rr + li * ri))
        });
        out
    };
    let mut acc: Vec<Moments> = vec![([0.0; N_OUT_CL], [0.0; N_OUT_CL]); roads.len()];
    // Head: the flat rectangle below the grid's start.
    let start = bp[0];
    let (yf, yr) = wheels(start);
    let wt = weight(start);
    for (st, (ms, mw)) in roads.iter().zip(acc.iter_mut()) {
        let head = psd(st, start, &yf, &yr);
        for j in 0..N_OUT_CL {
            ms[j] += head[j] * start;
            mw[j] += head[j] * wt[j] * start;
        }
    }
    let kappas: Vec<f64> = roads
        .iter()
        .map(|st| 2.0 * PI * st.spectrum.delay())
        .collect();
    for w in bp.windows(2) {
        let (a, b) = (w[0], w[1]);
        let (c, h) = (0.5 * (a + b), 0.5 * (b - a));
        let filon: Vec<bool> = roads
            .iter()
            .zip(&kappas)
            .map(|(st, k)| k * h > st.filon_above)
            .collect();
        if filon.iter().any(|f| !f) {
            // Gauss–Legendre in ln f for the roads whose delay is slow against this panel.
            let (ua, ub) = (m::ln(a), m::ln(b));
            let (mid, half) = (0.5 * (ua + ub), 0.5 * (ub - ua));
            for (xg, wg) in GAUSS_X.iter().zip(GAUSS_W.iter()) {
                let f = m::exp(mid + half * xg);
                let wq = wg * half * f;
                let (yf, yr) = wheels(f);
                let wt = weight(f);
                for (i, st) in roads.iter().enumerate() {
                    if filon[i] {
                        continue;
                    }
                    let p = psd(st, f, &yf, &yr);
                    let (ms, mw) = &mut acc[i];
                    for j in 0..N_OUT_CL {
                        ms[j] += wq * p[j];
                        mw[j] += wq * (p[j] * wt[j]);
                    }
                }
            }
        }
        if filon.iter().any(|f| *f) {
            // Filon's rule against e^{jκf} for the others: the smooth part and the cross part
            // of each road from the same wheel responses.
            let nodes: Vec<(f64, _)> = (0..GAUSS_ORDER)
                .map(|k| {
                    let f = c + h * GAUSS_X[k];
                    (f, wheels(f))
                })
                .collect();
            for (i, st) in roads.iter().enumerate() {
                if !filon[i] {
                    continue;
                }
                let kappa = kappas[i];
                let fw = filon_weights(kappa * h);
                let (sin, cos) = m::sin_cos(kappa * c);
                let (ms, mw) = &mut acc[i];
                for (k, (f, (yf, yr))) in nodes.iter().enumerate() {
                    let (wr0, wi0) = fw[k];
                    let (wr, wi) = (h * (wr0 * cos - wi0 * sin), h * (wr0 * sin + wi0 * cos));
                    let wq = h * GAUSS_W[k];
                    let (smooth, cross) = split_from_wheels(&st.spectrum, *f, yf, yr);
                    let wt = weight(*f);
                    for j in 0..N_OUT_CL {
                        let (cr, ci) = cross[j];
                        ms[j] += wq * smooth[j] + 2.0 * (wr * cr - wi * ci);
                        let (cr, ci) = (cr * wt[j], ci * wt[j]);
                        mw[j] += wq * (smooth[j] * wt[j]) + 2.0 * (wr * cr - wi * ci);
                    }
                }
            }
        }
    }
    for (st, (ms, mw)) in roads.iter().zip(acc.iter_mut()) {
        let tail = st.spectrum.tail_variance(st.f_max);
        let wt = weight(st.f_max);
        for j in 0..N_OUT_CL {
            let d2: f64 = (0..4).map(|i| cl.d[(j, i)] * cl.d[(j, i)]).sum();
            ms[j] += d2 * tail;
            mw[j] += d2 * tail * wt[j];
        }
        if !ms.iter().chain(mw.iter()).all(|v| v.is_finite()) {
            return Err(LinalgError::NotFinite);
        }
    }
    add_noise(cl, sch, &mut acc)?;
    Ok(acc)
}

/// The integrals compiled for AVX2: the same bodies, the same operations lane by lane. (Not
/// AVX-512: there the loop vectoriser turns the row updates into gathers and scatters, which
/// are slower than the portable build.)
#[cfg(target_arch = "x86_64")]
mod wide {
    use super::*;

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn integrate(
        st: &Stationary,
        cl: &ClosedLoop,
        sch: &RealSchur,
        poles: &[(f64, f64)],
        weight: Option<&dyn Fn(f64) -> [f64; N_OUT_CL]>,
    ) -> Integral {
        st.integrate_body(cl, sch, poles, weight)
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn moments_on_roads(
        roads: &[&Stationary],
        cl: &ClosedLoop,
        sch: &RealSchur,
        poles: &[(f64, f64)],
    ) -> Result<Vec<Moments>, LinalgError> {
        moments_on_roads_body(roads, cl, sch, poles)
    }
}

/// Adds the sensor noise's part of an LQG loop (the same on every road) to each moment pair.
fn add_noise(cl: &ClosedLoop, sch: &RealSchur, acc: &mut [Moments]) -> Result<(), LinalgError> {
    if let Some((np, nw)) = crate::lqg::noise_moments(cl, sch)? {
        for (ms, mw) in acc.iter_mut() {
            for j in 0..N_OUT_CL {
                ms[j] += np[j];
                mw[j] += nw[j];
            }
        }
    }
    Ok(())
}

/// The real Schur form of A_cl and its eigenvalues; an unstable loop has no stationary response.
pub(crate) fn stable_schur(cl: &ClosedLoop) -> Result<(RealSchur, Vec<(f64, f64)>), LinalgError> {
    let sch = cl.schur()?;
    let poles = sch.eigenvalues();
    let max_re = poles.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    if !(max_re < 0.0) {
        return Err(LinalgError::Unstable(max_re));
    }
    Ok((sch, poles))
}

/// Gauss–Legendre order of every panel.
pub(crate) const GAUSS_ORDER: usize = 8;
pub(crate) const GAUSS_X: [f64; GAUSS_ORDER] = [
    -0.960_289_856_497_536_2,
    -0.796_666_477_413_626_7,
    -0.525_532_409_916_329,
    -0.183_434_642_495_649_8,
    0.183_434_642_495_649_8,
    0.525_532_409_916_329,
    0.796_666_477_413_626_7,
    0.960_289_856_497_536_2,
];
pub(crate) const GAUSS_W: [f64; GAUSS_ORDER] = [
    0.101_228_536_290_376_26,
    0.222_381_034_453_374_47,
    0.313_706_645_877_887_3,
    0.362_683_783_378_362,
    0.362_683_783_378_362,
    0.313_706_645_877_887_3,
    0.222_381_034_453_374_47,
    0.101_228_536_290_376_26,
];

/// The widest panel of the back substitution, in columns (one or more diagonal blocks).
const PANEL: usize = 4;

/// The closed loop in real Schur coordinates: A = Z T Zᵀ with T quasi-upper-triangular, Zᵀ b and
/// C Z precomputed. (sI − T) needs no elimination, only a back substitution with real
/// coefficients; the two tracks' real and imaginary parts travel together as the four lanes of
/// one `[f64; 4]` (left re, left im, right re, right im), which the compiler vectorises.
pub(crate) struct Response {
    /// T, column-major.
    t: Vec<f64>,
    /// Diagonal blocks (first row, size 1 or 2), bottom to top.
    blocks: Vec<(usize, usize)>,
    /// The back substitution's panels, bottom to top: the blocks `b..e` of [`Self::blocks`],
    /// as many as fit in [`PANEL`] columns.
    panels: Vec<(usize, usize)>,
    /// Zᵀ b_i of the four wheel inputs.
    pub(crate) zb: [Vec<f64>; 4],
    /// C Z by state: `cz[r][j]` is output j's coefficient on Schur coordinate r.
    cz: Vec<[f64; N_OUT_CL]>,
    pub(crate) d: Vec<[f64; 4]>,
    /// D by input and output, two registers' worth of outputs (the rest zero): `dt[h][i][k]`
    /// is input i's feedthrough to output 8h + k, for the AVX-512 PSD ([`zmm::psds8`]).
    dt: [[[f64; 8]; 4]; 2],
    tau: f64,
    /// Whether the eight-lane solves and a node pair's PSDs run in AVX-512 registers ([`zmm`]):
    /// the CPU had AVX-512F and the wide kernels were allowed when this response was built.
    /// The values are the same either way.
    zmm: bool,
}

impl Response {
    pub(crate) fn new(cl: &ClosedLoop, sch: &RealSchur, tau: f64) -> Self {
        let n = cl.n_x();
        let z = from_colmajor(&sch.z, n, n);
        let zb_m = product_tn(z.as_ref(), cl.b.as_ref());
        let cz_m = product(cl.c.as_ref(), z.as_ref());
        let zb = std::array::from_fn(|i| (0..n).map(|r| zb_m[(r, i)]).collect());
        let cz = (0..n)
            .map(|r| std::array::from_fn(|j| cz_m[(j, r)]))
            .collect();
        let d: Vec<[f64; 4]> = (0..N_OUT_CL)
            .map(|j| std::array::from_fn(|i| cl.d[(j, i)]))
            .collect();
        let t = sch.t.clone();
        let mut blocks = Vec::new();
        let mut k = 0;
        while k < n {
            let size = if k + 1 < n && t[k + 1 + k * n] != 0.0 {
                2
            } else {
                1
            };
            blocks.push((k, size));
            k += size;
        }
        blocks.reverse();
        let mut panels = Vec::new();
        let mut b = 0;
        while b < blocks.len() {
            let (mut e, mut width) = (b, 0);
            while e < blocks.len() && width + blocks[e].1 <= PANEL {
                width += blocks[e].1;
                e += 1;
            }
            panels.push((b, e));
            b = e;
        }
        #[cfg(target_arch = "x86_64")]
        let zmm = crate::linalg::dense::simd::wide();
        #[cfg(not(target_arch = "x86_64"))]
        let zmm = false;
        let mut dt = [[[0.0; 8]; 4]; 2];
        for (j, dj) in d.iter().enumerate() {
            for (i, &v) in dj.iter().enumerate() {
                dt[j / 8][i][j % 8] = v;
            }
        }
        Response {
            t,
            blocks,
            panels,
            zb,
            cz,
            d,
            dt,
            tau,
            zmm,
        }
    }

    /// C Z (jωI − T)⁻¹ r for the two complex right-hand sides packed in the lanes of `x`,
    /// solved in place (the direct feedthrough is the caller's).
    #[inline(always)]
    pub(crate) fn respond(&self, w: f64, x: &mut [[f64; 4]]) -> [[f64; 4]; N_OUT_CL] {
        self.respond_lanes::<4, 1>(&[w], x)
    }

    /// [`Self::respond_lanes`] for two frequencies, in AVX-512 registers where the CPU has them.
    #[inline(always)]
    fn respond8(&self, w: &[f64; 2], x: &mut [[f64; 8]]) -> [[f64; 8]; N_OUT_CL] {
        #[cfg(target_arch = "x86_64")]
        if self.zmm {
            // SAFETY: `zmm` is set only when the CPU has AVX-512F; `x` holds n rows.
            return unsafe { zmm::respond8(self, w, x) };
        }
        self.respond_lanes::<8, 2>(w, x)
    }

    /// [`Self::respond`] for `G` groups of four lanes at once, group g at ω = `w[g]`: every
    /// coefficient of T and of C Z is loaded once for all `L = 4G` lanes, which fill a wider
    /// vector (eight lanes: two AVX2 registers). Each lane does exactly the operations of
    /// the four-lane solve, so the results are bitwise those of [`Self::respond`] per group.
    #[inline(always)]
    pub(crate) fn respond_lanes<const L: usize, const G: usize>(
        &self,
        w: &[f64; G],
        x: &mut [[f64; L]],
    ) -> [[f64; L]; N_OUT_CL] {
        debug_assert_eq!(L, 4 * G);
        let n = self.zb[0].len();
        // (jωI − T) x = r, bottom block first; a solved block moves T[0..k, block] x_block
        // to the right-hand sides above it. The blocks go in `panels`: inside a panel block
        // by block, then the rows above the panel take all the panel's columns in one pass
        // (each row loaded and stored once, not once per column). Every row still receives
        // the columns in the same order, so the sums are the same.
        let t = &self.t;
        for &(b, e) in &self.panels {
            let lo = self.blocks[e - 1].0;
            let mut cols = [0usize; PANEL];
            let mut count = 0;
            for &(k, size) in &self.blocks[b..e] {
                self.solve_block::<L, G>(w, x, k, size);
                for col in k..k + size {
                    let xc = x[col];
                    let tc = &t[col * n..col * n + k];
                    for (xi, &tik) in x[lo..k].iter_mut().zip(&tc[lo..]) {
                        *xi = axpy_lanes(*xi, tik, &xc);
                    }
                    cols[count] = col;
                    count += 1;
                }
            }
            match count {
                1 => update_above::<L, 1>(x, t, n, lo, [cols[0]]),
                2 => update_above::<L, 2>(x, t, n, lo, [cols[0], cols[1]]),
                3 => update_above::<L, 3>(x, t, n, lo, [cols[0], cols[1], cols[2]]),
                _ => update_above::<L, 4>(x, t, n, lo, cols),
            }
        }
        // A few outputs at a time, each over the states in order (the same sums as state by
        // state over all outputs): fifteen outputs of eight lanes would not fit in the
        // registers, and one output alone is a chain of dependent additions.
        const GROUP: usize = 5;
        const _: () = assert!(N_OUT_CL.is_multiple_of(GROUP));
        let mut y = [[0.0f64; L]; N_OUT_CL];
        for (g, yg) in y.chunks_exact_mut(GROUP).enumerate() {
            let mut acc = [[0.0f64; L]; GROUP];
            for (cr, xr) in self.cz.iter().zip(x.iter()) {
                for (o, a) in acc.iter_mut().enumerate() {
                    *a = axpy_lanes(*a, cr[GROUP * g + o], xr);
                }
            }
            yg.copy_from_slice(&acc);
        }
        y
    }

    /// Solves the diagonal block at row `k` (of size 1 or 2) of (jωI − T) x = r in place, for
    /// each group of four lanes at its ω.
    #[inline(always)]
    fn solve_block<const L: usize, const G: usize>(
        &self,
        w: &[f64; G],
        x: &mut [[f64; L]],
        k: usize,
        size: usize,
    ) {
        // Complex arithmetic on the (re, im) lane pairs as whole vectors: each lane times its
        // coefficient plus its pair partner (`swap_pairs`) times a signed one. Every lane
        // does the scalar formula's operations (a − b is a + (−b), products and sums commute
        // in IEEE arithmetic), so the values are those of the scalar solve bit for bit.
        let (t, n) = (&self.t, self.zb[0].len());
        let (ps, qs) = block_scalars(t, n, w, k, size);
        let mut pl = [0.0f64; L];
        let mut ql = [0.0f64; L];
        if size == 1 {
            for (g, (&p, &q)) in ps.iter().zip(&qs).enumerate() {
                for l in 4 * g..4 * g + 4 {
                    pl[l] = p;
                    ql[l] = if l & 1 == 0 { -q } else { q };
                }
            }
            let r = x[k];
            let sw = swap_pairs(&r);
            for l in 0..L {
                x[k][l] = r[l] * pl[l] + sw[l] * ql[l];
            }
        } else {
            // [[s − a, −b], [−c, s − d]] [x_k; x_k1] = [r_k; r_k1] by Cramer's rule, s = jω:
            // x_k = n0 / det, x_k1 = n1 / det, n0 = (s − d) r0 + b r1, n1 = c r0 + (s − a) r1.
            let (a, c) = (t[k + k * n], t[k + 1 + k * n]);
            let (b, d) = (t[k + (k + 1) * n], t[k + 1 + (k + 1) * n]);
            let mut wl = [0.0f64; L];
            for (g, &w) in w.iter().enumerate() {
                let (p, q) = (ps[g], qs[g]);
                for l in 4 * g..4 * g + 4 {
                    let re = l & 1 == 0;
                    pl[l] = p;
                    ql[l] = if re { -q } else { q };
                    wl[l] = if re { -w } else { w };
                }
            }
            let (r0, r1) = (x[k], x[k + 1]);
            let (s0, s1) = (swap_pairs(&r0), swap_pairs(&r1));
            let mut n0 = [0.0f64; L];
            let mut n1 = [0.0f64; L];
            for l in 0..L {
                // n0: re −d u0 − ω v0 + b u1, im ω u0 − d v0 + b v1.
                n0[l] = (-d * r0[l] + s0[l] * wl[l]) + b * r1[l];
                // n1: re c u0 − a u1 − ω v1, im c v0 + ω u1 − a v1 (the order of the scalar
                // formula, whose second and third terms trade places between re and im).
                let (t1, t2) = (-a * r1[l], s1[l] * wl[l]);
                let (second, third) = if l & 1 == 0 { (t1, t2) } else { (t2, t1) };
                n1[l] = (c * r0[l] + second) + third;
            }
            let (m0, m1) = (swap_pairs(&n0), swap_pairs(&n1));
            for l in 0..L {
                x[k][l] = n0[l] * pl[l] + m0[l] * ql[l];
                x[k + 1][l] = n1[l] * pl[l] + m1[l] * ql[l];
            }
        }
    }

    /// One-sided PSD of every output at frequency f.
    fn output_psd(&self, f: f64, spec: &RoadSpectrum, x: &mut Vec<[f64; 8]>) -> [f64; N_OUT_CL] {
        self.output_psds([f, f], spec, x)[0]
    }

    /// One-sided PSD of every output at the two frequencies `f`, solved in the two halves of
    /// eight lanes (see [`Self::respond_lanes`]).
    #[inline(always)]
    fn output_psds(
        &self,
        f: [f64; 2],
        spec: &RoadSpectrum,
        x: &mut Vec<[f64; 8]>,
    ) -> [[f64; N_OUT_CL]; 2] {
        let w = f.map(|f| 2.0 * PI * f);
        // e^{−jωτ} = dc + j ds.
        let e = w.map(|w| {
            let (sin, dc) = m::sin_cos(w * self.tau);
            (dc, -sin)
        });
        // Right-hand sides: left track (q1 + q3 delayed), right track (q2 + q4 delayed).
        // (Written in place: `extend` would be a call outside the AVX copy.)
        x.resize(self.zb[0].len(), [0.0; 8]);
        for (r, v) in x.iter_mut().enumerate() {
            let (b1, b2, b3, b4) = (self.zb[0][r], self.zb[1][r], self.zb[2][r], self.zb[3][r]);
            for (g, &(dc, ds)) in e.iter().enumerate() {
                v[4 * g..4 * g + 4].copy_from_slice(&[
                    b1 + dc * b3,
                    ds * b3,
                    b2 + dc * b4,
                    ds * b4,
                ]);
            }
        }
        let (mut gq, mut coh) = ([0.0; 2], [0.0; 2]);
        for g in 0..2 {
            (gq[g], coh[g]) = (spec.g_q(f[g]), spec.coherence(f[g] / spec.v));
        }
        #[cfg(target_arch = "x86_64")]
        if self.zmm {
            // SAFETY: `zmm` is set only when the CPU has AVX-512F; `x` holds n rows.
            return unsafe { zmm::psds8(self, &w, &e, gq, coh, x) };
        }
        let mut y = self.respond_lanes::<8, 2>(&w, x);
        // (Loops, not `array::from_fn`: its closure would not be inlined into the AVX copy.)
        let mut out = [[0.0; N_OUT_CL]; 2];
        for (g, psd) in out.iter_mut().enumerate() {
            let (dc, ds) = e[g];
            let o = 4 * g;
            let (gq, coh) = (gq[g], coh[g]);
            for ((yj, d), p) in y.iter_mut().zip(&self.d).zip(psd.iter_mut()) {
                // y_j += D_j (q1 + q3 delayed, q2 + q4 delayed).
                yj[o] += d[0] + dc * d[2];
                yj[o + 1] += ds * d[2];
                yj[o + 2] += d[1] + dc * d[3];
                yj[o + 3] += ds * d[3];
                let (lr, li, rr, ri) = (yj[o], yj[o + 1], yj[o + 2], yj[o + 3]);
                *p = gq * (lr * lr + li * li + rr * rr + ri * ri + 2.0 * coh * (lr * rr + li * ri));
            }
        }
        out
    }

    /// The four wheels' responses at f, feedthrough included: the front pair (H_1, H_2) and
    /// the rear pair (H_3, H_4), each as (re, im, re, im), from one eight-lane solve.
    #[inline(always)]
    #[allow(clippy::type_complexity)]
    pub(crate) fn wheels(
        &self,
        f: f64,
        x: &mut Vec<[f64; 8]>,
    ) -> ([[f64; 4]; N_OUT_CL], [[f64; 4]; N_OUT_CL]) {
        let w = 2.0 * PI * f;
        let zb = &self.zb;
        x.resize(zb[0].len(), [0.0; 8]);
        for (r, v) in x.iter_mut().enumerate() {
            *v = [zb[0][r], 0.0, zb[1][r], 0.0, zb[2][r], 0.0, zb[3][r], 0.0];
        }
        let y = self.respond8(&[w, w], x);
        let mut yf = [[0.0; 4]; N_OUT_CL];
        let mut yr = [[0.0; 4]; N_OUT_CL];
        for j in 0..N_OUT_CL {
            let d = &self.d[j];
            yf[j].copy_from_slice(&y[j][..4]);
            yr[j].copy_from_slice(&y[j][4..]);
            yf[j][0] += d[0];
            yf[j][2] += d[1];
            yr[j][0] += d[2];
            yr[j][2] += d[3];
        }
        (yf, yr)
    }

    /// The PSD at f split as g·S + 2 Re(e^{jωτ} g·C): S and C from the four wheels' responses
    /// H_1..H_4, S = Σ|H_i|² + 2γ Re(H_1 H_2* + H_3 H_4*), C = H_1 H_3* + H_2 H_4* +
    /// γ (H_1 H_4* + H_2 H_3*). Returns g·S and g·C (re, im).
    #[inline(always)]
    fn split_psd(
        &self,
        f: f64,
        spec: &RoadSpectrum,
        x: &mut Vec<[f64; 8]>,
    ) -> ([f64; N_OUT_CL], [(f64, f64); N_OUT_CL]) {
        let (yf, yr) = self.wheels(f, x);
        split_from_wheels(spec, f, &yf, &yr)
    }
}

/// The scalars (p, q) of the diagonal block of T at row `k` (size 1 or 2) for each ω of `w`,
/// which the portable and the AVX-512 solve both take from here: for a 1 × 1 block
/// 1/(jω − t) = (−t − jω)/(t² + ω²); for a 2 × 2 block [[a, b], [c, d]] the inverse of
/// det(jωI − block) = (ad − bc − ω²) − jω(a + d).
#[inline(always)]
fn block_scalars<const G: usize>(
    t: &[f64],
    n: usize,
    w: &[f64; G],
    k: usize,
    size: usize,
) -> ([f64; G], [f64; G]) {
    let mut p = [0.0f64; G];
    let mut q = [0.0f64; G];
    if size == 1 {
        let tk = t[k + k * n];
        for g in 0..G {
            let den = 1.0 / (tk * tk + w[g] * w[g]);
            (p[g], q[g]) = (-tk * den, -w[g] * den);
        }
    } else {
        let (a, c) = (t[k + k * n], t[k + 1 + k * n]);
        let (b, d) = (t[k + (k + 1) * n], t[k + 1 + (k + 1) * n]);
        for g in 0..G {
            let (dr, di) = (a * d - b * c - w[g] * w[g], -w[g] * (a + d));
            let m = 1.0 / (dr * dr + di * di);
            (p[g], q[g]) = (dr * m, -di * m);
        }
    }
    (p, q)
}

/// x_i += Σ_c T[i, cols[c]] x_{cols[c]} for the rows i < `lo`, the columns in the order given
/// (T column-major, n × n): one load and one store of each row for all C columns.
#[inline(always)]
fn update_above<const L: usize, const C: usize>(
    x: &mut [[f64; L]],
    t: &[f64],
    n: usize,
    lo: usize,
    cols: [usize; C],
) {
    let mut xc = [[0.0f64; L]; C];
    for (v, &col) in xc.iter_mut().zip(&cols) {
        *v = x[col];
    }
    for i in 0..lo {
        let mut xi = x[i];
        for (v, &col) in xc.iter().zip(&cols) {
            xi = axpy_lanes(xi, t[i + col * n], v);
        }
        x[i] = xi;
    }
}

/// Each (re, im) lane pair swapped: the partner that a complex product needs.
#[inline(always)]
fn swap_pairs<const L: usize>(v: &[f64; L]) -> [f64; L] {
    let mut s = [0.0f64; L];
    for l in 0..L {
        s[l] = v[l ^ 1];
    }
    s
}

/// `a + t b` lane by lane, on values (not through references into a slice of rows, which the
/// AVX-512 loop vectoriser would turn into gathers and scatters across the rows).
#[inline(always)]
fn axpy_lanes<const L: usize>(a: [f64; L], t: f64, b: &[f64; L]) -> [f64; L] {
    let mut out = a;
    for l in 0..L {
        out[l] = a[l] + t * b[l];
    }
    out
}

/// The PSD at f split as g·S + 2 Re(e^{jωτ} g·C): S and C from the four wheels' responses
/// H_1..H_4 (feedthrough included; front pair in `yf`, rear pair in `yr`), S = Σ|H_i|² +
/// 2γ Re(H_1 H_2* + H_3 H_4*), C = H_1 H_3* + H_2 H_4* + γ (H_1 H_4* + H_2 H_3*).
#[inline(always)]
fn split_from_wheels(
    spec: &RoadSpectrum,
    f: f64,
    yf: &[[f64; 4]; N_OUT_CL],
    yr: &[[f64; 4]; N_OUT_CL],
) -> ([f64; N_OUT_CL], [(f64, f64); N_OUT_CL]) {
    let g = spec.g_q(f);
    let coh = spec.coherence(f / spec.v);
    let mut smooth = [0.0; N_OUT_CL];
    let mut cross = [(0.0, 0.0); N_OUT_CL];
    for j in 0..N_OUT_CL {
        let (h1r, h1i, h2r, h2i) = (yf[j][0], yf[j][1], yf[j][2], yf[j][3]);
        let (h3r, h3i, h4r, h4i) = (yr[j][0], yr[j][1], yr[j][2], yr[j][3]);
        // a b* = (ar br + ai bi) + j (ai br − ar bi).
        let dot = |ar: f64, ai: f64, br: f64, bi: f64| (ar * br + ai * bi, ai * br - ar * bi);
        let s = h1r * h1r
            + h1i * h1i
            + h2r * h2r
            + h2i * h2i
            + h3r * h3r
            + h3i * h3i
            + h4r * h4r
            + h4i * h4i
            + 2.0 * coh * (dot(h1r, h1i, h2r, h2i).0 + dot(h3r, h3i, h4r, h4i).0);
        let c13 = dot(h1r, h1i, h3r, h3i);
        let c24 = dot(h2r, h2i, h4r, h4i);
        let c14 = dot(h1r, h1i, h4r, h4i);
        let c23 = dot(h2r, h2i, h3r, h3i);
        smooth[j] = g * s;
        cross[j] = (
            g * (c13.0 + c24.0 + coh * (c14.0 + c23.0)),
            g * (c13.1 + c24.1 + coh * (c14.1 + c23.1)),
        );
    }
    (smooth, cross)
}

/// ∫_{−1}^{1} ℓ_k(x) e^{jθx} dx for the Lagrange basis ℓ_k of the Gauss–Legendre nodes, θ > 1:
/// the moments I_m = ∫ x^m e^{jθx} dx by the upward recurrence I_m = [x^m e^{jθx}/(jθ)]₋₁¹ −
/// (m/(jθ)) I_{m−1} (stable for θ > 1 at m ≤ 7: the error grows by m!/θ^m at most), then
/// the basis' monomial coefficients.
pub(crate) fn filon_weights(theta: f64) -> [(f64, f64); GAUSS_ORDER] {
    let (s, c) = m::sin_cos(theta);
    // e^{jθ} = c + js, e^{−jθ} = c − js; 1/(jθ) = −j/θ.
    let mut moments = [(0.0f64, 0.0f64); GAUSS_ORDER];
    // I_0 = 2 sin θ / θ.
    moments[0] = (2.0 * s / theta, 0.0);
    for m in 1..GAUSS_ORDER {
        // [x^m e^{jθx}]₋₁¹ = e^{jθ} − (−1)^m e^{−jθ}.
        let (br, bi) = if m % 2 == 0 {
            (0.0, 2.0 * s)
        } else {
            (2.0 * c, 0.0)
        };
        // (B − m I_{m−1}) / (jθ) = −j (B − m I_{m−1}) / θ.
        let (pr, pi) = (
            br - m as f64 * moments[m - 1].0,
            bi - m as f64 * moments[m - 1].1,
        );
        moments[m] = (pi / theta, -pr / theta);
    }
    let coef = lagrange_monomials();
    std::array::from_fn(|k| {
        let mut acc = (0.0, 0.0);
        for m in 0..GAUSS_ORDER {
            acc.0 += coef[k][m] * moments[m].0;
            acc.1 += coef[k][m] * moments[m].1;
        }
        acc
    })
}

/// Monomial coefficients of the Lagrange basis polynomials of the Gauss–Legendre nodes:
/// ℓ_k(x) = Σ_m coef[k][m] x^m (solved once from the Vandermonde system; cond ≈ 1e3).
fn lagrange_monomials() -> &'static [[f64; GAUSS_ORDER]; GAUSS_ORDER] {
    static COEF: std::sync::OnceLock<[[f64; GAUSS_ORDER]; GAUSS_ORDER]> =
        std::sync::OnceLock::new();
    COEF.get_or_init(|| {
        let mut out = [[0.0; GAUSS_ORDER]; GAUSS_ORDER];
        for (k, row) in out.iter_mut().enumerate() {
            // ℓ_k = Π_{i≠k} (x − x_i)/(x_k − x_i), expanded.
            let mut poly = vec![1.0f64];
            let mut den = 1.0;
            for (i, &xi) in GAUSS_X.iter().enumerate() {
                if i == k {
                    continue;
                }
                let mut next = vec![0.0; poly.len() + 1];
                for (d, &p) in poly.iter().enumerate() {
                    next[d + 1] += p;
                    next[d] -= xi * p;
                }
                poly = next;
                den *= GAUSS_X[k] - xi;
            }
            for (m, v) in poly.iter().enumerate() {
                row[m] = v / den;
            }
        }
        out
    })
}

#[cfg(test)]
mod tests {
    use crate::closed_loop::ClosedLoop;
    use crate::config::{Config, EvaluatorKind, ScenarioKind};
    use crate::control::skyhook_gain;
    use crate::evaluator::{Evaluator, Status};
    use crate::linalg::LinalgError;

    /// The default config, its stationary evaluator and that evaluator's integrator.
    fn defaults() -> (Config, Evaluator, super::Stationary) {
        let cfg = Config::default();
        let ev = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
        let crate::evaluator::Response::Stationary(base) = &ev.nominal().response else {
            unreachable!()
        };
        let base = base.clone();
        (cfg, ev, base)
    }

    /// The evaluator's grid against 100× the nodes with plain Gauss–Legendre everywhere, on
    /// designs drawn log-uniformly from the whole weight box [1, 10¹⁵]¹⁵ (lightly damped poles
    /// from 10⁻⁴ Hz to the stator modes, resonances with ζ down to 10⁻⁵): every RMS (indices
    /// and forces) within 0.01 %. Prints the worst and the median error and the mean node count
    /// (`cargo test --release -p hmas-model --lib grid_holds_on_box_draws -- --nocapture`).
    #[test]
    fn the_grid_holds_on_box_draws() {
        let (_, ev, base) = defaults();
        let dense = base.dense();
        let mut seed = 29u64;
        let (mut errs, mut nodes, mut filon) = (Vec::new(), 0usize, 0usize);
        while errs.len() < 100 {
            let w: crate::control::Weights = std::array::from_fn(|_| {
                10f64.powf(15.0 * (crate::linalg::test_rng::lcg(&mut seed) + 0.5))
            });
            let Ok(sol) = ev.lqr(&w) else { continue };
            let cl = ClosedLoop::new(&ev.plant, &sol.k);
            let e = match base.grid_error(&dense, &cl) {
                Ok(e) => e,
                Err(LinalgError::Unstable(_)) => continue,
                Err(e) => panic!("design {w:?}: {e}"),
            };
            nodes += e.nodes;
            filon += e.filon;
            assert!(e.rms < 1e-4, "design {w:?}: RMS off by {:e}", e.rms);
            errs.push(e.rms);
        }
        errs.sort_by(|a, b| a.total_cmp(b));
        eprintln!(
            "100 box draws: worst RMS error {:.2e}, median {:.2e}; {:.1} nodes ({:.1} Filon)",
            errs[99],
            errs[50],
            nodes as f64 / 100.0,
            filon as f64 / 100.0
        );
    }

    /// Filon's weights integrate ℓ_k(x) e^{jθx} exactly: against a 2 000-point composite
    /// Gauss–Legendre rule, for a polynomial of degree 7 times the oscillation.
    #[test]
    fn filon_weights_are_exact_for_degree_7() {
        let p = |x: f64| 0.3 - x + 2.0 * x.powi(3) - 0.7 * x.powi(5) + 0.25 * x.powi(7);
        for theta in [1.5, 2.0, 5.0, 17.0, 150.0] {
            let w = super::filon_weights(theta);
            let (mut fr, mut fi) = (0.0, 0.0);
            for k in 0..super::GAUSS_ORDER {
                let v = p(super::GAUSS_X[k]);
                fr += w[k].0 * v;
                fi += w[k].1 * v;
            }
            let (mut rr, mut ri) = (0.0, 0.0);
            let panels = 250;
            for i in 0..panels {
                let (a, b) = (
                    -1.0 + 2.0 * i as f64 / panels as f64,
                    -1.0 + 2.0 * (i + 1) as f64 / panels as f64,
                );
                for k in 0..super::GAUSS_ORDER {
                    let x = 0.5 * (a + b) + 0.5 * (b - a) * super::GAUSS_X[k];
                    let wt = 0.5 * (b - a) * super::GAUSS_W[k];
                    rr += wt * p(x) * (theta * x).cos();
                    ri += wt * p(x) * (theta * x).sin();
                }
            }
            assert!(
                (fr - rr).abs() < 1e-12 && (fi - ri).abs() < 1e-12,
                "θ={theta}: ({fr}, {fi}) vs ({rr}, {ri})"
            );
        }
    }

    /// The default grid (24 points per decade, Filon's rule on panels wide against the rear
    /// delay's period) against 100× the nodes with plain Gauss–Legendre everywhere: the
    /// Bryson LQR and the best design known within 1e-7 of every mean square, and at least 100×
    /// closer than the same grid without Filon panels (which missed 1.5e-5 and 5e-4 on z̈_s).
    #[test]
    fn default_grid_matches_a_dense_plain_grid() {
        let (cfg, ev, base) = defaults();
        let base = &base;
        let dense = base.dense();
        let plain = super::Stationary {
            filon_above: f64::INFINITY,
            ..base.clone()
        };
        let bryson = crate::compare::bryson_for(&cfg).unwrap();
        let best = crate::control::REFERENCE_DESIGN;
        for (name, w, tol) in [("bryson", bryson, 1e-7), ("best", best, 1e-7)] {
            let k = ev.lqr(&w).unwrap().k;
            let cl = ClosedLoop::new(&ev.plant, &k);
            let (a, b, c) = (
                base.rms(&cl).unwrap(),
                dense.rms(&cl).unwrap(),
                plain.rms(&cl).unwrap(),
            );
            let err = |x: f64, r: f64| (x * x - r * r).abs() / (r * r);
            let mut worst = (0.0f64, 0.0f64);
            for j in 0..a.y.len() {
                let e = err(a.y[j], b.y[j]);
                assert!(
                    e < tol,
                    "{name} index {j}: {} vs {} ({e:e})",
                    a.y[j],
                    b.y[j]
                );
                worst = (worst.0.max(e), worst.1.max(err(c.y[j], b.y[j])));
            }
            assert!(
                worst.1 > 100.0 * worst.0,
                "{name}: Filon {:e}, plain {:e}",
                worst.0,
                worst.1
            );
        }
    }

    /// A design with weights at both ends of the box (1e15 on e and θ̈, 10 elsewhere) has a pole
    /// far below f_min and an 87 Hz resonance narrower than 0.005 Hz. Against a dense plain
    /// grid from 1e-6 Hz, every index within 1e-6 (before the lower limit and the graded
    /// breakpoints: e_1 off by 5 %, z̈_s by 1.2e-6).
    #[test]
    fn slow_poles_and_sharp_resonances_are_integrated() {
        let (_, ev, base) = defaults();
        let base = &base;
        let dense = super::Stationary {
            f_min: 1e-6,
            ..base.dense()
        };
        let stiff: [f64; 15] = std::array::from_fn(|i| {
            if [1, 2, 3, 4, 10].contains(&i) {
                1e15
            } else {
                10.0
            }
        });
        let k = ev.lqr(&stiff).unwrap().k;
        let cl = ClosedLoop::new(&ev.plant, &k);
        let poles = cl.poles().unwrap();
        assert!(
            base.lower_limit(&poles) < 0.1 * base.f_min,
            "the test needs a slow pole"
        );
        let (a, b) = (base.rms(&cl).unwrap(), dense.rms(&cl).unwrap());
        for j in 0..a.y.len() {
            let e = (a.y[j] * a.y[j] - b.y[j] * b.y[j]).abs() / (b.y[j] * b.y[j]);
            assert!(e < 1e-6, "index {j}: {} vs {} ({e:e})", a.y[j], b.y[j]);
        }
    }

    /// Positive velocity feedback (a "negative skyhook") destabilises the body: the stationary
    /// response refuses it instead of integrating a frequency response that has no meaning.
    /// The exact PSD integrates to the stationary mean square (a fine log grid from the
    /// quadrature's start to f_max, the flat head and the feedthrough tail added as in `rms`).
    #[test]
    fn the_exact_psd_integrates_to_the_mean_square() {
        let (_, ev, st) = defaults();
        let cl = ClosedLoop::new(&ev.plant, &ev.lqr(&[1.0; 15]).unwrap().k);
        let ms = st.mean_squares(&cl).unwrap();
        let n = 60_000;
        let (a, b) = (st.f_min.ln(), st.f_max.ln());
        let f: Vec<f64> = (0..=n)
            .map(|k| (a + (b - a) * k as f64 / n as f64).exp())
            .collect();
        let p = st.psd(&cl, &f).unwrap();
        let tail = st.spectrum.tail_variance(st.f_max);
        for j in 0..crate::closed_loop::N_OUT_CL {
            let mut v = p[0][j] * f[0];
            for k in 0..n {
                v += 0.5 * (p[k][j] + p[k + 1][j]) * (f[k + 1] - f[k]);
            }
            let d2: f64 = (0..4).map(|i| cl.d[(j, i)] * cl.d[(j, i)]).sum();
            v += d2 * tail;
            assert!(
                (v / ms[j] - 1.0).abs() < 2e-3,
                "output {j}: {v} vs {}",
                ms[j]
            );
        }
    }

    #[test]
    fn an_unstable_closed_loop_has_no_stationary_rms() {
        let cfg = Config::default();
        let ev = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
        let k = skyhook_gain(&ev.plant, -2.0e4);
        let cl = ClosedLoop::new(&ev.plant, &k);
        let max_re = cl
            .poles()
            .unwrap()
            .iter()
            .map(|p| p.0)
            .fold(f64::MIN, f64::max);
        assert!(max_re > 0.0, "the test gain must destabilise: {max_re}");
        match ev.rms_for_gain(&k) {
            Err(LinalgError::Unstable(re)) => assert!((re - max_re).abs() <= 1e-9 * max_re.abs()),
            other => panic!("expected Unstable, got {other:?}"),
        }
    }

    /// The fitness call skips the Riccati solver's pole check (the stationary response does it)
    /// and must give exactly what the fully checked path gives.
    #[test]
    fn evaluate_equals_the_checked_path() {
        let cfg = Config::default();
        let ev = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
        let mut w = crate::compare::bryson_for(&cfg).unwrap();
        for scale in [1.0, 1e3, 1e-2] {
            w[0] *= scale;
            let o = ev.evaluate(&w);
            assert_eq!(o.status, Status::Ok);
            let sol = ev.lqr(&w).unwrap();
            assert!(sol.closed_loop_poles.iter().all(|p| p.0 < 0.0));
            let checked = ev.score(&ev.measure_gain(&sol.k, false).unwrap());
            assert_eq!(o.h.to_bits(), checked.h.to_bits());
            assert_eq!(o.fitness.to_bits(), checked.fitness.to_bits());
        }
    }
}
