//! Road preview with output feedback (docs/model.md §11g): the feedforward driven by the
//! Kalman filter's front road estimate and its delay line, against the same design's ideal
//! preview (the true road) and against LQG without preview.

mod common;

use common::preview_part;
use hmas_model::closed_loop::Rms;
use hmas_model::config::{Config, ControlLaw, EvaluatorKind, PreviewMode, ScenarioKind};
use hmas_model::control::{Weights, REFERENCE_DESIGN};
use hmas_model::evaluator::Evaluator;
use hmas_model::model::N_U;

fn lqg(mode: PreviewMode) -> Config {
    let mut cfg = Config::default();
    cfg.control.controller = ControlLaw::Lqg;
    cfg.control.preview = mode;
    cfg
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

/// H and the RMS of weights `w` on `ev` with the design's preview (or none).
fn score(ev: &Evaluator, w: &Weights) -> (f64, Rms) {
    let sol = ev.lqr(w).unwrap();
    let ev = ev.with_design_preview(w, &sol).unwrap();
    (ev.score_gain(&sol.k).0.h, ev.rms_for_gain(&sol.k).unwrap())
}

/// The separation that makes the estimated preview a feedforward: on the design plant a
/// command added to the loop (as u_ff is) does not reach the filter's road estimate at all.
/// Measured on the loop's matrices by a dense solve of (jωI − A) x = b at several ω: the
/// transfer from each command to q̂₁, q̂₂ against the road's.
#[test]
fn the_road_estimate_does_not_see_the_command() {
    use faer::linalg::solvers::Solve;
    use faer::Mat;
    let ev = Evaluator::from_config(&lqg(PreviewMode::Wheelbase)).unwrap();
    let sol = ev.lqr(&REFERENCE_DESIGN).unwrap();
    let f = ev.filter.as_ref().unwrap();
    let cl = ev.closed_loop(&ev.plant, &sol.k);
    let rows = f.front_road_rows(&ev.plant);
    let n = cl.n_x();
    // Response of rows·x to input column b at ω, via the real form [[−A, −ωI], [ωI, −A]].
    let gain = |rows: &Mat<f64>, b: &Mat<f64>, w: f64| -> f64 {
        let big = Mat::from_fn(2 * n, 2 * n, |i, j| {
            let (bi, bj) = (i / n, j / n);
            let (ii, jj) = (i % n, j % n);
            let a = -cl.a[(ii, jj)];
            let eye = if ii == jj { w } else { 0.0 };
            match (bi, bj) {
                (0, 0) | (1, 1) => a,
                (0, 1) => -eye,
                _ => eye,
            }
        });
        let rhs = Mat::from_fn(2 * n, b.ncols(), |i, j| if i < n { b[(i, j)] } else { 0.0 });
        let x = big.partial_piv_lu().solve(&rhs);
        let mut worst = 0.0f64;
        for j in 0..b.ncols() {
            for r in 0..2 {
                let (mut re, mut im) = (0.0, 0.0);
                for i in 0..n {
                    re += rows[(r, i)] * x[(i, j)];
                    im += rows[(r, i)] * x[(n + i, j)];
                }
                worst = worst.max(re.hypot(im));
            }
        }
        worst
    };
    let road = cl.b.subcols(0, 4).to_owned();
    // The car's displacements (the first 11 states): what the command does move, in metres.
    let moved = |hz: f64| {
        (0..11)
            .map(|d| {
                let one = Mat::from_fn(2, n, |r, j| if r == 0 && j == d { 1.0 } else { 0.0 });
                gain(&one, &cl.b_s, 2.0 * std::f64::consts::PI * hz)
            })
            .fold(0.0, f64::max)
    };
    for hz in [0.3, 1.5, 10.0, 80.0] {
        let w = 2.0 * std::f64::consts::PI * hz;
        let g_rv = gain(&rows, &cl.b_s, w);
        let g_rw = gain(&rows, &road, w);
        let g_zv = moved(hz);
        let rel = g_rv / g_zv;
        eprintln!(
            "{hz} Hz: |q̂/u| {g_rv:.3e} m/N against the car's largest |x/u| {g_zv:.3e} m/N (relative {rel:.2e}); |q̂/q| {g_rw:.3e}"
        );
        assert!(
            g_rw > 1e-3,
            "{hz} Hz: the estimate hardly sees the road ({g_rw:e})"
        );
        assert!(
            rel < 1e-12,
            "{hz} Hz: the command reaches the estimate ({rel:e})"
        );
    }
}

/// LQG with the estimated wheelbase preview against LQG without preview and the ideal
/// preview of the same design (K, filter and feedforward; the feedforward fed the true road),
/// on the default config with the default GA design: the estimate keeps most of what the
/// ideal preview gains, and costs more force than none.
#[test]
fn estimated_preview_keeps_most_of_the_ideal_gain() {
    let w: Weights = REFERENCE_DESIGN;
    let none = Evaluator::from_config(&lqg(PreviewMode::None)).unwrap();
    let est = Evaluator::from_config(&lqg(PreviewMode::Wheelbase)).unwrap();
    let ideal = est.with_ideal_preview();
    let (h0, r0) = score(&none, &w);
    let (he, re) = score(&est, &w);
    let (hi, ri) = score(&ideal, &w);
    let force = |r: &Rms| r.u.iter().map(|f| f * f).sum::<f64>().sqrt() / 2.0;
    eprintln!(
        "LQG: H without preview {h0:.4}, estimated preview {he:.4}, ideal preview {hi:.4}; \
         force RMS (quadratic mean) {:.1} / {:.1} / {:.1} N",
        force(&r0),
        force(&re),
        force(&ri)
    );
    let kept = (h0 - he) / (h0 - hi);
    eprintln!(
        "the estimate keeps {:.1} % of the ideal preview's gain in H",
        100.0 * kept
    );
    assert!(hi < h0 - 0.05, "ideal preview: H {hi} vs {h0}");
    assert!(he < h0 - 0.02, "estimated preview: H {he} vs {h0}");
    assert!(
        he > hi,
        "the estimate cannot beat the true road: {he} vs {hi}"
    );
    assert!(kept > 0.3, "the estimate keeps only {kept}");
}

/// With more and more accurate sensors (the default set plus wheel accelerometers, then all
/// at a tenth of the default noise) the filter's road estimate approaches the true road, so the price of estimation
/// falls: the estimated preview's H moves towards the ideal preview's.
#[test]
fn accurate_sensors_approach_the_ideal_preview() {
    let w: Weights = REFERENCE_DESIGN;
    let price = |scale: f64| {
        let mut cfg = lqg(PreviewMode::Wheelbase);
        cfg.sensing.sensors = [
            "zs_acc_1", "zs_acc_2", "zs_acc_3", "zs_acc_4", "stroke_1", "stroke_2", "stroke_3",
            "stroke_4", "zt_acc_1", "zt_acc_2", "zt_acc_3", "zt_acc_4",
        ]
        .map(String::from)
        .to_vec();
        let n = &mut cfg.sensing.noise;
        n.zs_acc *= scale;
        n.stroke *= scale;
        n.zt_acc *= scale;
        let est = Evaluator::from_config(&cfg).unwrap();
        let (he, _) = score(&est, &w);
        let (hi, _) = score(&est.with_ideal_preview(), &w);
        eprintln!(
            "noise x {scale:e}: H estimated {he:.4}, ideal {hi:.4}, price {:.4}",
            he - hi
        );
        (he, hi)
    };
    let (e1, i1) = price(1.0);
    // Below ≈ 0.05 of the defaults the filter Riccati equation is too ill-conditioned.
    let (e2, i2) = price(0.1);
    assert!(e1 - i1 > 0.0 && e2 - i2 > 0.0, "{e1} {i1} {e2} {i2}");
    assert!(
        (e2 - i2) < 0.5 * (e1 - i1),
        "price {} with accurate sensors vs {} with the defaults",
        e2 - i2,
        e1 - i1
    );
}

/// The stationary RMS with the estimated preview (road and noise through the feedforward by
/// the frequency integral, the loop's own noise by Lyapunov) against a 600 s time-domain run
/// (the filter's estimate on its samples, its delay line interpolated), every index and
/// force within 3 %, with the noise raised 30× so that the noise path matters.
#[test]
fn stationary_estimated_preview_agrees_with_a_long_run() {
    let mut cfg = lqg(PreviewMode::Wheelbase);
    cfg.scenario.random.duration = 600.0;
    cfg.scenario.random.seed = 11;
    let n = &mut cfg.sensing.noise;
    n.zs_acc *= 30.0;
    n.stroke *= 30.0;
    let st = Evaluator::new(&cfg, EvaluatorKind::Stationary, ScenarioKind::Random).unwrap();
    let td = Evaluator::new(&cfg, EvaluatorKind::Time, ScenarioKind::Random).unwrap();
    let w: Weights = REFERENCE_DESIGN;
    let sol = st.lqr(&w).unwrap();
    let a = st
        .with_design_preview(&w, &sol)
        .unwrap()
        .rms_for_gain(&sol.k)
        .unwrap();
    let b = td
        .with_design_preview(&w, &sol)
        .unwrap()
        .rms_for_gain(&sol.k)
        .unwrap();
    let ideal = st
        .with_ideal_preview()
        .with_design_preview(&w, &sol)
        .unwrap()
        .rms_for_gain(&sol.k)
        .unwrap();
    let mut worst = 0.0f64;
    for j in 0..11 + N_U {
        let (x, y, z) = if j < 11 {
            (a.y[j], b.y[j], ideal.y[j])
        } else {
            (a.u[j - 11], b.u[j - 11], ideal.u[j - 11])
        };
        let e = rel(y, x);
        worst = worst.max(e);
        eprintln!(
            "output {j}: stationary {x:.4e} time {y:.4e} ({:.2} %), ideal preview {z:.4e}",
            100.0 * e
        );
        assert!(e < 0.03, "output {j}: time {y} vs stationary {x}");
    }
    eprintln!("largest difference {:.2} %", 100.0 * worst);
}

/// The cases an estimated preview cannot evaluate are refused, naming the field and the way
/// out; a look-ahead preview with output feedback uses the measured road and is accepted.
#[test]
fn what_an_estimated_preview_cannot_do_is_refused() {
    let base = "[control]\npreview = \"wheelbase\"\ncontroller = \"lqg\"\n";
    for (extra, field) in [
        (
            "[[conditions]]\nv_kmh = 72.0\nclass = \"C\"\n[[conditions]]\nv_kmh = 72.0\nclass = \"C\"\npayload = 200.0\n",
            "control.preview",
        ),
        ("[uncertainty]\nm_s = 0.1\n", "uncertainty"),
        ("[evaluator]\numf_harmonics = true\n", "evaluator.umf_harmonics"),
    ] {
        let cfg = Config::from_toml_str(&format!("{base}{extra}")).unwrap();
        let e = Evaluator::from_config(&cfg).unwrap_err().to_string();
        assert!(e.contains(field), "{extra}: {e}");
        assert!(e.contains("preview = \"ahead\""), "{extra}: no way out in {e}");
    }
    let ahead = Config::from_toml_str(
        "[control]\npreview = \"ahead\"\npreview_ahead_s = 0.1\ncontroller = \"lqg\"\n",
    )
    .unwrap();
    let ev = Evaluator::from_config(&ahead).unwrap();
    let o = ev.evaluate(&REFERENCE_DESIGN);
    assert!(o.h.is_finite(), "{o:?}");
    assert!(!ev.estimated_preview);
}

/// The evaluator's grid (Filon's rule per delay difference, for the road and for the noise
/// through the feedforward, and the noise's 1/f² tail beyond f_max) against a dense plain grid
/// that runs 4× further before its tail.
#[test]
fn the_estimated_preview_integral_matches_a_dense_grid() {
    use hmas_model::evaluator::Response;
    use hmas_model::stationary::Stationary;
    let mut cfg = lqg(PreviewMode::Wheelbase);
    // Noise 30× the defaults: its path through the feedforward is then a large part.
    cfg.sensing.noise.zs_acc *= 30.0;
    cfg.sensing.noise.stroke *= 30.0;
    let ev = Evaluator::from_config(&cfg).unwrap();
    let w: Weights = REFERENCE_DESIGN;
    let sol = ev.lqr(&w).unwrap();
    let ev = ev.with_design_preview(&w, &sol).unwrap();
    let cl = ev.closed_loop_at(0, &sol.k);
    assert!(cl.preview_estimate.is_some());
    let Response::Stationary(st) = &ev.nominal().response else {
        panic!("stationary")
    };
    let dense = Stationary {
        filon_above: f64::INFINITY,
        points_per_decade: 800,
        f_max: 4.0 * st.f_max,
        ..st.clone()
    };
    let (a, b) = (st.rms(&cl).unwrap(), dense.rms(&cl).unwrap());
    let mut worst = 0.0f64;
    for j in 0..11 + N_U {
        let (x, y) = if j < 11 {
            (a.y[j], b.y[j])
        } else {
            (a.u[j - 11], b.u[j - 11])
        };
        worst = worst.max(rel(x, y));
    }
    eprintln!("the evaluator's grid against a dense one to 4 f_max: {worst:.2e}");
    assert!(worst < 1e-4, "{worst:e}");
}

/// The sampled controller of an LQG design with wheelbase preview, as an ECU runs it: the
/// estimator's hold, K on the estimate, and the feedforward over a ring of the estimator's own
/// front road states (q̂₁, q̂₂ of ξ_{k+1}). Against the continuous loop with the same filter,
/// K and exact-delay feedforward on its continuous estimate, on the same road (time domain,
/// sensor noise off in both): every index, force and the preview's own part of each signal.
/// The ring's feedforward is checked tick by tick against the kernel at (k+1)T on the
/// estimates the ECU holds (an off-by-one tick fails it), and the step reads no road input.
#[test]
fn the_ecu_loop_with_estimated_preview_reproduces_the_continuous_loop() {
    use hmas_model::ecu::{run, run_road, EcuPreview, RoadSource, Vehicle};
    use hmas_model::evaluator::Response;
    use hmas_model::preview::PreviewBase;
    use std::sync::Arc;
    let mut cfg = lqg(PreviewMode::Wheelbase);
    cfg.evaluator.dt = 2e-4;
    let td = Evaluator::new(&cfg, EvaluatorKind::Time, ScenarioKind::Random).unwrap();
    let Response::Time(t) = &td.nominal().response else {
        unreachable!()
    };
    let w: Weights = REFERENCE_DESIGN;
    let sol = td.lqr(&w).unwrap();
    let road = td.nominal().preview_road.unwrap();
    let ff = PreviewBase::new(&td.plant, &w, &sol)
        .unwrap()
        .feedforward(&road)
        .unwrap();
    let f = td.filter.clone().unwrap();
    // The continuous loop without sensor noise (its intensity 0, the filter as designed).
    let mut cl = td
        .with_design_preview(&w, &sol)
        .unwrap()
        .closed_loop_at(0, &sol.k);
    let mut noise = (**cl.noise.as_ref().unwrap()).clone();
    noise.v.iter_mut().for_each(|v| *v = 0.0);
    cl.noise = Some(Arc::new(noise));
    assert!(cl.preview_estimate.is_some());
    // Without the filter's block structure the time domain cannot take the estimate from a
    // run without the feedforward, and says so.
    let no_filter = hmas_model::closed_loop::ClosedLoop {
        noise: None,
        ..cl.clone()
    };
    let e = t.rms(&no_filter).unwrap_err();
    assert!(
        matches!(e, hmas_model::linalg::LinalgError::EstimateSeesCommand(_)),
        "{e}"
    );
    let free_cl = hmas_model::closed_loop::ClosedLoop {
        preview: None,
        preview_estimate: None,
        ..cl.clone()
    };
    let want = t.rms(&cl).unwrap();
    let plain = t.rms(&free_cl).unwrap();
    let dt = t.road.dt;
    let q = &t.road.q;
    let sensors: Vec<String> = f.sensors.iter().map(|s| s.name()).collect();
    let vehicle = Vehicle::new(&td.plant, &hmas_model::lqg::catalogue(), dt).unwrap();
    let states = f.front_road_states();
    let pv = EcuPreview::estimated(&ff, dt, states).unwrap();
    assert_eq!(pv.source, RoadSource::Estimated { states });
    // A filter does not estimate the road ahead of the wheels.
    let mut ahead_road = road;
    ahead_road.ahead = 0.05;
    let ahead_ff = PreviewBase::new(&td.plant, &w, &sol)
        .unwrap()
        .feedforward(&ahead_road)
        .unwrap();
    assert!(EcuPreview::estimated(&ahead_ff, dt, states).is_err());
    let plain_ecu = f.ecu(&sol.k, dt, None).unwrap();
    let ecu = plain_ecu.clone().with_preview(Some(pv.clone()));
    assert_eq!(ecu.n_road(), 0, "the estimated preview reads no road input");
    // Road heights given to a controller that reads none are refused.
    let r = vec![[0.0; 2]; q.len()];
    assert!(run_road(&ecu, &vehicle, &sensors, q, &r).is_err());
    // The loop by hand, to see the ring: after step k its newest entry is q̂(t_{k+1}).
    let taps = ff.taps(dt).unwrap();
    let mut x = vec![0.0; vehicle.n];
    let mut s = ecu.init();
    let mut o = vec![0.0; vehicle.n_out()];
    let mut xw = vec![0.0; vehicle.n + hmas_model::ecu::VEHICLE_INPUTS];
    let idx: Vec<usize> = sensors
        .iter()
        .map(|n| vehicle.names.iter().position(|m| m == n).unwrap())
        .collect();
    let mut est: Vec<[f64; 2]> = Vec::with_capacity(q.len());
    let (mut num, mut den, mut late) = ([0.0; 4], [0.0; 4], [0.0; 4]);
    for (k, qk) in q.iter().enumerate() {
        let u = s.u;
        vehicle.state_and_inputs(&x, &u, qk, &mut xw);
        vehicle.outputs(&xw, &mut o);
        let y: Vec<f64> = idx.iter().map(|&i| o[i]).collect();
        vehicle.step(&xw, &mut x);
        ecu.step(&mut s, &y);
        let newest = s.ring[s.head];
        assert_eq!(newest, [s.xi[states[0]], s.xi[states[1]]]);
        est.push(newest);
        if k < pv.len() + 2 {
            continue;
        }
        // The road at the instant s as the controller knows it after step k: the estimates
        // at t_{j+1}, j ≤ k, interpolated, and e^{−α s} q̂(t_{k+1}) beyond the newest.
        let known = |s_: f64, lag: usize| -> [f64; 2] {
            let xk = s_ / dt - 1.0 - lag as f64;
            let k = k - lag;
            if xk > k as f64 {
                let w = (-road.alpha * (xk - k as f64) * dt).exp();
                return [w * est[k][0], w * est[k][1]];
            }
            let j = xk.floor();
            let phi = xk - j;
            let (a, b) = (est[j as usize], est[(j as usize + 1).min(k)]);
            [
                (1.0 - phi) * a[0] + phi * b[0],
                (1.0 - phi) * a[1] + phi * b[1],
            ]
        };
        let kernel = |lag: usize| -> [f64; 4] {
            let mut v = [0.0; 4];
            let t1 = (k + 1) as f64 * dt;
            for (i, tap) in taps.front.iter().enumerate() {
                let r = known(t1 + i as f64 * dt, lag);
                for (f, w) in v.iter_mut().enumerate() {
                    *w += tap[f][0] * r[0] + tap[f][1] * r[1];
                }
            }
            for (i, tap) in taps.rear.iter().enumerate() {
                let r = known(t1 + i as f64 * dt - road.tau, lag);
                for (f, w) in v.iter_mut().enumerate() {
                    *w += tap[f][0] * r[0] + tap[f][1] * r[1];
                }
            }
            v
        };
        let got = pv.feedforward(&s.ring, s.head);
        let (exact, stale) = (kernel(0), kernel(1));
        for i in 0..4 {
            num[i] += (got[i] - exact[i]).powi(2);
            den[i] += exact[i].powi(2);
            late[i] += (stale[i] - exact[i]).powi(2);
        }
    }
    for i in 0..4 {
        let (e, tick) = ((num[i] / den[i]).sqrt(), (late[i] / den[i]).sqrt());
        eprintln!(
            "feedforward {i}: the ring against the kernel on the estimates {e:.1e} of its RMS (on estimates a tick old: {tick:.1e})"
        );
        assert!(e < 1e-12 && tick > 1e-3, "feedforward {i}: {e:e}, {tick:e}");
    }
    let got_run = run(&ecu, &vehicle, &sensors, q).unwrap();
    let free_run = run(&plain_ecu, &vehicle, &sensors, q).unwrap();
    let with = t.trajectory(&cl).unwrap();
    let without = t.trajectory(&free_cl).unwrap();
    let mut worst_part: f64 = 0.0;
    for j in 0..11 + N_U {
        let (ecu_part, continuous_part, e) =
            preview_part(&got_run, &free_run, &with, &without, j, q.len());
        worst_part = worst_part.max(e);
        eprintln!(
            "signal {j}: the preview's part, ECU {ecu_part:.4e} continuous {continuous_part:.4e} ({:.3} %)",
            100.0 * e
        );
        assert!(
            e < 0.02,
            "signal {j}: the preview's part differs by {:.3} %",
            100.0 * e
        );
    }
    let (got, free) = (got_run.rms(), free_run.rms());
    let mut worst: f64 = 0.0;
    for j in 0..11 {
        let e = rel(got[4 + j], want.y[j]);
        worst = worst.max(e);
        eprintln!(
            "index {j}: ECU {:.5e} continuous {:.5e} ({:.3} %); without preview ECU {:.5e} continuous {:.5e}",
            got[4 + j],
            want.y[j],
            100.0 * e,
            free[4 + j],
            plain.y[j]
        );
        assert!(e < 0.02, "index {j}: {:.3} %", 100.0 * e);
    }
    for i in 0..N_U {
        let e = rel(got[i], want.u[i]);
        worst = worst.max(e);
        eprintln!(
            "force {i}: ECU {:.2} continuous {:.2} ({:.3} %); without preview ECU {:.2} continuous {:.2}",
            got[i], want.u[i], 100.0 * e, free[i], plain.u[i]
        );
        assert!(e < 0.04, "force {i}: {:.3} %", 100.0 * e);
    }
    eprintln!(
        "largest ECU/continuous difference {:.3} %, of the preview's part {:.3} %",
        100.0 * worst,
        100.0 * worst_part
    );
    // The preview matters on this road: the rear eccentricity falls well beyond the tolerance.
    assert!(
        got[4 + 3] < 0.95 * free[4 + 3],
        "e3 {} vs {}",
        got[7],
        free[7]
    );
}
