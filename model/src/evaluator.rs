//! The fitness of a weight set (docs/model.md §9–10), the single entry point the GA and the workers call:
//! weights → Q_c, R_c, N_c → K (checked CARE) → closed loop → RMS → ratios, H, feasibility.
//!
//! Everything that does not depend on the weights (plant, road, passive reference) is built
//! once in `Evaluator::new`, so `evaluate` is cheap to call 20 000 times.

use crate::closed_loop::{ClosedLoop, Poles, Rms};
use crate::comfort::{Comfort, WEIGHTED};
use crate::config::UncertaintyUse;
use crate::config::{
    Actuator, Aggregate, Condition, Config, ConfigError, EvaluatorKind, Fitness, Penalty,
    ScenarioKind, N_COMFORT, N_OUT,
};
use crate::config::{ControlLaw, Knob, PreviewMode};
use crate::control::{LqrDesign, Weights};
use crate::linalg::LinalgError;
use crate::lqg::{Filter, Sensing};
use crate::margins::design::{output_feedback_margins, state_feedback_margins, DesignMargins};
use crate::margins::{MarginError, Modal, Scope};
use crate::model::{Plant, N_U, N_Y};
use crate::preview::{Feedforward, PreviewBase, PreviewRoad};
use crate::riccati::{CareError, CareOptions, CareSolution};
use crate::road::{steps_for, Bump, RandomRoad, RoadSpectrum};
use crate::stationary::Stationary;
use crate::timedomain::{Start, TimeDomain};
use crate::umf::Umf;
use crate::uncertainty::UncertainPlant;
use faer::Mat;
use std::sync::{Arc, OnceLock};

/// Fitness given to a candidate whose Riccati solve or simulation failed: worse than any
/// feasible or merely infeasible candidate, finite so that every GA operator still works.
pub const FAILED_FITNESS: f64 = 1.0e6;

/// How an evaluation ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[repr(u32)]
pub enum Status {
    Ok = 0,
    /// The Riccati solve returned no checked stabilising solution.
    CareFailed = 1,
    /// The closed-loop response could not be computed (non-finite values).
    ResponseFailed = 2,
}

impl Status {
    pub fn from_code(c: u32) -> Option<Self> {
        match c {
            0 => Some(Status::Ok),
            1 => Some(Status::CareFailed),
            2 => Some(Status::ResponseFailed),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::CareFailed => "care_failed",
            Status::ResponseFailed => "response_failed",
        }
    }
}

/// The result of one fitness evaluation.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Outcome {
    pub status: Status,
    /// RMS of the 11 indices (NaN when the evaluation failed).
    pub rms: [f64; N_OUT],
    /// RMS / passive RMS.
    pub ratios: [f64; N_OUT],
    /// RMS of the four actuator forces, N.
    pub force_rms: [f64; N_U],
    /// ISO 2631-1 values (`COMFORT_NAMES` order) and their ratios to passive.
    pub comfort: [f64; N_COMFORT],
    pub comfort_ratios: [f64; N_COMFORT],
    /// Per corner: 3σ_F (stationary) or the run's max |F_u| (time domain), N.
    pub force_peak: [f64; N_U],
    /// Per corner force-rate RMS (N/s) and P_pos (W). They take a second response pass, so
    /// they are NaN unless an `[actuator]` limit needs them.
    pub force_rate_rms: [f64; N_U],
    pub power_pos: [f64; N_U],
    /// The multiloop disk margin α at the plant input (docs/model.md §14), the smallest over
    /// the conditions; NaN unless `[fitness] min_disk_margin` asks for it.
    pub margin: f64,
    /// H = Σ w_j ratio_j (Eq. 34), comfort indices included.
    pub h: f64,
    /// Σ_j max(0, ratio_j / c_j − 1) (Eq. 35), plus the actuator limits' terms.
    pub violation: f64,
    pub feasible: bool,
    /// What the GA minimises: H when feasible, penalised otherwise.
    pub fitness: f64,
}

impl Outcome {
    /// Everything the GA uses, as bits: the exact identity of a result (NaN-safe).
    pub fn bits(&self) -> Vec<u64> {
        self.rms
            .iter()
            .chain(&self.ratios)
            .chain(&self.force_rms)
            .chain(&self.comfort)
            .chain(&self.comfort_ratios)
            .chain(&self.force_peak)
            .chain(&self.force_rate_rms)
            .chain(&self.power_pos)
            .chain([&self.margin, &self.h, &self.violation, &self.fitness])
            .map(|x| x.to_bits())
            .chain([self.status as u64, u64::from(self.feasible)])
            .collect()
    }

    pub fn failed(status: Status) -> Self {
        Outcome {
            status,
            rms: [f64::NAN; N_OUT],
            ratios: [f64::NAN; N_OUT],
            force_rms: [f64::NAN; N_U],
            comfort: [f64::NAN; N_COMFORT],
            comfort_ratios: [f64::NAN; N_COMFORT],
            force_peak: [f64::NAN; N_U],
            force_rate_rms: [f64::NAN; N_U],
            power_pos: [f64::NAN; N_U],
            margin: f64::NAN,
            h: f64::NAN,
            violation: f64::INFINITY,
            feasible: false,
            fitness: FAILED_FITNESS,
        }
    }
}

/// What a worker must share with the coordinator to be given work: the model configuration
/// and the exact arithmetic of its evaluation. SHA-256 of the config's model hash and the bits
/// of one evaluation (unit weights), so that a worker of another build, or on a machine whose
/// arithmetic differs, is refused at the handshake instead of returning results that differ.
pub fn evaluation_identity(cfg: &Config, ev: &Evaluator) -> [u8; 32] {
    use sha2::{Digest, Sha256};
    let o = ev.evaluate(&[1.0; crate::config::N_WEIGHTS]);
    let mut h = Sha256::new();
    h.update(cfg.model_hash());
    for b in o.bits() {
        h.update(b.to_le_bytes());
    }
    h.finalize().into()
}

/// Why an evaluator could not be built or a response computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error("Riccati: {0}")]
    Care(#[from] CareError),
    #[error("closed-loop response: {0}")]
    Response(#[from] LinalgError),
    #[error("the closed loop is unstable (max Re of its poles {0:.3e}): no stationary RMS exists")]
    Unstable(f64),
    #[error("the Kalman filter of [sensing]: {0}")]
    Filter(String),
    #[error("stability margins: {0}")]
    Margin(String),
    /// A failure of one compared controller, named, so that a report says which design failed.
    #[error("{controller}: {source}")]
    Controller {
        controller: &'static str,
        source: Box<EvalError>,
    },
}

impl EvalError {
    /// `map_err(EvalError::of(name))`: the error of one named controller.
    pub fn of<E: Into<EvalError>>(controller: &'static str) -> impl FnOnce(E) -> EvalError {
        move |e| EvalError::Controller {
            controller,
            source: Box::new(e.into()),
        }
    }
}

/// The RMS calculator behind an evaluator.
#[derive(Debug, Clone)]
pub enum Response {
    Stationary(Stationary),
    Time(TimeDomain),
}

impl Response {
    /// Builds the scenario's response calculator (the random road is generated here, once).
    pub fn new(
        cfg: &Config,
        kind: EvaluatorKind,
        scenario: ScenarioKind,
    ) -> Result<Self, EvalError> {
        let e = &cfg.evaluator;
        match (kind, scenario) {
            (EvaluatorKind::Stationary, ScenarioKind::Random) => {
                let v = cfg.scenario.random.v_kmh / 3.6;
                Ok(Response::Stationary(Stationary {
                    spectrum: RoadSpectrum::from_config(cfg, v),
                    f_min: e.f_min,
                    f_max: e.f_max,
                    points_per_decade: e.points_per_decade,
                    filon_above: crate::stationary::FILON_ABOVE,
                }))
            }
            (EvaluatorKind::Stationary, ScenarioKind::Bump) => Err(ConfigError(
                "the stationary evaluator applies to the random road only; use --evaluator time for the bump"
                    .into(),
            )
            .into()),
            (EvaluatorKind::Time, scenario) => {
                // With preview the road continues beyond the run by the preview's horizon.
                let extra = |v: f64| match cfg.control.preview {
                    crate::config::PreviewMode::None => 0,
                    _ => {
                        let wb = cfg.vehicle.l_f + cfg.vehicle.l_r;
                        ((cfg.control.preview_ahead_s + wb / v) / e.dt).ceil() as usize + 4
                    }
                };
                let split = |mut r: crate::road::RoadSamples, steps: usize| {
                    let beyond = r.q.split_off((steps + 1).min(r.q.len()));
                    (r, beyond)
                };
                let ((road, beyond), start, v) = match scenario {
                    ScenarioKind::Random => {
                        let s = &cfg.scenario.random;
                        let v = s.v_kmh / 3.6;
                        let steps = steps_for(s.duration, e.dt);
                        let road = RandomRoad::generate(RoadSpectrum::from_config(cfg, v), e.dt, steps, s.seed);
                        // The realisation is periodic over n_fft ≥ 2 (steps + 1) samples.
                        let more = extra(v).min(road.n_fft - steps - 1);
                        (split(road.samples(steps + more), steps), Start::Equilibrium, v)
                    }
                    ScenarioKind::Bump => {
                        let b = Bump::from_config(cfg);
                        let steps = steps_for(cfg.scenario.bump.duration, e.dt);
                        (split(b.samples(e.dt, steps + extra(b.v)), steps), Start::Rest, b.v)
                    }
                };
                let umf = if e.umf_harmonics { Some((Umf::new(&cfg.motor), v)) } else { None };
                let a = &cfg.actuator;
                let saturation = a.saturate.then_some(a.f_sat);
                Ok(Response::Time(TimeDomain {
                    road,
                    start,
                    umf,
                    saturation,
                    noise_seed: cfg.scenario.random.seed,
                    beyond,
                }))
            }
        }
    }

    /// RMS of a closed loop.
    pub fn rms(&self, cl: &ClosedLoop) -> Result<Rms, LinalgError> {
        match self {
            Response::Stationary(s) => s.rms(cl),
            Response::Time(t) => t.rms(cl),
        }
    }

    /// Everything the fitness can use of a closed loop, from one response pass (two when
    /// `sheet`: the force rate and the power need other output rows). The RMS values are bit
    /// for bit those of [`Self::rms`].
    pub fn measure(
        &self,
        plant: &Plant,
        cl: &ClosedLoop,
        sheet: bool,
    ) -> Result<Measures, LinalgError> {
        self.measure_and_poles(plant, cl, sheet).map(|(m, _)| m)
    }

    /// [`Self::measure`] and, from a stationary response, the closed loop's eigenvalues of the
    /// Schur form it computed (`None` from a time-domain run, which has none).
    pub fn measure_and_poles(
        &self,
        plant: &Plant,
        cl: &ClosedLoop,
        sheet: bool,
    ) -> Result<(Measures, Option<Poles>), LinalgError> {
        let mut poles = None;
        let (rms, weighted, force_peak) = match self {
            Response::Stationary(s) => {
                let ((ms, mw), p) = s.moments_and_poles(cl)?;
                poles = Some(p);
                stationary_values(&ms, &mw)
            }
            Response::Time(t) => {
                let filters = WEIGHTED.map(|(_, kind)| kind.filter(t.road.dt));
                let mut running = filters.each_ref().map(|f| f.start());
                let mut ms = [0.0f64; crate::closed_loop::N_OUT_CL];
                let mut peak = [0.0f64; N_U];
                let count = t.run(cl, |y| {
                    for j in 0..ms.len() {
                        ms[j] += y[j] * y[j];
                    }
                    for (i, p) in peak.iter_mut().enumerate() {
                        *p = p.max(y[N_Y + i].abs());
                    }
                    for (r, (j, _)) in running.iter_mut().zip(WEIGHTED) {
                        r.push(y[j]);
                    }
                })?;
                for v in ms.iter_mut() {
                    *v /= count as f64;
                }
                let rms = Rms::from_mean_squares(&ms);
                (rms, running.each_ref().map(|r| r.rms()), peak)
            }
        };
        let m = self.complete(plant, cl, sheet, (rms, weighted, force_peak))?;
        Ok((m, poles))
    }

    /// The measures from the values of the response pass, with the force rate and power of a
    /// second pass when `sheet`.
    fn complete(
        &self,
        plant: &Plant,
        cl: &ClosedLoop,
        sheet: bool,
        (rms, weighted, force_peak): (Rms, [f64; 3], [f64; N_U]),
    ) -> Result<Measures, LinalgError> {
        let (force_rate_rms, power_pos) = if sheet {
            let a = match self {
                Response::Stationary(s) => crate::actuator::stationary(s, plant, cl)?,
                Response::Time(t) => crate::actuator::time_domain(t, plant, cl)?,
            };
            (a.rate_rms, a.power_pos)
        } else {
            ([f64::NAN; N_U], [f64::NAN; N_U])
        };
        let m = Measures {
            rms,
            comfort: Comfort::new(weighted[0], weighted[1], weighted[2]).values,
            force_peak,
            force_rate_rms,
            power_pos,
            margin: f64::NAN,
        };
        if !(m.rms.is_finite() && m.comfort.iter().chain(&m.force_peak).all(|v| v.is_finite())) {
            return Err(LinalgError::NotFinite);
        }
        Ok(m)
    }
}

/// RMS, weighted RMS and 3σ peaks from the stationary plain and weighted mean squares.
fn stationary_values(
    ms: &[f64; crate::closed_loop::N_OUT_CL],
    mw: &[f64; crate::closed_loop::N_OUT_CL],
) -> (Rms, [f64; 3], [f64; N_U]) {
    let rms = Rms::from_mean_squares(ms);
    let weighted: [f64; 3] = std::array::from_fn(|i| mw[WEIGHTED[i].0].max(0.0).sqrt());
    (rms, weighted, rms.u.map(|f| 3.0 * f))
}

/// What one response pass measures of a closed loop: the fitness's inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measures {
    pub rms: Rms,
    pub comfort: [f64; N_COMFORT],
    pub force_peak: [f64; N_U],
    /// NaN unless measured (see [`Outcome::force_rate_rms`]).
    pub force_rate_rms: [f64; N_U],
    pub power_pos: [f64; N_U],
    /// The multiloop disk margin, NaN unless measured (see [`Outcome::margin`]).
    pub margin: f64,
}

impl Measures {
    /// The measures an outcome carries (the inverse of [`Evaluator::score`]).
    pub fn of(o: &Outcome) -> Self {
        Measures {
            rms: Rms {
                y: o.rms,
                u: o.force_rms,
            },
            comfort: o.comfort,
            force_peak: o.force_peak,
            force_rate_rms: o.force_rate_rms,
            power_pos: o.power_pos,
            margin: o.margin,
        }
    }
}

/// The conditions of a scenario: on the random road the config's; on the bump, which has its own
/// speed, one per payload at the bump's speed (weights summed), so that no two are the same run.
fn conditions_for(cfg: &Config, scenario: ScenarioKind) -> Vec<Condition> {
    let all = cfg.conditions();
    if scenario == ScenarioKind::Random {
        return all;
    }
    let mut out: Vec<Condition> = Vec::new();
    for c in all {
        match out.iter_mut().find(|o| o.payload == c.payload) {
            Some(o) => o.weight += c.weight,
            None => out.push(Condition {
                v_kmh: cfg.scenario.bump.v_kmh,
                ..c
            }),
        }
    }
    out
}

/// What an LQG loop's wheelbase preview from the filter's road estimate needs (docs/model.md
/// §11g): the estimate is an input of the feedforward, not a loop through the delay, only
/// where the filter runs on the plant it was designed for (then its error does not see the
/// command). Another payload, a perturbed plant of `[uncertainty]` or the UMF harmonics of
/// the high-fidelity time domain (a force the filter does not model, which depends on the
/// state) would close a loop through the delay line; they are refused with the way out.
fn estimated_preview_supported(cfg: &Config) -> Result<(), ConfigError> {
    let way_out = "use preview = \"ahead\" (a measured road; the filter is not needed for it), controller = \"lqr\", or preview = \"none\"";
    let design = cfg.fitness.design_payload;
    if let Some(c) = cfg.conditions().iter().find(|c| c.payload != design) {
        return Err(ConfigError(format!(
            "config field `control.preview`: preview = \"wheelbase\" with controller = \"lqg\" drives the feedforward from the filter's road estimate, which needs every condition on the filter's design plant (payload {design} kg); a condition has {} kg. {way_out}",
            c.payload
        )));
    }
    if !cfg.uncertainty.is_empty() {
        return Err(ConfigError(format!(
            "config field `uncertainty`: preview = \"wheelbase\" with controller = \"lqg\" drives the feedforward from the filter's road estimate, which on a perturbed plant closes a loop through the delay line that is not evaluated; remove `[uncertainty]`, or {way_out}"
        )));
    }
    if cfg.evaluator.umf_harmonics {
        return Err(ConfigError(format!(
            "config field `evaluator.umf_harmonics`: preview = \"wheelbase\" with controller = \"lqg\" drives the feedforward from the filter's road estimate, and the UMF harmonics (a force the filter does not model) would make the estimate depend on the feedforward; set umf_harmonics = false, or {way_out}"
        )));
    }
    Ok(())
}

/// One operating condition inside an evaluator: its plant, its road, its passive references.
#[derive(Debug, Clone)]
pub struct ConditionEval {
    pub condition: Condition,
    /// The plant with this condition's payload (K comes from the design plant).
    pub plant: Plant,
    pub response: Response,
    /// Passive RMS at this condition: the reference of every ratio.
    pub passive: Rms,
    /// Passive ISO 2631-1 values: the reference of the comfort ratios.
    pub passive_comfort: [f64; N_COMFORT],
    /// The modal form of this plant's (A, B_u), made at the first margin a full-state design
    /// needs (it does not depend on the candidate).
    modal: Arc<OnceLock<Option<Modal>>>,
    /// What the controller previews of this condition's road (`[control] preview`).
    pub preview_road: Option<PreviewRoad>,
}

/// Fitness evaluator for one (config, evaluator kind, scenario).
#[derive(Debug, Clone)]
pub struct Evaluator {
    /// The design plant (payload `fitness.design_payload`): K is the LQR of this plant.
    pub plant: Plant,
    pub design: LqrDesign,
    /// The operating conditions, the first one the nominal (SPEC §9).
    /// Shared: an evaluator with a tuned filter (`with_tuned`) is a cheap copy of this one.
    pub conditions: Arc<Vec<ConditionEval>>,
    pub fitness: Fitness,
    /// The actuator limits of the fitness.
    pub actuator: Actuator,
    /// What K acts on: the full state, or the estimate of `filter`.
    pub law: ControlLaw,
    /// The Kalman filter (designed once per run: it does not depend on the candidate), when
    /// `law` is LQG or an LQG design was asked for (see [`Self::with_law`]).
    pub filter: Option<Arc<Filter>>,
    /// What the filter is designed from: the sensors and the first condition's road.
    sensing: Sensing,
    /// The filter's knobs that the search tunes (`[sensing] tune`, LQG only): extra design
    /// variable j of [`Self::evaluate_point`] is `tune[j]`.
    pub tune: Vec<Knob>,
    filter_road: RoadSpectrum,
    /// The uncertain plants of `[uncertainty]` and what they do to the fitness.
    pub uncertain: Arc<Vec<UncertainPlant>>,
    pub uncertainty_use: UncertaintyUse,
    /// The preview feedforward of one design in each condition (see
    /// [`Self::with_design_preview`]); empty: the loops have none.
    feedforward: Arc<Vec<Arc<Feedforward>>>,
    /// Whether an LQG loop's wheelbase preview is driven by the filter's front road estimate
    /// (what the car can run: it has no measurement of the road); `false` is the ideal
    /// preview of the same design, the reference of the price of estimation. A full-state
    /// loop and a look-ahead preview (`ahead`: a camera measures the road) use the true road.
    pub estimated_preview: bool,
}

/// A design over the uncertain plants (docs/model.md §11f).
#[derive(Debug, Clone, PartialEq)]
pub struct UncertaintySummary {
    pub samples: usize,
    pub unstable: usize,
    /// The largest real part of any sample's closed-loop poles.
    pub max_re: f64,
    /// The smallest multiloop disk margin (0 for an unstable sample).
    pub min_alpha: f64,
    /// Per index, the largest RMS over the stable samples divided by the RMS on the same
    /// payload's unperturbed plant.
    pub worst_ratio: [f64; N_OUT],
    /// The sample with the smallest margin: its payload and each parameter's factor 1 + r ξ.
    pub worst: Option<(f64, Vec<(String, f64)>)>,
}

impl Evaluator {
    /// The GA's evaluator: kind and scenario from `[evaluator]`.
    pub fn from_config(cfg: &Config) -> Result<Self, EvalError> {
        Self::new(cfg, cfg.evaluator.kind, cfg.evaluator.scenario)
    }

    /// Builds the design plant and, once per run, every condition's plant, road and passive
    /// references: nothing of that depends on the candidate. Conditions with the same payload
    /// share one plant.
    pub fn new(
        cfg: &Config,
        kind: EvaluatorKind,
        scenario: ScenarioKind,
    ) -> Result<Self, EvalError> {
        let design_payload = cfg.fitness.design_payload;
        let plant = Plant::from_config(&cfg.with_payload(design_payload))?;
        let design = LqrDesign::new(&plant);
        let mut plants: Vec<(f64, Plant)> = vec![(design_payload, plant.clone())];
        let mut conditions = Vec::new();
        for c in conditions_for(cfg, scenario) {
            let cfg_c = cfg.for_condition(&c);
            let p = match plants.iter().find(|(m, _)| *m == c.payload) {
                Some((_, p)) => p.clone(),
                None => {
                    let p = Plant::from_config(&cfg_c)?;
                    plants.push((c.payload, p.clone()));
                    p
                }
            };
            let response = Response::new(&cfg_c, kind, scenario)?;
            let passive = response.measure(&p, &ClosedLoop::new(&p, &p.passive_gain()), false)?;
            let v = match scenario {
                ScenarioKind::Random => c.v_kmh / 3.6,
                ScenarioKind::Bump => cfg_c.scenario.bump.v_kmh / 3.6,
            };
            let ctl = &cfg.control;
            let preview_road = PreviewRoad::new(
                ctl.preview,
                ctl.preview_ahead_s,
                v,
                cfg.vehicle.l_f + cfg.vehicle.l_r,
                cfg.road.n_00,
            )
            .map_err(ConfigError)?;
            conditions.push(ConditionEval {
                condition: c,
                plant: p,
                response,
                passive: passive.rms,
                passive_comfort: passive.comfort,
                modal: Arc::new(OnceLock::new()),
                preview_road,
            });
        }
        // The filter's road model: the first condition of the config (the random road's, also
        // when the bump is evaluated), on the design plant.
        let c0 = cfg.conditions()[0];
        let filter_road = RoadSpectrum::from_config(&cfg.for_condition(&c0), c0.v_kmh / 3.6);
        let ev = Evaluator {
            plant,
            design,
            conditions: Arc::new(conditions),
            fitness: cfg.fitness.clone(),
            actuator: cfg.actuator.clone(),
            law: ControlLaw::Lqr,
            filter: None,
            sensing: Sensing::from_config(&cfg.sensing),
            tune: match cfg.control.controller {
                ControlLaw::Lqg => cfg.sensing.tune.clone(),
                ControlLaw::Lqr => Vec::new(),
            },
            filter_road,
            uncertain: Arc::new(crate::uncertainty::plants(cfg)?),
            uncertainty_use: cfg.uncertainty.usage,
            feedforward: Arc::new(Vec::new()),
            estimated_preview: cfg.control.preview == PreviewMode::Wheelbase,
        };
        if cfg.control.preview == PreviewMode::Wheelbase
            && cfg.control.controller == ControlLaw::Lqg
        {
            estimated_preview_supported(cfg)?;
        }
        ev.with_law(cfg.control.controller)
    }

    /// The same evaluation with the gain acting through `law` (designing the filter if it is
    /// LQG and the filter is not there yet).
    pub fn with_law(&self, law: ControlLaw) -> Result<Evaluator, EvalError> {
        let mut ev = self.clone();
        ev.law = law;
        if law == ControlLaw::Lqg && ev.filter.is_none() {
            let f = Filter::design(&ev.plant, &ev.filter_road, &ev.sensing)
                .map_err(|e| EvalError::Filter(e.to_string()))?;
            ev.filter = Some(Arc::new(f));
        }
        Ok(ev)
    }

    /// The closed loop of `plant` under gain `k`, by the evaluator's law.
    pub fn closed_loop(&self, plant: &Plant, k: &Mat<f64>) -> ClosedLoop {
        match (&self.law, &self.filter) {
            (ControlLaw::Lqg, Some(f)) => f.closed_loop(plant, k),
            _ => ClosedLoop::new(plant, k),
        }
    }

    /// The closed loop of condition `i` under gain `k`, with this evaluator's preview
    /// feedforward of that condition if it has one.
    pub fn closed_loop_at(&self, i: usize, k: &Mat<f64>) -> ClosedLoop {
        let plant = &self.conditions[i].plant;
        let cl = self.closed_loop(plant, k);
        let ff = self.feedforward.get(i).cloned();
        let estimate = match (&self.law, &self.filter, &ff) {
            (ControlLaw::Lqg, Some(f), Some(_)) if self.estimated_preview => {
                Some(Arc::new(f.front_road_rows(plant)))
            }
            _ => None,
        };
        cl.with_preview(ff).with_preview_estimate(estimate)
    }

    /// The same evaluation with an LQG loop's preview driven by the true road: the ideal
    /// preview of the same design, against which the estimated one's cost is measured.
    pub fn with_ideal_preview(&self) -> Evaluator {
        Evaluator {
            estimated_preview: false,
            ..self.clone()
        }
    }

    /// Whether the loops' preview is driven by the filter's road estimate.
    pub fn estimates_preview(&self) -> bool {
        self.estimated_preview && self.law == ControlLaw::Lqg && self.has_feedforward()
    }

    /// Whether the configuration previews the road.
    pub fn previews(&self) -> bool {
        self.conditions.iter().any(|c| c.preview_road.is_some())
    }

    /// This evaluator with the preview feedforward of the LQR design (`w`, `sol`) in every
    /// condition (the road model and τ follow each condition's speed); without `[control]
    /// preview`, a copy. Every measure of a gain (`score_gain`, `measure_gain`, …) then includes
    /// the feedforward.
    pub fn with_design_preview(
        &self,
        w: &Weights,
        sol: &CareSolution,
    ) -> Result<Evaluator, LinalgError> {
        if !self.previews() {
            return Ok(self.clone());
        }
        let base = PreviewBase::new(&self.plant, w, sol)?;
        let ff = self
            .conditions
            .iter()
            .map(|c| match &c.preview_road {
                Some(r) => base.feedforward(r).map(Arc::new),
                None => Err(LinalgError::NotFinite),
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Evaluator {
            feedforward: Arc::new(ff),
            ..self.clone()
        })
    }

    /// Whether the loops carry a design's preview feedforward.
    pub fn has_feedforward(&self) -> bool {
        !self.feedforward.is_empty()
    }

    /// The first condition (the only one without `[[conditions]]`).
    pub fn nominal(&self) -> &ConditionEval {
        &self.conditions[0]
    }

    /// The evaluator of condition `i` alone, with the same design plant: what a per-condition
    /// table compares.
    pub fn for_condition(&self, i: usize) -> Evaluator {
        Evaluator {
            conditions: Arc::new(vec![self.conditions[i].clone()]),
            feedforward: Arc::new(self.feedforward.get(i).cloned().into_iter().collect()),
            ..self.clone()
        }
    }

    /// Whether the evaluation is the paper's single one: one condition on the design plant.
    fn single(&self) -> bool {
        self.conditions.len() == 1
            && self.conditions[0].condition.payload == self.fitness.design_payload
            && !self.uncertainty_in_fitness()
    }

    /// Whether the uncertain plants enter the fitness (then every evaluation covers them).
    pub fn uncertainty_in_fitness(&self) -> bool {
        !self.uncertain.is_empty() && self.uncertainty_use != UncertaintyUse::Check
    }

    /// The violation that the uncertain plants add (SPEC §16): 1 per unstable sample, and with
    /// `use = "margin"` the margin term of every stable one.
    fn uncertainty_violation(&self, k: &Mat<f64>) -> Result<f64, LinalgError> {
        let a_min = self.fitness.min_disk_margin;
        let mut v = 0.0;
        for s in self.uncertain.iter() {
            let poles = self.closed_loop(&s.plant, k).poles()?;
            let max_re = poles.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
            if !(max_re < 0.0) {
                v += 1.0;
            } else if self.uncertainty_use == UncertaintyUse::Margin && a_min > 0.0 {
                let a = self
                    .plant_margins(&s.plant, k, Scope::Requirement(a_min), None, Some(&poles))
                    .map_err(|_| LinalgError::NotFinite)?
                    .alpha();
                v += ((a_min - a) / a_min).max(0.0);
            }
        }
        Ok(v)
    }

    /// Gain `k` over the uncertain plants: stability, margin and the worst ratio of each index
    /// to the unperturbed plant of the same payload (at its first condition). `None` without
    /// `[uncertainty]`.
    pub fn uncertainty_summary(
        &self,
        k: &Mat<f64>,
        names: &[(String, f64)],
    ) -> Result<Option<UncertaintySummary>, EvalError> {
        if self.uncertain.is_empty() {
            return Ok(None);
        }
        let mut out = UncertaintySummary {
            samples: self.uncertain.len(),
            unstable: 0,
            max_re: f64::NEG_INFINITY,
            min_alpha: f64::INFINITY,
            worst_ratio: [0.0; N_OUT],
            worst: None,
        };
        let mut nominal: Vec<(f64, Option<Rms>)> = Vec::new();
        for s in self.uncertain.iter() {
            let Some(c) = self
                .conditions
                .iter()
                .find(|c| c.condition.payload == s.payload)
                .or(self.conditions.first())
            else {
                continue;
            };
            let cl = self.closed_loop(&s.plant, k);
            let poles = cl.poles()?;
            let max_re = poles.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
            out.max_re = out.max_re.max(max_re);
            let alpha = if max_re < 0.0 {
                self.plant_margins(&s.plant, k, Scope::Requirement(0.0), None, Some(&poles))
                    .map_err(|e| EvalError::Margin(e.to_string()))?
                    .alpha()
            } else {
                out.unstable += 1;
                0.0
            };
            if alpha < out.min_alpha {
                out.min_alpha = alpha;
                out.worst = Some((
                    s.payload,
                    names
                        .iter()
                        .zip(&s.xi)
                        .map(|((n, r), x)| (n.clone(), 1.0 + r * x))
                        .collect(),
                ));
            }
            if max_re < 0.0 {
                let base = match nominal.iter().find(|(p, _)| *p == s.payload) {
                    Some((_, r)) => *r,
                    None => {
                        let r = c.response.rms(&self.closed_loop(&c.plant, k)).ok();
                        nominal.push((s.payload, r));
                        r
                    }
                };
                if let (Some(b), Ok(r)) = (base, c.response.rms(&cl)) {
                    for j in 0..N_OUT {
                        out.worst_ratio[j] = out.worst_ratio[j].max(r.y[j] / b.y[j]);
                    }
                }
            }
        }
        Ok(Some(out))
    }

    /// The checked LQR solution of a weight set.
    pub fn lqr(&self, w: &Weights) -> Result<CareSolution, CareError> {
        self.design.solve(w)
    }

    /// RMS of the closed loop under gain K (at the nominal condition).
    pub fn rms_for_gain(&self, k: &Mat<f64>) -> Result<Rms, LinalgError> {
        self.nominal().response.rms(&self.closed_loop_at(0, k))
    }

    /// ISO 2631-1 comfort of the closed loop under gain `k`: stationary, the weighted
    /// integral of the PSD; in the time domain, the sampled outputs filtered by the weightings
    /// (from rest, so a short run slightly underestimates the low frequencies).
    pub fn comfort_for_gain(&self, k: &Mat<f64>) -> Result<Comfort, LinalgError> {
        let m = self.measure_gain(k, false)?;
        Ok(Comfort { values: m.comfort })
    }

    /// What the response measures of the closed loop under `k` (at the nominal condition).
    pub fn measure_gain(&self, k: &Mat<f64>, sheet: bool) -> Result<Measures, LinalgError> {
        let c = self.nominal();
        c.response
            .measure(&c.plant, &self.closed_loop_at(0, k), sheet)
    }

    /// The actuator sheet (force, peak, rate, power per corner) of the closed loop under `k`
    /// (at the nominal condition).
    pub fn actuators_for_gain(
        &self,
        k: &Mat<f64>,
    ) -> Result<crate::actuator::ActuatorSheet, LinalgError> {
        let c = self.nominal();
        let cl = self.closed_loop_at(0, k);
        match &c.response {
            Response::Stationary(s) => crate::actuator::stationary(s, &c.plant, &cl),
            Response::Time(t) => crate::actuator::time_domain(t, &c.plant, &cl),
        }
    }

    /// The margins of gain `k` in every condition, by the evaluator's law (conditions with the
    /// same payload share a plant, and so their margins).
    pub fn margins_for_gain(
        &self,
        k: &Mat<f64>,
        scope: Scope,
    ) -> Result<Vec<DesignMargins>, MarginError> {
        let mut done: Vec<(f64, DesignMargins)> = Vec::new();
        let mut out = Vec::with_capacity(self.conditions.len());
        for c in self.conditions.iter() {
            let p = c.condition.payload;
            let d = match done.iter().find(|(q, _)| *q == p) {
                Some((_, d)) => d.clone(),
                None => {
                    let d = self.margin_in(c, k, scope, None)?;
                    done.push((p, d.clone()));
                    d
                }
            };
            out.push(d);
        }
        Ok(out)
    }

    /// The margins of gain `k` on the design plant (what an export of the design states).
    pub fn design_margins(&self, k: &Mat<f64>) -> Result<DesignMargins, MarginError> {
        match (&self.law, &self.filter) {
            (ControlLaw::Lqg, Some(f)) => {
                output_feedback_margins(&self.plant, f, k, 0.0, Scope::All, None, None)
            }
            _ => state_feedback_margins(&self.plant, k, None, Scope::All, None),
        }
    }

    /// The margins of gain `k` over frequency at the plant input of the design plant, by the
    /// evaluator's law (`Ok(None)`: the loop is unstable).
    pub fn design_profile(
        &self,
        k: &Mat<f64>,
    ) -> Result<Option<Vec<crate::margins::ProfilePoint>>, MarginError> {
        let filter = match (&self.law, &self.filter) {
            (ControlLaw::Lqg, Some(f)) => Some(&**f),
            _ => None,
        };
        crate::margins::design::input_profile(&self.plant, filter, k)
    }

    /// The margins of gain `k` on condition `c`'s plant. `closed`: the eigenvalues of this
    /// plant's closed loop under the evaluator's law when the caller has them (the stationary
    /// response's Schur form), used for the margin's grid instead of an eigenvalue problem of
    /// its own.
    fn margin_in(
        &self,
        c: &ConditionEval,
        k: &Mat<f64>,
        scope: Scope,
        closed: Option<&[(f64, f64)]>,
    ) -> Result<DesignMargins, MarginError> {
        let modal = c
            .modal
            .get_or_init(|| Modal::new(&c.plant.a, &c.plant.b_u))
            .as_ref();
        self.plant_margins(&c.plant, k, scope, modal, closed)
    }

    /// The margins of gain `k` on `plant` by the evaluator's law (`modal`: the plant's cached
    /// modal form of (A, B_u); `closed` as for [`Self::margin_in`]).
    fn plant_margins(
        &self,
        plant: &Plant,
        k: &Mat<f64>,
        scope: Scope,
        modal: Option<&Modal>,
        closed: Option<&[(f64, f64)]>,
    ) -> Result<DesignMargins, MarginError> {
        match (&self.law, &self.filter) {
            (ControlLaw::Lqg, Some(f)) => {
                output_feedback_margins(plant, f, k, 0.0, scope, modal, closed)
            }
            _ => state_feedback_margins(plant, k, modal, scope, closed),
        }
    }

    /// The same evaluation with the filter designed for tuned knob values: `extra[j]` is the
    /// value of `tune[j]` (SPEC §15). Without tuned knobs, a copy of this evaluator.
    pub fn with_tuned(&self, extra: &[f64]) -> Result<Evaluator, EvalError> {
        if self.tune.is_empty() {
            return Ok(self.clone());
        }
        let mut sensing = self.sensing.clone();
        for (j, k) in self.tune.iter().enumerate() {
            let v = extra.get(j).copied().unwrap_or(f64::NAN);
            let ok = v.is_finite() && v > 0.0 && (*k != Knob::InputNoise || v <= 1e5);
            if !ok {
                return Err(EvalError::Filter(format!(
                    "the tuned {} = {v} is not a usable value (finite, > 0)",
                    k.name()
                )));
            }
            match k {
                Knob::ProcessNoise => sensing.process_noise = v,
                Knob::InputNoise => sensing.input_noise = v,
            }
        }
        let f = Filter::design(&self.plant, &self.filter_road, &sensing)
            .map_err(|e| EvalError::Filter(e.to_string()))?;
        Ok(Evaluator {
            filter: Some(Arc::new(f)),
            sensing,
            ..self.clone()
        })
    }

    /// Every knob and the value this evaluator's filter is designed with.
    pub fn knob_values(&self) -> [(Knob, f64); 2] {
        Knob::ALL.map(|k| {
            let v = match k {
                Knob::ProcessNoise => self.sensing.process_noise,
                Knob::InputNoise => self.sensing.input_noise,
            };
            (k, v)
        })
    }

    /// The tuned knobs and the values this evaluator's filter was designed with.
    pub fn tuned_values(&self) -> Vec<(Knob, f64)> {
        self.knob_values()
            .into_iter()
            .filter(|(k, _)| self.tune.contains(k))
            .collect()
    }

    /// The fitness of one point of the search: weights `w` and, when the filter's knobs are
    /// tuned, their values `extra` (a filter that cannot be designed for them is a failed
    /// Riccati solve). Never panics; failures are a status.
    pub fn evaluate_point(&self, w: &Weights, extra: &[f64]) -> Outcome {
        if self.tune.is_empty() {
            return self.evaluate(w);
        }
        match self.with_tuned(extra) {
            Ok(ev) => ev.evaluate(w),
            Err(_) => Outcome::failed(Status::CareFailed),
        }
    }

    /// The fitness of one weight set. Never panics; failures are a status.
    pub fn evaluate(&self, w: &Weights) -> Outcome {
        if !w.iter().all(|x| x.is_finite() && *x > 0.0) {
            return Outcome::failed(Status::CareFailed);
        }
        // The stationary response computes the closed loop's Schur form and refuses an unstable
        // one, so the Riccati solver's own eigenvalue check on the design plant would be the
        // same work twice when some stationary condition is that plant.
        let design_checked = self.conditions.iter().any(|c| {
            c.condition.payload == self.fitness.design_payload
                && matches!(c.response, Response::Stationary(_))
        });
        let opt = CareOptions {
            check_poles: !design_checked,
            ..CareOptions::default()
        };
        let sol = match self.design.solve_with(w, opt) {
            Ok(s) => s,
            Err(_) => return Outcome::failed(Status::CareFailed),
        };
        match self.with_design_preview(w, &sol) {
            Ok(ev) => ev.score_gain(&sol.k).0,
            Err(_) => Outcome::failed(Status::ResponseFailed),
        }
    }

    /// The outcome of weights `w` (aggregated) and each condition's, as the search scores
    /// them: their LQR gain with its preview feedforward when the config previews the road.
    pub fn score_weights(&self, w: &Weights) -> (Outcome, Vec<Outcome>) {
        let Ok(sol) = self.design.solve(w) else {
            return (Outcome::failed(Status::CareFailed), Vec::new());
        };
        match self.with_design_preview(w, &sol) {
            Ok(ev) => ev.score_gain(&sol.k),
            Err(_) => (Outcome::failed(Status::ResponseFailed), Vec::new()),
        }
    }

    /// The outcome of gain `k` (aggregated over the conditions) and, with several conditions,
    /// each condition's own outcome. A loop unstable in any condition is a failed evaluation,
    /// as a non-stabilising K is the Riccati solve's failure.
    pub fn score_gain(&self, k: &Mat<f64>) -> (Outcome, Vec<Outcome>) {
        let sheet = self.actuator.needs_sheet();
        let mut shared = if self.single() {
            Vec::new()
        } else {
            self.shared_measures(k, sheet)
        };
        shared.resize_with(self.conditions.len(), || None);
        let mut each = Vec::with_capacity(self.conditions.len());
        let mut alphas: Vec<(f64, f64)> = Vec::new();
        for (i, (c, pre)) in self.conditions.iter().zip(shared).enumerate() {
            let (m, poles) = match pre {
                Some(m) => (m, None),
                None => {
                    match c
                        .response
                        .measure_and_poles(&c.plant, &self.closed_loop_at(i, k), sheet)
                    {
                        Ok((m, poles)) => (Ok(m), poles),
                        Err(e) => (Err(e), None),
                    }
                }
            };
            let m = match (m, self.fitness.min_disk_margin > 0.0) {
                (Ok(mut m), true) => {
                    // The margin depends on the plant only: one per payload.
                    let p = c.condition.payload;
                    let scope = Scope::Requirement(self.fitness.min_disk_margin);
                    let a = match alphas.iter().find(|(q, _)| *q == p) {
                        Some((_, a)) => Ok(*a),
                        None => self
                            .margin_in(c, k, scope, poles.as_deref())
                            .map(|d| d.alpha()),
                    };
                    match a {
                        Ok(a) => {
                            alphas.push((p, a));
                            m.margin = a;
                            Ok(m)
                        }
                        Err(_) => Err(LinalgError::NotFinite),
                    }
                }
                (m, _) => m,
            };
            match m {
                Ok(m) => each.push(self.score_in(c, &m)),
                Err(LinalgError::Unstable(_)) => {
                    return (Outcome::failed(Status::CareFailed), Vec::new())
                }
                Err(_) => return (Outcome::failed(Status::ResponseFailed), Vec::new()),
            }
        }
        if self.single() {
            return (each[0], each);
        }
        let mut agg = self.aggregate(&each);
        if self.uncertainty_in_fitness() {
            match self.uncertainty_violation(k) {
                Ok(v) => {
                    agg.violation += v;
                    let (feasible, fitness) = self.penalised(agg.h, agg.violation);
                    agg.feasible = feasible;
                    agg.fitness = fitness;
                }
                Err(_) => return (Outcome::failed(Status::ResponseFailed), Vec::new()),
            }
        }
        (agg, each)
    }

    /// The stationary measures of the conditions that share a plant with another, from one
    /// Schur form and one set of wheel responses per plant (`stationary::moments_on_roads`);
    /// `None` for the others.
    fn shared_measures(
        &self,
        k: &Mat<f64>,
        sheet: bool,
    ) -> Vec<Option<Result<Measures, LinalgError>>> {
        let mut out: Vec<Option<Result<Measures, LinalgError>>> =
            (0..self.conditions.len()).map(|_| None).collect();
        if self.has_feedforward() {
            // Each condition's feedforward follows its own road: nothing to share.
            return out;
        }
        let mut groups: Vec<(f64, Vec<usize>)> = Vec::new();
        for (i, c) in self.conditions.iter().enumerate() {
            if !matches!(c.response, Response::Stationary(_)) {
                continue;
            }
            match groups.iter_mut().find(|(p, _)| *p == c.condition.payload) {
                Some((_, v)) => v.push(i),
                None => groups.push((c.condition.payload, vec![i])),
            }
        }
        for (_, idx) in groups.into_iter().filter(|(_, v)| v.len() > 1) {
            let c0 = &self.conditions[idx[0]];
            let cl = self.closed_loop(&c0.plant, k);
            let roads: Vec<&crate::stationary::Stationary> = idx
                .iter()
                .map(|&i| match &self.conditions[i].response {
                    Response::Stationary(s) => s,
                    Response::Time(_) => unreachable!("grouped stationary conditions only"),
                })
                .collect();
            match crate::stationary::moments_on_roads(&roads, &cl) {
                Ok(v) => {
                    for (&i, (ms, mw)) in idx.iter().zip(v) {
                        let c = &self.conditions[i];
                        out[i] = Some(c.response.complete(
                            &c.plant,
                            &cl,
                            sheet,
                            stationary_values(&ms, &mw),
                        ));
                    }
                }
                Err(e) => {
                    for &i in &idx {
                        out[i] = Some(Err(e.clone()));
                    }
                }
            }
        }
        out
    }

    /// The outcome over the conditions (SPEC §9.2): H the weighted mean (or the max) of the
    /// conditions' H_c, each ratio the same aggregate of its per-condition ratios, the violation
    /// the sum of theirs (every cap and limit holds in every condition). The RMS values, peaks,
    /// rates and powers are those of the nominal condition.
    pub fn aggregate(&self, each: &[Outcome]) -> Outcome {
        let weights = || self.conditions.iter().map(|c| c.condition.weight);
        let total: f64 = weights().sum();
        let agg = |v: &dyn Fn(&Outcome) -> f64| -> f64 {
            match self.fitness.aggregate {
                Aggregate::Mean => {
                    each.iter()
                        .zip(weights())
                        .map(|(o, w)| w * v(o))
                        .sum::<f64>()
                        / total
                }
                Aggregate::Max => each.iter().map(v).fold(f64::NEG_INFINITY, f64::max),
            }
        };
        let first = each[0];
        let violation: f64 = each.iter().map(|o| o.violation).sum();
        let h = agg(&|o| o.h);
        let (feasible, fitness) = self.penalised(h, violation);
        let margin = each.iter().map(|o| o.margin).fold(f64::INFINITY, f64::min);
        Outcome {
            ratios: std::array::from_fn(|j| agg(&|o| o.ratios[j])),
            margin: if margin.is_finite() {
                margin
            } else {
                first.margin
            },
            comfort_ratios: std::array::from_fn(|j| agg(&|o| o.comfort_ratios[j])),
            h,
            violation,
            feasible,
            fitness,
            ..first
        }
    }

    /// Whether `o` could have come from this evaluator: a success's ratios, H, violation,
    /// feasibility and fitness must be exactly (bit for bit) what [`Evaluator::score`] makes of
    /// its own RMS values, which must be finite and non-negative; a failure must carry the
    /// failure's fixed values. It needs no evaluation, so every result from outside the process
    /// is checked; whether the RMS values themselves are right takes a re-evaluation.
    pub fn consistent(&self, o: &Outcome) -> Result<(), String> {
        if o.status != Status::Ok {
            let f = Outcome::failed(o.status);
            return if o.fitness.to_bits() == f.fitness.to_bits() && !o.feasible {
                Ok(())
            } else {
                Err(format!(
                    "a failed outcome ({:?}) with fitness {} (expected {})",
                    o.status, o.fitness, f.fitness
                ))
            };
        }
        if let Some(v) = o
            .rms
            .iter()
            .chain(&o.force_rms)
            .chain(&o.comfort)
            .chain(&o.force_peak)
            .find(|v| !(v.is_finite() && **v >= 0.0))
        {
            return Err(format!("an RMS value {v} (RMS values are finite and >= 0)"));
        }
        if self.fitness.min_disk_margin > 0.0 {
            if !(o.margin.is_finite() && (0.0..=4.0).contains(&o.margin)) {
                return Err(format!("a disk margin {} (finite, in [0, 4])", o.margin));
            }
        } else if !o.margin.is_nan() {
            return Err("a disk margin that this evaluation does not compute".into());
        }
        let sheet = o.force_rate_rms.iter().chain(&o.power_pos);
        // An LQG loop with an ideal actuator has no finite force rate (white noise in it).
        let white_rate =
            (self.law == ControlLaw::Lqg || self.previews()) && self.plant.bandwidth_hz == 0.0;
        if self.actuator.needs_sheet() {
            let rate_ok = |v: &f64| {
                if white_rate {
                    v.is_nan()
                } else {
                    v.is_finite() && *v >= 0.0
                }
            };
            if let Some(v) = o.force_rate_rms.iter().find(|v| !rate_ok(v)) {
                return Err(format!(
                    "a force-rate RMS {v} (finite and >= 0; not available, NaN, for an LQG or preview loop with an ideal actuator)"
                ));
            }
            if let Some(v) = o.power_pos.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
                return Err(format!(
                    "a power {v} (the actuator limits need finite values >= 0)"
                ));
            }
        } else if !sheet.clone().all(|v| v.is_nan()) {
            return Err("a force rate or power that this evaluation does not compute".into());
        }
        if !self.single() {
            // Several conditions: the per-condition values stay with the worker, so only what
            // follows from the aggregate is checked here; the coordinator's re-evaluations
            // (every would-be best among them) check the rest.
            if !(o.h.is_finite() && o.violation.is_finite() && o.violation >= 0.0) {
                return Err(format!("H {} or violation {} not finite", o.h, o.violation));
            }
            let (feasible, fitness) = self.penalised(o.h, o.violation);
            if feasible != o.feasible || fitness.to_bits() != o.fitness.to_bits() {
                return Err(format!(
                    "feasibility or fitness do not follow from its H and violation (fitness {} \
                     where they give {fitness})",
                    o.fitness
                ));
            }
            return Ok(());
        }
        let want = self.score(&Measures::of(o));
        if o.bits() != want.bits() {
            return Err(format!(
                "ratios, H, violation or fitness do not follow from its RMS values \
                 (fitness {} where its RMS values give {})",
                o.fitness, want.fitness
            ));
        }
        Ok(())
    }

    /// The single-condition score of what a response measured at the nominal condition.
    pub fn score(&self, m: &Measures) -> Outcome {
        self.score_in(self.nominal(), m)
    }

    /// Feasibility and the penalised fitness of an aggregate H and violation.
    fn penalised(&self, h: f64, violation: f64) -> (bool, f64) {
        let f = &self.fitness;
        let feasible = violation == 0.0;
        // Any feasible H is at most Σ w_j c_j; infeasible candidates rank above that.
        let mut h_cap: f64 = (0..N_OUT).map(|j| f.w[j] * f.c[j]).sum();
        for j in 0..N_COMFORT {
            if f.w_comfort[j] != 0.0 {
                h_cap += f.w_comfort[j] * f.c_comfort[j];
            }
        }
        let fitness = if feasible {
            h
        } else {
            match f.penalty {
                Penalty::Paper => h_cap + h + 100.0 * violation,
                Penalty::Deb => h_cap + 1.0 + violation,
            }
        };
        (feasible, fitness.min(FAILED_FITNESS * 0.5))
    }

    /// Ratios, H, constraints and the penalised fitness of what a response measured at
    /// condition `c`. Terms that are off (a comfort index of weight 0 or without a cap, a limit
    /// of 0) are not added at all, so the paper's fitness is bit for bit the same with or
    /// without them.
    pub fn score_in(&self, c: &ConditionEval, m: &Measures) -> Outcome {
        let f = &self.fitness;
        let rms = &m.rms;
        let ratios: [f64; N_OUT] = std::array::from_fn(|j| rms.y[j] / c.passive.y[j]);
        let comfort_ratios: [f64; N_COMFORT] =
            std::array::from_fn(|j| m.comfort[j] / c.passive_comfort[j]);
        let mut h: f64 = (0..N_OUT).map(|j| f.w[j] * ratios[j]).sum();
        let mut violation: f64 = (0..N_OUT)
            .map(|j| (ratios[j] / f.c[j] - 1.0).max(0.0))
            .sum();
        for j in 0..N_COMFORT {
            if f.w_comfort[j] != 0.0 {
                h += f.w_comfort[j] * comfort_ratios[j];
            }
            if f.c_comfort[j].is_finite() {
                violation += (comfort_ratios[j] / f.c_comfort[j] - 1.0).max(0.0);
            }
        }
        violation += self.limit_violation(m);
        let a_min = f.min_disk_margin;
        if a_min > 0.0 {
            // A margin that is not there (NaN) violates as a margin of 0 does.
            let a = if m.margin.is_finite() { m.margin } else { 0.0 };
            violation += ((a_min - a) / a_min).max(0.0);
        }
        let (feasible, fitness) = self.penalised(h, violation);
        Outcome {
            status: Status::Ok,
            rms: rms.y,
            ratios,
            force_rms: rms.u,
            comfort: m.comfort,
            comfort_ratios,
            force_peak: m.force_peak,
            force_rate_rms: m.force_rate_rms,
            power_pos: m.power_pos,
            margin: m.margin,
            h,
            violation,
            feasible,
            fitness,
        }
    }

    /// Σ max(0, value/limit − 1) over the `[actuator]` limits that are set (per corner for the
    /// force limits, on the total for the power). A value that is not finite violates its limit.
    fn limit_violation(&self, m: &Measures) -> f64 {
        let a = &self.actuator;
        let over = |v: f64, limit: f64| {
            if v.is_finite() {
                (v / limit - 1.0).max(0.0)
            } else {
                f64::INFINITY
            }
        };
        let mut v = 0.0;
        for (limit, values) in [
            (a.f_rms_max, &m.rms.u),
            (a.f_peak_max, &m.force_peak),
            (a.rate_rms_max, &m.force_rate_rms),
        ] {
            if limit > 0.0 {
                v += values.iter().map(|x| over(*x, limit)).sum::<f64>();
            }
        }
        if a.power_max > 0.0 {
            v += over(m.power_pos.iter().sum(), a.power_max);
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The handshake identity changes with the evaluation's bits, not only with the config: a
    /// worker whose evaluator computes anything differently (here: another plant behind the
    /// same config hash) presents another identity and is refused.
    #[test]
    fn the_identity_fingerprints_the_evaluation() {
        let cfg = Config::default();
        let ev = Evaluator::from_config(&cfg).unwrap();
        let id = evaluation_identity(&cfg, &ev);
        assert_eq!(
            id,
            evaluation_identity(&cfg, &Evaluator::from_config(&cfg).unwrap())
        );
        let mut other = cfg.clone();
        other.vehicle.m_s *= 1.0 + f64::EPSILON;
        let odd = Evaluator::from_config(&other).unwrap();
        assert_ne!(id, evaluation_identity(&cfg, &odd));
    }

    /// Every field of a result from outside must follow from its RMS values bit for bit.
    #[test]
    fn consistency_is_exact() {
        let ev = Evaluator::from_config(&Config::default()).unwrap();
        let o = ev.evaluate(&[1.0; crate::config::N_WEIGHTS]);
        assert!(ev.consistent(&o).is_ok());
        let mut f = o;
        f.fitness = f64::from_bits(f.fitness.to_bits() + 1);
        assert!(ev.consistent(&f).is_err());
        let mut n = o;
        n.rms[3] = f64::NAN;
        assert!(ev.consistent(&n).is_err());
        let failed = Outcome::failed(Status::CareFailed);
        assert!(ev.consistent(&failed).is_ok());
        let mut sunk = failed;
        sunk.fitness = -1.0;
        assert!(ev.consistent(&sunk).is_err());
    }
}
