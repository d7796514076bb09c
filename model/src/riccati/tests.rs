//! Tests of the CARE solver: routes, checks, typed errors.
use super::*;

fn m(rows: &[&[f64]]) -> Mat<f64> {
    Mat::from_fn(rows.len(), rows[0].len(), |i, j| rows[i][j])
}

#[test]
fn scalar_closed_form() {
    let one = m(&[&[1.0]]);
    let s = care(one.as_ref(), one.as_ref(), one.as_ref(), one.as_ref(), None).unwrap();
    assert!((s.x[(0, 0)] - (1.0 + 2f64.sqrt())).abs() < 1e-14);
    assert!((s.closed_loop_poles[0].0 + 2f64.sqrt()).abs() < 1e-14);
}

#[test]
fn double_integrator() {
    // A = [[0,1],[0,0]], B = [0;1], Q = I, R = 1: X = [[√3, 1], [1, √3]].
    let a = m(&[&[0.0, 1.0], &[0.0, 0.0]]);
    let b = m(&[&[0.0], &[1.0]]);
    let q = Mat::<f64>::identity(2, 2);
    let r = m(&[&[1.0]]);
    let s = care(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref(), None).unwrap();
    let r3 = 3f64.sqrt();
    for (i, j, v) in [(0, 0, r3), (0, 1, 1.0), (1, 0, 1.0), (1, 1, r3)] {
        assert!((s.x[(i, j)] - v).abs() < 1e-13, "{i}{j}: {}", s.x[(i, j)]);
    }
    assert!(s.residual < 1e-14);
}

#[test]
fn uncontrollable_unstable_mode_fails() {
    let a = m(&[&[1.0, 0.0], &[0.0, -1.0]]);
    let b = m(&[&[0.0], &[1.0]]);
    let q = Mat::<f64>::identity(2, 2);
    let r = m(&[&[1.0]]);
    let e = care(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref(), None).unwrap_err();
    assert!(
        matches!(
            e,
            CareError::NotStabilizable(_) | CareError::ImaginaryAxis { .. }
        ),
        "{e}"
    );
}

#[test]
fn singular_r_fails() {
    let a = m(&[&[1.0, 0.0], &[0.0, -1.0]]);
    let b = m(&[&[1.0, 1.0], &[1.0, 1.0]]);
    let q = Mat::<f64>::identity(2, 2);
    let r = m(&[&[1.0, 1.0], &[1.0, 1.0]]);
    let e = care(a.as_ref(), b.as_ref(), q.as_ref(), r.as_ref(), None).unwrap_err();
    assert_eq!(e.code(), "singular_r", "{e}");
    let r0 = m(&[&[1.0, 0.0], &[0.0, 0.0]]);
    assert_eq!(
        care(a.as_ref(), b.as_ref(), q.as_ref(), r0.as_ref(), None)
            .unwrap_err()
            .code(),
        "singular_r"
    );
}

#[test]
fn doubling_and_schur_routes_agree_on_the_model() {
    use crate::config::{Config, N_WEIGHTS};
    use crate::control::{LqrDesign, REFERENCE_DESIGN};
    use crate::model::Plant;
    let plant = Plant::from_config(&Config::default()).unwrap();
    let design = LqrDesign::new(&plant);
    let bryson = crate::compare::bryson_for(&Config::default()).unwrap();
    let mut sets = vec![bryson, REFERENCE_DESIGN];
    let mut seed = 0x5DEECE66Du64;
    for _ in 0..12 {
        sets.push(std::array::from_fn::<f64, N_WEIGHTS, _>(|_| {
            10f64.powf(15.0 * (crate::linalg::test_rng::lcg(&mut seed) + 0.5))
        }));
    }
    let mut doubled = 0;
    for (i, w) in sets.iter().enumerate() {
        let (q, r, n) = design.weighting(w);
        let solve = |doubling| {
            care_with(
                plant.a.as_ref(),
                plant.b_u.as_ref(),
                q.as_ref(),
                r.as_ref(),
                Some(n.as_ref()),
                CareOptions {
                    doubling,
                    ..Default::default()
                },
            )
            .unwrap_or_else(|e| panic!("set {i}: {e}"))
        };
        let (fast, schur) = (solve(true), solve(false));
        assert_eq!(schur.route, CareRoute::Schur);
        assert_eq!(schur.doubling_steps, 0);
        if fast.route == CareRoute::Doubling {
            doubled += 1;
            assert!(fast.doubling_steps > 0);
        }
        let dk = (&fast.k - &schur.k).norm_l2() / schur.k.norm_l2();
        let dx = (&fast.x - &schur.x).norm_l2() / schur.x.norm_l2();
        assert!(dk < 1e-8 && dx < 1e-8, "set {i}: K {dk:e}, X {dx:e}");
        assert!(fast.closed_loop_poles.iter().all(|p| p.0 < 0.0), "set {i}");
    }
    // The two reference designs and most random draws go the fast way.
    assert!(
        doubled >= 10,
        "only {doubled} of {} by doubling",
        sets.len()
    );
}

#[test]
fn scalar_case_by_doubling() {
    let one = m(&[&[1.0]]);
    let s = care(one.as_ref(), one.as_ref(), one.as_ref(), one.as_ref(), None).unwrap();
    assert_eq!(s.route, CareRoute::Doubling);
    assert!((s.x[(0, 0)] - (1.0 + 2f64.sqrt())).abs() < 1e-14);
}

#[test]
fn fast_balancing_equals_its_definition_bit_for_bit() {
    // Entries spread over 30 decades, with zeros, like the Hamiltonians of the weight box; and
    // one case scaled so hard that d leaves the fast path's range (the reference takes over).
    let mut s: u64 = 0x2545_F491_4F6C_DD1D;
    let mut draw = |spread: f64| {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let u = (s >> 11) as f64 / (1u64 << 53) as f64;
        let v = ((s >> 3) & 0xff) as f64 / 255.0;
        if v < 0.15 {
            0.0
        } else {
            (if v < 0.55 { -1.0 } else { 1.0 }) * 10f64.powf(spread * (u - 0.5))
        }
    };
    let mut fallbacks = 0;
    for (case, spread, grade) in [
        (0, 30.0, 0.0),
        (1, 30.0, 0.0),
        (2, 60.0, 0.0),
        (3, 10.0, 0.0),
        (4, 2.0, 20.0),
    ] {
        let n = 22;
        // A graded tridiagonal Â (a_i,i±1 ~ 10^(±grade)) wants d_i ~ 10^(grade i).
        let a = Cm::from_fn(n, n, |i, j| {
            let x = draw(spread);
            match (grade > 0.0, j as i64 - i as i64) {
                (false, _) => x,
                (true, k @ -1..=1) => (x.abs() + 1.0) * 10f64.powf(grade * k as f64),
                _ => 0.0,
            }
        });
        let g0 = Cm::from_fn(n, n, |_, _| draw(spread));
        let q0 = Cm::from_fn(n, n, |_, _| draw(spread));
        // (No G and Q̂ in the graded case: they would hold the scaling back.)
        let keep = if grade > 0.0 { 0.0 } else { 1.0 };
        let g = Cm::from_fn(n, n, |i, j| keep * (g0[(i, j)] + g0[(j, i)]));
        let q = Cm::from_fn(n, n, |i, j| keep * (q0[(i, j)] + q0[(j, i)]));
        let fast = hamiltonian::symplectic_balance(&a, &g, &q);
        let reference = hamiltonian::symplectic_balance_reference(&a, &g, &q);
        let bits = |d: &[f64]| d.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&fast), bits(&reference), "case {case}");
        assert!(
            fast.iter().any(|&d| d != 1.0),
            "case {case} balanced nothing"
        );
        if fast.iter().any(|&d| !(d < 1e150 && d > 1e-150)) {
            fallbacks += 1;
        }
    }
    assert!(fallbacks >= 1, "no case exercised the fallback");
}

#[test]
fn nearest_power_of_two_is_libms_rounded_log2() {
    use super::hamiltonian::nearest_power_of_two;
    let libm = |f: f64| {
        let e = crate::math::log2(f).round();
        (e, crate::math::pow(2.0, e))
    };
    let mut checked = 0;
    let mut s: u64 = 0x9E37_79B9_7F4A_7C15;
    // Random values over the whole normal range, and the mantissas next to the midpoint √2
    // (where round(E + log₂ m) is decided by libm's rounding) at many exponents.
    let mut values: Vec<f64> = (0..200_000)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            f64::from_bits((s >> 2) & 0x7fef_ffff_ffff_ffff)
        })
        .collect();
    let mid = std::f64::consts::SQRT_2.to_bits();
    for e in -1021..=1022i32 {
        for k in -40i64..=40 {
            let m = f64::from_bits((mid as i64 + k) as u64);
            values.push(m * 2f64.powi(e));
        }
    }
    values.extend([1.0, 2.0, 0.5, f64::MIN_POSITIVE, f64::MAX, 1e-310, 3e-320]);
    for f in values {
        if !(f > 0.0 && f.is_finite()) {
            continue;
        }
        let (got, want) = (nearest_power_of_two(f), libm(f));
        assert_eq!(got.0.to_bits(), want.0.to_bits(), "exponent of {f:e}");
        assert_eq!(got.1.to_bits(), want.1.to_bits(), "power of {f:e}");
        checked += 1;
    }
    assert!(checked > 300_000, "{checked}");
}
