//! The paper's comparison (Tables 3 and 4): passive, Skyhook, LQR without GA (Bryson's rule)
//! and optionally an LQR with given weights, on one scenario with one evaluator.

use crate::actuator::ActuatorSheet;
use crate::closed_loop::Rms;
use crate::comfort::Comfort;
use crate::config::{Condition, Config, ControlLaw, EvaluatorKind, ScenarioKind, N_OUT};
use crate::control::{bryson_weights, skyhook_gain, ControllerKind, Weights};
use crate::evaluator::{EvalError, Evaluator, Measures, Outcome, Response};
use crate::margins::design::DesignMargins;
use crate::margins::Scope;
use crate::model::Plant;
use faer::Mat;

/// One controller's column.
#[derive(Debug, Clone)]
pub struct Column {
    pub kind: ControllerKind,
    pub rms: Rms,
    /// (RMS_passive − RMS) / RMS_passive in %, positive = better.
    pub improvement: [f64; N_OUT],
    /// ISO 2631-1 weighted RMS (`comfort::COMFORT_NAMES`) and their improvement in %.
    pub comfort: Comfort,
    pub comfort_improvement: [f64; 4],
    /// What the design asks of its actuators (force, peak, rate, power per corner).
    pub actuators: ActuatorSheet,
    /// With `[actuator] saturate` in the time domain: the RMS of the same run without
    /// saturation (`rms` is the saturated one).
    pub unsaturated: Option<Rms>,
    pub gain: Mat<f64>,
    /// The design's stability margins on this condition's plant (docs/model.md §14).
    pub margins: DesignMargins,
}

#[derive(Debug, Clone)]
pub struct Comparison {
    pub scenario: ScenarioKind,
    pub evaluator: EvaluatorKind,
    /// The columns at the nominal (first) condition.
    pub columns: Vec<Column>,
    pub bryson: Weights,
    /// With several conditions: the columns at each of them (the same gains).
    pub conditions: Vec<(Condition, Vec<Column>)>,
    /// Per controller, in the columns' order: its outcome as the fitness sees it (ratios, H,
    /// feasibility aggregated over the conditions) and each condition's own. Empty on the bump.
    pub scores: Vec<(Outcome, Vec<Outcome>)>,
    /// The nominal condition.
    pub nominal: Condition,
    /// Why LQG columns are missing: the filter of `[sensing]` could not be designed, or an
    /// LQG loop failed (unstable) in some condition.
    pub lqg_unavailable: Vec<String>,
    /// Per controller (the columns' order), over the plants of `[uncertainty]`; empty without.
    pub uncertainty: Vec<crate::evaluator::UncertaintySummary>,
    /// The ranges of `[uncertainty]` (name, r).
    pub uncertainty_ranges: Vec<(String, f64)>,
    /// What the samples do ("check", "stability", "margin").
    pub uncertainty_use: &'static str,
    /// Where a column's result leaves the model's validity (`crate::validity`), one line each
    /// naming the controller and the condition.
    pub validity: Vec<String>,
}

/// The Bryson ("LQR without GA") weights: y_ref is the passive stationary RMS on the random
/// road of the design plant at the first condition, whatever scenario is evaluated, so that one
/// controller is compared on both roads and in every condition.
pub fn bryson_for(cfg: &Config) -> Result<Weights, EvalError> {
    let first = Condition {
        payload: cfg.fitness.design_payload,
        weight: 1.0,
        ..cfg.conditions()[0]
    };
    let c0 = cfg.with_conditions(&[first]);
    let st = Evaluator::new(&c0, EvaluatorKind::Stationary, ScenarioKind::Random)?;
    Ok(bryson_weights(&st.nominal().passive.y, cfg.control.u_ref))
}

impl Comparison {
    /// The condition of the columns (the nominal one).
    pub fn condition0(&self) -> Condition {
        match self.conditions.first() {
            Some((c, _)) => *c,
            None => self.nominal,
        }
    }
}

/// The gains of the compared controllers: each LQR design beside the same gain acting on the
/// Kalman filter's estimate (the LQG one), so that the price of the sensors is visible.
pub fn gains(
    cfg: &Config,
    plant: &Plant,
    bryson: &Weights,
    weights: Option<&Weights>,
    ev: &Evaluator,
) -> Result<Vec<(ControllerKind, Mat<f64>)>, EvalError> {
    let k_bryson = ev
        .lqr(bryson)
        .map_err(EvalError::of(ControllerKind::LqrBryson.title()))?
        .k;
    let mut out = vec![
        (ControllerKind::Passive, plant.passive_gain()),
        (
            ControllerKind::Skyhook,
            skyhook_gain(plant, cfg.control.c_sky),
        ),
        (ControllerKind::LqrBryson, k_bryson.clone()),
        (ControllerKind::LqgBryson, k_bryson.clone()),
    ];
    // An LQG config with preview: the same gains on the estimate with their feedforward, and
    // (wheelbase: the feedforward from the filter's road estimate) beside them the ideal
    // preview of the same design, so that the price of estimation is visible.
    let lqg_preview = ev.previews() && cfg.control.controller == ControlLaw::Lqg;
    let estimated = lqg_preview && ev.estimated_preview;
    if ev.previews() {
        out.push((ControllerKind::PreviewBryson, k_bryson.clone()));
    }
    if lqg_preview {
        out.push((ControllerKind::LqgPreviewBryson, k_bryson.clone()));
    }
    if estimated {
        out.push((ControllerKind::IdealPreviewBryson, k_bryson));
    }
    if let Some(w) = weights {
        let k = ev
            .lqr(w)
            .map_err(EvalError::of(ControllerKind::LqrWeights.title()))?
            .k;
        out.push((ControllerKind::LqrWeights, k.clone()));
        out.push((ControllerKind::LqgWeights, k.clone()));
        if ev.previews() {
            out.push((ControllerKind::PreviewWeights, k.clone()));
        }
        if lqg_preview {
            out.push((ControllerKind::LqgPreviewWeights, k.clone()));
        }
        if estimated {
            out.push((ControllerKind::IdealPreviewWeights, k));
        }
    }
    Ok(out)
}

pub fn compare(
    cfg: &Config,
    scenario: ScenarioKind,
    kind: EvaluatorKind,
    weights: Option<&Weights>,
) -> Result<Comparison, EvalError> {
    let bryson = bryson_for(cfg)?;
    let ev = Evaluator::new(cfg, kind, scenario)?.with_law(ControlLaw::Lqr)?;
    // The LQG columns need the filter of `[sensing]`; an LQR config whose sensing cannot be
    // filtered still gets its comparison, without them, and the reason.
    let (lqg, lqg_unavailable) = match ev.with_law(ControlLaw::Lqg) {
        Ok(e) => (e, None),
        Err(e) if cfg.control.controller.is_lqr() => (ev.clone(), Some(e.to_string())),
        Err(e) => return Err(e),
    };
    // The preview columns: the same LQR gains with their designs' feedforward, on the full
    // state and (an LQG config) on the estimate, with the estimated and the ideal preview.
    let bind = |on: &Evaluator,
                k: ControllerKind,
                w: Option<&Weights>|
     -> Result<Option<Evaluator>, EvalError> {
        match w {
            Some(w) if ev.previews() => {
                let sol = ev.lqr(w).map_err(EvalError::of(k.title()))?;
                Ok(Some(
                    on.with_design_preview(w, &sol).map_err(named_again_fn(k))?,
                ))
            }
            _ => Ok(None),
        }
    };
    let bound = |k: ControllerKind, w: Option<&Weights>| bind(&ev, k, w);
    let lqg_preview = cfg.control.controller == ControlLaw::Lqg;
    let on_lqg = |k: ControllerKind, w: Option<&Weights>, ideal: bool| {
        if !lqg_preview {
            return Ok(None);
        }
        let on = if ideal {
            lqg.with_ideal_preview()
        } else {
            lqg.clone()
        };
        bind(&on, k, w)
    };
    use ControllerKind as K;
    let evs = Evaluators {
        preview_bryson: bound(K::PreviewBryson, Some(&bryson))?,
        preview_weights: bound(K::PreviewWeights, weights)?,
        lqg_preview: [
            (
                K::LqgPreviewBryson,
                on_lqg(K::LqgPreviewBryson, Some(&bryson), false)?,
            ),
            (
                K::LqgPreviewWeights,
                on_lqg(K::LqgPreviewWeights, weights, false)?,
            ),
            (
                K::IdealPreviewBryson,
                on_lqg(K::IdealPreviewBryson, Some(&bryson), true)?,
            ),
            (
                K::IdealPreviewWeights,
                on_lqg(K::IdealPreviewWeights, weights, true)?,
            ),
        ]
        .into_iter()
        .filter_map(|(k, e)| e.map(|e| (k, e)))
        .collect(),
        lqr: ev.clone(),
        lqg: lqg.clone(),
    };
    let mut gains = gains(cfg, &ev.plant, &bryson, weights, &ev)?;
    let mut lqg_unavailable: Vec<String> = lqg_unavailable.into_iter().collect();
    if !lqg_unavailable.is_empty() {
        gains.retain(|(c, _)| c.law() == ControlLaw::Lqr);
    }
    // An LQG column whose loop fails in some condition (output feedback has no guaranteed
    // margins: a payload the filter was not designed for can destabilise it) is left out with
    // its reason; its full-state column stays. Any other failure is the comparison's.
    let mut conditions = loop {
        let attempt = (0..ev.conditions.len())
            .map(|i| {
                Ok((
                    ev.conditions[i].condition,
                    columns_at(&evs.for_condition(i), &gains)?,
                ))
            })
            .collect::<Result<Vec<_>, EvalError>>();
        match attempt {
            Ok(c) => break c,
            Err(e) => {
                let failed = match &e {
                    EvalError::Controller { controller, .. } => gains
                        .iter()
                        .position(|(c, _)| c.law() == ControlLaw::Lqg && c.title() == *controller),
                    _ => None,
                };
                let Some(i) = failed else {
                    return Err(e);
                };
                let at = if ev.conditions.len() > 1 {
                    " in some operating condition"
                } else {
                    ""
                };
                lqg_unavailable.push(format!("{e}{at}"));
                gains.remove(i);
            }
        }
    };
    let mut validity = Vec::new();
    for (i, (cond, cols)) in conditions.iter().enumerate() {
        for col in cols {
            for f in crate::validity::flags(
                cfg,
                cond.payload,
                &col.rms.y,
                crate::validity::gaussian(scenario, kind),
            ) {
                let at = if conditions.len() > 1 {
                    format!(
                        " in condition {} ({} km/h, {} kg)",
                        i + 1,
                        cond.v_kmh,
                        cond.payload
                    )
                } else {
                    String::new()
                };
                validity.push(format!("{}{at}: {f}", col.kind.title()));
            }
        }
    }
    let columns = conditions[0].1.clone();
    if conditions.len() == 1 {
        conditions.clear();
    }
    // H needs every weighted index excited: on the bump the roll is not (its passive RMS is
    // rounding), so the bump has no H.
    let scores = if scenario == ScenarioKind::Random {
        gains
            .iter()
            .map(|(c, k)| evs.of(*c).score_gain(k))
            .collect()
    } else {
        Vec::new()
    };
    let ranges: Vec<(String, f64)> = cfg
        .uncertainty
        .ranges
        .iter()
        .map(|(n, r)| (n.clone(), *r))
        .collect();
    let mut uncertainty = Vec::new();
    for (c, k) in &gains {
        if let Some(u) = evs
            .of(*c)
            .uncertainty_summary(k, &ranges)
            .map_err(EvalError::of(c.title()))?
        {
            uncertainty.push(u);
        }
    }
    Ok(Comparison {
        scenario,
        evaluator: kind,
        columns,
        bryson,
        conditions,
        scores,
        nominal: ev.nominal().condition,
        lqg_unavailable,
        uncertainty,
        uncertainty_ranges: ranges,
        uncertainty_use: cfg.uncertainty.usage.name(),
        validity,
    })
}

/// The evaluators of the compared columns: by law, and the preview columns' with their
/// designs' feedforward.
#[derive(Clone)]
struct Evaluators {
    lqr: Evaluator,
    lqg: Evaluator,
    preview_bryson: Option<Evaluator>,
    preview_weights: Option<Evaluator>,
    /// The LQG preview columns' (an LQG config with preview), by kind.
    lqg_preview: Vec<(ControllerKind, Evaluator)>,
}

impl Evaluators {
    fn of(&self, k: ControllerKind) -> &Evaluator {
        match k {
            ControllerKind::PreviewBryson => self.preview_bryson.as_ref().unwrap_or(&self.lqr),
            ControllerKind::PreviewWeights => self.preview_weights.as_ref().unwrap_or(&self.lqr),
            k if k.previews() && k.law() == ControlLaw::Lqg => self
                .lqg_preview
                .iter()
                .find(|(c, _)| *c == k)
                .map_or(&self.lqg, |(_, e)| e),
            k if k.law() == ControlLaw::Lqg => &self.lqg,
            _ => &self.lqr,
        }
    }

    fn for_condition(&self, i: usize) -> Evaluators {
        Evaluators {
            lqr: self.lqr.for_condition(i),
            lqg: self.lqg.for_condition(i),
            preview_bryson: self.preview_bryson.as_ref().map(|e| e.for_condition(i)),
            preview_weights: self.preview_weights.as_ref().map(|e| e.for_condition(i)),
            lqg_preview: self
                .lqg_preview
                .iter()
                .map(|(k, e)| (*k, e.for_condition(i)))
                .collect(),
        }
    }
}

/// The columns of every controller at the single condition of `evs`.
fn columns_at(
    evs: &Evaluators,
    gains: &[(ControllerKind, Mat<f64>)],
) -> Result<Vec<Column>, EvalError> {
    let ev = &evs.lqr;
    let excited = excited(&ev.nominal().passive);
    // What the scenario does not excite (roll on the symmetric bump) is reported as 0.
    let comfort_of = |m: &Measures| {
        let [z, r, p, _] = m.comfort;
        Comfort::new(
            z,
            if excited[9] { r } else { 0.0 },
            if excited[10] { p } else { 0.0 },
        )
    };
    let passive = stable_measures(ev, &ev.plant.passive_gain())
        .map_err(EvalError::of(ControllerKind::Passive.title()))?;
    let passive_comfort = comfort_of(&passive);
    // With saturation, the same run without it, so that the report shows what the limit costs.
    let linear_of = |ev: &Evaluator| match &ev.nominal().response {
        Response::Time(t) if t.saturation.is_some() => {
            let mut lin = ev.clone();
            for c in std::sync::Arc::make_mut(&mut lin.conditions).iter_mut() {
                if let Response::Time(t) = &mut c.response {
                    t.saturation = None;
                }
            }
            Some(lin)
        }
        _ => None,
    };
    let mut columns = Vec::new();
    for (k, gain) in gains {
        let (k, gain) = (*k, gain.clone());
        let ev = evs.of(k);
        let linear = &linear_of(ev);
        let m = stable_measures(ev, &gain).map_err(EvalError::of(k.title()))?;
        let mut rms = m.rms;
        for j in 0..N_OUT {
            if !excited[j] {
                rms.y[j] = 0.0;
            }
        }
        let improvement = std::array::from_fn(|j| {
            let p = ev.nominal().passive.y[j];
            if excited[j] {
                100.0 * (p - rms.y[j]) / p
            } else {
                0.0
            }
        });
        let comfort = comfort_of(&m);
        let comfort_improvement = std::array::from_fn(|i| {
            let p = passive_comfort.values[i];
            if p > 0.0 {
                100.0 * (p - comfort.values[i]) / p
            } else {
                0.0
            }
        });
        let actuators = ev
            .actuators_for_gain(&gain)
            .map_err(|e| named_again(k, e))?;
        let unsaturated = match linear {
            Some(lin) => Some(lin.rms_for_gain(&gain).map_err(|e| named_again(k, e))?),
            None => None,
        };
        let margins = ev
            .margins_for_gain(&gain, Scope::All)
            .map_err(|e| EvalError::of(k.title())(EvalError::Margin(e.to_string())))?
            .remove(0);
        columns.push(Column {
            margins,
            kind: k,
            unsaturated,
            rms,
            improvement,
            comfort,
            comfort_improvement,
            actuators,
            gain,
        });
    }
    Ok(columns)
}

fn named_again(k: ControllerKind, e: crate::linalg::LinalgError) -> EvalError {
    EvalError::of(k.title())(EvalError::from(e))
}

fn named_again_fn(k: ControllerKind) -> impl FnOnce(crate::linalg::LinalgError) -> EvalError {
    move |e| named_again(k, e)
}

/// The RMS and ISO values of `gain` at the single condition of `ev` (one response pass),
/// refusing a loop that is unstable on that condition's plant.
fn stable_measures(ev: &Evaluator, gain: &Mat<f64>) -> Result<Measures, EvalError> {
    let poles = ev.closed_loop(&ev.nominal().plant, gain).poles()?;
    let max_re = poles.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    if max_re >= 0.0 {
        return Err(EvalError::Unstable(max_re));
    }
    Ok(ev.measure_gain(gain, false)?)
}

/// Indices the scenario does not excite: the roll of the symmetric bump (Table 4 prints 0).
/// An index counts as not excited when its passive RMS is below 1e-8 of the largest passive
/// RMS with the same unit; what the solver leaves there is rounding, and is reported as 0.
pub fn excited(passive: &Rms) -> [bool; N_OUT] {
    use crate::model::OUTPUT_UNITS;
    std::array::from_fn(|j| {
        let scale = (0..N_OUT)
            .filter(|&i| OUTPUT_UNITS[i] == OUTPUT_UNITS[j])
            .map(|i| passive.y[i])
            .fold(0.0, f64::max);
        passive.y[j] > 1e-8 * scale
    })
}
