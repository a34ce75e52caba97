//! A desired trajectory that always arrives (issue "past the seed"): h33ᵈ is a quintic from
//! h33(0) to 1 over T (zero slope at both ends), and h13ᵈ blends, with a quintic over T_b,
//! from the measured h13(0) to a function of the measured ψ and h33 chosen so that tracking it
//! puts the robot on the manifold φ = ψ + δ(ψ), δ = arctan(γ ψ).
//!
//! **Why it arrives.** With the target at the origin, distance ρ and ψ the direction of the line
//! of sight (SPEC §6; with the robot at (x, z) = ρ (sin ψ, −cos ψ)), the unicycle gives
//! ρ̇ = −v cos(φ − ψ) and ψ̇ = −(v/ρ) sin(φ − ψ), so dψ/dρ = tan(φ − ψ)/ρ. On the manifold
//! tan(φ − ψ) = γ ψ, hence dψ/dρ = γ ψ/ρ and ψ = ψ(0) (ρ/ρ(0))^γ exactly, whatever the speed
//! profile: ψ → 0 with the γ-th power of the distance, and φ = ψ + δ → 0 with it. The law makes
//! the output error decay as e^(−k13 t) (SPEC §8), so the robot converges onto the manifold. On the manifold
//! h33 = cos φ + ρ (|nz|/d) cos δ → 1 only as ρ → 0, so h33 = h33ᵈ(T) = 1 is the goal pose itself,
//! not the one-parameter family of the seed.
//!
//! **The output on the manifold (SPEC §4).** With a = x cos φ + z sin φ = −ρ sin δ and
//! b = −x sin φ + z cos φ = −ρ cos δ: h13/αx = sin φ + a nz/d and h33 = cos φ + b nz/d, so
//! eliminating ρ nz/d gives h13ᵈ = αx [sin φ + (h33 − cos φ) tan δ] with φ = ψ + δ — measurable:
//! ψ from the epipole, h33 from the homography, αx the controller's. It is odd in ψ (either side
//! of the target), 0 at ψ = 0 (no division: ψ(0) = 0 needs no special case), and continuous with
//! continuous derivatives everywhere, including T, after which h33ᵈ = 1 and the same formula
//! holds.

use super::trajectory::{Case, Desired, DesiredTrajectory, PsiTracker, TrajectoryError};
use crate::measurement::Measurement;

/// Parameters of the smooth trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SmoothParams {
    /// Time over which h13ᵈ blends from h13(0) onto the manifold value (a quintic, so that
    /// h13ᵈ starts at the measured value with zero slope), s.
    pub t_blend: f64,
    /// Time T at which h33ᵈ reaches 1, s.
    pub t_end: f64,
    /// γ > 0: ψ decays as (ρ/ρ0)^γ.
    pub gamma: f64,
    /// The controller's αx, px.
    pub alpha_x: f64,
}

/// The smooth desired trajectory (see the module documentation).
#[derive(Debug, Clone)]
pub struct SmoothTrajectory {
    p: SmoothParams,
    h13_0: f64,
    h33_0: f64,
    psi: PsiTracker,
}

/// The quintic smoothstep s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1] and its derivative; constant
/// outside.
pub fn smoothstep5(tau: f64) -> (f64, f64) {
    if tau <= 0.0 {
        return (0.0, 0.0);
    }
    if tau >= 1.0 {
        return (1.0, 0.0);
    }
    let t2 = tau * tau;
    (
        t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
        30.0 * t2 * (1.0 - 2.0 * tau + t2),
    )
}

/// h13ᵈ/αx on the manifold and its partial derivatives with respect to ψ and h33.
pub fn manifold_output(psi: f64, h33: f64, gamma: f64) -> (f64, f64, f64) {
    let delta = (gamma * psi).atan();
    let d_delta = gamma / (1.0 + gamma * gamma * psi * psi);
    let phi = psi + delta;
    let (sp, cp) = phi.sin_cos();
    let (sd, cd) = delta.sin_cos();
    let td = sd / cd;
    let f = sp + (h33 - cp) * td;
    let df_dpsi = (cp + sp * td) * (1.0 + d_delta) + (h33 - cp) * d_delta / (cd * cd);
    (f, df_dpsi, td)
}

impl SmoothTrajectory {
    /// The trajectory from the first measurement.
    pub fn new(
        p: SmoothParams,
        m0: &Measurement,
        psi: PsiTracker,
    ) -> Result<Self, TrajectoryError> {
        if !(p.t_blend > 0.0 && p.t_end > p.t_blend && p.t_end.is_finite()) {
            return Err(TrajectoryError::BadTimes {
                t1: p.t_blend,
                t2: p.t_end,
            });
        }
        Ok(SmoothTrajectory {
            p,
            h13_0: m0.h13(),
            h33_0: m0.h33(),
            psi,
        })
    }
}

impl DesiredTrajectory for SmoothTrajectory {
    fn evaluate(&mut self, t: f64, m: &Measurement) -> Result<Desired, TrajectoryError> {
        let (psi, psi_dot) = self
            .psi
            .update(t, m.psi)
            .ok_or(TrajectoryError::PsiUndefined { t })?;
        // (Holding h33ᵈ = h33(0) during the blend was tried: the robot then backs away while it
        // turns, since ḣ33 = (nz/d) v − (h13/αx) ω; a quintic from t = 0 behaves better.)
        let (s, ds) = smoothstep5(t / self.p.t_end);
        let h33 = self.h33_0 + (1.0 - self.h33_0) * s;
        let h33_dot = (1.0 - self.h33_0) * ds / self.p.t_end;
        let (f, df_dpsi, df_dh33) = manifold_output(psi, m.h33(), self.p.gamma);
        let on = self.p.alpha_x * f;
        let on_dot = self.p.alpha_x * (df_dpsi * psi_dot + df_dh33 * h33_dot);
        let (b, db) = smoothstep5(t / self.p.t_blend);
        let db = db / self.p.t_blend;
        Ok(Desired {
            h13: (1.0 - b) * self.h13_0 + b * on,
            h13_dot: db * (on - self.h13_0) + b * on_dot,
            h33,
            h33_dot,
        })
    }

    fn case(&self) -> Case {
        Case::Smooth
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{homography_entries, psi_from_pose, Plane};
    use crate::pose::Pose;

    #[test]
    fn smoothstep_is_c1_at_its_ends() {
        let (s0, d0) = smoothstep5(0.0);
        let (s1, d1) = smoothstep5(1.0);
        assert_eq!((s0, d0, s1, d1), (0.0, 0.0, 1.0, 0.0));
        let h = 1e-6;
        for &tau in &[1e-3, 0.2, 0.5, 0.8, 0.999] {
            let num = (smoothstep5(tau + h).0 - smoothstep5(tau - h).0) / (2.0 * h);
            assert!((num - smoothstep5(tau).1).abs() < 1e-6);
        }
        // Derivatives continuous across the ends.
        assert!(smoothstep5(1e-9).1 < 1e-12 && smoothstep5(1.0 - 1e-9).1 < 1e-12);
    }

    #[test]
    fn on_the_manifold_the_formula_is_the_homography() {
        // Place the robot on φ = ψ + atan(γψ) and compare with SPEC §4's h13.
        let plane = Plane::seed();
        for &(rho, psi_deg, gamma) in &[(12.0, 15.0, 1.0), (5.0, -20.0, 2.0), (0.7, 3.0, 0.5)] {
            let psi = f64::to_radians(psi_deg);
            let (x, z) = (rho * psi.sin(), -rho * psi.cos());
            let phi = psi + (gamma * psi).atan();
            let q = Pose { x, z, phi };
            assert!((psi_from_pose(&q) - psi).abs() < 1e-12);
            let h = homography_entries(&q, &plane, 800.0, 800.0);
            let (f, dpsi, dh33) = manifold_output(psi, h[(2, 2)], gamma);
            assert!(
                (800.0 * f - h[(0, 2)]).abs() < 1e-9,
                "{} vs {}",
                800.0 * f,
                h[(0, 2)]
            );
            // Partial derivatives against finite differences.
            let e = 1e-7;
            let num = (manifold_output(psi + e, h[(2, 2)], gamma).0
                - manifold_output(psi - e, h[(2, 2)], gamma).0)
                / (2.0 * e);
            assert!((num - dpsi).abs() < 1e-6);
            let num = (manifold_output(psi, h[(2, 2)] + e, gamma).0
                - manifold_output(psi, h[(2, 2)] - e, gamma).0)
                / (2.0 * e);
            assert!((num - dh33).abs() < 1e-6);
        }
        // Odd in ψ and zero at ψ = 0.
        assert_eq!(manifold_output(0.0, 1.7, 1.0).0, 0.0);
        let (a, _, _) = manifold_output(0.2, 1.3, 1.0);
        let (b, _, _) = manifold_output(-0.2, 1.3, 1.0);
        assert!((a + b).abs() < 1e-15);
    }
}
