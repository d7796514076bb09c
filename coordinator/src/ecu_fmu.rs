//! What the two FMUs of a design declare (SPEC §18): the controller's sensors in and commands
//! out at its fixed tick, the vehicle's commands and road heights in and its indices and
//! catalogue sensors out at any step; with the design's matrices as resources.

use anyhow::{anyhow, Result};
use hmas_model::ecu::{RoadSource, Vehicle, ROAD_AHEAD_NAMES, VEHICLE_INPUTS};
use hmas_model::evaluator::Evaluator;
use hmas_model::lqg::catalogue;
use hmas_model::model::{CONTROL_NAMES, N_U};
use serde_json::json;

use crate::commands::export::Loaded;
use crate::ecu_c::{describe, vehicle_inputs};
use crate::export_controller::ControllerExport;
use crate::fmu::{FmuSpec, Var, CONTROLLER_GLUE, CONTROLLER_PREVIEW_GLUE, VEHICLE_GLUE};

/// The controller FMU of a sampled controller export.
pub fn controller_spec(x: &ControllerExport) -> Result<FmuSpec> {
    let ecu = x
        .ecu
        .as_ref()
        .ok_or_else(|| anyhow!("the FMU is of the sampled controller: give --sample-rate"))?;
    let mut doc = serde_json::to_string_pretty(&crate::export_controller::json_doc(x))?;
    doc.push('\n');
    Ok(FmuSpec {
        id: "hmas_controller",
        description: format!(
            "hmas sampled LQG suspension controller at {} Hz (config {}); sampled loop: \
             spectral radius {:.6}, smallest multiloop disk margin {:.3} over {} payload(s); \
             unstable on its own, run it in closed loop only",
            1.0 / ecu.dt,
            x.config_hash,
            x.sampled
                .iter()
                .map(|(_, c)| c.loop_radius)
                .fold(0.0, f64::max),
            x.sampled
                .iter()
                .map(|(_, c)| c.margins.alpha())
                .fold(f64::INFINITY, f64::min),
            x.sampled.len()
        ) + match ecu.preview.as_ref().map(|p| p.source) {
            Some(RoadSource::Measured) => {
                "; with road preview: the inputs road_ahead_1, road_ahead_2 (m) are the left and \
                 right track's heights ahead of the front axle, set with the sensors at each tick"
            }
            Some(RoadSource::Estimated { .. }) => {
                "; with wheelbase preview on the filter's own front road estimate (no road inputs)"
            }
            None => "",
        },
        inputs: x
            .inputs()
            .into_iter()
            .zip(x.input_units())
            .map(|(name, unit)| Var {
                description: describe(&name).to_string(),
                name,
                unit: unit.to_string(),
            })
            .chain(
                ROAD_AHEAD_NAMES
                    .iter()
                    .take(ecu.n_road())
                    .zip(["left", "right"])
                    .map(|(name, side)| Var {
                        name: name.to_string(),
                        unit: "m".into(),
                        description: format!(
                            "road height of the {side} track ahead of the front axle"
                        ),
                    }),
            )
            .collect(),
        outputs: CONTROL_NAMES
            .iter()
            .enumerate()
            .map(|(i, n)| Var {
                name: n.to_string(),
                unit: "N".into(),
                description: format!("actuator force command at corner {}", i + 1),
            })
            .collect(),
        // The command of a tick is known before its measurement: no direct feedthrough.
        dependencies: vec![Vec::new(); N_U],
        step: ecu.dt,
        fixed_step: true,
        glue: if ecu.n_road() > 0 {
            CONTROLLER_PREVIEW_GLUE
        } else {
            CONTROLLER_GLUE
        }
        .to_string(),
        resources: vec![("controller.json".into(), doc.into_bytes())],
    })
}

/// The vehicle of a loaded design: the design plant (its payload), the 11 indices and every
/// catalogue sensor as outputs, held over `dt` (precomputed; any other step works too).
pub fn vehicle_of(l: &Loaded, dt: f64) -> Result<Vehicle> {
    let ev = Evaluator::from_config(&l.cfg).map_err(|e| anyhow!("{e}"))?;
    Vehicle::new(&ev.plant, &catalogue(), dt)
        .map_err(|e| anyhow!("the vehicle held over {dt} s: {e}"))
}

/// The vehicle's identity, as comment lines.
pub fn vehicle_identity(l: &Loaded, v: &Vehicle) -> Vec<String> {
    let bw = l.cfg.actuator.bandwidth_hz;
    vec![
        format!(
            "config (model) hash: {}",
            hmas_proto::hex(&l.cfg.model_hash()[..8])
        ),
        format!(
            "payload: the design plant's, fixed at export ({} kg over the configured vehicle)",
            l.cfg.fitness.design_payload
        ),
        "speed: the plant does not depend on it; the rear road heights are inputs of their own"
            .into(),
        format!(
            "states: {} ({})",
            v.n,
            if bw > 0.0 {
                format!("with the actuators' first-order lags at {bw} Hz")
            } else {
                "ideal actuators".to_string()
            }
        ),
    ]
}

/// A row-major array as rows of `w`.
fn rows(a: &[f64], w: usize) -> Vec<&[f64]> {
    a.chunks(w).collect()
}

/// The vehicle FMU.
pub fn vehicle_spec(l: &Loaded, v: &Vehicle, identity: &[String]) -> FmuSpec {
    let w = v.n + VEHICLE_INPUTS;
    let dependencies = (0..v.n_out())
        .map(|i| {
            (0..VEHICLE_INPUTS)
                .filter(|&j| v.out[i * w + v.n + j] != 0.0)
                .collect()
        })
        .collect();
    let doc = json!({
        "kind": "hmas-vehicle",
        "identity": identity,
        "states": hmas_model::model::state_names_of(v.n),
        "inputs": vehicle_inputs().iter().map(|x| x.0).collect::<Vec<_>>(),
        "outputs": v.names,
        "output_units": v.units,
        "abc": rows(&v.continuous, w),
        "abc_layout": "[A | B_u | B_q]: x' = A x + B_u u + B_q q",
        "out": rows(&v.out, w),
        "out_layout": "[C | D_u | D_q]: o = C x + D_u u + D_q q",
        "hold_dt": v.dt,
        "hold": rows(&v.hold, w),
        "payload": l.cfg.fitness.design_payload,
    });
    let mut text = serde_json::to_string_pretty(&doc).expect("json");
    text.push('\n');
    FmuSpec {
        id: "hmas_vehicle",
        description: format!(
            "hmas 11-DOF vehicle with hub motors, {} states, linear (config {})",
            v.n,
            hmas_proto::hex(&l.cfg.model_hash()[..8])
        ),
        inputs: vehicle_inputs()
            .iter()
            .enumerate()
            .map(|(i, (name, unit))| Var {
                name: name.to_string(),
                unit: unit.to_string(),
                description: if i < N_U {
                    format!("actuator force command at corner {}", i + 1)
                } else {
                    format!("road height under tyre {}", i - N_U + 1)
                },
            })
            .collect(),
        outputs: v
            .names
            .iter()
            .zip(&v.units)
            .map(|(n, u)| Var {
                name: n.clone(),
                unit: u.to_string(),
                description: describe(n).to_string(),
            })
            .collect(),
        dependencies,
        step: v.dt,
        fixed_step: false,
        glue: VEHICLE_GLUE.to_string(),
        resources: vec![("vehicle.json".into(), text.into_bytes())],
    }
}
