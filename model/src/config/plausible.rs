//! Plausible ranges: what a passenger car's values look like. A value outside its range is
//! not wrong for the equations (that is `validate`'s job) but is almost always a unit slip
//! (mm for m, t for kg, kN/m for N/m), and a GA run on it gives confident nonsense. The shell
//! refuses such a configuration before any evaluation unless the user says it is meant.

use super::Config;

/// One physical field's plausible range for a passenger car.
pub struct Range {
    pub field: &'static str,
    pub unit: &'static str,
    pub min: f64,
    pub max: f64,
    /// The field's value in a configuration.
    pub get: fn(&Config) -> f64,
}

const fn r(
    field: &'static str,
    unit: &'static str,
    min: f64,
    max: f64,
    get: fn(&Config) -> f64,
) -> Range {
    Range {
        field,
        unit,
        min,
        max,
        get,
    }
}

/// Every checked field with its range (listed in docs/model.md §12).
pub const RANGES: &[Range] = &[
    r("vehicle.m_s", "kg", 100.0, 5000.0, |c| c.vehicle.m_s),
    r("vehicle.m_ms", "kg", 1.0, 200.0, |c| c.vehicle.m_ms),
    r("vehicle.m_t", "kg", 5.0, 300.0, |c| c.vehicle.m_t),
    r("vehicle.d", "m", 0.8, 2.5, |c| c.vehicle.d),
    r("vehicle.l_f", "m", 0.3, 3.0, |c| c.vehicle.l_f),
    r("vehicle.l_r", "m", 0.3, 3.0, |c| c.vehicle.l_r),
    r("vehicle.i_x", "kg·m²", 20.0, 5000.0, |c| c.vehicle.i_x),
    r("vehicle.i_y", "kg·m²", 50.0, 20000.0, |c| c.vehicle.i_y),
    r("vehicle.k_t", "N/m", 5.0e4, 1.0e6, |c| c.vehicle.k_t),
    r("vehicle.k_bea", "N/m", 1.0e5, 1.0e10, |c| c.vehicle.k_bea),
    r("vehicle.c_s", "N·s/m", 100.0, 2.0e4, |c| c.vehicle.c_s),
    r("vehicle.kappa", "-", 1.0, 1.67, |c| c.vehicle.kappa),
    r("vehicle.a_e", "m²", 1.0e-3, 0.1, |c| c.vehicle.a_e),
    r("vehicle.v_0", "m³", 1.0e-4, 0.05, |c| c.vehicle.v_0),
    r("vehicle.p_a", "Pa", 5.0e4, 1.2e5, |c| c.vehicle.p_a),
    r("vehicle.g", "m/s²", 9.7, 9.9, |c| c.vehicle.g),
    r("motor.r", "m", 0.03, 0.5, |c| c.motor.r),
    r("motor.l", "m", 0.005, 0.5, |c| c.motor.l),
    r("motor.g_0", "m", 1.0e-4, 0.05, |c| c.motor.g_0),
    r("motor.r_w", "m", 0.15, 0.6, |c| c.motor.r_w),
    r("scenario.random.v_kmh", "km/h", 1.0, 250.0, |c| {
        c.scenario.random.v_kmh
    }),
    r("scenario.bump.v_kmh", "km/h", 1.0, 100.0, |c| {
        c.scenario.bump.v_kmh
    }),
    r("scenario.bump.h_b", "m", 0.005, 0.3, |c| {
        c.scenario.bump.h_b
    }),
    r("scenario.bump.l_b", "m", 0.05, 5.0, |c| c.scenario.bump.l_b),
    r("fitness.design_payload", "kg", 0.0, 1500.0, |c| {
        c.fitness.design_payload
    }),
    r("control.c_sky", "N·s/m", 0.0, 2.0e4, |c| c.control.c_sky),
    r("control.u_ref", "N", 1.0, 2.0e4, |c| c.control.u_ref),
];

/// The plausible speed (km/h) and payload (kg) of an operating condition.
pub const CONDITION_RANGES: ((f64, f64), (f64, f64)) = ((1.0, 250.0), (0.0, 1500.0));

impl Config {
    /// One line per field outside its plausible range: the field, its value and unit, the range
    /// and what the value most likely means. Empty for a plausible car.
    pub fn implausible(&self) -> Vec<String> {
        let line = |field: &str, v: f64, unit: &str, min: f64, max: f64| {
            (v < min || v > max).then(|| {
                format!(
                    "`{field}` = {v} {unit}: outside the plausible range {min}–{max} {unit} of a \
                     passenger car (a unit slip?)"
                )
            })
        };
        let mut out: Vec<String> = RANGES
            .iter()
            .filter_map(|rg| line(rg.field, (rg.get)(self), rg.unit, rg.min, rg.max))
            .collect();
        // Each operating condition's speed and payload, like the scenario's.
        for (i, c) in self.conditions.iter().enumerate() {
            let (v, p) = CONDITION_RANGES;
            out.extend(line(
                &format!("conditions[{i}].v_kmh"),
                c.v_kmh,
                "km/h",
                v.0,
                v.1,
            ));
            out.extend(line(
                &format!("conditions[{i}].payload"),
                c.payload,
                "kg",
                p.0,
                p.1,
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_defaults_are_plausible_and_unit_slips_are_caught() {
        assert!(Config::default().implausible().is_empty());
        for (text, field) in [
            ("[vehicle]\nl_f = 1200.0\n", "vehicle.l_f"),
            ("[vehicle]\nm_s = 1.5\n", "vehicle.m_s"),
            ("[vehicle]\nk_t = 300.0\n", "vehicle.k_t"),
            ("[scenario.bump]\nh_b = 30.0\n", "scenario.bump.h_b"),
            ("[scenario.bump]\nl_b = 300.0\n", "scenario.bump.l_b"),
            (
                "[[conditions]]\nv_kmh = 72.0\npayload = -300.0\n",
                "conditions[0].payload",
            ),
            (
                "[[conditions]]\nv_kmh = 72.0\npayload = 300000.0\n",
                "conditions[0].payload",
            ),
            ("[[conditions]]\nv_kmh = 280.0\n", "conditions[0].v_kmh"),
        ] {
            let c = Config::from_toml_str(text).unwrap();
            let msgs = c.implausible();
            assert_eq!(msgs.len(), 1, "{msgs:?}");
            assert!(
                msgs[0].contains(field) && msgs[0].contains("plausible range"),
                "{msgs:?}"
            );
        }
        for rg in RANGES {
            assert!(rg.min < rg.max, "{}", rg.field);
        }
    }
}
