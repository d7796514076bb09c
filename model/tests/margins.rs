//! The disk margins of hmas against an independent computation of their definitions
//! (tests/fixtures/gen_margin_fixture.py: SciPy, dense linear solves on a 200-per-decade grid
//! with every pole marked, a branch-and-bound D-scaling with a duality certificate), on the
//! default GA design, Bryson, the default-sensor LQG with process noise 0 and 1, and the latter
//! sampled at 5 kHz. The cases are written by `cargo run --release -p hmas-model --example
//! margins_cases`; every α must agree within 1 %.

use faer::Mat;
use hmas_model::compare::bryson_for;
use hmas_model::config::{Config, ControlLaw};
use hmas_model::control::REFERENCE_DESIGN;
use hmas_model::evaluator::Evaluator;
use hmas_model::margins::design::{output_feedback_margins, sampled_check, DesignMargins};
use hmas_model::margins::{LoopMargins, Scope};
use serde_json::Value;

fn reference() -> Value {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fixtures/margin_reference.json");
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

fn fro(m: &Mat<f64>) -> f64 {
    m.norm_l2()
}

fn close(what: &str, got: f64, want: f64, tol: f64) {
    let ok = if want == 0.0 {
        got.abs() < 1e-12
    } else {
        (got / want - 1.0).abs() <= tol
    };
    assert!(ok, "{what}: hmas {got}, reference {want}");
}

fn check_loop(name: &str, got: &LoopMargins, want: &Value) {
    assert_eq!(
        got.stable,
        want["stable"].as_bool().unwrap_or(true),
        "{name}"
    );
    close(
        &format!("{name} multiloop"),
        got.margins.multiloop.alpha,
        want["multiloop"]["alpha"].as_f64().unwrap(),
        0.01,
    );
    close(
        &format!("{name} unstructured"),
        got.margins.unstructured.alpha,
        want["unstructured"]["alpha"].as_f64().unwrap(),
        0.01,
    );
    let loops = want["loops"].as_array().unwrap();
    assert_eq!(loops.len(), got.margins.loops.len(), "{name}");
    for (i, (g, w)) in got.margins.loops.iter().zip(loops).enumerate() {
        close(
            &format!("{name} loop {i}"),
            g.alpha,
            w["alpha"].as_f64().unwrap(),
            0.01,
        );
    }
    // The multiloop bound is never below the unstructured one's α (μ ≤ σ̄).
    assert!(got.margins.multiloop.alpha >= got.margins.unstructured.alpha * (1.0 - 1e-9));
}

fn check(name: &str, got: &DesignMargins, want: &Value) {
    let mut input = want["input"].clone();
    input["stable"] = want["stable"].clone();
    check_loop(&format!("{name} input"), &got.input, &input);
    if let Some(o) = want.get("output") {
        let mut o = o.clone();
        o["stable"] = want["stable"].clone();
        check_loop(
            &format!("{name} output"),
            got.output.as_ref().expect("an output-feedback design"),
            &o,
        );
    }
}

#[test]
fn margins_agree_with_an_independent_reference() {
    let r = reference();
    let case = |n: &str| {
        r["cases"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["name"] == n)
            .unwrap_or_else(|| panic!("fixture case {n}"))
            .clone()
    };
    let cfg = Config::default();
    let ev = Evaluator::from_config(&cfg).unwrap();
    let bryson = bryson_for(&cfg).unwrap();
    for (name, w) in [("default_ga", REFERENCE_DESIGN), ("bryson", bryson)] {
        let want = case(name);
        let k = ev.lqr(&w).unwrap().k;
        close(
            &format!("{name} K"),
            fro(&k),
            want["k_fro"].as_f64().unwrap(),
            1e-9,
        );
        check(name, &ev.design_margins(&k).unwrap(), &want);
    }
    for pn in [0.0, 1.0] {
        let mut c = cfg.clone();
        c.control.controller = ControlLaw::Lqg;
        c.sensing.process_noise = pn;
        let ev = Evaluator::from_config(&c).unwrap();
        let f = ev.filter.clone().unwrap();
        let k = ev.lqr(&bryson).unwrap().k;
        let name = format!("lqg_bryson_pn{pn}");
        let want = case(&name);
        close(
            &format!("{name} C_k"),
            fro(&f.controller(&k).c),
            want["k_fro"].as_f64().unwrap(),
            1e-9,
        );
        let m = output_feedback_margins(&ev.plant, &f, &k, 0.0, Scope::All, None, None).unwrap();
        check(&name, &m, &want);
        if pn == 1.0 {
            let want = case("lqg_bryson_pn1_5khz");
            let s = sampled_check(&ev.plant, &f, &k, 5000.0).unwrap();
            close(
                "5 kHz loop radius",
                s.loop_radius,
                want["spectral_radius"].as_f64().unwrap(),
                1e-9,
            );
            close(
                "5 kHz controller radius",
                s.controller_radius,
                want["controller_spectral_radius"].as_f64().unwrap(),
                1e-9,
            );
            check("lqg_bryson_pn1_5khz", &s.margins, &want);
        }
    }
}

/// The requirement scope gives the exact α below the requirement and a guaranteed bound above
/// it: never more optimistic than the full computation.
#[test]
fn the_requirement_scope_is_exact_below_and_safe_above() {
    use hmas_model::margins::design::state_feedback_margins;
    let cfg = Config::default();
    let ev = Evaluator::from_config(&cfg).unwrap();
    let k = ev.lqr(&REFERENCE_DESIGN).unwrap().k;
    let full = state_feedback_margins(&ev.plant, &k, None, Scope::All, None)
        .unwrap()
        .alpha();
    for a_min in [0.3, 0.438, 0.5, 2.0 / 3.0, 1.5] {
        let req = state_feedback_margins(&ev.plant, &k, None, Scope::Requirement(a_min), None)
            .unwrap()
            .alpha();
        assert!(
            req <= full * (1.0 + 1e-9),
            "α_min {a_min}: {req} above {full}"
        );
        if full < a_min {
            close(&format!("below α_min {a_min}"), req, full, 1e-6);
        } else {
            assert!(
                req >= a_min,
                "α_min {a_min}: {req} where the full α is {full}"
            );
        }
    }
}

/// `poles` with the first one's real part moved just into the right half-plane and the last
/// one's moved back by as much: a list of the same trace (so it passes the size and trace
/// test of a handed list) that reads unstable.
fn unstable_same_trace(poles: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut shifted = poles.to_vec();
    let (i, j) = (0, poles.len() - 1);
    let step = poles[i].0.abs() + 1e-9 * (poles[i].0.abs() + poles[j].0.abs());
    shifted[i].0 += step;
    shifted[j].0 -= step;
    shifted
}

/// The closed-loop eigenvalues a caller hands over (the stationary response's Schur form of
/// A − B_u K) give the margin of the loop's own eigenvalue problem: on the best known design
/// and on box draws, α to 1e-9; a list that is not this loop's size is not used.
#[test]
fn handed_poles_give_the_same_margin() {
    use hmas_model::closed_loop::ClosedLoop;
    use hmas_model::margins::design::state_feedback_margins;
    let cfg = Config::default();
    let ev = Evaluator::from_config(&cfg).unwrap();
    let mut seed = 11u64;
    let mut draw = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut designs = vec![REFERENCE_DESIGN];
    for _ in 0..12 {
        designs.push(std::array::from_fn(|_| 10f64.powf(15.0 * draw())));
    }
    let mut compared = 0;
    for w in designs {
        let Ok(sol) = ev.lqr(&w) else { continue };
        let cl = ClosedLoop::new(&ev.plant, &sol.k);
        let poles = cl.schur().unwrap().eigenvalues();
        if poles.iter().any(|p| p.0 >= 0.0) {
            continue;
        }
        let own = state_feedback_margins(&ev.plant, &sol.k, None, Scope::All, None).unwrap();
        let handed =
            state_feedback_margins(&ev.plant, &sol.k, None, Scope::All, Some(&poles)).unwrap();
        close("handed poles", handed.alpha(), own.alpha(), 1e-9);
        assert_eq!(handed.input.stable, own.input.stable);
        let short =
            state_feedback_margins(&ev.plant, &sol.k, None, Scope::All, Some(&poles[1..])).unwrap();
        assert_eq!(short, own, "a list of the wrong size must not be used");
        // A list that is not this loop's is refused: the fastest pole's real part flipped
        // (the trace moves by twice it). And a list that passes is used: two real parts moved
        // against each other (the same trace), one into the right half-plane, make the loop
        // unstable.
        let mut foreign = poles.clone();
        let fast = (0..foreign.len())
            .max_by(|&a, &b| foreign[a].0.abs().total_cmp(&foreign[b].0.abs()))
            .unwrap();
        foreign[fast].0 = -foreign[fast].0;
        let refused =
            state_feedback_margins(&ev.plant, &sol.k, None, Scope::All, Some(&foreign)).unwrap();
        assert_eq!(
            refused, own,
            "a list that is not the loop's must not be used"
        );
        let shifted = unstable_same_trace(&poles);
        let used =
            state_feedback_margins(&ev.plant, &sol.k, None, Scope::All, Some(&shifted)).unwrap();
        assert!(
            !used.input.stable,
            "handed poles decide the loop's stability"
        );
        compared += 1;
    }
    assert!(compared >= 8, "only {compared} stable designs compared");
}

/// An LQG design's margins with the stationary loop's eigenvalues handed over (its Schur form
/// from the fixed filter block): both breaks as with the loop's own eigenvalue problem, to
/// 1e-9; an unstable list of the same trace is used (the loop reads unstable); a sampled
/// analysis ignores the continuous list.
#[test]
fn handed_poles_give_the_same_lqg_margins() {
    use hmas_model::closed_loop::ClosedLoop;
    let mut cfg = Config::default();
    cfg.control.controller = ControlLaw::Lqg;
    cfg.sensing.process_noise = 1.0;
    let ev = Evaluator::from_config(&cfg).unwrap();
    let f = ev.filter.clone().unwrap();
    for w in [REFERENCE_DESIGN, bryson_for(&cfg).unwrap()] {
        let k = ev.lqr(&w).unwrap().k;
        let cl: ClosedLoop = ev.closed_loop(&ev.plant, &k);
        let poles = cl.poles().unwrap();
        let own = output_feedback_margins(&ev.plant, &f, &k, 0.0, Scope::All, None, None).unwrap();
        let handed =
            output_feedback_margins(&ev.plant, &f, &k, 0.0, Scope::All, None, Some(&poles))
                .unwrap();
        close("LQG input α", handed.alpha(), own.alpha(), 1e-9);
        let (ho, oo) = (handed.output.unwrap(), own.output.unwrap());
        close(
            "LQG output α",
            ho.margins.multiloop.alpha,
            oo.margins.multiloop.alpha,
            1e-9,
        );
        let shifted = unstable_same_trace(&poles);
        let used =
            output_feedback_margins(&ev.plant, &f, &k, 0.0, Scope::All, None, Some(&shifted))
                .unwrap();
        assert!(
            !used.input.stable,
            "handed poles decide the LQG loop's stability"
        );
        let sampled =
            output_feedback_margins(&ev.plant, &f, &k, 2e-4, Scope::All, None, Some(&shifted))
                .unwrap();
        assert!(
            sampled.input.stable,
            "a sampled loop must not take continuous poles"
        );
    }
}
