//! The fitness of a weight set (docs/model.md §9–10), the single entry point the GA and the workers call:
//! weights → Q_c, R_c, N_c → K (checked CARE) → closed loop → RMS → ratios, H, feasibility.
//!
//! Everything that does not depend on the weights (plant, road, passive reference) is built
//! once in `Evaluator::new`, so `evaluate` is cheap to call 20 000 times.

use crate::closed_loop::{ClosedLoop, Rms};
use crate::config::{Config, ConfigError, EvaluatorKind, Fitness, Penalty, ScenarioKind, N_OUT};
use crate::control::{passive_gain, LqrDesign, Weights};
use crate::linalg::LinalgError;
use crate::model::{Plant, N_U};
use crate::riccati::{CareError, CareOptions, CareSolution};
use crate::road::{steps_for, Bump, RandomRoad, RoadSpectrum};
use crate::stationary::Stationary;
use crate::timedomain::{Start, TimeDomain};
use crate::umf::Umf;
use faer::Mat;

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
    /// H = Σ w_j ratio_j (Eq. 34).
    pub h: f64,
    /// Σ_j max(0, ratio_j / c_j − 1) (Eq. 35).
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
            .chain([&self.h, &self.violation, &self.fitness])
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
                let (road, start, v) = match scenario {
                    ScenarioKind::Random => {
                        let s = &cfg.scenario.random;
                        let v = s.v_kmh / 3.6;
                        let steps = steps_for(s.duration, e.dt);
                        let road = RandomRoad::generate(RoadSpectrum::from_config(cfg, v), e.dt, steps, s.seed);
                        (road.samples(steps), Start::Equilibrium, v)
                    }
                    ScenarioKind::Bump => {
                        let b = Bump::from_config(cfg);
                        let steps = steps_for(cfg.scenario.bump.duration, e.dt);
                        (b.samples(e.dt, steps), Start::Rest, b.v)
                    }
                };
                let umf = if e.umf_harmonics { Some((Umf::new(&cfg.motor), v)) } else { None };
                Ok(Response::Time(TimeDomain { road, start, umf }))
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
}

/// Fitness evaluator for one (config, evaluator kind, scenario).
#[derive(Debug, Clone)]
pub struct Evaluator {
    pub plant: Plant,
    pub design: LqrDesign,
    pub response: Response,
    /// Passive RMS: the reference of every ratio.
    pub passive: Rms,
    pub fitness: Fitness,
}

impl Evaluator {
    /// The GA's evaluator: kind and scenario from `[evaluator]`.
    pub fn from_config(cfg: &Config) -> Result<Self, EvalError> {
        Self::new(cfg, cfg.evaluator.kind, cfg.evaluator.scenario)
    }

    pub fn new(
        cfg: &Config,
        kind: EvaluatorKind,
        scenario: ScenarioKind,
    ) -> Result<Self, EvalError> {
        let plant = Plant::from_config(cfg)?;
        let design = LqrDesign::new(&plant);
        let response = Response::new(cfg, kind, scenario)?;
        let passive = response.rms(&ClosedLoop::new(&plant, &passive_gain()))?;
        Ok(Evaluator {
            plant,
            design,
            response,
            passive,
            fitness: cfg.fitness.clone(),
        })
    }

    /// The checked LQR solution of a weight set.
    pub fn lqr(&self, w: &Weights) -> Result<CareSolution, CareError> {
        self.design.solve(w)
    }

    /// RMS of the closed loop under gain K.
    pub fn rms_for_gain(&self, k: &Mat<f64>) -> Result<Rms, LinalgError> {
        self.response.rms(&ClosedLoop::new(&self.plant, k))
    }

    /// ISO 2631-1 comfort of the closed loop under gain `k`: stationary, the weighted
    /// integral of the PSD; in the time domain, the sampled outputs filtered by the weightings
    /// (from rest, so a short run slightly underestimates the low frequencies).
    pub fn comfort_for_gain(&self, k: &Mat<f64>) -> Result<crate::comfort::Comfort, LinalgError> {
        use crate::comfort::{weights_squared, Comfort, WEIGHTED};
        let cl = ClosedLoop::new(&self.plant, k);
        let v: [f64; 3] = match &self.response {
            Response::Stationary(s) => {
                let ms = s.mean_squares(&cl, weights_squared)?;
                std::array::from_fn(|i| ms[WEIGHTED[i].0].max(0.0).sqrt())
            }
            Response::Time(t) => {
                let tr = t.trajectory(&cl)?;
                std::array::from_fn(|i| {
                    let (j, kind) = WEIGHTED[i];
                    kind.filter(tr.dt).rms(tr.y.iter().map(|y| y[j]))
                })
            }
        };
        let c = Comfort::new(v[0], v[1], v[2]);
        if !c.values.iter().all(|x| x.is_finite()) {
            return Err(LinalgError::NotFinite);
        }
        Ok(c)
    }

    /// The actuator sheet (force, peak, rate, power per corner) of the closed loop under `k`.
    pub fn actuators_for_gain(
        &self,
        k: &Mat<f64>,
    ) -> Result<crate::actuator::ActuatorSheet, LinalgError> {
        let cl = ClosedLoop::new(&self.plant, k);
        match &self.response {
            Response::Stationary(s) => crate::actuator::stationary(s, &self.plant, &cl),
            Response::Time(t) => crate::actuator::time_domain(t, &self.plant, &cl),
        }
    }

    /// The fitness of one weight set. Never panics; failures are a status.
    pub fn evaluate(&self, w: &Weights) -> Outcome {
        if !w.iter().all(|x| x.is_finite() && *x > 0.0) {
            return Outcome::failed(Status::CareFailed);
        }
        // The stationary response computes the closed loop's Schur form and refuses an unstable
        // one, so the Riccati solver's own eigenvalue check would be the same work twice.
        let opt = CareOptions {
            check_poles: !matches!(self.response, Response::Stationary(_)),
            ..CareOptions::default()
        };
        let sol = match self.design.solve_with(w, opt) {
            Ok(s) => s,
            Err(_) => return Outcome::failed(Status::CareFailed),
        };
        match self.rms_for_gain(&sol.k) {
            Ok(rms) => self.score(&rms),
            // A non-stabilising K is the Riccati solve's failure, whoever detected it.
            Err(LinalgError::Unstable(_)) => Outcome::failed(Status::CareFailed),
            Err(_) => Outcome::failed(Status::ResponseFailed),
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
            .find(|v| !(v.is_finite() && **v >= 0.0))
        {
            return Err(format!("an RMS value {v} (RMS values are finite and >= 0)"));
        }
        let want = self.score(&Rms {
            y: o.rms,
            u: o.force_rms,
        });
        if o.bits() != want.bits() {
            return Err(format!(
                "ratios, H, violation or fitness do not follow from its RMS values \
                 (fitness {} where its RMS values give {})",
                o.fitness, want.fitness
            ));
        }
        Ok(())
    }

    /// Ratios, H, constraints and the penalised fitness of an RMS result.
    pub fn score(&self, rms: &Rms) -> Outcome {
        let f = &self.fitness;
        let ratios: [f64; N_OUT] = std::array::from_fn(|j| rms.y[j] / self.passive.y[j]);
        let h: f64 = (0..N_OUT).map(|j| f.w[j] * ratios[j]).sum();
        let violation: f64 = (0..N_OUT)
            .map(|j| (ratios[j] / f.c[j] - 1.0).max(0.0))
            .sum();
        let feasible = violation == 0.0;
        // Any feasible H is at most Σ w_j c_j; infeasible candidates rank above that.
        let h_cap: f64 = (0..N_OUT).map(|j| f.w[j] * f.c[j]).sum();
        let fitness = if feasible {
            h
        } else {
            match f.penalty {
                Penalty::Paper => h_cap + h + 100.0 * violation,
                Penalty::Deb => h_cap + 1.0 + violation,
            }
        };
        let fitness = fitness.min(FAILED_FITNESS * 0.5);
        Outcome {
            status: Status::Ok,
            rms: rms.y,
            ratios,
            force_rms: rms.u,
            h,
            violation,
            feasible,
            fitness,
        }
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
