use super::*;

/// A block-diagonal loop of four SISO channels, each a state-space (a_i, b_i, c_i) of size 1
/// or 2, so each L_ii has a closed form and μ(M) = max_i |M_ii| (a diagonal M).
fn diagonal(channels: &[(Vec<f64>, Vec<f64>, Vec<f64>)], dt: f64) -> LoopSystem {
    let n: usize = channels.iter().map(|c| c.1.len()).sum();
    let m = channels.len();
    let mut a = Mat::zeros(n, n);
    let mut b = Mat::zeros(n, m);
    let mut c = Mat::zeros(m, n);
    let mut off = 0;
    for (ch, (ai, bi, ci)) in channels.iter().enumerate() {
        let k = bi.len();
        for r in 0..k {
            for s in 0..k {
                a[(off + r, off + s)] = ai[r * k + s];
            }
            b[(off + r, ch)] = bi[r];
            c[(ch, off + r)] = ci[r];
        }
        off += k;
    }
    LoopSystem { a, b, c, dt }
}

/// Brute force: max |(1 − l)/(2(1 + l))| of a scalar response over a dense grid.
fn brute(l: impl Fn(f64) -> C, lo: f64, hi: f64, points: usize, log: bool) -> (f64, f64) {
    let mut best = (0.0, 0.0);
    for i in 0..=points {
        let t = i as f64 / points as f64;
        let w = if log {
            lo * (hi / lo).powf(t)
        } else {
            lo + (hi - lo) * t
        };
        let z = l(w);
        let m = ((C::ONE - z) / (C::ONE + z).scale(2.0)).abs();
        if m > best.0 {
            best = (m, w);
        }
    }
    best
}

/// Second order k ω²/(s² + 2ζω s + ω²) in companion form.
fn second(k: f64, w: f64, zeta: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    (
        vec![0.0, 1.0, -w * w, -2.0 * zeta * w],
        vec![0.0, 1.0],
        vec![k * w * w, 0.0],
    )
}

/// A lightly damped closed-loop pole (damping ≈ 0.0014) at four frequencies spread over three
/// decades: the narrow peaks are found, each within 0.1 % of a brute-force sweep.
#[test]
fn lightly_damped_peaks_are_found() {
    let zeta = 0.001;
    let ws = [1.0, 10.0, 100.0, 1000.0];
    let gains = [-0.5, -0.3, -0.4, -0.2];
    let ch: Vec<_> = ws
        .iter()
        .zip(&gains)
        .map(|(w, k)| second(*k, *w, zeta))
        .collect();
    let r = analyse(diagonal(&ch, 0.0), None, Scope::All).unwrap();
    assert!(r.stable);
    for (i, (w, k)) in ws.iter().zip(&gains).enumerate() {
        let l = |x: f64| {
            let s = C::new(0.0, x);
            C::new(k * w * w, 0.0) / (s * s + s.scale(2.0 * zeta * w) + C::new(w * w, 0.0))
        };
        let wc = w * (1.0 + k).sqrt();
        let (peak, at) = brute(l, wc * 0.99, wc * 1.01, 400_000, false);
        let alpha = 1.0 / peak;
        let got = r.margins.loops[i];
        assert!(
            (got.alpha / alpha - 1.0).abs() < 1e-3,
            "channel {i}: {} vs {alpha}",
            got.alpha
        );
        assert!((got.f_hz * 2.0 * PI / at - 1.0).abs() < 1e-3);
    }
    // A diagonal M: μ = max |M_ii| = σ̄, so all three agree with the worst channel.
    let worst = r
        .margins
        .loops
        .iter()
        .map(|m| m.alpha)
        .fold(f64::INFINITY, f64::min);
    assert!((r.margins.multiloop.alpha / worst - 1.0).abs() < 1e-3);
    assert!((r.margins.unstructured.alpha / worst - 1.0).abs() < 1e-3);
}

/// A very slow pole (10⁻⁴ rad/s) with L(0) = −0.9: the worst case is ω = 0 exactly, where
/// |M| = (1 + 0.9)/(2 (1 − 0.9)) = 9.5.
#[test]
fn a_very_slow_pole_and_the_worst_case_at_zero() {
    let a = 1e-4;
    let slow = (vec![-a], vec![1.0], vec![-0.9 * a]);
    let fast = (vec![-50.0], vec![1.0], vec![10.0]);
    let r = analyse(
        diagonal(&[slow, fast.clone(), fast.clone(), fast], 0.0),
        None,
        Scope::All,
    )
    .unwrap();
    assert!(r.stable);
    assert!(
        (r.margins.multiloop.alpha - 1.0 / 9.5).abs() < 1e-9,
        "{:?}",
        r.margins
    );
    assert_eq!(r.margins.multiloop.f_hz, 0.0);
    assert!((r.margins.loops[0].alpha - 1.0 / 9.5).abs() < 1e-9);
    // α = 2/3 is ±6.02 dB and ±36.87°.
    assert!((gm_db(VEHICLE_ALPHA).unwrap() - 6.0206).abs() < 1e-4);
    assert!((pm_deg(VEHICLE_ALPHA) - 36.8699).abs() < 1e-4);
    assert!(gm_db(2.0).is_none());
}

/// An unstable closed loop has margin 0.
#[test]
fn an_unstable_loop_has_no_margin() {
    // L = −2/(s + 1): 1 + L = (s − 1)/(s + 1), a closed-loop pole at +1.
    let ch = (vec![-1.0], vec![1.0], vec![-2.0]);
    let r = analyse(diagonal(&vec![ch; 4], 0.0), None, Scope::All).unwrap();
    assert!(!r.stable);
    assert!(r.stability > 0.9);
    assert_eq!(r.margins.multiloop.alpha, 0.0);
    assert!(r.margins.loops.iter().all(|m| m.alpha == 0.0));
}

/// A sampled loop k/(z − p) with a lightly damped complex pole pair: the discrete sweep from
/// 0 to π/T finds its peak within 0.1 % of a brute-force sweep.
#[test]
fn a_sampled_loop_peak() {
    let dt = 1e-3;
    // Discrete resonance at 200 rad/s, radius 0.999.
    let (r0, th): (f64, f64) = (0.999, 200.0 * dt);
    let a = vec![2.0 * r0 * th.cos(), -r0 * r0, 1.0, 0.0];
    let ch = (a.clone(), vec![1.0, 0.0], vec![0.0, -0.0005]);
    let quiet = (vec![0.5], vec![1.0], vec![0.1]);
    let sys = diagonal(&[ch, quiet.clone(), quiet.clone(), quiet], dt);
    let r = analyse(sys, None, Scope::All).unwrap();
    assert!(r.stable, "{}", r.stability);
    let l = |w: f64| {
        let z = C::cis(w * dt);
        // c (zI − A)⁻¹ b for the companion form: −0.0005 / (z² − a₀ z − a₁).
        C::new(-0.0005, 0.0) / (z * z - z.scale(a[0]) - C::new(a[1], 0.0))
    };
    let (peak, _) = brute(l, 0.0, PI / dt, 2_000_000, false);
    let got = r.margins.loops[0].alpha;
    assert!((got * peak - 1.0).abs() < 1e-3, "{got} vs {}", 1.0 / peak);
}

/// The modal response equals a dense solve on the vehicle's loops (full-state and LQG).
#[test]
fn modal_and_direct_responses_agree_on_the_vehicle() {
    use crate::config::Config;
    use crate::control::{LqrDesign, REFERENCE_DESIGN};
    let cfg = Config::default();
    let plant = crate::model::Plant::from_config(&cfg).unwrap();
    let k = LqrDesign::new(&plant).solve(&REFERENCE_DESIGN).unwrap().k;
    let resp = Response::new(state_feedback(&plant.a, &plant.b_u, &k), None);
    assert!(resp.is_modal());
    for w in [0.0, 0.3, 8.0, 60.0, 382.0, 2000.0] {
        let (x, y) = (resp.at(w), resp.direct_at(w));
        let scale = y.v.iter().map(|z| z.abs()).fold(0.0, f64::max);
        let d =
            x.v.iter()
                .zip(&y.v)
                .map(|(a, b)| (*a - *b).abs())
                .fold(0.0, f64::max);
        assert!(d <= 1e-9 * scale, "ω {w}: {d} of {scale}");
    }
}
