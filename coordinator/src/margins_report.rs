//! Stability margins as a report shows them (docs/model.md §14): the JSON layout of every
//! export and report, and the text lines of a table.

use hmas_model::margins::design::DesignMargins;
use hmas_model::margins::{LoopMargins, Margin, ProfilePoint, VEHICLE_ALPHA};
use serde_json::{json, Value};

/// Finite numbers as numbers, the rest (an infinite gain margin, the frequency of an unstable
/// loop) as null.
fn finite(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else {
        Value::Null
    }
}

/// `{"alpha", "gm_db", "pm_deg", "f_hz"}` (gm_db null: infinite).
pub fn margin_json(m: &Margin) -> Value {
    json!({
        "alpha": finite(m.alpha),
        "gm_db": m.gm_db().map_or(Value::Null, finite),
        "pm_deg": finite(m.pm_deg()),
        "f_hz": finite(m.f_hz),
    })
}

fn loop_json(l: &LoopMargins, names: &[String]) -> Value {
    let loops: Vec<Value> = l
        .margins
        .loops
        .iter()
        .enumerate()
        .map(|(i, m)| {
            let mut v = margin_json(m);
            if let Some(n) = names.get(i) {
                v["channel"] = json!(n);
            }
            v
        })
        .collect();
    json!({
        "stable": l.stable,
        "multiloop": margin_json(&l.margins.multiloop),
        "unstructured": margin_json(&l.margins.unstructured),
        "loops": loops,
    })
}

/// The input channels' names.
pub const INPUTS: [&str; 4] = ["F_u1", "F_u2", "F_u3", "F_u4"];

/// `{"input": {...}, "output": {...}}` (output for an output-feedback design only), plus the
/// sample time of a sampled loop.
pub fn margins_json(d: &DesignMargins) -> Value {
    let inputs: Vec<String> = INPUTS.iter().map(|s| s.to_string()).collect();
    let mut v = json!({ "input": loop_json(&d.input, &inputs) });
    if let Some(o) = &d.output {
        v["output"] = loop_json(o, &d.sensors);
    }
    if d.dt > 0.0 {
        v["sample_rate_hz"] = json!(1.0 / d.dt);
    }
    v["meets_vehicle_requirement"] = json!(d.alpha() >= VEHICLE_ALPHA);
    v
}

/// `α 0.438 (±3.9 dB, ±24.7°) at 0.138 Hz`.
pub fn margin_text(m: &Margin) -> String {
    if m.alpha == 0.0 && m.f_hz.is_nan() {
        return "0 (unstable)".into();
    }
    let gm = m.gm_db().map_or("∞ dB".to_string(), |g| {
        if g < 0.1 {
            format!("{g:.2e} dB")
        } else {
            format!("{g:.1} dB")
        }
    });
    format!(
        "{} (±{gm}, ±{:.1}°) at {}",
        alpha_text(m.alpha),
        m.pm_deg(),
        hz(m.f_hz)
    )
}

/// α with three decimals, or in scientific notation when that would read 0.000.
pub fn alpha_text(a: f64) -> String {
    if a != 0.0 && a.abs() < 0.01 {
        format!("{a:.2e}")
    } else {
        format!("{a:.3}")
    }
}

fn hz(f: f64) -> String {
    if f == 0.0 {
        "0 Hz".into()
    } else if f < 0.01 {
        format!("{f:.2e} Hz")
    } else {
        format!("{f:.3} Hz")
    }
}

/// The lines of one design: multiloop, unstructured, loop at a time; and at the sensors for an
/// output-feedback design.
pub fn margins_lines(title: &str, d: &DesignMargins) -> Vec<String> {
    let verdict = if d.alpha() >= VEHICLE_ALPHA {
        "meets ±6 dB/±36.9° at all inputs at once"
    } else {
        "below the vehicle requirement α ≥ 2/3 (±6 dB, ±36.9° at all inputs at once)"
    };
    let mut out = vec![format!(
        "{title}: multiloop disk margin at the plant input {}; {verdict}",
        margin_text(&d.input.margins.multiloop)
    )];
    let i = &d.input.margins;
    if !i.loops.is_empty() {
        out.push(format!(
            "  unstructured bound {}; loop at a time {}",
            margin_text(&i.unstructured),
            i.loops
                .iter()
                .zip(INPUTS)
                .map(|(m, n)| format!("{n} {}", alpha_text(m.alpha)))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if let Some(o) = &d.output {
        out.push(format!(
            "  at the sensors: multiloop {}; weakest loop {}",
            margin_text(&o.margins.multiloop),
            o.margins
                .loops
                .iter()
                .zip(&d.sensors)
                .min_by(|a, b| a.0.alpha.total_cmp(&b.0.alpha))
                .map_or("—".into(), |(m, n)| format!(
                    "{n} {}",
                    alpha_text(m.alpha)
                ))
        ));
    }
    out
}

/// The figure of a design's disk margins over frequency at the plant input: the multiloop
/// α(f) (μ bound), each actuator's loop-at-a-time α_i(f), and the vehicle requirement.
pub fn margin_figure(design: &str, law: &str, profile: &[ProfilePoint]) -> crate::plot::Figure {
    let mut series = vec![(
        "all four actuators at once (multiloop, mu bound)".to_string(),
        profile.iter().map(|p| (p.f_hz, p.multiloop)).collect(),
    )];
    for (i, name) in hmas_model::model::CONTROL_NAMES.iter().enumerate() {
        series.push((
            format!("{name} alone (loop at a time)"),
            profile
                .iter()
                .filter_map(|p| p.loops.get(i).map(|a| (p.f_hz, *a)))
                .collect(),
        ));
    }
    if let (Some(a), Some(b)) = (profile.first(), profile.last()) {
        series.push((
            "requirement 2/3 (+-6 dB, +-36.9 deg at all inputs at once)".into(),
            vec![(a.f_hz, VEHICLE_ALPHA), (b.f_hz, VEHICLE_ALPHA)],
        ));
    }
    crate::plot::Figure {
        file_stem: "margins".into(),
        title: format!(
            "{design} ({law}): symmetric disk margin at the plant input over frequency (design plant)"
        ),
        x_label: "frequency (Hz)".into(),
        y_label: "disk margin alpha".into(),
        axes: crate::plot::Axes::LogLog,
        band: None,
        series,
        thin_from: None,
    }
}
