//! Writes the designs whose margins tests/fixtures/gen_margin_fixture.py computes independently
//! (the default GA design, Bryson, the default-sensor LQG with process noise 0 and 1, and the
//! latter sampled at 5 kHz) as JSON on stdout, and prints hmas's own margins on stderr.
//!
//!     cargo run --release -p hmas-model --example margins_cases > /tmp/cases.json

use faer::Mat;
use hmas_model::compare::bryson_for;
use hmas_model::config::{Config, ControlLaw};
use hmas_model::control::REFERENCE_DESIGN;
use hmas_model::evaluator::Evaluator;
use hmas_model::margins::design::{output_feedback_margins, sampled_check};
use hmas_model::margins::Scope;
use serde_json::json;

fn rows(m: &Mat<f64>) -> serde_json::Value {
    json!((0..m.nrows())
        .map(|i| (0..m.ncols()).map(|j| m[(i, j)]).collect::<Vec<_>>())
        .collect::<Vec<_>>())
}

fn main() {
    let cfg = Config::default();
    let ev = Evaluator::from_config(&cfg).unwrap();
    let p = &ev.plant;
    let mut cases = Vec::new();
    let bryson = bryson_for(&cfg).unwrap();
    for (name, w) in [("default_ga", REFERENCE_DESIGN), ("bryson", bryson)] {
        let k = ev.lqr(&w).unwrap().k;
        let t = std::time::Instant::now();
        let m = ev.design_margins(&k).unwrap();
        eprintln!("{name}: {:?} ({:?})", m.input.margins, t.elapsed());
        cases.push(json!({"name": name, "kind": "state_feedback", "a": rows(&p.a), "b": rows(&p.b_u), "k": rows(&k)}));
    }
    for pn in [0.0, 1.0] {
        let mut c = cfg.clone();
        c.control.controller = ControlLaw::Lqg;
        c.sensing.process_noise = pn;
        let ev = Evaluator::from_config(&c).unwrap();
        let f = ev.filter.clone().unwrap();
        let k = ev.lqr(&bryson).unwrap().k;
        let t = std::time::Instant::now();
        let m = output_feedback_margins(&ev.plant, &f, &k, 0.0, Scope::All, None, None).unwrap();
        eprintln!(
            "lqg pn {pn}: in {:?}\n out {:?} ({:?})",
            m.input.margins,
            m.output.as_ref().unwrap().margins.multiloop,
            t.elapsed()
        );
        let (c_m, d_m) = f.sensed(&ev.plant);
        let ctrl = f.controller(&k);
        cases.push(json!({"name": format!("lqg_bryson_pn{pn}"), "kind": "lqg", "a": rows(&ev.plant.a), "b": rows(&ev.plant.b_u),
            "c_m": rows(&c_m), "d_m": rows(&d_m), "a_k": rows(&ctrl.a), "b_k": rows(&ctrl.b), "c_k": rows(&ctrl.c)}));
        if pn == 1.0 {
            let rate = 5000.0;
            let t = std::time::Instant::now();
            let s = sampled_check(&ev.plant, &f, &k, rate).unwrap();
            eprintln!(
                "sampled {rate}: radius {} ctrl {} in {:?} ({:?})",
                s.loop_radius,
                s.controller_radius,
                s.margins.input.margins.multiloop,
                t.elapsed()
            );
            let d = f.controller_zoh(&k, 1.0 / rate).unwrap();
            cases.push(json!({"name": "lqg_bryson_pn1_5khz", "kind": "lqg_discrete", "dt": 1.0 / rate, "a": rows(&ev.plant.a), "b": rows(&ev.plant.b_u),
                "c_m": rows(&c_m), "d_m": rows(&d_m), "a_d": rows(&d.a), "b_d": rows(&d.b), "c_d": rows(&d.c)}));
        }
    }
    println!("{}", json!({"cases": cases}));
}
