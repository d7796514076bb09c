//! The physics core against independent references: the Python/SciPy implementation of
//! the specification in `tests/fixtures/gen_fixtures.py` (model matrices, stationary RMS, CARE solutions
//! on this model's whole weight box, textbook and must-fail CARE cases).

#![allow(clippy::needless_range_loop)]

mod common;
use common::*;
use faer::Mat;
use hmas_model::config::{Config, EvaluatorKind, ScenarioKind};
use hmas_model::control::{bryson_weights, skyhook_gain, LqrDesign, Weights};
use hmas_model::evaluator::Evaluator;
use hmas_model::model::Plant;
use hmas_model::riccati::care;
use serde_json::Value;

fn vec_f(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn model_matrices_match_the_independent_implementation() {
    let f = fixture("model.json");
    let p = Plant::from_config(&Config::default()).unwrap();
    for (name, m) in [
        ("a", &p.a),
        ("b_u", &p.b_u),
        ("b_w", &p.b_w),
        ("c", &p.c),
        ("d_u", &p.d_u),
        ("d_w", &p.d_w),
    ] {
        let r = mat(&f[name]);
        assert_eq!((r.nrows(), r.ncols()), (m.nrows(), m.ncols()), "{name}");
        let e = rel(m, &r);
        assert!(e < 1e-13, "{name}: relative difference {e:e}");
    }
    assert!((p.air.p[0] - f["p1"].as_f64().unwrap()).abs() < 1e-6);
    assert!((p.air.k_a[2] - f["ka3"].as_f64().unwrap()).abs() < 1e-8);
    assert!((p.k_e - 2.5e5).abs() < 1e-6);
}

fn weights_of(case: &Value) -> Weights {
    let case = case.get("weights").unwrap_or(case);
    let p = vec_f(&case["p"]);
    let s = vec_f(&case["s"]);
    std::array::from_fn(|i| if i < 11 { p[i] } else { s[i - 11] })
}

#[test]
fn stationary_rms_matches_the_independent_integration() {
    let f = fixture("stationary.json");
    let cfg = Config::default();
    let ev = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
    let cases = f["cases"].as_object().unwrap();
    for (name, case) in cases {
        let k = match name.as_str() {
            "passive" => Mat::zeros(4, 22),
            "skyhook" => skyhook_gain(&ev.plant, cfg.control.c_sky),
            "lqr_bryson" => {
                // Our Bryson weights come from our passive RMS; they agree with the reference's
                // to the accuracy of the two integrations (weights ∝ 1/RMS²).
                let w = bryson_weights(&ev.nominal().passive.y, cfg.control.u_ref);
                let wr = &case["weights"];
                let w_ref: Weights = std::array::from_fn(|i| {
                    if i < 11 {
                        wr["p"][i].as_f64().unwrap()
                    } else {
                        wr["s"][i - 11].as_f64().unwrap()
                    }
                });
                for i in 0..15 {
                    assert!(
                        (w[i] / w_ref[i] - 1.0).abs() < 4e-4,
                        "Bryson weight {i}: {} vs {}",
                        w[i],
                        w_ref[i]
                    );
                }
                let sol = ev.lqr(&w_ref).unwrap();
                let e = rel(&sol.k, &mat(&case["K"]));
                assert!(e < 1e-6, "Bryson K: {e:e}");
                sol.k
            }
            _ => {
                let w = weights_of(case);
                let sol = ev.lqr(&w).unwrap();
                let e = rel(&sol.k, &mat(&case["K"]));
                assert!(e < 1e-6, "{name} K: {e:e}");
                sol.k
            }
        };
        let rms = ev.rms_for_gain(&k).unwrap();
        let want = vec_f(&case["rms"]);
        for j in 0..11 {
            let e = (rms.y[j] / want[j] - 1.0).abs();
            assert!(
                e < 1e-4,
                "{name} index {j}: {} vs {} ({e:e})",
                rms.y[j],
                want[j]
            );
        }
        let want_u = vec_f(&case["force_rms"]);
        for i in 0..4 {
            if want_u[i] > 0.0 {
                let e = (rms.u[i] / want_u[i] - 1.0).abs();
                assert!(e < 1e-4, "{name} force {i}: {} vs {}", rms.u[i], want_u[i]);
            } else {
                assert_eq!(rms.u[i], 0.0);
            }
        }
    }
}

#[test]
fn care_matches_scipy_across_the_weight_box() {
    let f = fixture("care_model.json");
    let p = Plant::from_config(&Config::default()).unwrap();
    let d = LqrDesign::new(&p);
    let mut worst_k: f64 = 0.0;
    let mut worst_res: f64 = 0.0;
    for case in f["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let w = weights_of(case);
        let sol = d.solve(&w).unwrap_or_else(|e| panic!("{name}: {e}"));
        let ek = rel(&sol.k, &mat(&case["k"]));
        let ex = rel(&sol.x, &mat(&case["x"]));
        worst_k = worst_k.max(ek);
        worst_res = worst_res.max(sol.residual);
        // The references themselves are accurate to ~1e-6 on the worst-conditioned sets
        // (`k_rel_change_by_newton` of the fixture: how far Newton moved SciPy's K).
        assert!(ek < 5e-6, "{name}: K differs by {ek:e}");
        assert!(ex < 5e-6, "{name}: X differs by {ex:e}");
        assert!(sol.closed_loop_poles.iter().all(|p| p.0 < 0.0), "{name}");
    }
    eprintln!("worst relative K difference {worst_k:e}, worst residual {worst_res:e}");
}

#[test]
fn care_textbook_cases() {
    let f = fixture("care_textbook.json");
    for case in f["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let n = case.get("n").filter(|v| !v.is_null()).map(mat);
        let sol = care(
            mat(&case["a"]).as_ref(),
            mat(&case["b"]).as_ref(),
            mat(&case["q"]).as_ref(),
            mat(&case["r"]).as_ref(),
            n.as_ref().map(|m| m.as_ref()),
        )
        .unwrap_or_else(|e| panic!("{name}: {e}"));
        let ex = rel(&sol.x, &mat(&case["x"]));
        let ek = rel(&sol.k, &mat(&case["k"]));
        assert!(ex < 1e-9 && ek < 1e-9, "{name}: X {ex:e}, K {ek:e}");
    }
}

#[test]
fn care_cases_that_must_fail() {
    let f = fixture("care_fail.json");
    for case in f["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let expect = case["expect"].as_str().unwrap();
        let n = case.get("n").filter(|v| !v.is_null()).map(mat);
        let e = care(
            mat(&case["a"]).as_ref(),
            mat(&case["b"]).as_ref(),
            mat(&case["q"]).as_ref(),
            mat(&case["r"]).as_ref(),
            n.as_ref().map(|m| m.as_ref()),
        )
        .err()
        .unwrap_or_else(|| panic!("{name}: must fail"));
        assert_eq!(e.code(), expect, "{name}: {e}");
    }
}

#[test]
fn passive_fitness_is_eleven() {
    let cfg = Config::default();
    let ev = Evaluator::from_config(&cfg).unwrap();
    let o = ev.score(&ev.measure_gain(&ev.plant.passive_gain(), false).unwrap());
    assert_eq!(o.h, 11.0);
    assert!(o.feasible);
    assert_eq!(o.comfort_ratios, [1.0; 4]);
}

/// Time-domain RMS over a long run approaches the stationary RMS (docs/model.md §9), every index,
/// for passive and for an LQR. 600 s leaves margin over the ~2 % scatter of a 400 s record.
/// The stationary and time-domain evaluators of a 600 s random road, and the Bryson gain.
fn long_run() -> (Evaluator, Evaluator, Mat<f64>) {
    let mut cfg = Config::default();
    cfg.scenario.random.duration = 600.0;
    cfg.scenario.random.seed = 11;
    let st = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
    let td = Evaluator::new(&cfg, EvaluatorKind::Time, ScenarioKind::Random).unwrap();
    let w = bryson_weights(&st.nominal().passive.y, cfg.control.u_ref);
    let k = st.lqr(&w).unwrap().k;
    (st, td, k)
}

#[test]
fn time_domain_agrees_with_stationary() {
    let (st, td, k_lqr) = long_run();
    for (name, k) in [("passive", Mat::zeros(4, 22)), ("lqr_bryson", k_lqr)] {
        let a = st.rms_for_gain(&k).unwrap();
        let b = td.rms_for_gain(&k).unwrap();
        for j in 0..11 {
            let e = (b.y[j] / a.y[j] - 1.0).abs();
            assert!(
                e < 0.03,
                "{name} index {j}: time {} vs stationary {} ({:.2} %)",
                b.y[j],
                a.y[j],
                100.0 * e
            );
        }
        // The ISO 2631-1 indices: |W|² in the frequency integral against the sampled
        // outputs through the weightings' exact discretisation, two independent routes.
        let a = st.comfort_for_gain(&k).unwrap();
        let b = td.comfort_for_gain(&k).unwrap();
        for (i, n) in hmas_model::comfort::COMFORT_NAMES.iter().enumerate() {
            let e = (b.values[i] / a.values[i] - 1.0).abs();
            assert!(
                e < 0.03,
                "{name} {n}: time {} vs stationary {} ({:.2} %)",
                b.values[i],
                a.values[i],
                100.0 * e
            );
        }
    }
}

/// The actuator sheet against independent computations: the stationary force-rate RMS
/// against (2πf)² times the exact force PSD integrated on a fine grid (the rate is the
/// force's derivative), and the Gaussian power formulas and the force RMS against a long
/// time-domain run's signals (means over 600 s). The time domain's rate is lower (3–4 %): its
/// road is sampled at 1 ms, while the rate's road feedthrough −K B_ω q keeps a PSD falling only
/// as 1/f², so 3.4 % of the Bryson design's rate variance lies beyond the 500 Hz the samples
/// can carry, and more of it near that limit, where the sampled road is least faithful.
#[test]
fn actuator_metrics_agree_with_independent_computations() {
    let (st, td, k) = long_run();
    let a = st.actuators_for_gain(&k).unwrap();
    let b = td.actuators_for_gain(&k).unwrap();
    let rms = st.rms_for_gain(&k).unwrap();
    // (2πf)² S_F(f) on a fine log grid, plus the feedthrough's closed-form tail.
    let hmas_model::evaluator::Response::Stationary(s) = &st.nominal().response else {
        unreachable!()
    };
    let cl = hmas_model::closed_loop::ClosedLoop::new(&st.plant, &k);
    let n = 80_000;
    let (lo, hi) = (s.f_min.ln(), s.f_max.ln());
    let f: Vec<f64> = (0..=n)
        .map(|i| (lo + (hi - lo) * i as f64 / n as f64).exp())
        .collect();
    let p = s.psd(&cl, &f).unwrap();
    let kb = hmas_model::linalg::fma::product(k.as_ref(), cl.b.as_ref());
    let tail = s.spectrum.tail_variance(s.f_max);
    for i in 0..4 {
        let g = |k: usize| (2.0 * std::f64::consts::PI * f[k]).powi(2) * p[k][11 + i];
        let mut v: f64 = (0..n)
            .map(|k| 0.5 * (g(k) + g(k + 1)) * (f[k + 1] - f[k]))
            .sum();
        v += (0..4).map(|j| kb[(i, j)].powi(2)).sum::<f64>() * tail;
        let r = v.sqrt() / a.rate_rms[i];
        assert!(
            (r - 1.0).abs() < 5e-3,
            "corner {i}: rate from the force PSD / sheet = {r}"
        );
        assert!((a.force_rms[i] / rms.u[i] - 1.0).abs() < 1e-12);
        assert_eq!(a.force_peak[i], 3.0 * a.force_rms[i]);
        let close = |what: &str, x: f64, y: f64, tol: f64| {
            assert!(
                (x / y - 1.0).abs() < tol,
                "corner {i} {what}: stationary {y}, time domain {x}"
            );
        };
        close("force RMS", b.force_rms[i], a.force_rms[i], 0.03);
        close("P_net", b.power_net[i], a.power_net[i], 0.03);
        close("P_pos", b.power_pos[i], a.power_pos[i], 0.03);
        let rate = b.rate_rms[i] / a.rate_rms[i];
        assert!(
            (0.94..1.0).contains(&rate),
            "corner {i}: time-domain rate / stationary {rate}"
        );
        assert!(a.power_pos[i] >= a.power_net[i].max(0.0));
        assert!(b.force_peak[i] > 2.5 * b.force_rms[i]);
    }
}
