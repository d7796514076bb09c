//! Actuators and comfort in the fitness (SPEC §10, §13): the 26-state plant of an actuator
//! bandwidth against SciPy (`tests/fixtures/gen_bandwidth.py`), the limits and the ISO indices
//! in H and the violation against independent computations, saturation in the time domain.

#![allow(clippy::needless_range_loop)]

mod common;
use common::*;
use faer::Mat;
use hmas_model::config::{Config, EvaluatorKind, ScenarioKind};
use hmas_model::control::{bryson_weights, LqrDesign, Weights};
use hmas_model::evaluator::Evaluator;
use hmas_model::model::Plant;

fn with_bandwidth(f_a: f64) -> Config {
    let mut cfg = Config::default();
    cfg.actuator.bandwidth_hz = f_a;
    cfg
}

fn bryson(cfg: &Config) -> Weights {
    hmas_model::compare::bryson_for(cfg).unwrap()
}

#[test]
fn the_26_state_plant_and_its_gain_match_scipy() {
    let f = fixture("bandwidth.json");
    for case in f["cases"].as_array().unwrap() {
        let name = case["name"].as_str().unwrap();
        let p =
            Plant::from_config(&with_bandwidth(case["bandwidth_hz"].as_f64().unwrap())).unwrap();
        assert_eq!(p.n_x(), 26);
        for (m, key) in [(&p.a, "a"), (&p.b_u, "b_u"), (&p.b_w, "b_w"), (&p.c, "c")] {
            let e = rel(m, &mat(&case[key]));
            assert!(e < 1e-13, "{name} {key}: {e:e}");
        }
        assert!(p.d_u.norm_l2() == 0.0, "the outputs do not see the command");
        let w: Weights = std::array::from_fn(|i| case["weights"][i].as_f64().unwrap());
        let sol = LqrDesign::new(&p).solve(&w).unwrap();
        assert_eq!((sol.k.nrows(), sol.k.ncols()), (4, 26));
        let e = rel(&sol.k, &mat(&case["k"]));
        assert!(e < 1e-7, "{name}: K differs from SciPy's by {e:e}");
        assert_eq!(&p.state_names()[22..], &["Fu1", "Fu2", "Fu3", "Fu4"]);
    }
}

/// As f_a grows the lag vanishes and the design tends to the ideal actuator's: its H, and its
/// effective gain on the 22 vehicle states. (With F_u ≈ F_cmd = −K_x x − K_F F_u, the command
/// is −(I + K_F)⁻¹ K_x x; K_x alone does not converge.) Below the motor's modes (≈ 90 Hz) a
/// lag changes the design qualitatively, so the approach is measured from 100 Hz up.
#[test]
fn a_fast_actuator_tends_to_the_ideal_design() {
    use faer::linalg::solvers::Solve;
    let ideal_cfg = Config::default();
    let w = bryson(&ideal_cfg);
    let ideal = Evaluator::from_config(&ideal_cfg).unwrap();
    let h0 = ideal.evaluate(&w).h;
    let k0 = ideal.lqr(&w).unwrap().k;
    let mut last = (f64::INFINITY, f64::INFINITY);
    for f_a in [2.0, 5.0, 20.0, 100.0, 1000.0, 1e4] {
        let ev = Evaluator::from_config(&with_bandwidth(f_a)).unwrap();
        let o = ev.evaluate(&w);
        assert!(o.status == hmas_model::evaluator::Status::Ok, "{f_a} Hz");
        let k = ev.lqr(&w).unwrap().k;
        let kf = Mat::<f64>::identity(4, 4) + k.subcols(22, 4);
        let k_eff = kf.partial_piv_lu().solve(k.subcols(0, 22));
        let dk = rel(&k_eff, &k0);
        let dh = (o.h / h0 - 1.0).abs();
        eprintln!(
            "f_a {f_a} Hz: H {:.5} (ideal {h0:.5}), |ΔK_eff|/|K| {dk:.2e}",
            o.h
        );
        if f_a >= 100.0 {
            assert!(
                dh < last.0 && dk < last.1,
                "{f_a} Hz: not closer than the slower actuator"
            );
            if f_a >= 1e4 {
                // The lag's effect is of order 1/f_a: a decade faster, a decade closer.
                assert!(dk < 0.2 * last.1, "{f_a} Hz: {dk:e} after {:e}", last.1);
            }
            last = (dh, dk);
        }
    }
    assert!(last.0 < 2e-3 && last.1 < 0.05, "{last:?}");
}

/// With a comfort index in `w` and `c` (tables keyed by name), H and the violation are the
/// 11 ratios' terms plus the comfort ratio's, from the comfort values of the same design.
#[test]
fn comfort_indices_enter_h_and_the_caps() {
    let text = "[fitness]\nw = { comfort_av = 2.0, zs_acc = 0.0 }\nc = { comfort_av = 0.9 }\n";
    let cfg = Config::from_toml_str(text).unwrap();
    assert_eq!(cfg.fitness.w[0], 0.0);
    assert_eq!(cfg.fitness.w[1..], [1.0; 10]);
    assert_eq!(cfg.fitness.c, [1.2; 11]);
    let ev = Evaluator::from_config(&cfg).unwrap();
    let plain = Evaluator::from_config(&Config::default()).unwrap();
    let w = bryson(&cfg);
    let o = ev.evaluate(&w);
    let p = plain.evaluate(&w);
    // The comfort ratio, independently: a_v of the design over a_v of passive.
    let k = plain.lqr(&w).unwrap().k;
    let av = plain.comfort_for_gain(&k).unwrap().values[3];
    let av0 = plain
        .comfort_for_gain(&plain.plant.passive_gain())
        .unwrap()
        .values[3];
    let r = av / av0;
    assert_eq!(o.comfort_ratios[3], r);
    let h_want = p.h - p.ratios[0] + 2.0 * r;
    assert!((o.h - h_want).abs() < 1e-12 * h_want, "{} vs {h_want}", o.h);
    let v_want = p.violation + (r / 0.9 - 1.0).max(0.0);
    assert!(
        (o.violation - v_want).abs() < 1e-12,
        "{} vs {v_want}",
        o.violation
    );
    // A cap the design meets leaves the violation to the 11; one it misses adds its term.
    let met = Config::from_toml_str(&format!(
        "[fitness]\nw = {{ comfort_av = 2.0 }}\nc = {{ comfort_av = {} }}\n",
        2.0 * r
    ))
    .unwrap();
    let m = Evaluator::from_config(&met).unwrap().evaluate(&w);
    assert_eq!(m.violation, p.violation);
    let tight = Config::from_toml_str(&format!(
        "[fitness]\nw = {{ comfort_av = 2.0 }}\nc = {{ comfort_av = {} }}\n",
        0.5 * r
    ))
    .unwrap();
    let t = Evaluator::from_config(&tight).unwrap().evaluate(&w);
    assert!(!t.feasible);
    assert!(
        (t.violation - (p.violation + 1.0)).abs() < 1e-9,
        "{}",
        t.violation
    );
    assert!(ev.consistent(&o).is_ok());
}

#[test]
fn comfort_tables_are_checked() {
    let err = |text: &str| Config::from_toml_str(text).unwrap_err().0;
    let e = err("[fitness]\nw = { comfort = 1.0 }\n");
    assert!(
        e.contains("fitness.w.comfort") && e.contains("comfort_av"),
        "{e}"
    );
    let e = err("[fitness]\nw = { comfort_av = 1.0 }\n");
    assert!(
        e.contains("fitness.w.comfort_av") && e.contains("fitness.c.comfort_av"),
        "{e}"
    );
    let e = err("[fitness]\nw = [1.0, 2.0]\n");
    assert!(e.contains("fitness.w") && e.contains("11"), "{e}");
    let e = err("[fitness]\nc = { zs_acc_wk = -1.0 }\n");
    assert!(e.contains("fitness.c.zs_acc_wk"), "{e}");
    let e = err("[fitness]\nw = \"all\"\n");
    assert!(
        e.contains("fitness.w") && e.contains("table keyed by index name"),
        "{e}"
    );
    let e = err("[actuator]\nsaturate = true\n");
    assert!(e.contains("actuator.f_sat"), "{e}");
    let e = err("[actuator]\nf_rms_max = -5.0\n");
    assert!(e.contains("actuator.f_rms_max"), "{e}");
    // The paper's fitness written back is the paper's text (and hash).
    let d = Config::default();
    assert_eq!(Config::from_toml_str(&d.to_toml_string()).unwrap(), d);
    let c =
        Config::from_toml_str("[fitness]\nw = { comfort_av = 1.0 }\nc = { comfort_av = 1.0 }\n")
            .unwrap();
    assert_eq!(Config::from_toml_str(&c.to_toml_string()).unwrap(), c);
    assert_ne!(c.model_hash(), d.model_hash());
}

/// Each `[actuator]` limit adds max(0, value/limit − 1) per corner (the power: of the total),
/// with the values of the actuator sheet computed independently; without rate and power
/// limits the outcome does not carry them.
#[test]
fn actuator_limits_add_their_terms_to_the_violation() {
    let base = Config::default();
    let w = bryson(&base);
    let plain = Evaluator::from_config(&base).unwrap();
    let p = plain.evaluate(&w);
    assert!(p
        .force_rate_rms
        .iter()
        .chain(&p.power_pos)
        .all(|v| v.is_nan()));
    let sheet = plain.actuators_for_gain(&plain.lqr(&w).unwrap().k).unwrap();
    let f_max = sheet.force_rms.iter().copied().fold(0.0, f64::max);
    let r_max = sheet.rate_rms.iter().copied().fold(0.0, f64::max);
    let p_tot = sheet.power_pos_total();
    let cases: [(&str, f64, f64); 4] = [
        (
            "f_rms_max",
            0.9 * f_max,
            sheet
                .force_rms
                .iter()
                .map(|f| (f / (0.9 * f_max) - 1.0).max(0.0))
                .sum(),
        ),
        (
            "f_peak_max",
            2.7 * f_max,
            sheet
                .force_rms
                .iter()
                .map(|f| (3.0 * f / (2.7 * f_max) - 1.0).max(0.0))
                .sum(),
        ),
        (
            "rate_rms_max",
            0.8 * r_max,
            sheet
                .rate_rms
                .iter()
                .map(|r| (r / (0.8 * r_max) - 1.0).max(0.0))
                .sum(),
        ),
        ("power_max", 0.5 * p_tot, 1.0),
    ];
    for (key, limit, extra) in cases {
        let cfg = Config::from_toml_str(&format!("[actuator]\n{key} = {limit}\n")).unwrap();
        let ev = Evaluator::from_config(&cfg).unwrap();
        let o = ev.evaluate(&w);
        assert!(!o.feasible, "{key}");
        let want = p.violation + extra;
        assert!(
            (o.violation - want).abs() < 1e-9 * want.max(1.0),
            "{key}: {} vs {want}",
            o.violation
        );
        assert_eq!(o.h, p.h, "{key}: limits do not change H");
        assert!(ev.consistent(&o).is_ok(), "{key}");
        if cfg.actuator.needs_sheet() {
            for i in 0..4 {
                assert!(
                    (o.force_rate_rms[i] / sheet.rate_rms[i] - 1.0).abs() < 1e-12,
                    "{key}"
                );
                assert!(
                    (o.power_pos[i] - sheet.power_pos[i]).abs() < 1e-9 * p_tot,
                    "{key}"
                );
            }
            let mut forged = o;
            forged.power_pos[0] = f64::NAN;
            assert!(
                ev.consistent(&forged).is_err(),
                "{key}: a missing power is refused"
            );
        } else {
            assert!(o.power_pos.iter().all(|v| v.is_nan()));
            let mut forged = o;
            forged.power_pos = [1.0; 4];
            assert!(
                ev.consistent(&forged).is_err(),
                "{key}: an unasked power is refused"
            );
        }
        // A limit the design meets changes nothing.
        let loose =
            Config::from_toml_str(&format!("[actuator]\n{key} = {}\n", 10.0 * limit)).unwrap();
        let l = Evaluator::from_config(&loose).unwrap().evaluate(&w);
        assert_eq!(
            (l.violation, l.fitness, l.h),
            (p.violation, p.fitness, p.h),
            "{key}"
        );
    }
}

/// Saturation in the time domain: a limit above every force changes no bit; a tight one caps
/// the applied force at f_sat and costs comfort.
#[test]
fn saturation_clips_the_applied_force() {
    let mut cfg = Config::default();
    cfg.scenario.random.duration = 10.0;
    let w = bryson(&cfg);
    let td = |sat: Option<f64>| {
        let mut c = cfg.clone();
        if let Some(f) = sat {
            c.actuator.saturate = true;
            c.actuator.f_sat = f;
        }
        Evaluator::new(&c, EvaluatorKind::Time, ScenarioKind::Random).unwrap()
    };
    let free = td(None);
    let k = free.lqr(&w).unwrap().k;
    let o = free.evaluate(&w);
    let peak = o.force_peak.iter().copied().fold(0.0, f64::max);
    let high = td(Some(10.0 * peak)).evaluate(&w);
    assert_eq!(high.bits(), o.bits(), "an unreached limit changes nothing");
    let f_sat = 0.5 * peak;
    let ev = td(Some(f_sat));
    let s = ev.evaluate(&w);
    let sheet = ev.actuators_for_gain(&k).unwrap();
    for i in 0..4 {
        assert!(
            s.force_peak[i] <= f_sat * (1.0 + 1e-12),
            "corner {i}: {}",
            s.force_peak[i]
        );
        assert!(sheet.force_peak[i] <= f_sat * (1.0 + 1e-12));
        assert!(s.force_rms[i] < o.force_rms[i]);
    }
    // Clipping moves the design towards passive: Bryson's z̈_s (above passive's) falls.
    assert!(
        s.rms[0] != o.rms[0] && s.ratios[0] < o.ratios[0],
        "{} vs {}",
        s.ratios[0],
        o.ratios[0]
    );
    assert!(ev.consistent(&s).is_ok());
}

/// The stationary RMS and comfort from one pass equal those of separate passes, bit for bit.
#[test]
fn one_pass_measures_equal_separate_ones() {
    let cfg = Config::default();
    let ev = Evaluator::from_config(&cfg).unwrap();
    let w = bryson_weights(&ev.nominal().passive.y, cfg.control.u_ref);
    let k = ev.lqr(&w).unwrap().k;
    let m = ev.measure_gain(&k, false).unwrap();
    assert_eq!(m.rms, ev.rms_for_gain(&k).unwrap());
    let cl = hmas_model::closed_loop::ClosedLoop::new(&ev.plant, &k);
    let hmas_model::evaluator::Response::Stationary(st) = &ev.nominal().response else {
        unreachable!()
    };
    let ms = st.moments(&cl).unwrap().1;
    assert_eq!(m.comfort[0], ms[0].sqrt());
}
