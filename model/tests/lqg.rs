//! Output feedback (SPEC §11): the Kalman filter of the default sensor set against SciPy
//! (`tests/fixtures/gen_lqg.py`), and the LQG loop approaching full-state LQR when every state
//! that matters is measured with little noise.

mod common;
use common::*;

use hmas_model::config::Config;
use hmas_model::evaluator::{Evaluator, Response};
use hmas_model::lqg::{Filter, LqgError, Sensing};

fn stationary(ev: &Evaluator) -> &hmas_model::stationary::Stationary {
    match &ev.nominal().response {
        Response::Stationary(s) => s,
        Response::Time(_) => unreachable!(),
    }
}

#[test]
fn the_filter_of_the_default_sensors_matches_scipy() {
    let fx = fixture("lqg.json");
    let ev = Evaluator::from_config(&Config::default()).unwrap();
    let f = Filter::design(
        &ev.plant,
        &stationary(&ev).spectrum,
        &Sensing::default_set(),
    )
    .unwrap();
    for (m, key, tol) in [
        (&f.a_f, "a_f", 1e-13),
        (&f.c_m, "c_m", 1e-13),
        (&f.d_m, "d_m", 1e-13),
        (&f.l, "l", 1e-7),
    ] {
        let e = rel(m, &mat(&fx[key]));
        assert!(e < tol, "{key}: relative difference {e:e}");
    }
    assert!(
        f.residual < 1e-10,
        "filter Riccati residual {:e}",
        f.residual
    );
}

/// The LQG loop of the default sensors under the LQR gain of fixed weights: its stationary RMS
/// on the true road (coherence, rear delay) and the noise part of every index, against the
/// reference's loop built from the same equations (its integral is a dense trapezoid, ~1e-4;
/// its noise part a Lyapunov solve).
#[test]
fn the_lqg_loop_matches_the_reference() {
    let fx = fixture("lqg.json");
    let ev = Evaluator::from_config(&Config::default()).unwrap();
    let st = stationary(&ev);
    let f = Filter::design(&ev.plant, &st.spectrum, &Sensing::default_set()).unwrap();
    let w: hmas_model::control::Weights =
        std::array::from_fn(|i| fx["loop_weights"][i].as_f64().unwrap());
    let k = ev.lqr(&w).unwrap().k;
    assert!(rel(&k, &mat(&fx["loop_k"])) < 1e-6);
    let cl = f.closed_loop(&ev.plant, &k);
    assert_eq!(cl.n_x(), 48);
    // The composed Schur form (plant block and the fixed filter block) has the loop's poles.
    let mut general = cl.clone();
    general.noise = None;
    let mut a = cl.poles().unwrap();
    let mut b = general.poles().unwrap();
    assert!(a.iter().all(|p| p.0 < 0.0));
    let key = |p: &(f64, f64)| (p.0, p.1);
    a.sort_by(|x, y| key(x).partial_cmp(&key(y)).unwrap());
    b.sort_by(|x, y| key(x).partial_cmp(&key(y)).unwrap());
    for (x, y) in a.iter().zip(&b) {
        let scale = x.0.hypot(x.1).max(1.0);
        assert!(
            (x.0 - y.0).abs() + (x.1 - y.1).abs() < 1e-8 * scale,
            "{x:?} {y:?}"
        );
    }
    // The road part (the loop without noise), then the noise part from its covariance.
    let road = st.mean_squares(&general).unwrap();
    let total = st.mean_squares(&cl).unwrap();
    let sigma = hmas_model::lqg::noise_covariance(&cl, &cl.schur().unwrap())
        .unwrap()
        .unwrap();
    let noise = hmas_model::lqg::output_mean_squares(&cl.c, &sigma);
    // The ISO cascade's plain part is the same covariance by another Lyapunov equation.
    let (cascade, _) = hmas_model::lqg::noise_moments(&cl, &cl.schur().unwrap())
        .unwrap()
        .unwrap();
    for j in 0..15 {
        assert!((total[j] - road[j] - noise[j]).abs() <= 1e-9 * total[j]);
        assert!(
            (cascade[j] / noise[j] - 1.0).abs() < 1e-6,
            "{j}: {} {}",
            cascade[j],
            noise[j]
        );
    }
    for j in 0..11 {
        let want = fx["loop_road_rms"][j].as_f64().unwrap();
        let e = (road[j].sqrt() / want - 1.0).abs();
        assert!(
            e < 3e-4,
            "index {j}: road RMS {} against {want} ({e:e})",
            road[j].sqrt()
        );
        let want = fx["loop_noise_ms"][j].as_f64().unwrap();
        let e = (noise[j] / want - 1.0).abs();
        assert!(
            e < 1e-6,
            "index {j}: noise mean square {} against {want} ({e:e})",
            noise[j]
        );
    }
}

#[test]
fn a_filter_that_cannot_be_designed_says_why() {
    let ev = Evaluator::from_config(&Config::default()).unwrap();
    let st = stationary(&ev);
    let mut s = Sensing::default_set();
    s.noise[0] = 0.0;
    assert_eq!(
        Filter::design(&ev.plant, &st.spectrum, &s).unwrap_err(),
        LqgError::Noise
    );
    let e = Sensing::with_scale(&["zs_acc_5"], 1.0).unwrap_err();
    assert!(e.contains("zs_acc_5") && e.contains("stroke_1..4"), "{e}");
    // Far below the convergence test's noise, the filter Riccati equation is ill-conditioned
    // in double precision: the solver reports it instead of returning a poor gain.
    let s = Sensing::with_scale(&ALL, 0.01).unwrap();
    match Filter::design(&ev.plant, &st.spectrum, &s) {
        Err(LqgError::Care(e)) => {
            let msg = LqgError::Care(e).to_string();
            assert!(msg.contains("raise the noise densities"), "{msg}");
        }
        other => panic!(
            "expected a reported Riccati failure, got {:?}",
            other.map(|f| f.residual)
        ),
    }
}

const ALL: [&str; 16] = [
    "zs_acc_1", "zs_acc_2", "zs_acc_3", "zs_acc_4", "stroke_1", "stroke_2", "stroke_3", "stroke_4",
    "zt_acc_1", "zt_acc_2", "zt_acc_3", "zt_acc_4", "e_1", "e_2", "e_3", "e_4",
];

/// SPEC §11's convergence check: with all 16 sensors at 0.05× the default noise, the LQG loop
/// of the Bryson weights is within 1 % of full-state LQR in every index. The filter Riccati
/// equation there defeats the direct routes; the continuation in the noise solves it.
#[test]
fn accurate_sensors_approach_full_state_feedback() {
    let cfg = Config::default();
    let ev = Evaluator::from_config(&cfg).unwrap();
    let st = stationary(&ev);
    let k = ev
        .lqr(&hmas_model::compare::bryson_for(&cfg).unwrap())
        .unwrap()
        .k;
    let lqr = st
        .rms(&hmas_model::closed_loop::ClosedLoop::new(&ev.plant, &k))
        .unwrap();
    let mut worst_at = Vec::new();
    for scale in [1.0, 0.05] {
        let f = Filter::design(
            &ev.plant,
            &st.spectrum,
            &Sensing::with_scale(&ALL, scale).unwrap(),
        )
        .unwrap();
        assert!(f.residual < 1e-8, "{scale}: residual {:e}", f.residual);
        let lqg = st.rms(&f.closed_loop(&ev.plant, &k)).unwrap();
        let worst = (0..11)
            .map(|j| (lqg.y[j] / lqr.y[j] - 1.0).abs())
            .fold(0.0, f64::max);
        worst_at.push(worst);
    }
    assert!(
        worst_at[1] < 0.01,
        "0.05×: worst index {:.3} %",
        100.0 * worst_at[1]
    );
    // And the default noise is measurably farther: the test can tell the two apart.
    assert!(worst_at[0] > 2.0 * worst_at[1], "{worst_at:?}");
}

/// The stationary LQG RMS (road part by the frequency integral, noise part by Lyapunov) against
/// a 600 s time-domain run of the same loop with sampled sensor noise, every index and force,
/// with the noise raised 30× so that its part is large (up to half of the force variance).
#[test]
fn stationary_lqg_matches_a_long_noisy_run() {
    let mut cfg = Config::default();
    cfg.scenario.random.duration = 600.0;
    cfg.scenario.random.seed = 11;
    cfg.control.controller = hmas_model::config::ControlLaw::Lqg;
    let n = &mut cfg.sensing.noise;
    n.zs_acc *= 30.0;
    n.stroke *= 30.0;
    use hmas_model::config::{EvaluatorKind, ScenarioKind};
    let st = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
    let td = Evaluator::new(&cfg, EvaluatorKind::Time, ScenarioKind::Random).unwrap();
    let k = st
        .lqr(&hmas_model::compare::bryson_for(&cfg).unwrap())
        .unwrap()
        .k;
    let a = st.rms_for_gain(&k).unwrap();
    let b = td.rms_for_gain(&k).unwrap();
    // The noise's share of the force variance, so the comparison tests the noise path.
    let cl = st.closed_loop(&st.plant, &k);
    let sigma = hmas_model::lqg::noise_covariance(&cl, &cl.schur().unwrap())
        .unwrap()
        .unwrap();
    let noise = hmas_model::lqg::output_mean_squares(&cl.c, &sigma);
    assert!(
        noise[11] / (a.u[0] * a.u[0]) > 0.2,
        "noise share {}",
        noise[11] / (a.u[0] * a.u[0])
    );
    for j in 0..15 {
        let (x, y) = if j < 11 {
            (a.y[j], b.y[j])
        } else {
            (a.u[j - 11], b.u[j - 11])
        };
        let e = (y / x - 1.0).abs();
        assert!(
            e < 0.03,
            "output {j}: time {y} vs stationary {x} ({:.2} %)",
            100.0 * e
        );
    }
}

/// With an actuator bandwidth the design model carries the lag states (30), the loop has 56,
/// and its force rate is finite (F_u is a state); with an ideal actuator it is not available.
#[test]
fn a_lagged_actuator_gets_a_30_state_filter() {
    let cfg = Config::default();
    let ev = Evaluator::from_config(&cfg).unwrap();
    let st = stationary(&ev);
    let lag = ev.plant.with_bandwidth(5.0);
    let f = Filter::design(&lag, &st.spectrum, &Sensing::default_set()).unwrap();
    assert_eq!(f.a_f.nrows(), 30);
    let design = hmas_model::control::LqrDesign::new(&lag);
    let k = design
        .solve(&hmas_model::compare::bryson_for(&cfg).unwrap())
        .unwrap()
        .k;
    let cl = f.closed_loop(&lag, &k);
    assert_eq!(cl.n_x(), 56);
    let sheet = hmas_model::actuator::stationary(st, &lag, &cl).unwrap();
    assert!(
        sheet.rate_rms.iter().all(|r| r.is_finite() && *r > 0.0),
        "{:?}",
        sheet.rate_rms
    );
    let f0 = Filter::design(&ev.plant, &st.spectrum, &Sensing::default_set()).unwrap();
    let k0 = ev
        .lqr(&hmas_model::compare::bryson_for(&cfg).unwrap())
        .unwrap()
        .k;
    let sheet =
        hmas_model::actuator::stationary(st, &ev.plant, &f0.closed_loop(&ev.plant, &k0)).unwrap();
    assert!(sheet.rate_rms.iter().all(|r| r.is_nan()));
    assert!(sheet.power_pos.iter().all(|p| p.is_finite() && *p > 0.0));
}

/// The exported controller discretised for a 5 kHz ECU (zero-order hold), run against the plant
/// discretised the same way (the force held over each step, the road first-order as the time
/// domain holds it), on the same road record from the same equilibrium: every index's RMS within
/// 1 % of the continuous LQG loop's time-domain run (noise off in both, so the difference is the
/// sampling alone).
#[test]
fn the_discrete_controller_reproduces_the_continuous_loop() {
    use faer::linalg::solvers::Solve;
    use faer::Mat;
    use hmas_model::config::{EvaluatorKind, ScenarioKind};
    let mut cfg = Config::default();
    // 5 kHz: a zero-order hold delays the command by half a step, which at 1 kHz moves z̈_s by
    // 2 % and at 2 kHz e3 by 1.2 % (measured); at 5 kHz every index is within 0.3 %.
    cfg.evaluator.dt = 2e-4;
    let td = Evaluator::new(&cfg, EvaluatorKind::Time, ScenarioKind::Random)
        .unwrap()
        .with_law(hmas_model::config::ControlLaw::Lqg)
        .unwrap();
    let Response::Time(t) = &td.nominal().response else {
        unreachable!()
    };
    let plant = &td.plant;
    let f = td.filter.clone().unwrap();
    let k = td
        .lqr(&hmas_model::compare::bryson_for(&cfg).unwrap())
        .unwrap()
        .k;
    let mut cl = f.closed_loop(plant, &k);
    cl.noise = None;
    let want = t.rms(&cl).unwrap();

    let h = t.road.dt;
    let ctrl = f.controller_zoh(&k, h).unwrap();
    let (n, nf) = (plant.n_x(), f.n_f());
    // exp of [[A h, B_u h, B_q h, 0], [0, 0, 0, 0], [0, 0, 0, I], [0, 0, 0, 0]].
    let big = n + 4 + 8;
    let blk = Mat::from_fn(big, big, |i, j| {
        if i < n {
            if j < n {
                plant.a[(i, j)] * h
            } else if j < n + 4 {
                plant.b_u[(i, j - n)] * h
            } else if j < n + 8 {
                plant.b_w[(i, j - n - 4)] * h
            } else {
                0.0
            }
        } else if i >= n + 4 && i < n + 8 && j == i + 4 {
            1.0
        } else {
            0.0
        }
    });
    let e = hmas_model::linalg::expm::expm(blk.as_ref());
    let cx = f.c_m.submatrix(0, 0, f.c_m.nrows(), n).to_owned();
    let dq = f.c_m.submatrix(0, n, f.c_m.nrows(), 4).to_owned();
    // The continuous loop's equilibrium on the first road sample, z = (x, ε), x̂_f = [x; 0] + ε.
    let q = &t.road.q;
    let bq = Mat::from_fn(cl.n_x(), 1, |i, _| {
        -(0..4).map(|j| cl.b[(i, j)] * q[0][j]).sum::<f64>()
    });
    let z0 = cl.a.partial_piv_lu().solve(&bq);
    let mut x: Vec<f64> = (0..n).map(|i| z0[(i, 0)]).collect();
    let mut xh: Vec<f64> = (0..nf)
        .map(|i| z0[(n + i, 0)] + if i < n { z0[(i, 0)] } else { 0.0 })
        .collect();
    let mut ms = [0.0f64; 11];
    for step in 0..q.len() {
        let u: Vec<f64> = (0..4)
            .map(|r| (0..nf).map(|j| ctrl.c[(r, j)] * xh[j]).sum())
            .collect();
        let y_m: Vec<f64> = (0..cx.nrows())
            .map(|r| {
                (0..n).map(|j| cx[(r, j)] * x[j]).sum::<f64>()
                    + (0..4)
                        .map(|j| dq[(r, j)] * q[step][j] + f.d_m[(r, j)] * u[j])
                        .sum::<f64>()
            })
            .collect();
        for (o, m) in ms.iter_mut().enumerate() {
            let y: f64 = (0..n).map(|j| plant.c[(o, j)] * x[j]).sum::<f64>()
                + (0..4)
                    .map(|j| plant.d_u[(o, j)] * u[j] + plant.d_w[(o, j)] * q[step][j])
                    .sum::<f64>();
            *m += y * y;
        }
        if step + 1 == q.len() {
            break;
        }
        let qn = q[step + 1];
        x = (0..n)
            .map(|i| {
                (0..n).map(|j| e[(i, j)] * x[j]).sum::<f64>()
                    + (0..4)
                        .map(|j| {
                            let (ga, gb) = (e[(i, n + 4 + j)], e[(i, n + 8 + j)]);
                            e[(i, n + j)] * u[j] + (ga - gb) * q[step][j] + gb * qn[j]
                        })
                        .sum::<f64>()
            })
            .collect();
        xh = (0..nf)
            .map(|i| {
                (0..nf).map(|j| ctrl.a[(i, j)] * xh[j]).sum::<f64>()
                    + (0..y_m.len()).map(|j| ctrl.b[(i, j)] * y_m[j]).sum::<f64>()
            })
            .collect();
    }
    for (j, m) in ms.iter().enumerate() {
        let got = (m / q.len() as f64).sqrt();
        let e = (got / want.y[j] - 1.0).abs();
        assert!(
            e < 0.01,
            "index {j}: discrete {got} against continuous {} ({:.3} %)",
            want.y[j],
            100.0 * e
        );
    }
}

/// `[control] controller` and `[sensing]`: bad values name the field and the fix; an LQR
/// config that spells out the defaults hashes as the paper's; the sensing defines the hash of an
/// LQG run only.
#[test]
fn the_sensing_config_is_validated() {
    let err = |text: &str| Config::from_toml_str(text).unwrap_err().to_string();
    let e = err("[control]\ncontroller = \"lqg\"\n[sensing]\nsensors = [\"zs_acc_9\"]\n");
    assert!(
        e.contains("sensing.sensors[0]") && e.contains("zs_acc_1..4"),
        "{e}"
    );
    let e = err("[sensing]\nsensors = [\"e_1\", \"e_1\"]\n");
    assert!(e.contains("listed twice"), "{e}");
    let e = err("[sensing]\nnoise = { stroke = -1e-5 }\n");
    assert!(e.contains("sensing.noise.stroke"), "{e}");
    let e = err("[sensing]\nprocess_noise = -1.0\n");
    assert!(e.contains("sensing.process_noise"), "{e}");
    let e = err("[control]\ncontroller = \"kalman\"\n");
    assert!(e.contains("control.controller"), "{e}");
    let e = err("[control]\ncontroller = \"lqg\"\n[actuator]\nrate_rms_max = 5e4\n");
    assert!(e.contains("bandwidth_hz"), "{e}");
    let d = Config::default();
    let same =
        Config::from_toml_str("[control]\ncontroller = \"lqr\"\n[sensing]\nprocess_noise = 0.0\n")
            .unwrap();
    assert_eq!(same.model_hash(), d.model_hash());
    assert_eq!(same.to_toml_string(), d.to_toml_string());
    let lqr_other = Config::from_toml_str("[sensing]\nsensors = [\"e_1\"]\n").unwrap();
    assert_eq!(
        lqr_other.model_hash(),
        d.model_hash(),
        "LQR ignores the sensing"
    );
    let lqg = Config::from_toml_str("[control]\ncontroller = \"lqg\"\n").unwrap();
    let lqg_other =
        Config::from_toml_str("[control]\ncontroller = \"lqg\"\n[sensing]\nsensors = [\"e_1\"]\n")
            .unwrap();
    assert_ne!(lqg.model_hash(), d.model_hash());
    assert_ne!(lqg.model_hash(), lqg_other.model_hash());
    // And it round-trips.
    assert_eq!(
        Config::from_toml_str(&lqg_other.to_toml_string()).unwrap(),
        lqg_other
    );
}

/// LQG over operating conditions. On the empty car at four speeds (one plant, the filter
/// designed at the first condition's speed) the shared evaluation (one Schur form and one set of
/// wheel responses, the noise part once) agrees with each condition alone. With a payload the
/// filter was not designed for, the loop is the general one, and the Bryson LQG loop is
/// unstable: output feedback has no guaranteed margins, and this one (body accelerometers, whose
/// force feedthrough 1/m the filter cancels with the design mass, and absolute heights fed back)
/// loses stability already at +10 kg; full-state LQR keeps it.
#[test]
fn lqg_over_operating_conditions() {
    let mut text = String::from("[control]\ncontroller = \"lqg\"\n");
    for v in [30.0, 60.0, 90.0, 120.0] {
        text.push_str(&format!(
            "[[conditions]]\nv_kmh = {v}\nclass = \"C\"\npayload = 0.0\nweight = 1.0\n"
        ));
    }
    let cfg = Config::from_toml_str(&text).unwrap();
    let ev = Evaluator::from_config(&cfg).unwrap();
    let k = ev
        .lqr(&hmas_model::compare::bryson_for(&cfg).unwrap())
        .unwrap()
        .k;
    let (agg, each) = ev.score_gain(&k);
    assert_eq!(agg.status, hmas_model::evaluator::Status::Ok);
    assert_eq!(each.len(), 4);
    for (i, o) in each.iter().enumerate() {
        let alone = ev.for_condition(i).score_gain(&k).0;
        for j in 0..11 {
            let e = (o.ratios[j] / alone.ratios[j] - 1.0).abs();
            assert!(e < 1e-9, "condition {i} index {j}: {e:e}");
        }
        assert!(ev
            .closed_loop(&ev.conditions[i].plant, &k)
            .noise
            .unwrap()
            .fixed_block
            .is_some());
    }
    // A payload the filter was not designed for.
    for payload in [10.0, 350.0] {
        let loaded = hmas_model::model::Plant::from_config(&cfg.with_payload(payload)).unwrap();
        let lqg = ev.closed_loop(&loaded, &k);
        assert!(lqg.noise.as_ref().unwrap().fixed_block.is_none());
        let worst = |p: Vec<(f64, f64)>| p.iter().map(|z| z.0).fold(f64::NEG_INFINITY, f64::max);
        assert!(
            worst(lqg.poles().unwrap()) > 0.0,
            "+{payload} kg: LQG stable"
        );
        let lqr = hmas_model::closed_loop::ClosedLoop::new(&loaded, &k);
        assert!(
            worst(lqr.poles().unwrap()) < 0.0,
            "+{payload} kg: LQR unstable"
        );
    }
}

/// A wheel accelerometer sees the UMF residual F_h directly (it is a force on the wheel): the
/// estimation error's input from F_h is L·D_ω − E·B_ω, not −E·B_ω alone.
#[test]
fn wheel_accelerometers_see_the_umf_residual() {
    let ev = Evaluator::from_config(&Config::default()).unwrap();
    let st = stationary(&ev);
    let s = Sensing::with_scale(&["zt_acc_1", "stroke_1"], 1.0).unwrap();
    let f = Filter::design(&ev.plant, &st.spectrum, &s).unwrap();
    let k = ev.lqr(&[1.0; 15]).unwrap().k;
    let cl = f.closed_loop(&ev.plant, &k);
    let n = ev.plant.n_x();
    // F_h1 is ω column 4; the wheel accelerometer sees it through the wheel's velocity row.
    use hmas_model::model::{dof_t, N_DOF};
    let seen = ev.plant.b_w[(N_DOF + dof_t(0), 4)];
    assert!(seen != 0.0);
    for i in 0..f.n_f() {
        let e_b = if i < n { ev.plant.b_w[(i, 4)] } else { 0.0 };
        let want = f.l[(i, 0)] * seen - e_b;
        let got = cl.b[(n + i, 4)];
        assert!(
            (got - want).abs() <= 1e-12 * want.abs().max(1e-300),
            "row {i}: {got} {want}"
        );
    }
}

/// With an actuator power limit the sheet is computed; an LQG loop on an ideal actuator has no
/// finite force rate, and a worker's answer that carries NaN there is consistent, one that
/// carries a number is not.
#[test]
fn an_lqg_power_limit_is_checked_without_a_force_rate() {
    let mut cfg = Config::default();
    cfg.control.controller = hmas_model::config::ControlLaw::Lqg;
    cfg.actuator.power_max = 2000.0;
    let ev = Evaluator::from_config(&cfg).unwrap();
    let o = ev.evaluate(&hmas_model::compare::bryson_for(&cfg).unwrap());
    assert_eq!(o.status, hmas_model::evaluator::Status::Ok);
    assert!(o.force_rate_rms.iter().all(|r| r.is_nan()));
    assert!(o.power_pos.iter().all(|p| p.is_finite() && *p > 0.0));
    ev.consistent(&o).unwrap();
    let mut forged = o;
    forged.force_rate_rms = [1.0; 4];
    assert!(ev.consistent(&forged).is_err());
}

/// The loop as the ECU runs it (`hmas_model::ecu`: the controller's step, the vehicle held over
/// each tick, the road held, from rest) against the continuous LQG loop's time-domain run (noise
/// off), at 5 kHz; and its saturation: a limit never reached changes no bit, a low one bounds
/// every command.
#[test]
fn the_ecu_loop_reproduces_the_continuous_loop() {
    use hmas_model::config::{EvaluatorKind, ScenarioKind};
    use hmas_model::ecu::{run, Vehicle};
    let mut cfg = Config::default();
    cfg.evaluator.dt = 2e-4;
    let td = Evaluator::new(&cfg, EvaluatorKind::Time, ScenarioKind::Random)
        .unwrap()
        .with_law(hmas_model::config::ControlLaw::Lqg)
        .unwrap();
    let Response::Time(t) = &td.nominal().response else {
        unreachable!()
    };
    let f = td.filter.clone().unwrap();
    let k = td
        .lqr(&hmas_model::compare::bryson_for(&cfg).unwrap())
        .unwrap()
        .k;
    let mut cl = f.closed_loop(&td.plant, &k);
    cl.noise = None;
    let want = t.rms(&cl).unwrap();
    let dt = t.road.dt;
    let sensors: Vec<String> = f.sensors.iter().map(|s| s.name()).collect();
    let vehicle = Vehicle::new(&td.plant, &hmas_model::lqg::catalogue(), dt).unwrap();
    assert_eq!(vehicle.n_out(), 11 + 16);
    let ecu = f.ecu(&k, dt, None).unwrap();
    let free = run(&ecu, &vehicle, &sensors, &t.road.q).unwrap();
    let rms = free.rms();
    for (j, w) in want.y.iter().enumerate() {
        let e = (rms[4 + j] / w - 1.0).abs();
        assert!(
            e < 0.01,
            "index {j}: ECU loop {} against continuous {w} ({:.3} %)",
            rms[4 + j],
            100.0 * e
        );
    }
    // The step is the discrete controller A_d = Φ − Γ_u K̄ of the export, to rounding.
    let d = ecu.discrete();
    let zoh = f.controller_zoh(&k, dt).unwrap();
    let diff = (&d.a - &zoh.a).norm_max() / zoh.a.norm_max();
    assert!(diff < 1e-14, "A_d differs by {diff:e}");
    // A limit above every command changes nothing; a low one bounds them all.
    let peak = free.u.iter().flatten().fold(0.0f64, |m, u| m.max(u.abs()));
    let high = f.ecu(&k, dt, Some(2.0 * peak)).unwrap();
    assert_eq!(run(&high, &vehicle, &sensors, &t.road.q).unwrap(), free);
    let low = f.ecu(&k, dt, Some(0.3 * peak)).unwrap();
    let clipped = run(&low, &vehicle, &sensors, &t.road.q).unwrap();
    assert!(clipped.u.iter().flatten().all(|u| u.abs() <= 0.3 * peak));
    assert!(clipped.u.iter().flatten().any(|u| u.abs() == 0.3 * peak));
    // Another tick than the vehicle's, or a sensor it has not, is refused.
    let other = Vehicle::new(&td.plant, &hmas_model::lqg::catalogue(), dt * 2.0).unwrap();
    assert!(run(&ecu, &other, &sensors, &t.road.q).is_err());
    assert!(run(&ecu, &vehicle, &["nope".to_string()], &t.road.q).is_err());
}
