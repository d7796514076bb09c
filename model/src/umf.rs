//! Unbalanced magnetic force of an eccentric outer-rotor hub motor (docs/model.md §5, Eq. 4–7).
//!
//! The air-gap field is a sum of harmonics rotating with the rotor, modulated by the relative
//! permeance ε = g_0 / g(α, t) of the eccentric gap. Eq. 6–7 (Maxwell stress) are integrated
//! over α with the periodic trapezoidal rule, which is spectrally accurate for this smooth,
//! periodic integrand. Eq. 6 as written is the force on the stator; the rotor gets its negative.

use crate::config::Motor;
use crate::math as mth;
use std::f64::consts::PI;

/// Vacuum permeability μ_0 (docs/model.md §5: the paper prints u_0).
pub const MU_0: f64 = 4.0e-7 * PI;

/// Precomputed quadrature nodes and field harmonics of one motor.
#[derive(Debug, Clone)]
pub struct Umf {
    motor: Motor,
    sin_a: Vec<f64>,
    cos_a: Vec<f64>,
    alpha: Vec<f64>,
    k_e: f64,
}

/// The radial and tangential field (before the permeance) at the nodes, for one rotor angle.
#[derive(Debug, Clone)]
pub struct FieldSnapshot {
    br: Vec<f64>,
    bt: Vec<f64>,
}

impl Umf {
    pub fn new(motor: &Motor) -> Self {
        let n = motor.quadrature_points;
        let alpha: Vec<f64> = (0..n).map(|j| 2.0 * PI * j as f64 / n as f64).collect();
        let mut u = Umf {
            motor: motor.clone(),
            sin_a: alpha.iter().map(|a| mth::sin(*a)).collect(),
            cos_a: alpha.iter().map(|a| mth::cos(*a)).collect(),
            alpha,
            k_e: 0.0,
        };
        u.k_e = u.linearised_stiffness();
        u
    }

    /// k_e = ∂F_ez,stator/∂e at e = 0, averaged over one revolution of the rotor (> 0).
    pub fn k_e(&self) -> f64 {
        self.k_e
    }

    /// Field of the PM harmonics (orders 1, 3, 5, … times p) and the armature reaction at rotor
    /// angle β: B_r = Σ b_r,k cos(k p (α − β)) + b_ar cos(p (α − β) − φ_ar),
    /// B_t = Σ b_t,k sin(k p (α − β)).
    pub fn field(&self, beta: f64) -> FieldSnapshot {
        let m = &self.motor;
        let p = m.p as f64;
        let mut br = vec![0.0; self.alpha.len()];
        let mut bt = vec![0.0; self.alpha.len()];
        for (j, a) in self.alpha.iter().enumerate() {
            let th = a - beta;
            let mut r = m.b_ar * mth::cos(p * th - m.phi_ar);
            for (k, b) in m.b_r.iter().enumerate() {
                r += b * mth::cos((2 * k + 1) as f64 * p * th);
            }
            let mut t = 0.0;
            for (k, b) in m.b_t.iter().enumerate() {
                t += b * mth::sin((2 * k + 1) as f64 * p * th);
            }
            br[j] = r;
            bt[j] = t;
        }
        FieldSnapshot { br, bt }
    }

    /// Eq. 6 (force on the stator, N) for static eccentricity `e` (m, stator above rotor > 0),
    /// a dynamic eccentricity `e_dyn` rotating at rotor angle `beta`, and the given field.
    pub fn force_on_stator(&self, field: &FieldSnapshot, e: f64, e_dyn: f64, beta: f64) -> f64 {
        let m = &self.motor;
        let (sb, cb) = mth::sin_cos(beta);
        let mut acc = 0.0;
        for j in 0..self.alpha.len() {
            let (s, c) = (self.sin_a[j], self.cos_a[j]);
            // cos(α − β) = cos α cos β + sin α sin β
            let gap = m.g_0 - e * s - e_dyn * (c * cb + s * sb);
            let eps = m.g_0 / gap;
            let eps2 = eps * eps;
            let (r, t) = (field.br[j], field.bt[j]);
            acc += ((r * r - t * t) * s + 2.0 * r * t * c) * eps2;
        }
        let dalpha = 2.0 * PI / self.alpha.len() as f64;
        m.l * m.r / (2.0 * MU_0) * acc * dalpha
    }

    /// The harmonic residual on the rotor, F_h = F_ez,rotor(e, t) − (−k_e e), at rotor angle β.
    pub fn residual(&self, field: &FieldSnapshot, e: f64, beta: f64) -> f64 {
        -self.force_on_stator(field, e, self.motor.e_dyn, beta) + self.k_e * e
    }

    /// Rotor angle at time t for vehicle speed v (m/s): β = v t / R_w.
    pub fn rotor_angle(&self, v: f64, t: f64) -> f64 {
        v * t / self.motor.r_w
    }

    fn linearised_stiffness(&self) -> f64 {
        // ∂ε²/∂e at e = 0 is 2 sin α / g_0; average the derivative over rotor angles (the
        // integrand has harmonics of order ≤ 2·(max order)·p + 1 in β, so 8·p·orders points
        // integrate it exactly).
        let m = &self.motor;
        let orders = m.b_r.len().max(m.b_t.len()).max(1);
        let nb = 8 * m.p as usize * (2 * orders + 1);
        let dalpha = 2.0 * PI / self.alpha.len() as f64;
        let mut total = 0.0;
        for ib in 0..nb {
            let beta = 2.0 * PI * ib as f64 / nb as f64;
            let f = self.field(beta);
            let mut acc = 0.0;
            for j in 0..self.alpha.len() {
                let (s, c) = (self.sin_a[j], self.cos_a[j]);
                let (r, t) = (f.br[j], f.bt[j]);
                acc += ((r * r - t * t) * s + 2.0 * r * t * c) * 2.0 * s / m.g_0;
            }
            total += m.l * m.r / (2.0 * MU_0) * acc * dalpha;
        }
        total / nb as f64
    }
}

/// Closed form of k_e for one sinusoidal radial harmonic B_1 with p ≥ 2 pole pairs (docs/model.md §5).
pub fn k_e_closed_form(motor: &Motor) -> f64 {
    PI * motor.l * motor.r * motor.b_r[0].powi(2) / (2.0 * MU_0 * motor.g_0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    #[test]
    fn k_e_matches_closed_form() {
        let m = Config::default().motor;
        let u = Umf::new(&m);
        let closed = k_e_closed_form(&m);
        assert!(
            (closed - 2.5e5).abs() < 1e-6 * 2.5e5,
            "closed form {closed}"
        );
        assert!(
            (u.k_e() - closed).abs() < 1e-10 * closed,
            "quadrature {} vs {closed}",
            u.k_e()
        );
    }

    #[test]
    fn k_e_matches_finite_difference_of_eq6() {
        let mut m = Config::default().motor;
        m.b_r = vec![0.5, 0.1];
        m.b_t = vec![0.05];
        let u = Umf::new(&m);
        // Central difference of the full integral at fixed rotor angles, averaged.
        let h = 1e-7;
        let nb = 8 * 8 * 5;
        let mut fd = 0.0;
        for ib in 0..nb {
            let beta = 2.0 * PI * ib as f64 / nb as f64;
            let f = u.field(beta);
            fd += (u.force_on_stator(&f, h, 0.0, beta) - u.force_on_stator(&f, -h, 0.0, beta))
                / (2.0 * h);
        }
        fd /= nb as f64;
        assert!(
            (fd - u.k_e()).abs() < 1e-6 * u.k_e(),
            "fd {fd} vs {}",
            u.k_e()
        );
    }

    #[test]
    fn stator_is_pulled_towards_the_smaller_gap() {
        let m = Config::default().motor;
        let u = Umf::new(&m);
        let f = u.field(0.3);
        assert!(u.force_on_stator(&f, 1e-4, 0.0, 0.3) > 0.0);
        assert!(u.force_on_stator(&f, -1e-4, 0.0, 0.3) < 0.0);
        // Centred motor, no dynamic eccentricity: no net force, no residual.
        assert!(u.force_on_stator(&f, 0.0, 0.0, 0.3).abs() < 1e-9);
    }

    #[test]
    fn residual_oscillates_at_wheel_rotation() {
        let m = Config::default().motor;
        let u = Umf::new(&m);
        // With e = 0 the residual comes from e_dyn only: ≈ -k_e e_dyn sin β.
        for beta in [0.0, 0.5, 1.2, 2.0, 4.0] {
            let f = u.field(beta);
            let fh = u.residual(&f, 0.0, beta);
            let lin = -u.k_e() * m.e_dyn * mth::sin(beta);
            assert!(
                (fh - lin).abs() < 0.02 * u.k_e() * m.e_dyn,
                "beta {beta}: {fh} vs {lin}"
            );
        }
        // At e_dyn = 0 the residual is what the linearisation leaves out: the e² term vanishes
        // by symmetry (∫ sin³α = 0), so it grows as e³ — doubling e multiplies it by 8.
        let mut m0 = m.clone();
        m0.e_dyn = 0.0;
        let u0 = Umf::new(&m0);
        let f = u0.field(0.0);
        let r1 = u0.residual(&f, 1e-5, 0.0).abs();
        let r2 = u0.residual(&f, 2e-5, 0.0).abs();
        assert!(r1 < 1e-3 * u0.k_e() * 1e-5, "{r1}");
        assert!(r1 > 0.0 && (r2 / r1 - 8.0).abs() < 0.1, "{r1} {r2}");
    }
}
