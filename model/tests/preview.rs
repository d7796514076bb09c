//! Road preview (docs/model.md §13): the exact-delay design against the Padé chain, the
//! stationary evaluation against a long time-domain run, and the cases that have no preview.

mod common;

use common::preview_part;
use hmas_model::closed_loop::{ClosedLoop, Rms};
use hmas_model::config::{Config, EvaluatorKind, PreviewMode, ScenarioKind};
use hmas_model::control::{Weights, REFERENCE_DESIGN};
use hmas_model::evaluator::{Evaluator, Response};
use hmas_model::preview::{Feedforward, PreviewBase, PreviewRoad};
use hmas_model::stationary::Stationary;
use std::sync::Arc;

fn with_preview(mode: PreviewMode, ahead: f64) -> Config {
    let mut cfg = Config::default();
    cfg.control.preview = mode;
    cfg.control.preview_ahead_s = ahead;
    cfg
}

fn rel(a: f64, b: f64) -> f64 {
    (a / b - 1.0).abs()
}

/// Every RMS of the design evaluated with the Padé-chain feedforward converges to the
/// exact-delay design's as the sections shorten (an error ∝ section length³),
/// both on a dense plain grid (the chain's terms are not split by delay, so Filon's rule does
/// not apply to them); and the exact design's RMS on the evaluator's own grid (Filon's rule for
/// each delay difference) equals the dense grid's.
#[test]
fn the_exact_delay_design_is_the_limit_of_the_pade_chain() {
    for (mode, ahead) in [(PreviewMode::Wheelbase, 0.0), (PreviewMode::Ahead, 0.1)] {
        let cfg = with_preview(mode, ahead);
        let ev = Evaluator::from_config(&cfg).unwrap();
        let w: Weights = REFERENCE_DESIGN;
        let sol = ev.lqr(&w).unwrap();
        let base = PreviewBase::new(&ev.plant, &w, &sol).unwrap();
        let road = ev.nominal().preview_road.unwrap();
        let Response::Stationary(st) = &ev.nominal().response else {
            panic!("stationary")
        };
        let dense = Stationary {
            filon_above: f64::INFINITY,
            points_per_decade: 800,
            ..st.clone()
        };
        let rms_of = |st: &Stationary, ff: Feedforward| {
            let cl = ClosedLoop::new(&ev.nominal().plant, &sol.k).with_preview(Some(Arc::new(ff)));
            st.rms(&cl).unwrap()
        };
        let largest = |a: &Rms, b: &Rms| {
            (0..11)
                .map(|j| rel(a.y[j], b.y[j]))
                .chain((0..4).map(|i| rel(a.u[i], b.u[i])))
                .fold(0.0, f64::max)
        };
        let exact = rms_of(&dense, base.feedforward(&road).unwrap());
        let quick = rms_of(st, base.feedforward(&road).unwrap());
        let e = largest(&quick, &exact);
        eprintln!("{mode:?}: the evaluator's grid against a dense one: {e:.2e}");
        assert!(e < 1e-5, "{mode:?}: {e:e}");
        let mut errs = Vec::new();
        for per_tau in [4, 8, 16, 32, 64] {
            let chain = rms_of(&dense, Feedforward::chain(&base, &road, per_tau).unwrap());
            let e = largest(&chain, &exact);
            eprintln!(
                "{mode:?}: {per_tau:>2} Padé sections per tau: largest RMS difference {e:.2e}"
            );
            errs.push(e);
        }
        assert!(errs.windows(2).all(|p| p[1] < p[0]), "{mode:?}: {errs:?}");
        // SPEC §19's 1e-4 at 32 sections per τ holds for the wheelbase; a look-ahead lengthens
        // the chain (as many sections again over t_p), which doubles the error.
        assert!(
            errs[3] < 2e-4,
            "{mode:?}: 32 sections per tau: {:e}",
            errs[3]
        );
        assert!(
            errs[4] < 3e-5,
            "{mode:?}: 64 sections per tau: {:e}",
            errs[4]
        );
    }
}

/// The stationary RMS with preview (the feedforward's frequency response on the true road)
/// against a 600 s time-domain run (the feedforward as a kernel over the road samples
/// ahead), every index and force within 3 % (the record's scatter is ~2 %).
#[test]
fn stationary_preview_agrees_with_a_long_time_domain_run() {
    for (mode, ahead) in [(PreviewMode::Wheelbase, 0.0), (PreviewMode::Ahead, 0.1)] {
        let mut cfg = with_preview(mode, ahead);
        cfg.scenario.random.duration = 600.0;
        cfg.scenario.random.seed = 11;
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
        let plain = st.rms_for_gain(&sol.k).unwrap();
        for j in 0..11 {
            let e = rel(b.y[j], a.y[j]);
            eprintln!(
                "{mode:?} index {j}: stationary {:.4e} time {:.4e} ({:.2} %), without preview {:.4e}",
                a.y[j],
                b.y[j],
                100.0 * e,
                plain.y[j]
            );
            assert!(
                e < 0.03,
                "{mode:?} index {j}: time {} vs stationary {}",
                b.y[j],
                a.y[j]
            );
        }
        for i in 0..4 {
            let e = rel(b.u[i], a.u[i]);
            eprintln!(
                "{mode:?} force {i}: stationary {:.1} time {:.1} ({:.2} %), without preview {:.1}",
                a.u[i],
                b.u[i],
                100.0 * e,
                plain.u[i]
            );
            assert!(
                e < 0.03,
                "{mode:?} force {i}: time {} vs stationary {}",
                b.u[i],
                a.u[i]
            );
        }
    }
}

/// Preview lowers the default GA design's H (SPEC §19: from 9.694 to about 8.7) and its
/// forces, with the same feedback K.
#[test]
fn preview_improves_the_default_design() {
    let plain = Evaluator::from_config(&Config::default()).unwrap();
    let h0 = plain.evaluate(&REFERENCE_DESIGN).h;
    let mut last = h0;
    for (mode, ahead) in [
        (PreviewMode::Wheelbase, 0.0),
        (PreviewMode::Ahead, 0.05),
        (PreviewMode::Ahead, 0.2),
    ] {
        let ev = Evaluator::from_config(&with_preview(mode, ahead)).unwrap();
        let o = ev.evaluate(&REFERENCE_DESIGN);
        eprintln!("{mode:?} {ahead} s: H {:.4} (without preview {h0:.4})", o.h);
        assert!(o.h < last, "{mode:?} {ahead}: H {} not below {last}", o.h);
        last = o.h;
    }
}

/// A speed of 0 has no preview; a look-ahead without "ahead" is refused with the field named
/// (preview with output feedback: tests/lqg_preview.rs).
#[test]
fn meaningless_previews_are_refused() {
    let e = PreviewRoad::new(PreviewMode::Wheelbase, 0.0, 0.0, 2.6, 0.011).unwrap_err();
    assert!(e.contains("speed"), "{e}");
    assert!(PreviewRoad::new(PreviewMode::None, 0.0, 0.0, 2.6, 0.011)
        .unwrap()
        .is_none());
    for (text, field) in [
        (
            "[control]\npreview_ahead_s = 0.2\n",
            "control.preview_ahead_s",
        ),
        (
            "[control]\npreview = \"ahead\"\n",
            "control.preview_ahead_s",
        ),
        (
            "[control]\npreview = \"ahead\"\npreview_ahead_s = 5.0\n",
            "control.preview_ahead_s",
        ),
    ] {
        let e = Config::from_toml_str(text).unwrap_err().to_string();
        assert!(e.contains(field), "{text}: {e}");
    }
}

/// The sampled controller with preview (SPEC §17, §19) as an ECU runs it at 5 kHz — the
/// default sensors' estimator, K of the default GA design, the feedforward as a ring buffer
/// of the road heights ahead of the front axle — against the continuous loop of the same
/// estimator and K with the exact-delay feedforward, on the same road (time domain, no
/// sensor noise). A look-ahead of a fractional number of ticks exercises the interpolation of
/// the front samples too; the rear's τ/T is fractional at 72 km/h.
#[test]
fn the_ecu_loop_with_preview_reproduces_the_continuous_loop() {
    use hmas_model::config::ControlLaw;
    use hmas_model::ecu::{road_ahead, run, run_road, EcuPreview, Vehicle};
    for (mode, ahead) in [(PreviewMode::Wheelbase, 0.0), (PreviewMode::Ahead, 0.05007)] {
        let mut cfg = with_preview(mode, ahead);
        cfg.evaluator.dt = 2e-4;
        let td = Evaluator::new(&cfg, EvaluatorKind::Time, ScenarioKind::Random)
            .unwrap()
            .with_law(ControlLaw::Lqg)
            .unwrap();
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
        let mut cl = f.closed_loop(&td.plant, &sol.k);
        cl.noise = None;
        let plain = t.rms(&cl).unwrap();
        let cl = cl;
        let want = t
            .rms(&cl.clone().with_preview(Some(Arc::new(ff.clone()))))
            .unwrap();
        let dt = t.road.dt;
        let sensors: Vec<String> = f.sensors.iter().map(|s| s.name()).collect();
        let vehicle = Vehicle::new(&td.plant, &hmas_model::lqg::catalogue(), dt).unwrap();
        let pv = EcuPreview::new(&ff, dt).unwrap();
        // The ring spans the wheelbase delay and the look-ahead, and a tick of interpolation.
        let span = (road.tau + road.ahead) / dt;
        assert!(
            pv.len() as f64 >= span && (pv.len() as f64) < span + 2.0,
            "{mode:?}: ring of {} for {span} ticks",
            pv.len()
        );
        // The ring's feedforward, tick by tick, against the design's kernel at the instant the
        // command is applied, (k+1)T, on the road the controller knows at kT: the measurements
        // r_j = q_f(jT + t_p), j ≤ k, interpolated linearly at the kernel's instants (the rear
        // ones τ earlier), and the road model's expectation e^{−αs} r_k beyond the newest.
        let q = &t.road.q;
        let all: Vec<[f64; 4]> = q.iter().chain(&t.beyond).copied().collect();
        let r = road_ahead(&all, q.len(), road.ahead, dt).unwrap();
        let taps = ff.taps(dt).unwrap();
        let known = |k: usize, s: f64| -> [f64; 2] {
            // The road at the instant s (s) from what the controller has measured by kT.
            let x = (s - road.ahead) / dt; // in measurement indices
            if x > k as f64 {
                let w = (-road.alpha * (s - road.ahead - k as f64 * dt)).exp();
                return [w * r[k][0], w * r[k][1]];
            }
            let j = x.floor();
            let phi = x - j;
            let (a, b) = (r[j as usize], r[(j as usize + 1).min(k)]);
            [
                (1.0 - phi) * a[0] + phi * b[0],
                (1.0 - phi) * a[1] + phi * b[1],
            ]
        };
        let mut ring = vec![[0.0; 2]; pv.len()];
        let mut head = 0;
        let (mut num, mut den, mut late) = ([0.0; 4], [0.0; 4], [0.0; 4]);
        for (k, rk) in r.iter().enumerate() {
            EcuPreview::push(&mut ring, &mut head, *rk);
            if k < pv.len() + 2 {
                continue;
            }
            let got = pv.feedforward(&ring, head);
            let mut want = [0.0; 4];
            let t1 = (k + 1) as f64 * dt;
            for (i, tap) in taps.front.iter().enumerate() {
                let v = known(k, t1 + i as f64 * dt);
                for (f, w) in want.iter_mut().enumerate() {
                    *w += tap[f][0] * v[0] + tap[f][1] * v[1];
                }
            }
            for (i, tap) in taps.rear.iter().enumerate() {
                let v = known(k, t1 + i as f64 * dt - road.tau);
                for (f, w) in want.iter_mut().enumerate() {
                    *w += tap[f][0] * v[0] + tap[f][1] * v[1];
                }
            }
            // The same kernel one tick earlier: what an off-by-one would give.
            let before = taps.at(&all, k);
            for i in 0..4 {
                num[i] += (got[i] - want[i]).powi(2);
                den[i] += want[i].powi(2);
                late[i] += (before[i] - want[i]).powi(2);
            }
        }
        for i in 0..4 {
            let (e, tick) = ((num[i] / den[i]).sqrt(), (late[i] / den[i]).sqrt());
            eprintln!(
                "{mode:?} feedforward {i}: the ring against the kernel on the known road {e:.1e} of its RMS (a tick earlier: {tick:.1e})"
            );
            assert!(
                e < 1e-12 && tick > 1e-3,
                "{mode:?} feedforward {i}: {e:e}, {tick:e}"
            );
        }
        let plain_ecu = f.ecu(&sol.k, dt, None).unwrap();
        let ecu = plain_ecu.clone().with_preview(Some(pv));
        // A preview controller without its road inputs is refused.
        assert!(run(&ecu, &vehicle, &sensors, q).is_err());
        let got_run = run_road(&ecu, &vehicle, &sensors, q, &r).unwrap();
        // The preview's own contribution to every signal (the loop is linear: with preview
        // minus without, tick by tick), sampled and continuous: the feedforward's path alone.
        let free_run = run(&plain_ecu, &vehicle, &sensors, q).unwrap();
        let with = t
            .trajectory(&cl.clone().with_preview(Some(Arc::new(ff.clone()))))
            .unwrap();
        let without = t.trajectory(&cl).unwrap();
        let mut worst_part: f64 = 0.0;
        for j in 0..15 {
            let (ecu_part, continuous_part, e) =
                preview_part(&got_run, &free_run, &with, &without, j, q.len());
            worst_part = worst_part.max(e);
            assert!(
                e < 0.02,
                "{mode:?} signal {j}: the preview's part differs by {:.3} %",
                100.0 * e
            );
            eprintln!(
                "{mode:?} signal {j}: the preview's part, ECU {ecu_part:.4e} continuous \
                 {continuous_part:.4e} ({:.3} %)",
                100.0 * e
            );
        }
        let got = got_run.rms();
        let free = run(&plain_ecu, &vehicle, &sensors, q).unwrap().rms();
        let mut worst: f64 = 0.0;
        for j in 0..11 {
            let e = rel(got[4 + j], want.y[j]);
            worst = worst.max(e);
            eprintln!(
                "{mode:?} index {j}: ECU {:.5e} continuous {:.5e} ({:.3} %); without preview ECU {:.5e} continuous {:.5e}",
                got[4 + j],
                want.y[j],
                100.0 * e,
                free[4 + j],
                plain.y[j]
            );
            assert!(e < 0.02, "{mode:?} index {j}: {:.3} %", 100.0 * e);
        }
        for i in 0..4 {
            let e = rel(got[i], want.u[i]);
            worst = worst.max(e);
            eprintln!(
                "{mode:?} force {i}: ECU {:.2} continuous {:.2} ({:.3} %); without preview ECU {:.2} continuous {:.2}",
                got[i],
                want.u[i],
                100.0 * e,
                free[i],
                plain.u[i]
            );
            // Without preview the sampled forces already differ from the continuous ones by up
            // to 2 % (the estimator's fast poles); the feedforward cancels much of the feedback
            // force, so the same difference is a larger share of what is left.
            assert!(e < 0.04, "{mode:?} force {i}: {:.3} %", 100.0 * e);
        }
        eprintln!(
            "{mode:?}: largest ECU/continuous difference {:.3} %, of the preview's part {:.3} %",
            100.0 * worst,
            100.0 * worst_part
        );
        // Preview matters here: the rear eccentricity falls well beyond the tolerance.
        assert!(
            got[4 + 3] < 0.9 * free[4 + 3],
            "{mode:?}: e3 {} vs {}",
            got[7],
            free[7]
        );
    }
}
