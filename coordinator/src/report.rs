//! Tables and machine-readable documents of results: the paper's Tables 3/4 layout, gains.
//! Pure formatting: strings and JSON values, no I/O.

use faer::Mat;
use hmas_model::actuator::ActuatorSheet;
use hmas_model::comfort::{COMFORT_NAMES, COMFORT_UNITS};
use hmas_model::compare::Comparison;
use hmas_model::config::{Knob, ScenarioKind, N_OUT};
use hmas_model::control::Weights;
use hmas_model::margins::design::DesignMargins;
use hmas_model::model::{state_names_of, CONTROL_NAMES, OUTPUT_NAMES, OUTPUT_UNITS};
use serde_json::{json, Value};

/// Scientific or fixed notation with 5 significant digits, as the paper prints RMS values.
pub fn num(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.is_nan() {
        "n/a".into() // not available, e.g. an LQG loop's force rate with an ideal actuator
    } else if !v.is_finite() {
        format!("{v}")
    } else if v.abs() >= 1e-2 && v.abs() < 1e5 {
        let digits = (4 - v.abs().log10().floor() as i32).max(0) as usize;
        format!("{v:.digits$}")
    } else {
        format!("{v:.4e}")
    }
}

fn scenario_title(c: &Comparison) -> String {
    let road = match c.scenario {
        ScenarioKind::Random => "random road",
        ScenarioKind::Bump => "speed bump",
    };
    let how = match c.evaluator {
        hmas_model::config::EvaluatorKind::Stationary => {
            "stationary RMS (frequency domain, infinite horizon)"
        }
        hmas_model::config::EvaluatorKind::Time => "time-domain RMS over the run",
    };
    format!("{road}: {how}")
}

/// A column's title: the weights' columns take the caller's title ("LQR (GA)", and "LQG (GA)"
/// for the same gain on the filter's estimate).
pub fn column_title(k: hmas_model::control::ControllerKind, weights_title: &str) -> String {
    use hmas_model::control::ControllerKind as K;
    match k {
        K::LqrWeights => weights_title.to_string(),
        K::LqgWeights if weights_title.contains("LQR") => weights_title.replace("LQR", "LQG"),
        K::LqgWeights => format!("LQG: {weights_title}"),
        K::PreviewWeights => format!("{weights_title}+preview"),
        K::LqgPreviewWeights => format!("{}+preview", column_title(K::LqgWeights, weights_title)),
        K::IdealPreviewWeights => format!(
            "{}+ideal preview",
            column_title(K::LqgWeights, weights_title)
        ),
        _ => k.title().to_string(),
    }
}

/// H of column `k` as the fitness scores it (`None` for a failed evaluation or the bump).
fn column_h(c: &Comparison, k: usize) -> Option<f64> {
    c.scores
        .get(k)
        .filter(|s| s.0.status == hmas_model::evaluator::Status::Ok)
        .map(|s| s.0.h)
}

/// Column `b` against column `a`: H, and each excited index's RMS ratio − 1 (and with
/// `forces`, each actuator force's).
fn price_lines(c: &Comparison, (i, j): (usize, usize), head: &str, forces: bool) -> String {
    let (a, b) = (&c.columns[i], &c.columns[j]);
    let mut out = match (column_h(c, i), column_h(c, j)) {
        (Some(x), Some(y)) => format!(
            "{head}: H {x:.4} → {y:.4} ({:+.2} %)\n",
            100.0 * (y / x - 1.0)
        ),
        _ => format!("{head}:\n"),
    };
    let cells: Vec<String> = (0..N_OUT)
        .filter(|&k| a.rms.y[k] > 0.0)
        .map(|k| {
            format!(
                "{} {:+.1}%",
                OUTPUT_NAMES[k],
                100.0 * (b.rms.y[k] / a.rms.y[k] - 1.0)
            )
        })
        .collect();
    out.push_str(&format!("  RMS: {}\n", cells.join(", ")));
    if forces {
        let cells: Vec<String> = (0..a.rms.u.len())
            .map(|k| format!("F_u{} {:.1} → {:.1} N", k + 1, a.rms.u[k], b.rms.u[k]))
            .collect();
        out.push_str(&format!("  force RMS: {}\n", cells.join(", ")));
    }
    out
}

/// What estimating the road costs an LQG design with wheelbase preview (docs/model.md §11g):
/// its feedforward driven by the filter's road estimate against the same design's ideal
/// preview (the true road), and what the estimated preview still gains over none.
pub fn estimation_price(c: &Comparison, weights_title: &str) -> String {
    use hmas_model::control::ControllerKind as K;
    let mut out = String::new();
    let pos = |k| c.columns.iter().position(|col| col.kind == k);
    for (none, est, ideal) in [
        (K::LqgBryson, K::LqgPreviewBryson, K::IdealPreviewBryson),
        (K::LqgWeights, K::LqgPreviewWeights, K::IdealPreviewWeights),
    ] {
        let (Some(e), Some(i)) = (pos(est), pos(ideal)) else {
            continue;
        };
        if out.is_empty() {
            out.push_str(&format!(
                "== the price of estimation ({}): the feedforward from the filter's road estimate \
                 against ideal preview (the true road), same design ==\n",
                scenario_title(c)
            ));
        }
        let title = |k| column_title(k, weights_title);
        out.push_str(&price_lines(
            c,
            (i, e),
            &format!("{} → {}", title(ideal), title(est)),
            true,
        ));
        if let Some(n) = pos(none) {
            out.push_str(&price_lines(
                c,
                (n, e),
                &format!("{} → {}", title(none), title(est)),
                true,
            ));
        }
    }
    out
}

/// What the sensors cost: each LQG column against the full-state LQR with the same gain, per
/// index (RMS ratio − 1) and in H (the fitness, aggregated over the conditions).
pub fn sensors_price(c: &Comparison, weights_title: &str) -> String {
    use hmas_model::control::ControllerKind as K;
    let mut out = String::new();
    for why in &c.lqg_unavailable {
        out.push_str(&format!("LQG column left out: {why}\n"));
    }
    for (lqr, lqg) in [(K::LqrBryson, K::LqgBryson), (K::LqrWeights, K::LqgWeights)] {
        let pos = |k| c.columns.iter().position(|col| col.kind == k);
        let (Some(i), Some(j)) = (pos(lqr), pos(lqg)) else {
            continue;
        };
        if out.is_empty() {
            out.push_str(&format!(
                "== the price of the sensors ({}): LQG against full-state LQR, same gain ==\n",
                scenario_title(c)
            ));
        }
        let head = format!(
            "{} → {}",
            column_title(lqr, weights_title),
            column_title(lqg, weights_title)
        );
        out.push_str(&price_lines(c, (i, j), &head, false));
    }
    out
}

/// The comparison as a text table: RMS and improvement against passive, then the forces.
pub fn comparison_table(c: &Comparison) -> String {
    comparison_table_titled(c, "LQR (weights)")
}

/// The table with the title of the LQR-with-weights column (e.g. "LQR (GA)"); with several
/// operating conditions, one table per condition and a summary of H in each.
pub fn comparison_table_titled(c: &Comparison, weights_title: &str) -> String {
    if c.conditions.is_empty() {
        let mut out = columns_table(&scenario_title(c), &c.columns, weights_title);
        out.push_str(&sensors_price(c, weights_title));
        out.push_str(&estimation_price(c, weights_title));
        out.push_str(&margins_section(c, weights_title));
        out.push_str(&uncertainty_section(c, weights_title));
        out.push_str(&validity_section(c));
        return out;
    }
    let mut out = String::new();
    for (i, (cond, cols)) in c.conditions.iter().enumerate() {
        let head = format!(
            "{} — condition {}: {}",
            scenario_title(c),
            i + 1,
            condition_label(cond)
        );
        out.push_str(&columns_table(&head, cols, weights_title));
        out.push('\n');
    }
    if !c.scores.is_empty() {
        out.push_str(&conditions_summary(c, weights_title));
    }
    out.push_str(&sensors_price(c, weights_title));
    out.push_str(&estimation_price(c, weights_title));
    out.push_str(&margins_section(c, weights_title));
    out.push_str(&uncertainty_section(c, weights_title));
    out.push_str(&validity_section(c));
    out
}

/// The designs over the plants of `[uncertainty]` (docs/model.md §11f): unstable samples, the
/// largest closed-loop real part, the smallest margin, the worst sample and the largest ratio of
/// each index to the unperturbed plant.
pub fn uncertainty_section(c: &Comparison, weights_title: &str) -> String {
    if c.uncertainty.is_empty() {
        return String::new();
    }
    let ranges: Vec<String> = c
        .uncertainty_ranges
        .iter()
        .map(|(n, r)| format!("{n} ±{:.0} %", 100.0 * r))
        .collect();
    let mut out = format!(
        "\nParameter uncertainty ({}; {} uncertain plants; use = \"{}\"), the controller not redesigned:\n",
        ranges.join(", "),
        c.uncertainty[0].samples,
        c.uncertainty_use
    );
    for (col, u) in c.columns.iter().zip(&c.uncertainty) {
        if col.kind == hmas_model::control::ControllerKind::Passive {
            continue;
        }
        let worst = u.worst.as_ref().map_or(String::new(), |(p, f)| {
            format!(
                "; worst sample: payload {p} kg, {}",
                f.iter()
                    .map(|(n, x)| format!("{n} ×{x:.3}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        });
        let ratio = if u.unstable == u.samples {
            "none: no sample is stable".to_string()
        } else {
            OUTPUT_NAMES
                .iter()
                .zip(&u.worst_ratio)
                .map(|(n, r)| format!("{n} {r:.3}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        out.push_str(&format!(
            "  {}: {} of {} unstable, max Re {:.4}, smallest multiloop α {}{worst}\n    largest ratio to the unperturbed plant (stable samples): {ratio}\n",
            column_title(col.kind, weights_title),
            u.unstable,
            u.samples,
            u.max_re,
            crate::margins_report::alpha_text(u.min_alpha)
        ));
    }
    out
}

/// Per controller, the index of the condition with the smallest multiloop margin and its
/// margins (the nominal column without conditions).
pub fn worst_margins(c: &Comparison, ci: usize) -> (Option<usize>, &DesignMargins) {
    if c.conditions.is_empty() {
        return (None, &c.columns[ci].margins);
    }
    let (i, cols) = c
        .conditions
        .iter()
        .map(|(_, cols)| cols)
        .enumerate()
        .min_by(|a, b| a.1[ci].margins.alpha().total_cmp(&b.1[ci].margins.alpha()))
        .expect("a comparison with conditions has at least one");
    (Some(i), &cols[ci].margins)
}

/// The stability margins of every compared design (docs/model.md §14); with several
/// conditions, each design's worst condition, named.
pub fn margins_section(c: &Comparison, weights_title: &str) -> String {
    let mut out = String::from(
        "\nStability margins (symmetric disk margins, loop broken at the forces the plant receives):\n",
    );
    for (ci, col) in c.columns.iter().enumerate() {
        if col.kind == hmas_model::control::ControllerKind::Passive {
            continue;
        }
        let (at, m) = worst_margins(c, ci);
        let mut title = column_title(col.kind, weights_title);
        if let Some(i) = at {
            title = format!(
                "{title} (worst of {} conditions: condition {}, {})",
                c.conditions.len(),
                i + 1,
                condition_label(&c.conditions[i].0)
            );
        }
        for l in crate::margins_report::margins_lines(&title, m) {
            out.push_str(&format!("  {l}\n"));
        }
    }
    out
}

/// `72 km/h, G_d 2.56e-4 m³, +350 kg`.
pub fn condition_label(c: &hmas_model::config::Condition) -> String {
    format!(
        "{} km/h, G_d(n0) {:.3e} m³, payload {} kg, weight {}",
        c.v_kmh, c.g_d_n0, c.payload, c.weight
    )
}

/// H of every controller in every condition (as the fitness counts it), its aggregate and
/// whether it meets every cap everywhere.
pub fn conditions_summary(c: &Comparison, weights_title: &str) -> String {
    let title = |k| column_title(k, weights_title);
    let (w0, wc) = (44, 24);
    let mut out = format!("== {}: H in each condition ==\n", scenario_title(c));
    out.push_str(&format!("{:<w0$}", "condition"));
    for col in &c.columns {
        out.push_str(&format!("{:>wc$}", title(col.kind)));
    }
    out.push('\n');
    let cell = |o: &hmas_model::evaluator::Outcome| {
        if o.status == hmas_model::evaluator::Status::Ok {
            format!("{:.4}{}", o.h, if o.feasible { "" } else { " *" })
        } else {
            "unstable".to_string()
        }
    };
    for (i, (cond, _)) in c.conditions.iter().enumerate() {
        let label = format!("{} km/h, +{} kg", cond.v_kmh, cond.payload);
        out.push_str(&format!("{label:<w0$}"));
        for (agg, each) in &c.scores {
            let v = each.get(i).map(cell).unwrap_or_else(|| cell(agg));
            out.push_str(&format!("{v:>wc$}"));
        }
        out.push('\n');
    }
    out.push_str(&format!("{:<w0$}", "aggregate H"));
    for (agg, _) in &c.scores {
        out.push_str(&format!("{:>wc$}", cell(agg)));
    }
    out.push_str("\n*: beyond a cap or a limit in that condition (infeasible); unstable: the gain does not stabilise some condition's plant\n");
    out
}

/// One table of the columns at one condition.
fn columns_table(
    head: &str,
    columns: &[hmas_model::compare::Column],
    weights_title: &str,
) -> String {
    let mut out = String::new();
    out.push_str(&format!("== {head} ==\n"));
    let w0 = 22;
    // 24 characters a column, wider when a title needs it (a space before the longest).
    let wc = columns
        .iter()
        .map(|col| column_title(col.kind, weights_title).chars().count() + 1)
        .fold(24, usize::max);
    out.push_str(&format!("{:<w0$}", "index (unit)"));
    for col in columns {
        let t = column_title(col.kind, weights_title);
        out.push_str(&format!("{t:>wc$}"));
    }
    out.push('\n');
    for j in 0..N_OUT {
        let label = format!("{} ({})", OUTPUT_NAMES[j], OUTPUT_UNITS[j]);
        out.push_str(&format!("{label:<w0$}"));
        for (i, col) in columns.iter().enumerate() {
            let cell = if i == 0 {
                num(col.rms.y[j])
            } else if columns[0].rms.y[j] == 0.0 {
                format!("{} (   -   )", num(col.rms.y[j]))
            } else {
                format!("{} ({:+.2}%)", num(col.rms.y[j]), col.improvement[j])
            };
            out.push_str(&format!("{cell:>wc$}"));
        }
        out.push('\n');
    }
    for (i, name) in COMFORT_NAMES.iter().enumerate() {
        let label = format!("{name} ({})", COMFORT_UNITS[i]);
        out.push_str(&format!("{label:<w0$}"));
        for (k, col) in columns.iter().enumerate() {
            let v = col.comfort.values[i];
            let cell = if k == 0 {
                num(v)
            } else if columns[0].comfort.values[i] == 0.0 {
                format!("{} (   -   )", num(v))
            } else {
                format!("{} ({:+.2}%)", num(v), col.comfort_improvement[i])
            };
            out.push_str(&format!("{cell:>wc$}"));
        }
        out.push('\n');
    }
    out.push_str("improvement: (passive − RMS)/passive, positive = better; 0 (-): not excited by this road\n");
    if columns.iter().any(|col| col.unsaturated.is_some()) {
        // What the force limit costs: the same runs without it.
        for (j, name) in OUTPUT_NAMES.iter().enumerate() {
            let label = format!("{name} linear");
            out.push_str(&format!("{label:<w0$}"));
            for col in columns {
                let cell = match &col.unsaturated {
                    Some(u) => num(u.y[j]),
                    None => "-".into(),
                };
                out.push_str(&format!("{cell:>wc$}"));
            }
            out.push('\n');
        }
        out.push_str(
            "saturated: the index rows above apply clip(F_cmd, ±f_sat); the `linear` rows are the \
             same runs without the limit\n",
        );
    }
    out.push_str(
        "*_wk, *_we: ISO 2631-1 frequency-weighted RMS at the centre of mass; comfort_av: the \
         overall value (roll × 0.63, pitch × 0.4 m/rad)\n",
    );
    for (i, name) in CONTROL_NAMES.iter().enumerate() {
        let label = format!("{name} (N)");
        out.push_str(&format!("{label:<w0$}"));
        for col in columns {
            out.push_str(&format!("{:>wc$}", num(col.rms.u[i])));
        }
        out.push('\n');
    }
    out.push_str("F_u: RMS of the actuator forces (not part of H)\n");
    // The actuator sheet: per corner, in the columns' order; peaks 3σ (stationary) or the
    // run's largest |F_u| (time domain).
    type PerCorner = fn(&ActuatorSheet) -> [f64; 4];
    let rows: [(&str, PerCorner); 4] = [
        ("peak", |a| a.force_peak),
        ("rate RMS (N/s)", |a| a.rate_rms),
        ("P_net (W)", |a| a.power_net),
        ("P_pos (W)", |a| a.power_pos),
    ];
    for (what, get) in rows {
        for (i, name) in CONTROL_NAMES.iter().enumerate() {
            let label = if what == "peak" {
                format!("{name} peak (N)")
            } else {
                format!("{name} {what}")
            };
            out.push_str(&format!("{label:<w0$}"));
            for col in columns {
                out.push_str(&format!("{:>wc$}", num(get(&col.actuators)[i])));
            }
            out.push('\n');
        }
    }
    for (what, get) in [
        (
            "P_net total (W)",
            hmas_model::actuator::ActuatorSheet::power_net_total as fn(&_) -> f64,
        ),
        (
            "P_pos total (W)",
            hmas_model::actuator::ActuatorSheet::power_pos_total,
        ),
    ] {
        out.push_str(&format!("{what:<w0$}"));
        for col in columns {
            out.push_str(&format!("{:>wc$}", num(get(&col.actuators))));
        }
        out.push('\n');
    }
    out.push_str(
        "actuators: peak 3σ (stationary) or max |F_u| (time domain); power p = F_u × stroke \
         velocity, P_net its mean (ideal recovery), P_pos the mean of its positive part\n",
    );
    out
}

/// Values of the 11 indices and the ISO ones (RMS or ratios), keyed by name.
fn by_name(r: &[f64; N_OUT], c: &[f64; 4]) -> serde_json::Map<String, Value> {
    OUTPUT_NAMES
        .iter()
        .zip(r)
        .chain(COMFORT_NAMES.iter().zip(c))
        .map(|(n, v)| ((*n).to_string(), json!(v)))
        .collect()
}

/// One condition of one controller: the condition, its RMS values (the column) and the
/// fitness's ratios and H there (`null` when the gain does not stabilise that plant).
fn condition_json(
    cond: &hmas_model::config::Condition,
    col: &hmas_model::compare::Column,
    o: Option<&hmas_model::evaluator::Outcome>,
) -> Value {
    let o = o.filter(|o| o.status == hmas_model::evaluator::Status::Ok);
    let rms = by_name(&col.rms.y, &col.comfort.values);
    let mut v = json!({
        "v_kmh": cond.v_kmh,
        "payload": cond.payload,
        "g_d_n0": cond.g_d_n0,
        "weight": cond.weight,
        "rms": rms,
        "ratios": o.map(|o| Value::Object(by_name(&o.ratios, &o.comfort_ratios))).unwrap_or(Value::Null),
        "h": o.map(|o| json!(o.h)).unwrap_or(Value::Null),
        "feasible": o.is_some_and(|o| o.feasible),
        "force_rms": col.rms.u.to_vec(),
        "margins": crate::margins_report::margins_json(&col.margins),
    });
    merge(&mut v, actuator_json(&col.actuators));
    v
}

/// The actuator sheet's keys of the CLI contract.
fn actuator_json(a: &ActuatorSheet) -> Value {
    json!({
        "force_peak": a.force_peak.to_vec(),
        "force_rate_rms": a.rate_rms.to_vec(),
        "power_net": a.power_net.to_vec(),
        "power_pos": a.power_pos.to_vec(),
        "power_net_total": a.power_net_total(),
        "power_pos_total": a.power_pos_total(),
    })
}

/// Adds the keys of the object `more` to the object `v`.
fn merge(v: &mut Value, more: Value) {
    if let (Value::Object(a), Value::Object(b)) = (v, more) {
        a.extend(b);
    }
}

/// The comparison as JSON with the index and controller names of the CLI contract.
pub fn comparison_json(c: &Comparison) -> Value {
    let mut ctrls = serde_json::Map::new();
    let passive = &c.columns[0];
    for (ci, col) in c.columns.iter().enumerate() {
        // The 11 indices, then the ISO 2631-1 ones.
        let values = |col: &hmas_model::compare::Column| -> Vec<(String, f64, f64)> {
            (0..N_OUT)
                .map(|j| {
                    (
                        OUTPUT_NAMES[j].to_string(),
                        col.rms.y[j],
                        col.improvement[j],
                    )
                })
                .chain((0..COMFORT_NAMES.len()).map(|i| {
                    (
                        COMFORT_NAMES[i].to_string(),
                        col.comfort.values[i],
                        col.comfort_improvement[i],
                    )
                }))
                .collect()
        };
        let mine = values(col);
        let reference = values(passive);
        let rms: serde_json::Map<String, Value> =
            mine.iter().map(|(n, v, _)| (n.clone(), json!(v))).collect();
        let imp: serde_json::Map<String, Value> =
            mine.iter().map(|(n, _, i)| (n.clone(), json!(i))).collect();
        // Ratio to passive; an index the scenario does not excite has none (null).
        let ratios: serde_json::Map<String, Value> = mine
            .iter()
            .zip(&reference)
            .map(|((n, v, _), (_, p, _))| {
                let r = if *p > 0.0 { json!(v / p) } else { Value::Null };
                (n.clone(), r)
            })
            .collect();
        let mut entry = json!({
                "rms": rms,
                "ratios": ratios,
                "improvement_pct": imp,
                "force_rms": col.rms.u.to_vec(),
        });
        merge(&mut entry, actuator_json(&col.actuators));
        // The fitness's view: H and feasibility over the conditions, the aggregate ratios.
        // (On the bump, whose roll is not excited, there is no H: `null`.)
        let score = c.scores.get(ci);
        let agg = score.map(|s| &s.0);
        let ok = agg.is_some_and(|a| a.status == hmas_model::evaluator::Status::Ok);
        entry["h"] = agg.filter(|_| ok).map_or(Value::Null, |a| json!(a.h));
        entry["feasible"] = agg.map_or(Value::Null, |a| json!(ok && a.feasible));
        if !c.conditions.is_empty() {
            entry["ratios"] = match agg.filter(|_| ok) {
                Some(a) => Value::Object(by_name(&a.ratios, &a.comfort_ratios)),
                None => Value::Null,
            };
        }
        let per: Vec<Value> = if c.conditions.is_empty() {
            vec![condition_json(&c.condition0(), col, agg)]
        } else {
            c.conditions
                .iter()
                .enumerate()
                .map(|(i, (cond, cols))| {
                    condition_json(cond, &cols[ci], score.and_then(|s| s.1.get(i)))
                })
                .collect()
        };
        entry["conditions"] = Value::Array(per);
        // The worst condition's margins, labelled with that condition (0-based).
        let (at, worst) = worst_margins(c, ci);
        entry["margins"] = crate::margins_report::margins_json(worst);
        entry["margins"]["condition"] = at.map_or(json!(0), |i| json!(i));
        if let Some(u) = &col.unsaturated {
            entry["rms_unsaturated"] = Value::Object(
                (0..N_OUT)
                    .map(|j| (OUTPUT_NAMES[j].to_string(), json!(u.y[j])))
                    .collect(),
            );
            entry["force_rms_unsaturated"] = json!(u.u.to_vec());
        }
        if let Some(u) = c.uncertainty.get(ci) {
            entry["uncertainty"] = json!({
                "use": c.uncertainty_use,
                "samples": u.samples,
                "unstable": u.unstable,
                "max_re": u.max_re,
                "min_alpha": u.min_alpha,
                "worst_ratio": if u.unstable == u.samples {
                    Value::Null
                } else {
                    Value::Object(
                        OUTPUT_NAMES.iter().zip(&u.worst_ratio).map(|(n, r)| ((*n).to_string(), json!(r))).collect()
                    )
                },
                "worst_sample": u.worst.as_ref().map(|(p, f)| json!({
                    "payload": p,
                    "factors": Value::Object(f.iter().map(|(n, x)| (n.clone(), json!(x))).collect()),
                })),
            });
        }
        ctrls.insert(col.kind.name().to_string(), entry);
    }
    json!({
        "scenario": c.scenario.name(),
        "evaluator": c.evaluator.name(),
        "indices": OUTPUT_NAMES.iter().chain(&COMFORT_NAMES).collect::<Vec<_>>(),
        "units": OUTPUT_UNITS.iter().chain(&COMFORT_UNITS).collect::<Vec<_>>(),
        "controllers": ctrls,
        "bryson_weights": weights_json(&c.bryson),
        "validity": c.validity,
    })
}

/// The results that leave the model's validity (docs/model.md §6), as a block of the tables.
pub fn validity_section(c: &Comparison) -> String {
    if c.validity.is_empty() {
        return String::new();
    }
    let mut out = String::from(
        "\nOUTSIDE THE MODEL'S VALIDITY (the numbers above are the linear model's, not the car's):\n",
    );
    for l in &c.validity {
        out.push_str(&format!("  - {l}\n"));
    }
    out
}

/// The tied weights by name, `q` by their index, `r` by their force (`r1`..`r4`): the pairs
/// of best.json's and front.json's `tied_weights`.
pub fn tied_names(tie: &hmas_ga::WeightTie) -> Vec<[String; 2]> {
    let name = |i: usize| match i.checked_sub(N_OUT) {
        None => OUTPUT_NAMES[i].to_string(),
        Some(k) => format!("r{}", k + 1),
    };
    tie.pairs()
        .iter()
        .map(|&(a, b)| [name(a), name(b)])
        .collect()
}

/// The line a report and the terminal give a tied search (`None` untied): "weights tied left
/// = right ([ga] tie_left_right): e1 = e2, …, r3 = r4 (9 variables of 15)".
pub fn tie_line(tie: &hmas_ga::WeightTie) -> Option<String> {
    tie.is_tied().then(|| {
        let pairs: Vec<String> = tied_names(tie)
            .iter()
            .map(|[a, b]| format!("{a} = {b}"))
            .collect();
        format!(
            "weights tied left = right ([ga] tie_left_right): {} ({} weight variables of 15)",
            pairs.join(", "),
            tie.n_free()
        )
    })
}

/// Weights in the file format of `--weights`: {"q": [11], "r": [4]}.
pub fn weights_json(w: &Weights) -> Value {
    json!({ "q": w[..N_OUT].to_vec(), "r": w[N_OUT..].to_vec() })
}

/// The tuned filter knobs of a design: {"process_noise": σ_p, "input_noise": σ_u} (those tuned).
pub fn filter_json(tuned: &[(Knob, f64)]) -> Value {
    Value::Object(
        tuned
            .iter()
            .map(|(k, v)| (k.name().to_string(), json!(v)))
            .collect(),
    )
}

/// The filter knobs a weights document carries under `filter` (a best.json or a front design
/// of a run with `[sensing] tune`, or a controller export, whose `filter` also holds the
/// filter's matrices): the knobs present with a value > 0; empty when there are none.
pub fn parse_filter(v: &Value) -> Result<Vec<(Knob, f64)>, String> {
    let Some(f) = v.get("filter") else {
        return Ok(Vec::new());
    };
    let obj = f
        .as_object()
        .ok_or("`filter` must be an object {\"process_noise\": σ_p, \"input_noise\": σ_u}")?;
    let mut out = Vec::new();
    for k in Knob::ALL {
        let Some(x) = obj.get(k.name()) else {
            continue;
        };
        match x.as_f64() {
            // 0: the knob is off (a controller export of an untuned design).
            Some(0.0) => {}
            Some(x) if x.is_finite() && x > 0.0 => out.push((k, x)),
            _ => {
                return Err(format!(
                    "`filter.{}` = {x}: must be a finite number >= 0",
                    k.name()
                ))
            }
        }
    }
    Ok(out)
}

/// Parses a weights document {"q": [11 values], "r": [4 values]}, or any document that holds
/// one under `weights` (a run's `best.json`).
pub fn parse_weights(v: &Value) -> Result<Weights, String> {
    let v = match v.get("weights") {
        Some(w) if v.get("q").is_none() => w,
        _ => v,
    };
    let get = |key: &str, n: usize| -> Result<Vec<f64>, String> {
        let arr = v
            .get(key)
            .and_then(|x| x.as_array())
            .ok_or_else(|| format!("weights: missing array `{key}` ({n} positive numbers)"))?;
        if arr.len() != n {
            return Err(format!(
                "weights: `{key}` has {} values, expected {n}",
                arr.len()
            ));
        }
        arr.iter()
            .enumerate()
            .map(|(i, x)| {
                let f = x
                    .as_f64()
                    .ok_or_else(|| format!("weights: `{key}[{i}]` is not a number"))?;
                if f.is_finite() && f > 0.0 {
                    Ok(f)
                } else {
                    Err(format!(
                        "weights: `{key}[{i}]` = {f} must be a finite number > 0"
                    ))
                }
            })
            .collect()
    };
    let q = get("q", N_OUT)?;
    let r = get("r", 4)?;
    Ok(std::array::from_fn(|i| {
        if i < N_OUT {
            q[i]
        } else {
            r[i - N_OUT]
        }
    }))
}

pub fn mat_json(m: &Mat<f64>) -> Value {
    Value::Array(
        (0..m.nrows())
            .map(|i| json!((0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<_>>()))
            .collect(),
    )
}

pub fn poles_json(p: &[(f64, f64)]) -> Value {
    Value::Array(p.iter().map(|(re, im)| json!([re, im])).collect())
}

/// A labelled gain table: one row per control, one column per state.
pub fn gain_table(k: &Mat<f64>) -> String {
    let mut out = String::new();
    out.push_str(&format!("{:<6}", "K"));
    for s in state_names_of(k.ncols()) {
        out.push_str(&format!("{s:>12}"));
    }
    out.push('\n');
    for i in 0..k.nrows() {
        out.push_str(&format!("{:<6}", CONTROL_NAMES[i]));
        for j in 0..k.ncols() {
            out.push_str(&format!("{:>12.4e}", k[(i, j)]));
        }
        out.push('\n');
    }
    out
}

/// What a run's `report.md` shows.
pub struct RunSummary<'a> {
    pub dir: &'a std::path::Path,
    pub tables: &'a [String],
    pub figures: &'a [std::path::PathBuf],
    /// The best design's gain, or `None` when it could not be rebuilt (then `failures` says why).
    pub design: Option<&'a crate::export::Design>,
    /// What failed after the search (a comparison, a figure, the design): each one line.
    pub failures: &'a [String],
    /// What was checked of the workers' results and what was caught, one line each.
    pub integrity: &'a [String],
    pub state: &'a crate::evaluated::RunState,
    pub config_toml: &'a str,
    pub backend: &'a str,
    /// H of the passive suspension under the run's weights (Σ w_j).
    pub passive_h: f64,
    /// What the design does, index by index (see [`explain`]).
    pub explained: &'a [String],
    /// What the margin requirement costs in H (`crate::margin_price`), when there is one.
    pub margin_price: Vec<String>,
}

/// What a design does against the passive suspension, in a few lines: which indices improved,
/// which got worse, which sit on their cap (the active constraints of Eq. 35), and how to ask
/// for another trade-off. `c` are the caps of `[fitness] c`. The numbers follow the tables'
/// convention: the improvement over passive in %, positive when the RMS is lower.
pub fn explain(items: &[(&str, f64, f64)]) -> Vec<String> {
    let pct = |r: f64| improvement_text(r);
    let list = |pick: &dyn Fn(f64, f64) -> bool, show: &dyn Fn(&str, f64, f64) -> String| {
        items
            .iter()
            .filter(|(_, r, c)| pick(*r, *c))
            .map(|(n, r, c)| show(n, *r, *c))
            .collect::<Vec<String>>()
    };
    let better = list(&|r, _| r < 0.995, &|n, r, _| format!("{n} {}", pct(r)));
    let worse = list(&|r, _| r > 1.005, &|n, r, _| format!("{n} {}", pct(r)));
    let capped = list(
        &|r, c| r >= c * (1.0 - 5e-3) && r <= c * (1.0 + 5e-3),
        &|n, r, c| format!("{n} ({r:.3} of its cap {c})"),
    );
    let violated = list(&|r, c| r > c * (1.0 + 5e-3), &|n, r, c| {
        format!("{n} ({r:.3} > its cap {c})")
    });
    let line = |label: &str, items: &[String]| {
        let listed = if items.is_empty() {
            "none".to_string()
        } else {
            items.join(", ")
        };
        format!("{label}: {listed}")
    };
    let mut out = vec![
        line(
            "better than passive (improvement, + = lower RMS, as in the tables)",
            &better,
        ),
        line("worse than passive", &worse),
        line(
            "on or within 0.5 % of their caps (the active constraints)",
            &capped,
        ),
    ];
    if !violated.is_empty() {
        out.push(line(
            "beyond their caps (violated: the design is infeasible)",
            &violated,
        ));
    }
    if items
        .first()
        .is_some_and(|(n, r, _)| *n == "zs_acc" && *r > 1.0)
    {
        out.push(
            "this design spends ride comfort (zs_acc) to gain elsewhere: to put comfort first, \
             cap it below 1 (`[fitness] c = { zs_acc = ... }`), weigh it more in `[fitness] w`, \
             or tune for the ISO 2631-1 rating (examples/comfort.toml); how low a cap can go \
             with this car and its actuator limits is what `hmas pareto` shows (its front), \
             not a number this report has checked"
                .to_string(),
        );
    }
    out
}

/// What a finished run's best design does, for the terminal and report.md: against passive
/// (over several conditions the aggregate, labelled, and every condition where an index is
/// worse), against Skyhook (per condition too), and which actuator limits are active. `c` is
/// the comparison of the search's scenario with the design's column, `o` the best outcome.
pub fn design_summary(
    cfg: &hmas_model::config::Config,
    c: Option<&hmas_model::compare::Comparison>,
    o: &hmas_model::evaluator::Outcome,
) -> Vec<String> {
    use hmas_model::control::ControllerKind;
    let mut out = Vec::new();
    let n = c.map_or(0, |c| c.conditions.len());
    if n > 1 {
        out.push(format!(
            "over the {n} operating conditions: the next lines give the {} over them \
             (fitness.aggregate), as the search scored the design; best.json `conditions` has \
             each one's values and `worst` the worst per index",
            format!("{:?}", cfg.fitness.aggregate).to_lowercase()
        ));
    }
    out.extend(explain(&cfg.fitness.indexed(&o.ratios, &o.comfort_ratios)));
    let design_kind = if !cfg.control.preview.is_none() && !cfg.control.controller.is_lqr() {
        ControllerKind::LqgPreviewWeights
    } else if !cfg.control.preview.is_none() {
        ControllerKind::PreviewWeights
    } else if cfg.control.controller.is_lqr() {
        ControllerKind::LqrWeights
    } else {
        ControllerKind::LqgWeights
    };
    let col = |k: ControllerKind| c.and_then(|c| c.columns.iter().position(|x| x.kind == k));
    let per = |i: usize| -> Vec<hmas_model::evaluator::Outcome> {
        c.and_then(|c| c.scores.get(i))
            .map_or_else(Vec::new, |s| s.1.clone())
    };
    let label = |i: usize| -> String {
        c.and_then(|c| c.conditions.get(i))
            .map_or_else(String::new, |(cond, _)| {
                format!("{} km/h, {} kg", cond.v_kmh, cond.payload)
            })
    };
    let mine = col(design_kind).map(per).unwrap_or_default();
    if n > 1 && mine.len() == n {
        for (i, oc) in mine.iter().enumerate() {
            let worse: Vec<String> = hmas_model::model::OUTPUT_NAMES
                .iter()
                .zip(&oc.ratios)
                .filter(|(_, r)| **r > 1.005)
                .map(|(name, r)| format!("{name} {}", improvement_text(*r)))
                .collect();
            if !worse.is_empty() {
                out.push(format!(
                    "condition {} ({}): worse than passive: {}",
                    i + 1,
                    label(i),
                    worse.join(", ")
                ));
            }
        }
    }
    // Against Skyhook, the simple active law: an LQR that barely beats it is worth saying.
    if let (Some(si), Some(di)) = (col(ControllerKind::Skyhook), col(design_kind)) {
        let h = |i: usize| c.and_then(|c| c.scores.get(i)).map(|s| s.0.h);
        if let (Some(hd), Some(hs)) = (h(di), h(si)) {
            if hd.is_finite() && hs.is_finite() {
                let mut line = format!(
                    "against Skyhook: H {hd:.4} vs {hs:.4} ({:+.2} %)",
                    100.0 * (hd / hs - 1.0)
                );
                let sky = per(si);
                if n > 1 && sky.len() == n && mine.len() == n {
                    let better: Vec<String> = (0..n)
                        .filter(|&i| sky[i].h < mine[i].h)
                        .map(|i| format!("{} ({})", i + 1, label(i)))
                        .collect();
                    line.push_str(&format!(
                        "; Skyhook is better in {} of {n} conditions{}",
                        better.len(),
                        if better.is_empty() {
                            String::new()
                        } else {
                            format!(": {}", better.join(", "))
                        }
                    ));
                }
                if hd > 0.99 * hs {
                    line.push_str(
                        " — within 1 % of Skyhook: the active design barely pays for its \
                         actuators and sensors here",
                    );
                }
                out.push(line);
            }
        }
    }
    // The actuator limits: which bind, which never do.
    let each = if mine.is_empty() { vec![*o] } else { mine };
    for (i, oc) in each.iter().enumerate() {
        let payload = c
            .and_then(|c| c.conditions.get(i))
            .map_or(cfg.fitness.design_payload, |(cond, _)| cond.payload);
        for f in hmas_model::validity::flags(
            cfg,
            payload,
            &oc.rms,
            hmas_model::validity::gaussian(cfg.evaluator.scenario, cfg.evaluator.kind),
        ) {
            let at = if each.len() > 1 {
                format!("condition {} ({}): ", i + 1, label(i))
            } else {
                String::new()
            };
            out.push(format!("OUTSIDE THE MODEL'S VALIDITY: {at}{f}"));
        }
    }
    let a = &cfg.actuator;
    let worst = |f: &dyn Fn(&hmas_model::evaluator::Outcome) -> f64| worst_of(&each, f);
    let max4 = |v: &[f64; 4]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    for (name, limit, unit, what, value) in [
        (
            "f_rms_max",
            a.f_rms_max,
            "N",
            "largest corner force RMS",
            worst(&|o| max4(&o.force_rms)),
        ),
        (
            "f_peak_max",
            a.f_peak_max,
            "N",
            "largest corner force peak",
            worst(&|o| max4(&o.force_peak)),
        ),
        (
            "rate_rms_max",
            a.rate_rms_max,
            "N/s",
            "largest force-rate RMS",
            worst(&|o| max4(&o.force_rate_rms)),
        ),
        (
            "power_max",
            a.power_max,
            "W",
            "power drawn",
            worst(&|o| o.power_pos.iter().sum()),
        ),
    ] {
        if limit <= 0.0 || !value.0.is_finite() {
            continue;
        }
        let share = value.0 / limit;
        let at = if each.len() > 1 {
            format!(", condition {} ({})", value.1 + 1, label(value.1))
        } else {
            String::new()
        };
        out.push(format!(
            "actuator limit {name} = {limit} {unit}: {} ({what} {:.1} {unit}, {:.0} % of it{at})",
            if share >= 0.995 {
                "active"
            } else {
                "never active"
            },
            value.0,
            100.0 * share
        ));
    }
    out
}

/// The largest value of `f` over the conditions' outcomes and the (0-based) condition it
/// comes from; the first of equal ones.
pub fn worst_of(
    each: &[hmas_model::evaluator::Outcome],
    f: &dyn Fn(&hmas_model::evaluator::Outcome) -> f64,
) -> (f64, usize) {
    each.iter()
        .enumerate()
        .map(|(i, o)| (f(o), i))
        .fold((f64::NEG_INFINITY, 0), |m, x| if x.0 > m.0 { x } else { m })
}

/// A ratio to passive as the tables show it: the improvement 100 (1 − ratio) in %, signed.
pub fn improvement_text(ratio: f64) -> String {
    format!("{:+.1} %", 100.0 * (1.0 - ratio))
}

/// A Markdown section of bullets under `head`, left out when there is nothing to say.
pub fn section(md: &mut String, head: &str, lines: &[String]) {
    if !lines.is_empty() {
        md.push_str(head);
        for l in lines {
            md.push_str(&format!("- {l}\n"));
        }
        md.push('\n');
    }
}

/// A Markdown report of a finished run: tables, figures, best weights and K, config, timing.
pub fn run_report(r: &RunSummary) -> String {
    let s = &r.state.settings;
    let best = r.state.best.as_ref().map(|b| b.1);
    let mut md = String::from("# hmas run report\n\n");
    md.push_str(&format!(
        "- seed {}, population {}, {} generations run of {}, {} evaluations (budget {})\n",
        s.ga.seed,
        s.ga.population,
        r.state.history.len(),
        s.ga.generations,
        r.state.evaluations,
        s.budget
    ));
    md.push_str(&format!(
        "- wall time {:.1} s, evaluation by {}\n",
        r.state.elapsed_s, r.backend
    ));
    if let Some(line) = tie_line(&s.tie) {
        md.push_str(&format!("- {line}\n"));
    }
    if let Some(o) = best {
        md.push_str(&format!(
            "- best H = {:.4} ({}; passive = {})\n\n",
            o.h,
            if o.feasible { "feasible" } else { "infeasible" },
            r.passive_h
        ));
    }
    section(
        &mut md,
        "## What failed\n\nThe search finished and its best design is in `best.json`; these \
         steps after it did not complete:\n\n",
        r.failures,
    );
    if best.is_some() {
        section(&mut md, "## What the design does\n\n", r.explained);
    }
    section(&mut md, "## The price of the margin\n\n", &r.margin_price);
    section(&mut md, "## Integrity\n\n", r.integrity);
    md.push_str("## Comparison (Tables 3 and 4 layout)\n\n");
    for t in r.tables {
        md.push_str("```text\n");
        md.push_str(t);
        md.push_str("```\n\n");
    }
    md.push_str("## Figures\n\n");
    for f in r.figures {
        let rel = f.strip_prefix(r.dir).unwrap_or(f);
        let name = f.file_stem().and_then(|x| x.to_str()).unwrap_or("figure");
        md.push_str(&format!("![{name}]({})\n\n", rel.display()));
    }
    if let Some(w) = r.state.best_point().map(|p| p.weights) {
        md.push_str("## Best weights\n\n");
        if s.tie.is_tied() {
            md.push_str(
                "Left and right weights tied (`[ga] tie_left_right`): each pair is one value.\n\n",
            );
        }
        md.push_str("| output | q |\n|---|---|\n");
        for (j, n) in OUTPUT_NAMES.iter().enumerate() {
            md.push_str(&format!("| {n} | {:.4e} |\n", w[j]));
        }
        md.push_str("\n| control | r |\n|---|---|\n");
        for (i, n) in CONTROL_NAMES.iter().enumerate() {
            md.push_str(&format!("| {n} | {:.4e} |\n", w[N_OUT + i]));
        }
    }
    if let Some(d) = r.design {
        md.push_str(&format!(
            "\n## Gain K (u = −K x), CARE residual {:.2e}\n\n```text\n",
            d.residual
        ));
        md.push_str(&gain_table(&d.k));
        md.push_str("```\n");
    }
    md.push_str("\n## Configuration\n\n```toml\n");
    md.push_str(r.config_toml);
    md.push_str("```\n");
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_explanation_names_gains_losses_and_active_caps() {
        let mut r = [0.75; N_OUT];
        r[0] = 1.2;
        r[9] = 1.197;
        r[10] = 1.0;
        let items = |r: &[f64; N_OUT]| -> Vec<(&str, f64, f64)> {
            hmas_model::model::OUTPUT_NAMES
                .iter()
                .zip(r)
                .map(|(n, r)| (*n, *r, 1.2))
                .collect()
        };
        let lines = explain(&items(&r));
        assert!(
            lines[0].starts_with(
                "better than passive (improvement, + = lower RMS, as in the tables): e1 +25.0 %"
            ),
            "{lines:?}"
        );
        assert!(lines[1].contains("zs_acc -20.0 %") && lines[1].contains("roll_acc -19.7 %"));
        assert!(
            !lines[1].contains("pitch_acc"),
            "a ratio of 1 is neither better nor worse"
        );
        assert!(
            lines[2].contains("zs_acc (1.200 of its cap 1.2)") && lines[2].contains("roll_acc")
        );
        assert!(lines[3].contains("comfort first"));
        let calm = explain(&items(&[0.9; N_OUT]));
        assert_eq!(calm[1], "worse than passive: none");
        assert_eq!(calm.len(), 3);
        let mut over = [0.9; N_OUT];
        over[0] = 3.167;
        let lines = explain(&items(&over));
        assert_eq!(
            lines[2],
            "on or within 0.5 % of their caps (the active constraints): none"
        );
        assert!(
            lines[3].contains("violated") && lines[3].contains("zs_acc (3.167 > its cap 1.2)"),
            "{lines:?}"
        );
    }

    #[test]
    fn a_best_json_is_a_weights_file() {
        let w: Weights = std::array::from_fn(|i| 10f64.powi(i as i32));
        let best = json!({"h": 9.69, "weights": weights_json(&w), "k": [[1.0]]});
        assert_eq!(parse_weights(&best).unwrap(), w);
        let e = parse_weights(&json!({"weights": {"q": [1.0]}})).unwrap_err();
        assert!(e.contains("`q` has 1 values"), "{e}");
    }

    #[test]
    fn weights_round_trip_and_errors() {
        let w: Weights = std::array::from_fn(|i| (i + 1) as f64);
        assert_eq!(parse_weights(&weights_json(&w)).unwrap(), w);
        let bad = json!({"q": vec![1.0; 10], "r": vec![1.0; 4]});
        assert!(parse_weights(&bad).unwrap_err().contains("`q` has 10"));
        let neg = json!({"q": vec![1.0; 11], "r": [1.0, -1.0, 1.0, 1.0]});
        assert!(parse_weights(&neg).unwrap_err().contains("r[1]"));
    }

    #[test]
    fn numbers_print_like_the_paper() {
        assert_eq!(num(1.44784), "1.4478");
        assert_eq!(num(1206.83), "1206.8");
        assert_eq!(num(1.85271e-4), "1.8527e-4");
    }
}
