//! The margins of a design (a gain K, and the filter of an output-feedback design) on one
//! plant: at the plant input for every design, and at the measurements for an LQG one;
//! continuous, or sampled at an ECU's rate (SPEC §17's timing).

use super::response::Response;
use super::{
    analyse_with_poles, output_feedback_analysis, output_feedback_profile, profile_response,
    state_feedback, zoh, LoopMargins, MarginError, Modal, ProfilePoint, Scope, SensedPlant,
};
use crate::lqg::Filter;
use crate::model::Plant;
use faer::Mat;

/// The margins of one design on one plant.
#[derive(Debug, Clone, PartialEq)]
pub struct DesignMargins {
    /// Broken at the four forces the plant receives.
    pub input: LoopMargins,
    /// Broken at the measurements (output feedback only), one loop per sensor.
    pub output: Option<LoopMargins>,
    /// The sensors' names, in the order of `output`'s loops.
    pub sensors: Vec<String>,
    /// The sample time of a sampled loop; 0 for the continuous one.
    pub dt: f64,
}

impl DesignMargins {
    /// The multiloop α at the plant input: what `[fitness] min_disk_margin` bounds.
    pub fn alpha(&self) -> f64 {
        self.input.margins.multiloop.alpha
    }
}

/// Full-state feedback u = −K x on `plant`; `modal` is the plant's cached decomposition of
/// (A, B_u) and `closed` the eigenvalues of A − B_u K when the caller has them (see
/// [`analyse_with_poles`]).
pub fn state_feedback_margins(
    plant: &Plant,
    k: &Mat<f64>,
    modal: Option<&Modal>,
    scope: Scope,
    closed: Option<&[(f64, f64)]>,
) -> Result<DesignMargins, MarginError> {
    let sys = state_feedback(&plant.a, &plant.b_u, k);
    let input = analyse_with_poles(sys, modal, scope, closed)?;
    Ok(DesignMargins {
        input,
        output: None,
        sensors: Vec::new(),
        dt: 0.0,
    })
}

/// The margins over frequency at the plant input of the continuous loop of `plant` under
/// full-state K (`filter` `None`) or K on `filter`'s estimate; `Ok(None)` when it is unstable.
pub fn input_profile(
    plant: &Plant,
    filter: Option<&Filter>,
    k: &Mat<f64>,
) -> Result<Option<Vec<ProfilePoint>>, MarginError> {
    match filter {
        None => profile_response(state_feedback(&plant.a, &plant.b_u, k), |sys| {
            Response::new(sys, None)
        }),
        Some(f) => output_feedback_profile(&continuous_sensed(plant, f), &f.controller(k)),
    }
}

/// Output feedback: K on the estimate of `filter`, on `plant` (whose own sensor rows the
/// controller sees), continuous (`dt` = 0) or sampled every `dt` with the plant held by a
/// zero-order hold and the controller of [`Filter::controller_zoh`]. `closed`: the
/// eigenvalues of the continuous closed loop when the caller has them (see
/// [`super::analyse_with_poles`]; both breaks have the same closed loop).
pub fn output_feedback_margins(
    plant: &Plant,
    filter: &Filter,
    k: &Mat<f64>,
    dt: f64,
    scope: Scope,
    plant_modal: Option<&Modal>,
    closed: Option<&[(f64, f64)]>,
) -> Result<DesignMargins, MarginError> {
    // The cached modal form is of the continuous plant (A, B_u) only, and so are the closed
    // loop's eigenvalues a caller hands over.
    let plant_modal = plant_modal.filter(|_| dt == 0.0);
    let closed = closed.filter(|_| dt == 0.0);
    let (sensed, ctrl) = if dt > 0.0 {
        let (c_m, d_m) = filter.sensed(plant);
        let (phi, gamma) = zoh(&plant.a, &plant.b_u, dt);
        let ctrl = filter
            .controller_zoh(k, dt)
            .map_err(|_| MarginError::NotFinite)?;
        (
            SensedPlant {
                a: phi,
                b_u: gamma,
                c_m,
                d_m,
                dt,
            },
            ctrl,
        )
    } else {
        (continuous_sensed(plant, filter), filter.controller(k))
    };
    let input = output_feedback_analysis(&sensed, &ctrl, false, plant_modal, scope, closed)?;
    let output = if scope == Scope::All {
        Some(output_feedback_analysis(
            &sensed,
            &ctrl,
            true,
            plant_modal,
            scope,
            closed,
        )?)
    } else {
        None
    };
    Ok(DesignMargins {
        input,
        output,
        sensors: filter.sensors.iter().map(|s| s.name()).collect(),
        dt,
    })
}

/// The sampled loop of an output-feedback design (SPEC §17): the spectral radius of the loop
/// and of the controller alone, and the discrete margins.
#[derive(Debug, Clone, PartialEq)]
pub struct SampledCheck {
    pub rate_hz: f64,
    pub loop_radius: f64,
    pub controller_radius: f64,
    pub margins: DesignMargins,
}

impl SampledCheck {
    pub fn stable(&self) -> bool {
        self.margins.input.stable
    }
}

/// The check of the controller sampled at `rate_hz` on `plant`.
pub fn sampled_check(
    plant: &Plant,
    filter: &Filter,
    k: &Mat<f64>,
    rate_hz: f64,
) -> Result<SampledCheck, MarginError> {
    let dt = 1.0 / rate_hz;
    let ctrl = filter
        .controller_zoh(k, dt)
        .map_err(|_| MarginError::NotFinite)?;
    let margins = output_feedback_margins(plant, filter, k, dt, Scope::All, None, None)?;
    Ok(SampledCheck {
        rate_hz,
        loop_radius: margins.input.stability,
        controller_radius: super::spectral_radius(&ctrl.a),
        margins,
    })
}

/// The continuous plant from the commands to `filter`'s sensors (the plant's own sensor rows).
fn continuous_sensed(plant: &Plant, filter: &Filter) -> SensedPlant {
    let (c_m, d_m) = filter.sensed(plant);
    SensedPlant {
        a: plant.a.clone(),
        b_u: plant.b_u.clone(),
        c_m,
        d_m,
        dt: 0.0,
    }
}
