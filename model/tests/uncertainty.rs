//! `[uncertainty]` (docs/model.md §11f): the configuration's checks, and the samples in the
//! fitness with `use = "stability"`.

use hmas_model::compare::bryson_for;
use hmas_model::config::Config;
use hmas_model::evaluator::Evaluator;

fn with(extra: &str) -> Result<Config, String> {
    Config::from_toml_str(&format!("{}\n{extra}", hmas_model::config::DEFAULT_CONFIG))
        .map_err(|e| e.to_string())
}

#[test]
fn bad_ranges_are_named() {
    let e = with("[uncertainty]\nm_x = 0.2\n").unwrap_err();
    assert!(e.contains("uncertainty.m_x") && e.contains("m_s"), "{e}");
    let e = with("[uncertainty]\nm_s = 20.0\n").unwrap_err();
    assert!(e.contains("(0, 1)") && e.contains("unit slip"), "{e}");
    let e = with("[uncertainty]\nm_s = 0.2\nuse = \"always\"\n").unwrap_err();
    assert!(e.contains("uncertainty.use"), "{e}");
    // "check" leaves the fitness, and so the model hash, as it was.
    let plain = Config::default();
    let check = with("[uncertainty]\nm_s = 0.2\n").unwrap();
    assert_eq!(plain.model_hash(), check.model_hash());
    let stab = with("[uncertainty]\nm_s = 0.2\nuse = \"stability\"\n").unwrap();
    assert_ne!(plain.model_hash(), stab.model_hash());
}

/// With `use = "stability"` every evaluation covers the samples: a gain that holds on all of
/// them keeps its H and feasibility; the LQG of process noise 0, which a small change of the
/// body mass destabilises, gets 1 of violation per unstable sample. The outcome passes the
/// consistency check of results from outside.
#[test]
fn unstable_samples_make_a_design_infeasible() {
    let extra = "[uncertainty]\nm_s = 0.1\nsamples = 8\nuse = \"stability\"\n";
    let cfg = with(extra).unwrap();
    let ev = Evaluator::from_config(&cfg).unwrap();
    assert_eq!(ev.uncertain.len(), 8 + 2);
    let w = bryson_for(&cfg).unwrap();
    let plain = Evaluator::from_config(&Config::default())
        .unwrap()
        .evaluate(&w);
    let o = ev.evaluate(&w);
    assert_eq!(o.h.to_bits(), plain.h.to_bits());
    assert_eq!(o.violation, plain.violation);
    assert!(ev.consistent(&o).is_ok());
    let mut lqg = cfg.clone();
    lqg.control.controller = hmas_model::config::ControlLaw::Lqg;
    let ev = Evaluator::from_config(&lqg).unwrap();
    let o = ev.evaluate(&w);
    assert!(!o.feasible, "{o:?}");
    assert!(o.violation >= 9.0, "{}", o.violation);
    assert!(ev.consistent(&o).is_ok());
}
