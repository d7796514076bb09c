//! `hmas export DIR --controller`: the design as the controller a car runs, from the
//! measurements of `[sensing]` to the four commanded forces (SPEC §11): continuous, and for an
//! ECU sampling at `--sample-rate` discretised by zero-order hold; with K, L and the filter's
//! design data; with `[control] preview`, the sampled controller's road-preview feedforward
//! (`hmas_model::ecu::EcuPreview`). Pure formatting of what the model computes.

use anyhow::{anyhow, bail, Result};
use hmas_model::ecu::{RoadSource, ROAD_AHEAD_NAMES};
use hmas_model::evaluator::Evaluator;
use hmas_model::lqg::{Controller, Filter};
use hmas_model::model::{state_names_of, CONTROL_NAMES};
use serde_json::{json, Value};

use crate::export::{m_matrix, m_names, Design, Format};
use crate::margins_report::{margins_json, margins_lines};
use crate::report::mat_json;
use hmas_model::margins::design::{
    output_feedback_margins, sampled_check, DesignMargins, SampledCheck,
};
use hmas_model::margins::{Scope, VEHICLE_ALPHA};

/// The controller of a design: the filter of the run's sensing (designed as the run's
/// evaluator does) and the continuous and, with a sample rate, discrete systems, with the
/// checks of the loops they close (docs/model.md §14, §17).
pub struct ControllerExport {
    pub design: Design,
    pub filter: Filter,
    pub continuous: Controller,
    pub discrete: Option<Controller>,
    /// The sampled controller as the ECU steps it (`--format c`, `fmu`), with the saturation of
    /// `[actuator]` when configured.
    pub ecu: Option<hmas_model::ecu::EcuController>,
    /// The first 16 hex digits of the run's model hash: the design's identity in C and FMUs.
    pub config_hash: String,
    /// Whether the run tuned the weights with the filter in the loop.
    pub tuned_with: &'static str,
    /// The filter's design knobs σ_p, σ_u and whether the search tuned each.
    pub knobs: Vec<(hmas_model::config::Knob, f64, bool)>,
    /// The continuous loop's margins on each plant (payload, margins): the design plant first.
    pub margins: Vec<(f64, DesignMargins)>,
    /// The sampled loop's check on the same plants.
    pub sampled: Vec<(f64, SampledCheck)>,
    /// The largest real part of the continuous controller's own poles.
    pub controller_max_re: f64,
    /// How the rate was chosen (`--sample-rate auto`: the rates tried, each with its verdict).
    pub rate_search: Vec<String>,
    /// Warnings that the export states (a margin below the requirement).
    pub warnings: Vec<String>,
    /// What the design previews of the road (`[control] preview`), whose feedforward the ECU
    /// runs (`ecu.preview`); `None` without preview.
    pub preview: Option<hmas_model::preview::PreviewRoad>,
}

/// `--sample-rate`: a rate in Hz, or `auto` (SPEC §17).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SampleRate {
    Hz(f64),
    Auto,
}

impl std::str::FromStr for SampleRate {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        if s == "auto" {
            return Ok(SampleRate::Auto);
        }
        match s.parse::<f64>() {
            Ok(r) if r.is_finite() && r >= 0.1 => Ok(SampleRate::Hz(r)),
            _ => Err(format!(
                "`{s}`: a number of Hz >= 0.1 (an ECU's rate, e.g. 5000) or `auto`"
            )),
        }
    }
}

/// The 1-2-5 series that `--sample-rate auto` searches, Hz.
pub const AUTO_RATES: [f64; 9] = [
    100.0, 200.0, 500.0, 1000.0, 2000.0, 5000.0, 10000.0, 20000.0, 0.0,
];

impl ControllerExport {
    pub fn new(
        ev: &Evaluator,
        config_hash: String,
        design: Design,
        sample_rate: Option<SampleRate>,
        allow_unstable: bool,
    ) -> Result<Self> {
        let tuned_with = ev.law.name();
        let lqg = ev
            .with_law(hmas_model::config::ControlLaw::Lqg)
            .map_err(|e| anyhow!("{e}"))?;
        let filter = (**lqg.filter.as_ref().expect("designed by with_law")).clone();
        let continuous = filter.controller(&design.k);
        let controller_max_re = hmas_model::linalg::eigenvalues(continuous.a.as_ref())
            .map_err(|e| anyhow!("the controller's poles: {e}"))?
            .iter()
            .map(|e| e.0)
            .fold(f64::NEG_INFINITY, f64::max);
        // The plants the loop is checked on: the design plant, then each condition's payload.
        let mut plants: Vec<(f64, hmas_model::model::Plant)> =
            vec![(ev.fitness.design_payload, lqg.plant.clone())];
        for c in lqg.conditions.iter() {
            if !plants.iter().any(|(p, _)| *p == c.condition.payload) {
                plants.push((c.condition.payload, c.plant.clone()));
            }
        }
        let margins = plants
            .iter()
            .map(|(p, plant)| {
                output_feedback_margins(plant, &filter, &design.k, 0.0, Scope::All, None, None)
                    .map(|m| (*p, m))
                    .map_err(|e| anyhow!("margins with payload {p} kg: {e}"))
            })
            .collect::<Result<Vec<_>>>()?;
        let check_at = |rate: f64| -> Result<Vec<(f64, SampledCheck)>> {
            plants
                .iter()
                .map(|(p, plant)| {
                    sampled_check(plant, &filter, &design.k, rate)
                        .map(|c| (*p, c))
                        .map_err(|e| anyhow!("the loop sampled at {rate} Hz, payload {p} kg: {e}"))
                })
                .collect()
        };
        let mut rate_search = Vec::new();
        let (discrete, sampled) = match sample_rate {
            None => (None, Vec::new()),
            Some(SampleRate::Hz(r)) => (Some(r), check_at(r)?),
            Some(SampleRate::Auto) => {
                // From the fastest rate down: the lowest rate such that it and every faster one
                // of the series hold (stable everywhere, α_d ≥ 0.9 α_c on every plant).
                let mut chosen = None;
                for &r in AUTO_RATES.iter().rev().filter(|r| **r > 0.0) {
                    let checks = check_at(r)?;
                    let failing: Vec<String> = checks
                        .iter()
                        .zip(&margins)
                        .filter_map(|((p, c), (_, m))| {
                            if !c.stable() {
                                Some(format!("payload {p} kg unstable"))
                            } else if c.margins.alpha() < 0.9 * m.alpha() {
                                Some(format!(
                                    "payload {p} kg: α {} < 0.9 × continuous {}",
                                    crate::margins_report::alpha_text(c.margins.alpha()),
                                    crate::margins_report::alpha_text(m.alpha())
                                ))
                            } else {
                                None
                            }
                        })
                        .collect();
                    let good = failing.is_empty();
                    let worst = checks
                        .iter()
                        .map(|(_, c)| c.margins.alpha())
                        .fold(f64::INFINITY, f64::min);
                    let radius = checks
                        .iter()
                        .map(|(_, c)| c.loop_radius)
                        .fold(0.0, f64::max);
                    rate_search.push(format!(
                        "{r} Hz: loop spectral radius {radius:.6}, smallest multiloop α {} — {}",
                        crate::margins_report::alpha_text(worst),
                        if good {
                            "holds".to_string()
                        } else {
                            format!("fails ({})", failing.join("; "))
                        }
                    ));
                    if !good {
                        break;
                    }
                    chosen = Some((r, checks));
                }
                match chosen {
                    Some((r, checks)) => (Some(r), checks),
                    None => bail!(
                        "--sample-rate auto: no rate of the series 100 Hz … 20 kHz gives a stable \
                         sampled loop with at least 0.9 of the continuous margin at it and at every \
                         faster rate ({}); no file written",
                        rate_search.join("; ")
                    ),
                }
            }
        };
        if let Some(r) = discrete {
            let bad: Vec<String> = sampled
                .iter()
                .filter(|(_, c)| !c.stable())
                .map(|(p, c)| format!("payload {p} kg: loop spectral radius {:.6}", c.loop_radius))
                .collect();
            if !bad.is_empty() && !allow_unstable {
                bail!(
                    "the controller sampled at {r} Hz makes an UNSTABLE loop with the plant held by a \
                     zero-order hold ({}); no file written. Stability is not monotone in the rate: \
                     try --sample-rate auto, or --allow-unstable to write it anyway",
                    bad.join("; ")
                );
            }
        }
        let mut warnings = Vec::new();
        let a_min = ev.fitness.min_disk_margin;
        for (p, m) in &margins {
            if m.alpha() < VEHICLE_ALPHA {
                warnings.push(format!(
                    "continuous loop, payload {p} kg: multiloop disk margin {:.3} is below the \
                     vehicle requirement 2/3 (±6 dB, ±36.9° at all inputs at once)",
                    m.alpha()
                ));
            }
        }
        for (p, c) in &sampled {
            if !c.stable() {
                warnings.push(format!(
                    "sampled loop at {} Hz, payload {p} kg: UNSTABLE (spectral radius {:.6}), \
                     written because of --allow-unstable",
                    c.rate_hz, c.loop_radius
                ));
            } else if a_min > 0.0 && c.margins.alpha() < a_min {
                warnings.push(format!(
                    "sampled loop at {} Hz, payload {p} kg: multiloop disk margin {:.3} is below \
                     the config's min_disk_margin {a_min}",
                    c.rate_hz,
                    c.margins.alpha()
                ));
            }
        }
        let saturation = ev.actuator.saturate.then_some(ev.actuator.f_sat);
        // The road-preview feedforward of a full-state design with `[control] preview`: the
        // same kernel as the design's export, at the ECU's tick. It is outside the loop (the
        // estimator is fed the applied command), so every check above holds with it.
        let feedforward = match ev.nominal().preview_road {
            Some(_) => {
                let sol = ev
                    .lqr(&design.weights)
                    .map_err(|e| anyhow!("the preview design: {e}"))?;
                // The feedforward is of the design's own K (it solves a Sylvester equation in
                // A − B K): the same weights must give the same gain.
                if (&sol.k - &design.k).norm_max() > 1e-9 * design.k.norm_max() {
                    bail!("the preview design: the weights' LQR gain is not the design's K");
                }
                crate::export::design_feedforward(ev, &design.weights, &sol)
                    .map_err(|e| anyhow!("the preview feedforward: {e}"))?
            }
            None => None,
        };
        let preview = feedforward.as_ref().map(|f| f.road);
        // An LQG design's wheelbase preview runs on the filter's front road estimate (as the
        // run evaluated it); a full-state design's, and any look-ahead, on measured heights.
        let estimated = ev.estimated_preview && ev.law == hmas_model::config::ControlLaw::Lqg;
        let ecu = match discrete {
            Some(r) => {
                let pv = feedforward
                    .as_ref()
                    .map(|f| {
                        if estimated {
                            hmas_model::ecu::EcuPreview::estimated(
                                f,
                                1.0 / r,
                                filter.front_road_states(),
                            )
                        } else {
                            hmas_model::ecu::EcuPreview::new(f, 1.0 / r)
                        }
                    })
                    .transpose()
                    .map_err(|e| anyhow!("the preview's delay line at {r} Hz: {e}"))?;
                Some(
                    filter
                        .ecu(&design.k, 1.0 / r, saturation)
                        .map_err(|e| anyhow!("discretising at {r} Hz: {e}"))?
                        .with_preview(pv),
                )
            }
            None => None,
        };
        let discrete = ecu.as_ref().map(|e| e.discrete());
        Ok(ControllerExport {
            preview,
            design,
            filter,
            continuous,
            discrete,
            ecu,
            config_hash,
            tuned_with,
            knobs: lqg
                .knob_values()
                .into_iter()
                .map(|(k, v)| (k, v, lqg.tune.contains(&k)))
                .collect(),
            margins,
            sampled,
            controller_max_re,
            rate_search,
            warnings,
        })
    }

    /// What the controller's own instability means, for the file and the docs.
    pub fn controller_note(&self) -> String {
        let mut s = format!(
            "the controller alone (from y to u, not connected to the car) has its largest pole \
             real part at {:.4e} rad/s",
            self.controller_max_re
        );
        if let Some(d) = &self.discrete {
            let r = hmas_model::margins::spectral_radius(&d.a);
            s.push_str(&format!("; sampled, its spectral radius is {r:.6}"));
        }
        if self.controller_max_re >= 0.0 {
            s.push_str(
                ". It is UNSTABLE ON ITS OWN: it is stable only in closed loop with the car. On an \
                 ECU, never run it open loop (bench tests with recorded measurements diverge), \
                 start it with the loop closed (state 0, command 0), and stop it (reset the state) \
                 whenever the actuators are disabled or saturate for long",
            );
        }
        s
    }

    pub fn inputs(&self) -> Vec<String> {
        self.filter.sensors.iter().map(|s| s.name()).collect()
    }
    pub fn input_units(&self) -> Vec<&'static str> {
        self.filter.sensors.iter().map(|s| s.unit()).collect()
    }
    pub fn states(&self) -> Vec<String> {
        let n = self.filter.n_f() - 4;
        state_names_of(n)
            .iter()
            .map(|s| format!("{s}_hat"))
            .chain((1..=4).map(|i| format!("q{i}_hat")))
            .collect()
    }
}

fn system_json(c: &Controller) -> Value {
    json!({ "a": mat_json(&c.a), "b": mat_json(&c.b), "c": mat_json(&c.c), "d": mat_json(&c.d) })
}

pub fn json_doc(x: &ControllerExport) -> Value {
    let f = &x.filter;
    let mut v = json!({
        "kind": "hmas-controller",
        "law": "u = C x_hat + D y (D = 0), the LQR gain acting on a steady-state Kalman filter's estimate",
        "tuned_with": x.tuned_with,
        "inputs": x.inputs(),
        "input_units": x.input_units(),
        "outputs": CONTROL_NAMES,
        "output_units": ["N", "N", "N", "N"],
        "states": x.states(),
        "continuous": system_json(&x.continuous),
        "k": mat_json(&x.design.k),
        "l": mat_json(&f.l),
        "weights": crate::report::weights_json(&x.design.weights),
        "filter": {
            "a_f": mat_json(&f.a_f),
            "b_f": mat_json(&f.b_f),
            "c_m": mat_json(&f.c_m),
            "d_m": mat_json(&f.d_m),
            "p": mat_json(&f.p),
            "noise_intensity": f.v,
            "riccati_residual": f.residual,
            "riccati_route": f.route,
            "slowest_error_pole": f.slowest,
        },
    });
    for (k, val, _) in &x.knobs {
        v["filter"][k.name()] = json!(val);
    }
    let tuned: Vec<&str> = x.knobs.iter().filter(|t| t.2).map(|t| t.0.name()).collect();
    if !tuned.is_empty() {
        v["filter"]["tuned"] = json!(tuned);
    }
    if let Some(d) = &x.discrete {
        let mut s = system_json(d);
        s["dt"] = json!(d.dt);
        s["sample_rate_hz"] = json!(1.0 / d.dt);
        s["hold"] = json!("zero-order hold of the command and the measurements");
        s["timing"] = json!(
            "u_k = C x_k is applied on [kT, (k+1)T); y_k is sampled at kT and sees u_k; \
             x_{k+1} = A x_k + B y_k"
        );
        v["discrete"] = s;
    }
    v["margins"] = json!({
        "continuous": x.margins.iter().map(|(p, m)| {
            let mut v = margins_json(m);
            v["payload"] = json!(p);
            v
        }).collect::<Vec<_>>(),
        "sampled": x.sampled.iter().map(|(p, c)| {
            let mut v = margins_json(&c.margins);
            v["payload"] = json!(p);
            v["loop_spectral_radius"] = json!(c.loop_radius);
            v["controller_spectral_radius"] = json!(c.controller_radius);
            v
        }).collect::<Vec<_>>(),
        "plants": "the design plant first, then each operating condition's payload",
    });
    v["controller_stability"] = json!({
        "continuous_max_re": x.controller_max_re,
        "unstable_alone": x.controller_max_re >= 0.0,
        "note": x.controller_note(),
    });
    if !x.rate_search.is_empty() {
        v["sample_rate_search"] = json!(x.rate_search);
    }
    if let (Some(road), Some(pv)) = (&x.preview, x.ecu.as_ref().and_then(|e| e.preview.as_ref())) {
        v["law"] = json!(
            "u = C x_hat + u_ff: the LQR gain acting on a steady-state Kalman filter's estimate, \
             plus the road-preview feedforward (see `preview`)"
        );
        v["preview"] = json!({
            "mode": road.mode.name(),
            "tau_s": road.tau,
            "ahead_s": road.ahead,
            "road_model_alpha": road.alpha,
            "inputs": ROAD_AHEAD_NAMES,
            "input_units": ["m", "m"],
            "inputs_are": PREVIEW_INPUTS_ARE,
            "dt": pv_dt(x),
            "ring_length": pv.len(),
            "taps": pv.taps,
            "taps_layout": "taps[a][force][track]: the weight (N/m) of the measurement a ticks old (a = 0: the one of this tick) of road_ahead_1 (track 0) and road_ahead_2 (track 1)",
            "gamma_u": mat_json(&gamma_u(x)),
            "gamma_u_is": "how the applied command enters the estimate over a tick (the discrete A folds u = C x; with the feedforward the estimator is fed the whole applied command)",
            "law": PREVIEW_LAW,
            "margins": PREVIEW_MARGINS,
        });
        if let RoadSource::Estimated { states } = pv.source {
            let p = &mut v["preview"];
            p["inputs"] = json!([]);
            p["input_units"] = json!([]);
            p["inputs_are"] = json!(ESTIMATED_INPUTS_ARE);
            p["road_states"] = json!(states);
            p["road_state_names"] = json!(road_state_names(x, states));
            p["taps_layout"] = json!("taps[a][force][track]: the weight (N/m) of the estimate a ticks old (a = 0: the one of x_{k+1}) of the left front road (track 0, state road_states[0]) and the right (track 1, state road_states[1])");
            p["law"] = json!(ESTIMATED_LAW);
        }
    }
    v["warnings"] = json!(x.warnings);
    v
}

/// What the road-preview inputs are.
pub const PREVIEW_INPUTS_ARE: &str = "the road height of the left (road_ahead_1: wheels 1, 3) and the right (road_ahead_2: wheels 2, 4) track ahead_s before the front axle, measured at each tick kT; the rear wheels' road is the front wheels' tau_s earlier, which the ring buffer holds";

/// The sampled controller's law with preview.
pub const PREVIEW_LAW: &str = "at tick k, after sampling y_k and r_k = (road_ahead_1, road_ahead_2): r_k enters a ring buffer of the last ring_length measurements, x_{k+1} = A x_k + B y_k + Gamma_u (u_k - C x_k) (the estimator fed the applied command u_k, feedforward included), u_{k+1} = sat(C x_{k+1} + sum_a taps[a] r_{k-a}), applied on [(k+1)T, (k+2)T); the taps are the design's kernel at (k+1)T with the road samples between measurements interpolated linearly and those beyond the newest the road model's expectation exp(-alpha s) r_k";

/// Where an estimated preview's road comes from.
pub const ESTIMATED_INPUTS_ARE: &str = "none: the feedforward runs on the estimator's own front road states (q1_hat: the left track, wheels 1, 3; q2_hat: the right, wheels 2, 4), as the design was evaluated; the rear wheels' road is the front estimate tau_s earlier, which the ring buffer holds";

/// The sampled controller's law with an estimated preview.
pub const ESTIMATED_LAW: &str = "at tick k, after sampling y_k: x_{k+1} = A x_k + B y_k + Gamma_u (u_k - C x_k) (the estimator fed the applied command u_k, feedforward included); r_{k+1} = (x_{k+1}[road_states[0]], x_{k+1}[road_states[1]]), the estimate of the front road at (k+1)T, enters a ring buffer of the last ring_length estimates; u_{k+1} = sat(C x_{k+1} + sum_a taps[a] r_{k+1-a}), applied on [(k+1)T, (k+2)T); the taps are the design's kernel at (k+1)T with the road samples between estimates interpolated linearly and those beyond the newest the road model's expectation exp(-alpha s) r_{k+1}";

/// The names of an estimated preview's road states.
fn road_state_names(x: &ControllerExport, states: [usize; 2]) -> Vec<String> {
    let names = x.states();
    states.iter().map(|&i| names[i].clone()).collect()
}

/// Γ_u of the sampled estimator (n × 4): what the law with preview needs beside A_d, B_d.
fn gamma_u(x: &ControllerExport) -> faer::Mat<f64> {
    match &x.ecu {
        Some(e) => {
            let h = e.hold_matrix();
            h.submatrix(0, e.n, e.n, CONTROL_NAMES.len()).to_owned()
        }
        None => faer::Mat::zeros(0, 0),
    }
}

/// Why the checks hold with preview.
pub const PREVIEW_MARGINS: &str = "the feedforward is outside the loop (the estimator is fed the applied command, feedforward included): the loop's spectral radius and margins are those of the feedback alone";

fn pv_dt(x: &ControllerExport) -> f64 {
    x.ecu.as_ref().map_or(f64::NAN, |e| e.dt)
}

/// The road preview of a sampled controller, as comment lines (none without preview).
pub fn preview_lines(x: &ControllerExport) -> Vec<String> {
    let (Some(road), Some(pv)) = (&x.preview, x.ecu.as_ref().and_then(|e| e.preview.as_ref()))
    else {
        return Vec::new();
    };
    let head = format!(
        "road preview ({}): tau = {:e} s (the rear axle meets the front axle's road this much \
         later), look-ahead t_p = {:e} s before the front axle",
        road.mode.name(),
        road.tau,
        road.ahead
    );
    match pv.source {
        RoadSource::Measured => vec![
            head,
            format!("inputs road_ahead_1, road_ahead_2 (m): {PREVIEW_INPUTS_ARE}"),
            format!(
                "feedforward: a ring buffer of the last {} measurements (fixed at export from \
                 tau, t_p and the tick); {PREVIEW_LAW}",
                pv.len()
            ),
            PREVIEW_MARGINS.to_string(),
        ],
        RoadSource::Estimated { states } => vec![
            head,
            format!(
                "road inputs: {ESTIMATED_INPUTS_ARE} (states {} and {}: {})",
                states[0],
                states[1],
                road_state_names(x, states).join(", ")
            ),
            format!(
                "feedforward: a ring buffer of the last {} estimates (fixed at export from tau \
                 and the tick); {ESTIMATED_LAW}",
                pv.len()
            ),
            PREVIEW_MARGINS.to_string(),
        ],
    }
}

/// The checks of the loops, one line each (comment lines of a script or of C).
pub fn check_lines(x: &ControllerExport) -> Vec<String> {
    let mut s = Vec::new();
    for (p, m) in &x.margins {
        s.extend(margins_lines(
            &format!("continuous loop, payload {p} kg"),
            m,
        ));
    }
    for (p, c) in &x.sampled {
        s.push(format!(
            "sampled at {} Hz, payload {p} kg: loop spectral radius {:.6} ({})",
            c.rate_hz,
            c.loop_radius,
            if c.stable() { "stable" } else { "UNSTABLE" }
        ));
        s.extend(margins_lines("  sampled loop", &c.margins));
    }
    s.push(x.controller_note());
    s.extend(x.warnings.iter().map(|w| format!("WARNING: {w}")));
    s
}

fn checks_comment(x: &ControllerExport) -> String {
    check_lines(x).iter().map(|l| format!("% {l}\n")).collect()
}

/// A MATLAB/Octave script: `ss(Ak, Bk, Ck, Dk)` is the controller from the measurements to the
/// forces; with a sample rate, `ss(Akd, Bkd, Ckd, Dkd, dt)` the ECU's.
pub fn matlab(x: &ControllerExport) -> String {
    let mut s = String::from(
        "% hmas output-feedback controller (LQG): from the measurements y to the forces u\n\
         %   dxh/dt = Ak xh + Bk y,  u = Ck xh + Dk y\n\
         % xh: the Kalman filter's estimate of the plant state and the four road heights.\n\
         % K: the LQR gain on the estimate; L: the filter gain.\n",
    );
    s.push_str(&format!("% weights tuned with: {}\n", x.tuned_with));
    s.push_str(&knobs_comment(x));
    s.push_str(&checks_comment(x));
    s.push_str(&m_names("inputs", &x.inputs()));
    s.push_str(&m_names("outputs", &CONTROL_NAMES));
    s.push_str(&m_names("states", &x.states()));
    for (name, m) in [
        ("Ak", &x.continuous.a),
        ("Bk", &x.continuous.b),
        ("Ck", &x.continuous.c),
        ("Dk", &x.continuous.d),
        ("K", &x.design.k),
        ("L", &x.filter.l),
        ("Af", &x.filter.a_f),
        ("Bf", &x.filter.b_f),
        ("Cm", &x.filter.c_m),
        ("Dm", &x.filter.d_m),
        ("P", &x.filter.p),
    ] {
        s.push_str(&m_matrix(name, m));
    }
    if let Some(d) = &x.discrete {
        s.push_str(&format!(
            "% discrete (zero-order hold of u and y), sample time dt\ndt = {:.17e};\n",
            d.dt
        ));
        for (name, m) in [("Akd", &d.a), ("Bkd", &d.b), ("Ckd", &d.c), ("Dkd", &d.d)] {
            s.push_str(&m_matrix(name, m));
        }
    }
    if let Some(pv) = x.ecu.as_ref().and_then(|e| e.preview.as_ref()) {
        for l in preview_lines(x) {
            s.push_str(&format!("% {l}\n"));
        }
        match pv.source {
            RoadSource::Measured => {
                s.push_str(
                    "% preview_taps(a+1, :): the weights of the measurement a ticks old, columns \
                     F_u1 left, F_u1 right, F_u2 left, ... (road_ahead_1 is the left track, \
                     road_ahead_2 the right)\n",
                );
                s.push_str(&m_names("preview_inputs", &ROAD_AHEAD_NAMES));
            }
            RoadSource::Estimated { states } => {
                s.push_str(
                    "% preview_taps(a+1, :): the weights of the estimate a ticks old, columns \
                     F_u1 left, F_u1 right, F_u2 left, ... (the left and right front road \
                     estimates, states preview_road_states of x, 1-based)\n",
                );
                s.push_str(&format!(
                    "preview_road_states = [{} {}];\n",
                    states[0] + 1,
                    states[1] + 1
                ));
            }
        }
        s.push_str(&format!("preview_ring_length = {};\n", pv.len()));
        s.push_str("% Gammau: how the applied command enters the estimate over a tick\n");
        s.push_str(&m_matrix("Gammau", &gamma_u(x)));
        s.push_str(&m_matrix(
            "preview_taps",
            &crate::export::preview_matrix(&pv.taps),
        ));
    }
    s
}

pub fn render(x: &ControllerExport, format: Format) -> Result<Vec<u8>> {
    match format {
        Format::Json => {
            let mut s = serde_json::to_string_pretty(&json_doc(x)).expect("json");
            s.push('\n');
            Ok(s.into_bytes())
        }
        Format::M => Ok(matlab(x).into_bytes()),
        other => bail!("--controller writes json or m, not {}", other.extension()),
    }
}

/// The filter's design knobs, one line.
pub fn knobs_line(x: &ControllerExport) -> String {
    let list: Vec<String> = x
        .knobs
        .iter()
        .map(|(k, v, tuned)| {
            format!(
                "{} = {v:.6e}{}",
                k.name(),
                if *tuned { " (tuned)" } else { "" }
            )
        })
        .collect();
    format!("filter knobs: {}", list.join(", "))
}

fn knobs_comment(x: &ControllerExport) -> String {
    format!("% {}\n", knobs_line(x))
}
