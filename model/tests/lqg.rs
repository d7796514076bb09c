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
    let (cl, b_v) = f.closed_loop(&ev.plant, &k);
    assert_eq!(cl.n_x(), 48);
    assert!(cl.poles().unwrap().iter().all(|p| p.0 < 0.0));
    let road = st.mean_squares(&cl, |_| [1.0; 15]).unwrap();
    let noise = f.noise_mean_squares(&cl, &b_v).unwrap();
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
    let lag = ev.plant.with_bandwidth(5.0);
    assert_eq!(
        Filter::design(&lag, &st.spectrum, &Sensing::default_set()).unwrap_err(),
        LqgError::Bandwidth
    );
}
