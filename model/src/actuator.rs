//! What a design asks of its actuators (SPEC §10.1): per corner the force RMS, a peak, the
//! force-rate RMS, and the mechanical power p_i = F_u,i ḟ_d,i (ḟ_d,i = ż_s,i − ż_ms,i, the
//! stroke velocity): its mean P_net (with ideal energy recovery) and the mean of its positive
//! part P_pos (without). Both evaluators give them from the same closed loop, with other
//! output rows: the force rate is the loop output −K(A_cl x + B_ω ω), finite because the road
//! enters through heights; the stroke velocity is a row of the state.

use crate::closed_loop::{ClosedLoop, N_OUT_CL};
use crate::linalg::fma::product;
use crate::linalg::LinalgError;
use crate::model::{dof_ms, Plant, N_DOF, N_U, N_W, N_Y};
use crate::stationary::Stationary;
use crate::timedomain::TimeDomain;
use faer::Mat;
use std::f64::consts::PI;

/// The actuator requirement sheet of one design on one road, per corner.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActuatorSheet {
    pub force_rms: [f64; N_U],
    /// Stationary: 3σ; time domain: the largest |F_u| of the run.
    pub force_peak: [f64; N_U],
    pub rate_rms: [f64; N_U],
    pub power_net: [f64; N_U],
    pub power_pos: [f64; N_U],
}

impl ActuatorSheet {
    pub fn power_net_total(&self) -> f64 {
        self.power_net.iter().sum()
    }
    pub fn power_pos_total(&self) -> f64 {
        self.power_pos.iter().sum()
    }
    /// Everything finite, except a force rate that is not available (NaN, see [`white_rate`]).
    fn is_finite(&self) -> bool {
        [
            self.force_rms,
            self.force_peak,
            self.power_net,
            self.power_pos,
        ]
        .iter()
        .flatten()
        .all(|v| v.is_finite())
            && self.rate_rms.iter().all(|v| v.is_finite() || v.is_nan())
    }
}

/// Whether the force rate has a white-noise part (an LQG loop with an ideal actuator:
/// dF/dt = −K̄ dx̂/dt contains K̄ L v), so that its RMS is infinite: it is reported as not
/// available (NaN). With an actuator bandwidth F_u is a plant state and its rate is finite.
///
/// With road preview and an ideal actuator the command follows the road height ahead
/// directly (the feedforward's feedthrough), so its rate follows the road's own rate, whose
/// spectrum does not fall with frequency: not available either.
pub fn white_rate(cl: &ClosedLoop) -> bool {
    if cl.preview.is_some() && ideal_forces(cl) {
        return true;
    }
    let Some(noise) = cl.noise.as_ref() else {
        return false;
    };
    let cf = cl.c.subrows(N_Y, N_U);
    let fb = product(cf, noise.b_v.as_ref());
    (0..fb.nrows()).any(|i| (0..fb.ncols()).any(|j| fb[(i, j)] != 0.0))
}

/// Whether the applied forces feed through the command (an ideal actuator: D_F = I).
fn ideal_forces(cl: &ClosedLoop) -> bool {
    (0..N_U).any(|i| cl.d_s[(N_Y + i, i)] != 0.0)
}

/// Stroke velocity rows: ḟ_d,i = ż_s,i − ż_ms,i.
fn stroke_velocity_rows(plant: &Plant) -> Mat<f64> {
    let mut m = plant.corner_velocity_rows();
    for i in 0..N_U {
        m[(i, N_DOF + dof_ms(i))] -= 1.0;
    }
    m
}

/// One output row: its coefficients on the state, the road/UMF inputs and the saturation excess.
type Row = (Vec<f64>, Vec<f64>, Vec<f64>);

/// The loop `cl` with its outputs replaced by `rows` (up to N_OUT_CL outputs).
fn with_outputs(cl: &ClosedLoop, rows: &[Row]) -> ClosedLoop {
    let n = cl.n_x();
    let mut c = Mat::zeros(N_OUT_CL, n);
    let mut d = Mat::zeros(N_OUT_CL, N_W);
    let mut d_s = Mat::zeros(N_OUT_CL, N_U);
    for (r, (cr, dr, sr)) in rows.iter().enumerate() {
        for j in 0..n {
            c[(r, j)] = cr[j];
        }
        for j in 0..N_W {
            d[(r, j)] = dr[j];
        }
        for j in 0..N_U {
            d_s[(r, j)] = sr[j];
        }
    }
    ClosedLoop {
        a: cl.a.clone(),
        b: cl.b.clone(),
        c,
        d,
        k: cl.k.clone(),
        b_s: cl.b_s.clone(),
        d_s,
        noise: cl.noise.clone(),
        preview: cl.preview.clone(),
        preview_estimate: cl.preview_estimate.clone(),
    }
}

/// Rows of F_u (the loop's force outputs), its rate (their derivative along the loop,
/// c_F (A_cl x + B_ω ω + B_s s)) and the stroke velocity, by corner. For an ideal actuator the
/// rate is −K(A_cl x + B_ω ω), the command's; with a bandwidth it is the lag state's.
fn rows(plant: &Plant, cl: &ClosedLoop) -> [Vec<Row>; 3] {
    let n = cl.n_x();
    let cf = cl.c.subrows(N_Y, N_U).to_owned();
    let ca = product(cf.as_ref(), cl.a.as_ref());
    let cb = product(cf.as_ref(), cl.b.as_ref());
    let cs = product(cf.as_ref(), cl.b_s.as_ref());
    let s = stroke_velocity_rows(plant);
    // A plant row has the plant's states only; in an LQG loop they are the first ones.
    let row = |m: &Mat<f64>, i: usize, len: usize| {
        (0..len)
            .map(|j| if j < m.ncols() { m[(i, j)] } else { 0.0 })
            .collect::<Vec<_>>()
    };
    let force = (0..N_U)
        .map(|i| (row(&cf, i, n), vec![0.0; N_W], row(&cl.d_s, N_Y + i, N_U)))
        .collect();
    let rate = (0..N_U)
        .map(|i| (row(&ca, i, n), row(&cb, i, N_W), row(&cs, i, N_U)))
        .collect();
    let stroke = (0..N_U)
        .map(|i| (row(&s, i, n), vec![0.0; N_W], vec![0.0; N_U]))
        .collect();
    [force, rate, stroke]
}

/// E[p] and E[max(0, p)] for p = F v with F, v jointly Gaussian (σ_F, σ_v, E[F v]).
pub fn gaussian_power(sigma_f: f64, sigma_v: f64, mean_fv: f64) -> (f64, f64) {
    if sigma_f == 0.0 || sigma_v == 0.0 {
        return (0.0, 0.0);
    }
    let rho = (mean_fv / (sigma_f * sigma_v)).clamp(-1.0, 1.0);
    let abs = 2.0 / PI * sigma_f * sigma_v * ((1.0 - rho * rho).sqrt() + rho * rho.asin());
    (mean_fv, 0.5 * (mean_fv + abs))
}

/// The sheet in the stationary evaluator: mean squares of the force, rate and stroke
/// velocity, and E[F v] by polarisation, E[F v] = (E[(F + αv)²] − E[(F − αv)²]) / (4α) with
/// α = σ_F/σ_v (balanced, so neither square swamps the other).
pub fn stationary(
    st: &Stationary,
    plant: &Plant,
    cl: &ClosedLoop,
) -> Result<ActuatorSheet, LinalgError> {
    let [force, rate, stroke] = rows(plant, cl);
    let mut first = force.clone();
    first.extend(rate);
    first.extend(stroke.clone());
    let ms = st.mean_squares(&with_outputs(cl, &first))?;
    let sf: [f64; N_U] = std::array::from_fn(|i| ms[i].max(0.0).sqrt());
    let sr: [f64; N_U] = std::array::from_fn(|i| ms[N_U + i].max(0.0).sqrt());
    let sv: [f64; N_U] = std::array::from_fn(|i| ms[2 * N_U + i].max(0.0).sqrt());
    let alpha: [f64; N_U] = std::array::from_fn(|i| if sv[i] > 0.0 { sf[i] / sv[i] } else { 0.0 });
    let mixed = |sign: f64| -> Vec<Row> {
        (0..N_U)
            .map(|i| {
                let c = force[i]
                    .0
                    .iter()
                    .zip(&stroke[i].0)
                    .map(|(f, v)| f + sign * alpha[i] * v)
                    .collect();
                (c, vec![0.0; N_W], force[i].2.clone())
            })
            .collect()
    };
    let mut second = mixed(1.0);
    second.extend(mixed(-1.0));
    let pm = st.mean_squares(&with_outputs(cl, &second))?;
    let mut sheet = ActuatorSheet {
        force_rms: sf,
        force_peak: std::array::from_fn(|i| 3.0 * sf[i]),
        rate_rms: if white_rate(cl) { [f64::NAN; N_U] } else { sr },
        power_net: [0.0; N_U],
        power_pos: [0.0; N_U],
    };
    for i in 0..N_U {
        let fv = if alpha[i] > 0.0 {
            (pm[i] - pm[N_U + i]) / (4.0 * alpha[i])
        } else {
            0.0
        };
        (sheet.power_net[i], sheet.power_pos[i]) = gaussian_power(sf[i], sv[i], fv);
    }
    if !sheet.is_finite() {
        return Err(LinalgError::NotFinite);
    }
    Ok(sheet)
}

/// The sheet in the time domain: from the sampled force, rate and stroke velocity of the run.
pub fn time_domain(
    td: &TimeDomain,
    plant: &Plant,
    cl: &ClosedLoop,
) -> Result<ActuatorSheet, LinalgError> {
    let [force, rate, stroke] = rows(plant, cl);
    let mut all = force;
    all.extend(rate);
    all.extend(stroke);
    let tr = td.trajectory(&with_outputs(cl, &all))?;
    let n = tr.y.len().max(1) as f64;
    let mut sheet = ActuatorSheet {
        force_rms: [0.0; N_U],
        force_peak: [0.0; N_U],
        rate_rms: [0.0; N_U],
        power_net: [0.0; N_U],
        power_pos: [0.0; N_U],
    };
    for y in &tr.y {
        for i in 0..N_U {
            let (f, r, v) = (y[i], y[N_U + i], y[2 * N_U + i]);
            sheet.force_rms[i] += f * f;
            sheet.force_peak[i] = sheet.force_peak[i].max(f.abs());
            sheet.rate_rms[i] += r * r;
            sheet.power_net[i] += f * v;
            sheet.power_pos[i] += (f * v).max(0.0);
        }
    }
    // The sampled rate of a white-noise part is finite only through the step: not available.
    let white = white_rate(cl);
    for i in 0..N_U {
        sheet.force_rms[i] = (sheet.force_rms[i] / n).sqrt();
        sheet.rate_rms[i] = if white {
            f64::NAN
        } else {
            (sheet.rate_rms[i] / n).sqrt()
        };
        sheet.power_net[i] /= n;
        sheet.power_pos[i] /= n;
    }
    if !sheet.is_finite() {
        return Err(LinalgError::NotFinite);
    }
    Ok(sheet)
}
