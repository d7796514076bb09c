//! The AVX-512 and AVX2 builds of the hand-written kernels round exactly like the portable ones: the
//! whole fitness of a fixed set of weight sets is bit-identical with them forced off and on.
//! (A test binary of its own: the switch is process-wide.)

use hmas_model::config::{Config, ControlLaw, PreviewMode};
use hmas_model::evaluator::Evaluator;
use hmas_model::linalg::dense::set_wide_kernels;

/// The configs whose evaluation runs a wide copy of its own: the default (CARE, stationary
/// integral), the margin (the sweep's complex kernels), the preview (its stationary integral,
/// measured road and ahead) and the LQG loop with estimated preview.
fn configs() -> Vec<(&'static str, Config)> {
    let mut margin = Config::default();
    margin.fitness.min_disk_margin = 0.667;
    let mut wheelbase = Config::default();
    wheelbase.control.preview = PreviewMode::Wheelbase;
    let mut ahead = wheelbase.clone();
    ahead.control.preview = PreviewMode::Ahead;
    ahead.control.preview_ahead_s = 0.05;
    let mut lqg_preview = wheelbase.clone();
    lqg_preview.control.controller = ControlLaw::Lqg;
    vec![
        ("default", Config::default()),
        ("margin", margin),
        ("wheelbase", wheelbase),
        ("ahead", ahead),
        ("lqg with wheelbase", lqg_preview),
    ]
}

#[test]
fn fitness_is_bit_identical_with_wide_kernels_off_and_on() {
    for (name, cfg) in configs() {
        let sets = if name == "default" { 60 } else { 12 };
        same_bits(name, &cfg, sets);
    }
}

fn same_bits(name: &str, cfg: &Config, count: usize) {
    let ev = Evaluator::from_config(cfg).unwrap();
    // Log-uniform weights over the GA's box [1, 1e15], from a fixed LCG.
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let sets: Vec<[f64; 15]> = (0..count)
        .map(|_| {
            std::array::from_fn(|_| {
                x = x
                    .wrapping_mul(6_364_136_223_846_793_005)
                    .wrapping_add(1_442_695_040_888_963_407);
                10f64.powf(15.0 * ((x >> 11) as f64 / (1u64 << 53) as f64))
            })
        })
        .collect();
    set_wide_kernels(false);
    let portable: Vec<Vec<u64>> = sets.iter().map(|w| ev.evaluate(w).bits()).collect();
    set_wide_kernels(true);
    let wide: Vec<Vec<u64>> = sets.iter().map(|w| ev.evaluate(w).bits()).collect();
    let ok = portable.iter().filter(|b| b[b.len() - 2] == 0).count();
    assert!(
        2 * ok > sets.len(),
        "{name}: most draws evaluate: {ok} of {}",
        sets.len()
    );
    for (i, (p, w)) in portable.iter().zip(&wide).enumerate() {
        assert_eq!(
            p, w,
            "{name}: weight set {i} differs between portable and wide kernels"
        );
    }
    eprintln!(
        "wide kernels available: AVX-512F {}, AVX2 {}",
        std::arch::is_x86_feature_detected!("avx512f"),
        std::arch::is_x86_feature_detected!("avx2")
    );
}
