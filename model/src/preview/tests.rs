use super::chain::{road_model, ChainFeedforward, TrackModel};
use super::*;
use crate::config::Config;
use crate::control::{LqrDesign, REFERENCE_DESIGN};
use crate::linalg::fma::product_tn;
use crate::riccati::{care_with, CareOptions};

fn setup(w: &Weights) -> (Plant, CareSolution, PreviewBase) {
    let cfg = Config::default();
    let plant = Plant::from_config(&cfg).unwrap();
    let sol = LqrDesign::new(&plant).solve(w).unwrap();
    let base = PreviewBase::new(&plant, w, &sol).unwrap();
    (plant, sol, base)
}

fn road(mode: PreviewMode, ahead: f64) -> PreviewRoad {
    let cfg = Config::default();
    PreviewRoad::new(
        mode,
        ahead,
        20.0,
        cfg.vehicle.l_f + cfg.vehicle.l_r,
        cfg.road.n_00,
    )
    .unwrap()
    .unwrap()
}

fn bryson() -> Weights {
    crate::compare::bryson_for(&Config::default()).unwrap()
}

/// The augmented CARE of the car and the chain road model: its gain's car block is K and its
/// road block the Sylvester equation's K_r.
#[test]
fn sylvester_feedforward_equals_the_augmented_care() {
    for (mode, ahead) in [(PreviewMode::Wheelbase, 0.0), (PreviewMode::Ahead, 0.05)] {
        let w = bryson();
        let (plant, sol, base) = setup(&w);
        let rd = road(mode, ahead);
        let ch = ChainFeedforward::design(&base, &rd, 1).unwrap();
        let (ar, cr) = road_model(&TrackModel::new(&rd, 1));
        let n = plant.n_x();
        let nr = ar.nrows();
        let na = n + nr;
        let e = plant.b_w.subcols(0, 4).to_owned();
        let ec = product(e.as_ref(), cr.as_ref());
        let a_a = Mat::from_fn(na, na, |i, j| match (i < n, j < n) {
            (true, true) => plant.a[(i, j)],
            (true, false) => ec[(i, j - n)],
            (false, false) => ar[(i - n, j - n)],
            _ => 0.0,
        });
        let b_a = Mat::from_fn(na, N_U, |i, j| if i < n { plant.b_u[(i, j)] } else { 0.0 });
        let dqc = product(plant.d_w.subcols(0, 4), cr.as_ref());
        let c_a = Mat::from_fn(N_Y, na, |i, j| {
            if j < n {
                plant.c[(i, j)]
            } else {
                dqc[(i, j - n)]
            }
        });
        let (q, r) = (&w[..N_OUT], &w[N_OUT..]);
        let qc = Mat::from_fn(N_Y, na, |i, j| q[i] * c_a[(i, j)]);
        let qd = Mat::from_fn(N_Y, N_U, |i, j| q[i] * plant.d_u[(i, j)]);
        let q_a = product_tn(c_a.as_ref(), qc.as_ref());
        let mut r_a = product_tn(plant.d_u.as_ref(), qd.as_ref());
        for i in 0..N_U {
            r_a[(i, i)] += r[i];
        }
        let n_a = product_tn(c_a.as_ref(), qd.as_ref());
        let aug = care_with(
            a_a.as_ref(),
            b_a.as_ref(),
            q_a.as_ref(),
            r_a.as_ref(),
            Some(n_a.as_ref()),
            CareOptions::default(),
        )
        .unwrap();
        let kx = aug.k.subcols(0, n).to_owned();
        let kr = aug.k.subcols(n, nr).to_owned();
        let ek = (&kx - &sol.k).norm_l2() / sol.k.norm_l2();
        let er = (&kr - &ch.k_r).norm_l2() / ch.k_r.norm_l2();
        assert!(
            ek < 1e-9,
            "{mode:?}: car block of the augmented gain differs from K by {ek:e}"
        );
        assert!(
            er < 1e-9,
            "{mode:?}: K_r of the Sylvester equation differs from the augmented CARE's by {er:e}"
        );
    }
}

/// The chain's feedforward converges to the exact one as its sections shorten.
#[test]
fn the_pade_chain_converges_to_the_exact_feedforward() {
    for (mode, ahead) in [(PreviewMode::Wheelbase, 0.0), (PreviewMode::Ahead, 0.1)] {
        let (_, _, base) = setup(&REFERENCE_DESIGN);
        let rd = road(mode, ahead);
        let exact = base.feedforward(&rd).unwrap();
        let mut x = Vec::new();
        let mut last = f64::INFINITY;
        for per_tau in [4, 8, 16, 32, 64] {
            let ch = Feedforward::chain(&base, &rd, per_tau).unwrap();
            let mut worst = 0.0f64;
            let mut scale = 0.0f64;
            for f in [0.1, 1.0, 3.0, 10.0, 30.0, 85.0, 200.0] {
                let w = 2.0 * PI * f;
                let a = exact.combined_at(w, &mut x);
                let b = ch.combined_at(w, &mut x);
                for i in 0..N_U {
                    for l in 0..4 {
                        worst = worst.max((a[i][l] - b[i][l]).abs());
                        scale = scale.max(a[i][l].abs());
                    }
                }
            }
            let rel = worst / scale;
            eprintln!("{mode:?} {per_tau:>2} sections per tau: max |F_chain - F_exact| / max |F| = {rel:.3e}");
            assert!(
                rel < last,
                "{mode:?}: no convergence at {per_tau}: {rel} after {last}"
            );
            last = rel;
        }
        assert!(
            last < 1e-7,
            "{mode:?}: 64 sections per tau still {last:e} away"
        );
    }
}
