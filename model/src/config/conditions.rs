//! Operating conditions (SPEC §9.1): the speeds, roads and payloads a design must hold on.
//!
//! A `[[conditions]]` table names the speed and the road class (or G_d(n₀)) and, optionally,
//! a payload and a weight. Without the list the run has one condition: `[scenario.random]`'s
//! speed on `[road]`'s class, no payload, weight 1, and everything is the paper's case.

use super::{iso8608_class, Config, ConfigError};
use serde::{Deserialize, Serialize};

/// One operating condition as written in the config.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConditionCfg {
    pub v_kmh: f64,
    /// ISO 8608 class letter; `g_d_n0` instead gives the roughness itself. Neither: `[road]`'s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub class: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub g_d_n0: Option<f64>,
    /// kg, carried like the body's own mass (SPEC §9.1).
    #[serde(default)]
    pub payload: f64,
    #[serde(default = "one")]
    pub weight: f64,
}

fn one() -> f64 {
    1.0
}

/// How the conditions' H_c combine into H.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Aggregate {
    /// H = Σ_c ω_c H_c / Σ_c ω_c.
    #[default]
    Mean,
    /// H = max_c H_c.
    Max,
}

/// A resolved condition: what the evaluator builds a plant and a road from.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Condition {
    pub v_kmh: f64,
    /// G_d(n₀) in m³.
    pub g_d_n0: f64,
    pub payload: f64,
    pub weight: f64,
}

impl From<Condition> for ConditionCfg {
    /// The table of a resolved condition (its roughness as `g_d_n0`).
    fn from(c: Condition) -> Self {
        ConditionCfg {
            v_kmh: c.v_kmh,
            class: None,
            g_d_n0: Some(c.g_d_n0),
            payload: c.payload,
            weight: c.weight,
        }
    }
}

impl Config {
    /// This configuration with `conditions` as its `[[conditions]]` list.
    pub fn with_conditions(&self, conditions: &[Condition]) -> Config {
        let mut c = self.clone();
        c.conditions = conditions.iter().map(|&x| x.into()).collect();
        c
    }

    /// The run's conditions: the `[[conditions]]` list, or the single default condition.
    pub fn conditions(&self) -> Vec<Condition> {
        if self.conditions.is_empty() {
            return vec![Condition {
                v_kmh: self.scenario.random.v_kmh,
                g_d_n0: self.g_d_n0(),
                payload: 0.0,
                weight: 1.0,
            }];
        }
        self.conditions
            .iter()
            .map(|c| Condition {
                v_kmh: c.v_kmh,
                g_d_n0: match (&c.class, c.g_d_n0) {
                    (_, Some(g)) => g,
                    (Some(k), None) => iso8608_class(k).expect("validated"),
                    (None, None) => self.g_d_n0(),
                },
                payload: c.payload,
                weight: c.weight,
            })
            .collect()
    }

    /// The vehicle with `payload` kg on board, distributed like the body's own mass: m_s + Δm,
    /// the inertias scaled by (m_s + Δm)/m_s, the same centre of mass. The air springs are
    /// height-levelled, so their pressures (and stiffnesses) follow from the loaded mass.
    pub fn with_payload(&self, payload: f64) -> Config {
        let mut c = self.clone();
        if payload != 0.0 {
            let v = &mut c.vehicle;
            let scale = (v.m_s + payload) / v.m_s;
            v.m_s += payload;
            v.i_x *= scale;
            v.i_y *= scale;
        }
        c
    }

    /// The single-condition configuration of condition `c`: its payload, its speed on the random
    /// road and its roughness (the bump keeps its own speed).
    pub fn for_condition(&self, c: &Condition) -> Config {
        let mut cfg = self.with_payload(c.payload);
        cfg.scenario.random.v_kmh = c.v_kmh;
        cfg.road.g_d_n0 = Some(c.g_d_n0);
        cfg.conditions.clear();
        cfg
    }

    pub(super) fn validate_conditions(&self) -> Result<(), ConfigError> {
        let m_s = self.vehicle.m_s;
        let loaded = |field: &str, payload: f64| {
            if !payload.is_finite() || m_s + payload <= 0.0 {
                return Err(ConfigError(format!(
                    "config field `{field}` = {payload}: the loaded body mass m_s + payload = {} kg \
                     must stay > 0 (a negative payload unloads the car; at most {m_s} kg)",
                    m_s + payload
                )));
            }
            Ok(())
        };
        loaded("fitness.design_payload", self.fitness.design_payload)?;
        if self.conditions.len() > MAX_CONDITIONS {
            return Err(ConfigError(format!(
                "config field `conditions`: {} conditions, at most {MAX_CONDITIONS}",
                self.conditions.len()
            )));
        }
        for (i, c) in self.conditions.iter().enumerate() {
            let at = |f: &str| format!("conditions[{i}].{f}");
            if !(c.v_kmh.is_finite() && c.v_kmh > 0.0 && c.v_kmh <= 300.0) {
                return Err(ConfigError(format!(
                    "config field `{}` = {}: must be a speed in (0, 300] km/h",
                    at("v_kmh"),
                    c.v_kmh
                )));
            }
            match (&c.class, c.g_d_n0) {
                (Some(_), Some(_)) => {
                    return Err(ConfigError(format!(
                        "config field `{}`: give either class or g_d_n0, not both",
                        at("class")
                    )))
                }
                (Some(k), None) if iso8608_class(k).is_none() => {
                    return Err(ConfigError(format!(
                        "config field `{}` = \"{k}\": an ISO 8608 class is one of A..H",
                        at("class")
                    )))
                }
                (None, Some(g)) if !(g.is_finite() && g > 0.0) => {
                    return Err(ConfigError(format!(
                        "config field `{}` = {g}: must be a roughness > 0 (m³)",
                        at("g_d_n0")
                    )))
                }
                _ => {}
            }
            loaded(&at("payload"), c.payload)?;
            if !(c.weight.is_finite() && c.weight >= 0.0) {
                return Err(ConfigError(format!(
                    "config field `{}` = {}: must be a finite number >= 0",
                    at("weight"),
                    c.weight
                )));
            }
        }
        if !self.conditions.is_empty() && self.conditions.iter().all(|c| c.weight == 0.0) {
            return Err(ConfigError(
                "config field `conditions`: at least one condition needs a weight > 0".into(),
            ));
        }
        Ok(())
    }
}

/// At most this many conditions in one run.
pub const MAX_CONDITIONS: usize = 64;
