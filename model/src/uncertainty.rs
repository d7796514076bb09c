//! What the model gets wrong (docs/model.md §11f): the design plant (and each condition's) with
//! named parameters scaled, p = p₀ (1 + r ξ), every derived quantity recomputed from them; the
//! controller is not redesigned and runs on the perturbed plant with that plant's own sensor
//! rows.

use crate::config::{Config, ConfigError, UncertaintyCfg};
use crate::model::Plant;
use crate::umf::Umf;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One uncertain plant: its ξ per range (the ranges' name order), the payload of the condition
/// it perturbs, and the plant.
#[derive(Debug, Clone)]
pub struct UncertainPlant {
    pub xi: Vec<f64>,
    pub payload: f64,
    pub plant: Plant,
}

/// ξ of every sample: the nominal plant (all 0) first, then the box's vertices when there are
/// at most 4 ranges, then a Latin hypercube of `samples` points seeded by `seed`.
pub fn sample_points(u: &UncertaintyCfg, seed: u64) -> Vec<Vec<f64>> {
    let k = u.ranges.len();
    let mut out = vec![vec![0.0; k]];
    if k == 0 {
        return out;
    }
    if k <= 4 {
        for v in 0..(1usize << k) {
            out.push(
                (0..k)
                    .map(|d| if v >> d & 1 == 1 { 1.0 } else { -1.0 })
                    .collect(),
            );
        }
    }
    let n = u.samples;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut cols: Vec<Vec<f64>> = Vec::with_capacity(k);
    for _ in 0..k {
        // A random permutation of the n strata (Fisher–Yates), a uniform point in each.
        let mut perm: Vec<usize> = (0..n).collect();
        for i in (1..n).rev() {
            let j = rng.random_range(0..=i);
            perm.swap(i, j);
        }
        cols.push(
            perm.iter()
                .map(|&s| -1.0 + 2.0 * (s as f64 + rng.random_range(0.0..1.0)) / n as f64)
                .collect(),
        );
    }
    for i in 0..n {
        out.push(cols.iter().map(|c| c[i]).collect());
    }
    out
}

/// The plant of `cfg` (a condition's config: its payload already applied) with the ranges of
/// `u` at `xi`. `[vehicle]` and `[motor]` numbers scale the config (so m_s moves the static
/// air-spring pressures and their stiffness); `k_e` scales the UMF stiffness; `actuator_gain`
/// the force the plant receives (B_u and the outputs' D_u, so the sensors' D_m too), not the
/// estimator's copy of the command.
pub fn perturbed(cfg: &Config, u: &UncertaintyCfg, xi: &[f64]) -> Result<Plant, ConfigError> {
    let mut v = serde_json::to_value(cfg).expect("serialisable");
    let (mut k_e, mut gain) = (1.0, 1.0);
    for ((name, r), x) in u.ranges.iter().zip(xi) {
        let f = 1.0 + r * x;
        match name.as_str() {
            "k_e" => k_e = f,
            "actuator_gain" => gain = f,
            _ => {
                for section in ["vehicle", "motor"] {
                    if let Some(p) = v[section].get_mut(name.as_str()) {
                        let p0 = p.as_f64().expect("validated: a number");
                        *p = serde_json::json!(p0 * f);
                    }
                }
            }
        }
    }
    let c: Config = serde_json::from_value(v)
        .map_err(|e| ConfigError(format!("an uncertainty sample: {e}")))?;
    let mut plant = Plant::with_k_e(&c, Umf::new(&c.motor).k_e() * k_e)?;
    if gain != 1.0 {
        plant.b_u = &plant.b_u * gain;
        plant.d_u = &plant.d_u * gain;
        plant.d_f = &plant.d_f * gain;
    }
    Ok(match c.actuator.bandwidth_hz {
        f if f > 0.0 => plant.with_bandwidth(f),
        _ => plant,
    })
}

/// Every uncertain plant of `cfg`: the samples on each distinct payload of the conditions
/// (the design payload first), without the nominal points (they are the conditions' own
/// plants).
pub fn plants(cfg: &Config) -> Result<Vec<UncertainPlant>, ConfigError> {
    let u = &cfg.uncertainty;
    if u.is_empty() {
        return Ok(Vec::new());
    }
    let mut payloads = vec![cfg.fitness.design_payload];
    for c in cfg.conditions() {
        if !payloads.contains(&c.payload) {
            payloads.push(c.payload);
        }
    }
    let points = sample_points(u, cfg.scenario.random.seed);
    let mut out = Vec::new();
    for p in payloads {
        let c = cfg.with_payload(p);
        for xi in points.iter().skip(1) {
            out.push(UncertainPlant {
                xi: xi.clone(),
                payload: p,
                plant: perturbed(&c, u, xi)?,
            });
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_cover_the_box_and_repeat() {
        let mut u = UncertaintyCfg {
            samples: 10,
            ..UncertaintyCfg::default()
        };
        u.ranges.insert("m_s".into(), 0.2);
        u.ranges.insert("k_t".into(), 0.1);
        let p = sample_points(&u, 3);
        assert_eq!(p.len(), 1 + 4 + 10);
        assert_eq!(p, sample_points(&u, 3));
        // One point per stratum in each dimension.
        for d in 0..2 {
            let mut strata: Vec<usize> = p[5..]
                .iter()
                .map(|x| ((x[d] + 1.0) / 2.0 * 10.0).floor() as usize)
                .collect();
            strata.sort();
            assert_eq!(strata, (0..10).collect::<Vec<_>>());
        }
    }

    /// The nominal point gives the nominal plant; m_s moves the air-spring stiffness too.
    #[test]
    fn a_perturbed_plant_recomputes_what_derives_from_its_parameters() {
        let cfg = Config::default();
        let mut u = UncertaintyCfg {
            samples: 4,
            ..UncertaintyCfg::default()
        };
        u.ranges.insert("m_s".into(), 0.2);
        let nominal = Plant::from_config(&cfg).unwrap();
        assert_eq!(perturbed(&cfg, &u, &[0.0]).unwrap().a, nominal.a);
        let heavy = perturbed(&cfg, &u, &[1.0]).unwrap();
        let mut cfg2 = cfg.clone();
        cfg2.vehicle.m_s *= 1.2;
        assert_eq!(heavy.a, Plant::from_config(&cfg2).unwrap().a);
        u.ranges.insert("actuator_gain".into(), 0.5);
        // The ranges in name order: actuator_gain, m_s.
        let weak = perturbed(&cfg, &u, &[-1.0, 0.0]).unwrap();
        assert!((&weak.b_u * 2.0 - &nominal.b_u).norm_l2() < 1e-12 * nominal.b_u.norm_l2());
    }
}
