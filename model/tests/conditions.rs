//! Operating conditions (SPEC §9) against the independent reference
//! `tests/fixtures/gen_conditions.py`: the loaded plant, the per-condition ratios of two
//! designs, and the aggregates.

mod common;
use common::*;
use hmas_model::config::{Config, EvaluatorKind, ScenarioKind};
use hmas_model::control::Weights;
use hmas_model::evaluator::{Evaluator, Status};
use hmas_model::model::Plant;
use serde_json::Value;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap()
}

/// The fixture's four conditions as `[[conditions]]` tables, with `extra` below them.
fn config(extra: &str) -> Config {
    let fx = fixture("conditions.json");
    let mut text = String::new();
    for c in fx["conditions"].as_array().unwrap() {
        text.push_str(&format!(
            "[[conditions]]\nv_kmh = {}\ng_d_n0 = {:e}\npayload = {}\nweight = {}\n",
            f(&c["v_kmh"]),
            f(&c["g_d_n0"]),
            f(&c["payload"]),
            f(&c["weight"])
        ));
    }
    text.push_str(extra);
    Config::from_toml_str(&text).unwrap()
}

#[test]
fn the_loaded_plant_matches_the_reference() {
    let fx = fixture("conditions.json");
    let r = &fx["plant_350"];
    let p = Plant::from_config(&Config::default().with_payload(350.0)).unwrap();
    assert!((p.air.p[0] / f(&r["p1"]) - 1.0).abs() < 1e-13);
    assert!((p.air.p[2] / f(&r["p3"]) - 1.0).abs() < 1e-13);
    assert!((p.air.k_a[0] / f(&r["ka1"]) - 1.0).abs() < 1e-13);
    assert!((p.air.k_a[2] / f(&r["ka3"]) - 1.0).abs() < 1e-13);
    let a = mat(&r["a"]);
    let e = (&p.a - &a).norm_l2() / a.norm_l2();
    assert!(e < 1e-13, "A differs by {e:e}");
    // The undamped natural frequencies of the loaded car, sqrt(eig(M⁻¹K))/2π.
    let mk = faer::Mat::from_fn(11, 11, |i, j| -p.a[(11 + i, j)]);
    let mut f: Vec<f64> = hmas_model::linalg::eigenvalues(mk.as_ref())
        .unwrap()
        .iter()
        .map(|(re, _)| re.sqrt() / (2.0 * std::f64::consts::PI))
        .collect();
    f.sort_by(f64::total_cmp);
    for (a, b) in f.iter().zip(r["undamped_freqs_hz"].as_array().unwrap()) {
        assert!(
            (a / b.as_f64().unwrap() - 1.0).abs() < 1e-9,
            "mode {a} Hz vs {b}"
        );
    }
    // The body modes fall with the load (the levelled springs stiffen less than the mass grows).
    let empty = Plant::from_config(&Config::default()).unwrap();
    assert!(p.air.k_a[0] > empty.air.k_a[0]);
    let mk0 = faer::Mat::from_fn(11, 11, |i, j| -empty.a[(11 + i, j)]);
    let mut f0: Vec<f64> = hmas_model::linalg::eigenvalues(mk0.as_ref())
        .unwrap()
        .iter()
        .map(|(re, _)| re.sqrt() / (2.0 * std::f64::consts::PI))
        .collect();
    f0.sort_by(f64::total_cmp);
    assert!(
        f[0] < f0[0],
        "the lowest body mode {} Hz loaded, {} Hz empty",
        f[0],
        f0[0]
    );
}

/// K from the empty plant, applied to each condition's plant: the per-condition ratios and H_c
/// of two designs, and the mean and max aggregates, against the reference (its stationary
/// integral is a dense trapezoid, accurate to ~1e-4).
#[test]
fn per_condition_ratios_and_aggregates_match_the_reference() {
    let fx = fixture("conditions.json");
    for aggregate in ["mean", "max"] {
        let cfg = config(&format!("[fitness]\naggregate = \"{aggregate}\"\n"));
        let ev = Evaluator::from_config(&cfg).unwrap();
        assert_eq!(ev.conditions.len(), 4);
        for (i, c) in ev.conditions.iter().enumerate() {
            let want = &fx["passive_rms"][i];
            for j in 0..11 {
                let e = (c.passive.y[j] / f(&want[j]) - 1.0).abs();
                assert!(e < 2e-4, "passive condition {i} index {j}: {e:e}");
            }
        }
        for (name, d) in fx["designs"].as_object().unwrap() {
            let w: Weights = std::array::from_fn(|i| f(&d["weights"][i]));
            let k = ev.lqr(&w).unwrap().k;
            let (agg, each) = ev.score_gain(&k);
            assert_eq!(agg.status, Status::Ok, "{name}");
            for (i, o) in each.iter().enumerate() {
                let want = &d["conditions"][i];
                for j in 0..11 {
                    let e = (o.ratios[j] / f(&want["ratios"][j]) - 1.0).abs();
                    assert!(
                        e < 3e-4,
                        "{name} condition {i} index {j}: ratio off by {e:e}"
                    );
                }
                let e = (o.h / f(&want["h"]) - 1.0).abs();
                assert!(e < 2e-4, "{name} condition {i}: H_c off by {e:e}");
            }
            let want = f(&d[if aggregate == "mean" {
                "h_mean"
            } else {
                "h_max"
            }]);
            assert!(
                (agg.h / want - 1.0).abs() < 2e-4,
                "{name} {aggregate}: {} vs {want}",
                agg.h
            );
            // The aggregate's own arithmetic, exactly: weights 1, 1, 1, 2.
            let hs: Vec<f64> = each.iter().map(|o| o.h).collect();
            let exact = match aggregate {
                "mean" => (hs[0] + hs[1] + hs[2] + 2.0 * hs[3]) / 5.0,
                _ => hs.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            };
            assert!((agg.h - exact).abs() <= 1e-12 * exact);
            assert_eq!(agg.violation, each.iter().map(|o| o.violation).sum::<f64>());
            assert_eq!(agg.feasible, each.iter().all(|o| o.feasible));
            // evaluate() is score_gain of the LQR gain.
            assert_eq!(ev.evaluate(&w).bits(), agg.bits(), "{name}");
            assert!(ev.consistent(&agg).is_ok());
        }
    }
}

/// Without `[[conditions]]` the single condition is the paper's; listing that one condition
/// explicitly gives the same outcome bit for bit.
#[test]
fn one_listed_condition_is_the_paper_case() {
    let d = Config::default();
    let listed = Config::from_toml_str("[[conditions]]\nv_kmh = 72.0\nclass = \"C\"\n").unwrap();
    let w = hmas_model::control::REFERENCE_DESIGN;
    let a = Evaluator::from_config(&d).unwrap().evaluate(&w);
    let b = Evaluator::from_config(&listed).unwrap().evaluate(&w);
    assert_eq!(a.bits(), b.bits());
}

/// Ratios of a full-state LQR do not depend on the road class (the model is linear), and a
/// gain that does not stabilise one condition's plant fails the whole evaluation.
#[test]
fn class_cancels_in_ratios_and_one_unstable_condition_fails() {
    let c = Config::from_toml_str(
        "[[conditions]]\nv_kmh = 60.0\nclass = \"B\"\n[[conditions]]\nv_kmh = 60.0\nclass = \"E\"\n",
    )
    .unwrap();
    let ev = Evaluator::from_config(&c).unwrap();
    let k = ev.lqr(&hmas_model::control::REFERENCE_DESIGN).unwrap().k;
    let (_, each) = ev.score_gain(&k);
    for j in 0..11 {
        assert!(
            (each[0].ratios[j] / each[1].ratios[j] - 1.0).abs() < 1e-9,
            "index {j}"
        );
    }
    // A Skyhook gain of the wrong sign destabilises every plant: a failed evaluation.
    let bad = hmas_model::control::skyhook_gain(&ev.plant, -5.0e4);
    assert_eq!(ev.score_gain(&bad).0.status, Status::CareFailed);
}

#[test]
fn bad_conditions_are_refused_with_the_field_named() {
    let err = |t: &str| Config::from_toml_str(t).unwrap_err().0;
    let e = err("[[conditions]]\nv_kmh = 60.0\npayload = -800.0\n");
    assert!(
        e.contains("conditions[0].payload") && e.contains("m_s"),
        "{e}"
    );
    let e = err("[[conditions]]\nv_kmh = 0.0\n");
    assert!(e.contains("conditions[0].v_kmh"), "{e}");
    let e = err("[[conditions]]\nv_kmh = 60.0\nclass = \"Q\"\n");
    assert!(e.contains("conditions[0].class"), "{e}");
    let e = err("[[conditions]]\nv_kmh = 60.0\nclass = \"C\"\ng_d_n0 = 1e-4\n");
    assert!(e.contains("either class or g_d_n0"), "{e}");
    let e = err("[[conditions]]\nv_kmh = 60.0\nweight = 0.0\n");
    assert!(e.contains("weight > 0"), "{e}");
    let e = err("[[conditions]]\nv_kmh = 60.0\nspeed = 3\n");
    assert!(e.contains("speed"), "{e}");
    let e = err("[fitness]\ndesign_payload = -1000.0\n");
    assert!(e.contains("fitness.design_payload"), "{e}");
    // The time domain takes conditions too (one road per condition).
    let mut t = config("");
    t.scenario.random.duration = 2.0;
    let ev = Evaluator::new(&t, EvaluatorKind::Time, ScenarioKind::Random).unwrap();
    assert_eq!(ev.conditions.len(), 4);
}

/// The conditions of one plant share its Schur form and wheel responses; each condition's
/// values agree with its own single-condition evaluation to rounding.
#[test]
fn shared_plant_integration_agrees_with_each_condition_alone() {
    let text = std::fs::read_to_string(format!(
        "{}/../examples/robust.toml",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap();
    let cfg = Config::from_toml_str(&text).unwrap();
    let ev = Evaluator::from_config(&cfg).unwrap();
    assert_eq!(ev.conditions.len(), 8);
    for w in [hmas_model::control::REFERENCE_DESIGN, [1e3; 15]] {
        let k = ev.lqr(&w).unwrap().k;
        let (_, each) = ev.score_gain(&k);
        for (i, o) in each.iter().enumerate() {
            let alone = ev.for_condition(i).score_gain(&k).0;
            for j in 0..11 {
                let e = (o.rms[j] / alone.rms[j] - 1.0).abs();
                assert!(e < 1e-10, "condition {i} index {j}: {e:e}");
            }
            for j in 0..4 {
                let e = (o.comfort[j] / alone.comfort[j] - 1.0).abs();
                assert!(e < 1e-10, "condition {i} comfort {j}: {e:e}");
                let e = (o.force_rms[j] / alone.force_rms[j] - 1.0).abs();
                assert!(e < 1e-10, "condition {i} force {j}: {e:e}");
            }
        }
    }
}
