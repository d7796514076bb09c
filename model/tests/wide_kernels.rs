//! The AVX-512 and AVX2 builds of the hand-written kernels round exactly like the portable ones: the
//! whole fitness of a fixed set of weight sets is bit-identical with them forced off and on.
//! (A test binary of its own: the switch is process-wide.)

use hmas_model::config::Config;
use hmas_model::evaluator::Evaluator;
use hmas_model::linalg::dense::set_wide_kernels;

#[test]
fn fitness_is_bit_identical_with_wide_kernels_off_and_on() {
    let ev = Evaluator::from_config(&Config::default()).unwrap();
    // Log-uniform weights over the GA's box [1, 1e15], from a fixed LCG.
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let sets: Vec<[f64; 15]> = (0..60)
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
    assert!(ok > 30, "most draws evaluate: {ok} of {}", sets.len());
    for (i, (p, w)) in portable.iter().zip(&wide).enumerate() {
        assert_eq!(
            p, w,
            "weight set {i} differs between portable and wide kernels"
        );
    }
    eprintln!(
        "wide kernels available: AVX-512F {}, AVX2 {}",
        std::arch::is_x86_feature_detected!("avx512f"),
        std::arch::is_x86_feature_detected!("avx2")
    );
}
