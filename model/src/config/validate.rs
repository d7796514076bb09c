//! Validation of a parsed configuration: every field against what the model needs (finite,
//! positive, the bearing stiffer than the magnetic pull, a known road class, ...). Each error is
//! one line naming the field, the value and the allowed range.

use super::*;

impl Config {
    /// Checks every field. The message names the field, the value and the allowed range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let v = &self.vehicle;
        for (name, val, unit) in [
            ("vehicle.m_s", v.m_s, "kg"),
            ("vehicle.m_ms", v.m_ms, "kg"),
            ("vehicle.m_t", v.m_t, "kg"),
            ("vehicle.d", v.d, "m"),
            ("vehicle.l_f", v.l_f, "m"),
            ("vehicle.l_r", v.l_r, "m"),
            ("vehicle.i_x", v.i_x, "kg·m²"),
            ("vehicle.i_y", v.i_y, "kg·m²"),
            ("vehicle.k_t", v.k_t, "N/m"),
            ("vehicle.k_bea", v.k_bea, "N/m"),
            ("vehicle.kappa", v.kappa, "-"),
            ("vehicle.a_e", v.a_e, "m²"),
            ("vehicle.v_0", v.v_0, "m³"),
            ("vehicle.p_a", v.p_a, "Pa"),
            ("vehicle.g", v.g, "m/s²"),
        ] {
            positive(name, val, unit)?;
        }
        non_negative("vehicle.c_s", v.c_s, "N·s/m")?;

        let m = &self.motor;
        positive("motor.r", m.r, "m")?;
        positive("motor.l", m.l, "m")?;
        positive("motor.g_0", m.g_0, "m")?;
        if m.p < 2 {
            return Err(ConfigError(format!(
                "config field `motor.p` = {}: must be an integer >= 2 pole pairs (with p = 1 the \
                 field itself pulls the rotor and the linearisation of docs/model.md §5 does not hold)",
                m.p
            )));
        }
        if m.b_r.is_empty() {
            return Err(ConfigError(
                "config field `motor.b_r` = []: give at least the fundamental radial field in T"
                    .into(),
            ));
        }
        for (i, b) in m.b_r.iter().enumerate() {
            finite(&format!("motor.b_r[{i}]"), *b, "T")?;
        }
        for (i, b) in m.b_t.iter().enumerate() {
            finite(&format!("motor.b_t[{i}]"), *b, "T")?;
        }
        finite("motor.b_ar", m.b_ar, "T")?;
        finite("motor.phi_ar", m.phi_ar, "rad")?;
        non_negative("motor.e_dyn", m.e_dyn, "m")?;
        if m.e_dyn >= 0.5 * m.g_0 {
            return Err(ConfigError(format!(
                "config field `motor.e_dyn` = {}: must be below half the magnetic gap g_0 = {} m",
                m.e_dyn, m.g_0
            )));
        }
        positive("motor.r_w", m.r_w, "m")?;
        if !(16..=65536).contains(&m.quadrature_points) {
            return Err(ConfigError(format!(
                "config field `motor.quadrature_points` = {}: must be in 16..=65536",
                m.quadrature_points
            )));
        }

        let k_e = crate::umf::Umf::new(m).k_e();
        if !(k_e < v.k_bea) {
            return Err(ConfigError(format!(
                "config field `vehicle.k_bea` = {}: must exceed the UMF stiffness k_e = {k_e:.4e} N/m \
                 of [motor]; otherwise the net bearing stiffness k_bea − k_e ≤ 0 and the \
                 stator/rotor mode is unstable (raise k_bea or weaken the motor field b_r)",
                v.k_bea
            )));
        }

        let r = &self.road;
        match r.g_d_n0 {
            Some(g) => positive("road.g_d_n0", g, "m³")?,
            None => {
                if iso8608_class(&r.class).is_none() {
                    return Err(ConfigError(format!(
                        "config field `road.class` = {:?}: must be an ISO 8608 class letter A..H \
                         (or set road.g_d_n0 in m³)",
                        r.class
                    )));
                }
            }
        }
        positive("road.n_0", r.n_0, "1/m")?;
        positive("road.n_00", r.n_00, "1/m")?;
        positive("road.coherence.a", r.coherence.a, "-")?;
        positive("road.coherence.w", r.coherence.w, "-")?;
        non_negative("road.coherence.p", r.coherence.p, "-")?;
        positive("road.coherence.n_c", r.coherence.n_c, "1/m")?;

        let s = &self.scenario;
        positive("scenario.random.v_kmh", s.random.v_kmh, "km/h")?;
        positive("scenario.random.duration", s.random.duration, "s")?;
        positive("scenario.bump.v_kmh", s.bump.v_kmh, "km/h")?;
        positive("scenario.bump.duration", s.bump.duration, "s")?;
        non_negative("scenario.bump.t_0", s.bump.t_0, "s")?;
        positive("scenario.bump.l_b", s.bump.l_b, "m")?;
        finite("scenario.bump.h_b", s.bump.h_b, "m")?;

        let c = &self.control;
        non_negative("control.c_sky", c.c_sky, "N·s/m")?;
        positive("control.u_ref", c.u_ref, "N")?;
        match c.preview {
            super::PreviewMode::Ahead if !(c.preview_ahead_s > 0.0 && c.preview_ahead_s <= 1.0) => {
                return Err(ConfigError(format!(
                    "config field `control.preview_ahead_s` = {}: with preview = \"ahead\" the look-ahead must be in (0, 1] s (0 is preview = \"wheelbase\")",
                    c.preview_ahead_s
                )));
            }
            super::PreviewMode::Ahead => {}
            _ if c.preview_ahead_s != 0.0 => {
                return Err(ConfigError(format!(
                    "config field `control.preview_ahead_s` = {}: a look-ahead needs preview = \"ahead\" (preview is \"{}\"); set both or drop preview_ahead_s",
                    c.preview_ahead_s,
                    c.preview.name()
                )));
            }
            _ => {}
        }

        let e = &self.evaluator;
        positive("evaluator.dt", e.dt, "s")?;
        for (name, dur) in [
            ("scenario.random.duration", s.random.duration),
            ("scenario.bump.duration", s.bump.duration),
        ] {
            if e.dt * 10.0 > dur {
                return Err(ConfigError(format!(
                    "config field `evaluator.dt` = {}: must be at most a tenth of {name} = {dur} s",
                    e.dt
                )));
            }
            if dur / e.dt > 5.0e7 {
                return Err(ConfigError(format!(
                    "config field `{name}` = {dur}: more than 5e7 time steps of dt = {} s",
                    e.dt
                )));
            }
        }
        positive("evaluator.f_min", e.f_min, "Hz")?;
        positive("evaluator.f_max", e.f_max, "Hz")?;
        if e.f_max <= e.f_min * 10.0 {
            return Err(ConfigError(format!(
                "config field `evaluator.f_max` = {}: must exceed 10 × evaluator.f_min = {} Hz",
                e.f_max,
                10.0 * e.f_min
            )));
        }
        if !(5..=2000).contains(&e.points_per_decade) {
            return Err(ConfigError(format!(
                "config field `evaluator.points_per_decade` = {}: must be in 5..=2000",
                e.points_per_decade
            )));
        }
        if e.kind == EvaluatorKind::Stationary && e.scenario == ScenarioKind::Bump {
            return Err(ConfigError(
                "config field `evaluator.kind` = \"stationary\": the stationary evaluator applies to \
                 the random road only; use kind = \"time\" with scenario = \"bump\""
                    .into(),
            ));
        }

        let f = &self.fitness;
        for (j, w) in f.w.iter().enumerate() {
            non_negative(&format!("fitness.w[{j}]"), *w, "-")?;
        }
        if f.w.iter().chain(&f.w_comfort).all(|w| *w == 0.0) {
            return Err(ConfigError(
                "config field `fitness.w`: at least one weight must be > 0".into(),
            ));
        }
        for (j, c) in f.c.iter().enumerate() {
            positive(&format!("fitness.c[{j}]"), *c, "-")?;
        }
        for (j, name) in crate::comfort::COMFORT_NAMES.iter().enumerate() {
            let (w, c) = (f.w_comfort[j], f.c_comfort[j]);
            non_negative(&format!("fitness.w.{name}"), w, "-")?;
            if !(c > 0.0) {
                return Err(ConfigError(format!(
                    "config field `fitness.c.{name}` = {c}: must be > 0 (or absent: no cap)"
                )));
            }
            if w > 0.0 && !c.is_finite() {
                return Err(ConfigError(format!(
                    "config field `fitness.w.{name}` = {w}: a weighted index needs a cap, because \
                     the penalty ranks infeasible designs above the largest feasible H, Σ w_j c_j; \
                     set `fitness.c.{name}` (e.g. c = {{ {name} = 1.2 }})"
                )));
            }
        }
        positive("fitness.w_min", f.w_min, "-")?;
        positive("fitness.w_max", f.w_max, "-")?;
        if f.w_max <= f.w_min {
            return Err(ConfigError(format!(
                "config field `fitness.w_max` = {}: must exceed fitness.w_min = {}",
                f.w_max, f.w_min
            )));
        }
        if !(f.min_disk_margin.is_finite() && (0.0..2.0).contains(&f.min_disk_margin)) {
            return Err(ConfigError(format!(
                "config field `fitness.min_disk_margin` = {}: a disk margin α in [0, 2) (0 = off; \
                 2/3 is ±6 dB and ±36.9° at every actuator at once)",
                f.min_disk_margin
            )));
        }

        self.validate_conditions()?;
        self.uncertainty.validate(&self.parameter_names())?;

        let a = &self.actuator;
        for (name, val, unit) in [
            ("actuator.f_rms_max", a.f_rms_max, "N, 0 = no limit"),
            ("actuator.f_peak_max", a.f_peak_max, "N, 0 = no limit"),
            ("actuator.rate_rms_max", a.rate_rms_max, "N/s, 0 = no limit"),
            ("actuator.power_max", a.power_max, "W, 0 = no limit"),
            ("actuator.f_sat", a.f_sat, "N"),
            ("actuator.bandwidth_hz", a.bandwidth_hz, "Hz, 0 = ideal"),
        ] {
            non_negative(name, val, unit)?;
        }
        if a.saturate && a.f_sat <= 0.0 {
            return Err(ConfigError(format!(
                "config field `actuator.f_sat` = {}: saturate = true needs the force limit f_sat > 0 (N)",
                a.f_sat
            )));
        }
        self.sensing.validate()?;
        if !self.sensing.tune.is_empty() && self.control.controller != super::ControlLaw::Lqg {
            return Err(ConfigError(
                "config field `sensing.tune`: the filter's knobs are design variables only of an \
                 output-feedback design; set [control] controller = \"lqg\" or drop sensing.tune"
                    .into(),
            ));
        }
        if self.control.controller == super::ControlLaw::Lqg
            && a.rate_rms_max > 0.0
            && a.bandwidth_hz == 0.0
        {
            return Err(ConfigError(
                "config field `actuator.rate_rms_max`: with controller = \"lqg\" and an ideal actuator the force rate has a white-noise part (infinite RMS); set actuator.bandwidth_hz > 0 or drop the rate limit".into(),
            ));
        }
        if !self.control.preview.is_none() && a.rate_rms_max > 0.0 && a.bandwidth_hz == 0.0 {
            return Err(ConfigError(
                "config field `actuator.rate_rms_max`: with road preview and an ideal actuator the command follows the road height ahead directly, so its rate has no finite RMS; set actuator.bandwidth_hz > 0 or drop the rate limit".into(),
            ));
        }
        if a.bandwidth_hz > 0.0 && a.bandwidth_hz < 0.01 {
            return Err(ConfigError(format!(
                "config field `actuator.bandwidth_hz` = {}: must be 0 (ideal) or >= 0.01 Hz",
                a.bandwidth_hz
            )));
        }

        Ok(())
    }
}

fn finite(name: &str, v: f64, unit: &str) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError(format!(
            "config field `{name}` = {v}: must be a finite number ({unit})"
        )))
    }
}

fn positive(name: &str, v: f64, unit: &str) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError(format!(
            "config field `{name}` = {v}: must be a finite number > 0 ({unit})"
        )))
    }
}

fn non_negative(name: &str, v: f64, unit: &str) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError(format!(
            "config field `{name}` = {v}: must be a finite number >= 0 ({unit})"
        )))
    }
}
