//! Outputs, decoupling matrix and control law (method §7–§8, thesis 5.15–5.21).

use nalgebra::Matrix2;
use serde::Serialize;

use super::trajectory::Desired;
use crate::robot::Command;

/// Smallest |h33| (and |det L| scale) at which the law is still evaluated; below it the
/// decoupling matrix is treated as singular (method §8).
pub const H33_MIN: f64 = 1e-6;

/// Gains k13, k33 > 0 of the error dynamics ė = −k e (method §8; seed: 1, 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Gains {
    /// Gain on the h13 error, 1/s.
    pub k13: f64,
    /// Gain on the h33 error, 1/s.
    pub k33: f64,
}

impl Default for Gains {
    fn default() -> Self {
        Gains { k13: 1.0, k33: 1.0 }
    }
}

/// What the law needs to know of the camera and the plane: the controller's *estimates* of
/// αx and nz/d (method §8), which may differ from the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LawModel {
    /// Focal length αx in pixels as the controller believes it.
    pub alpha_x: f64,
    /// nz/d in 1/m as the controller believes it.
    pub nz_over_d: f64,
}

/// Why the law cannot be evaluated.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum LawError {
    /// det L = −αx h33 nz/d vanishes (method §7–§8).
    #[error(
        "decoupling matrix singular: h33 = {h33:.3e}, nz/d = {nz_over_d:.3e}, αx = {alpha_x:.3e}"
    )]
    Singular {
        /// Measured h33.
        h33: f64,
        /// The controller's nz/d.
        nz_over_d: f64,
        /// The controller's αx.
        alpha_x: f64,
    },
    /// h33 ≤ 0: outside the region where the law is defined; the seed shows h33 > 0 wherever
    /// the target is visible (method §8).
    #[error("h33 = {h33:.4} ≤ 0: outside the region where the control law is defined (method §8)")]
    H33NotPositive {
        /// Measured h33.
        h33: f64,
    },
    /// An input or the result is NaN or infinite.
    #[error("non-finite value in the control law ({what})")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
    },
}

/// The decoupling matrix L with [ḣ13, ḣ33]ᵀ = L [v, ω]ᵀ (method §7, 5.15, 5.21):
/// L = [[0, αx h33], [nz/d, −h13/αx]].
pub fn decoupling_matrix(h13: f64, h33: f64, model: &LawModel) -> Matrix2<f64> {
    Matrix2::new(
        0.0,
        model.alpha_x * h33,
        model.nz_over_d,
        -h13 / model.alpha_x,
    )
}

/// The output rates ḣ13 = αx h33 ω, ḣ33 = (nz/d) v − (h13/αx) ω (method §7).
pub fn output_rates(h13: f64, h33: f64, model: &LawModel, cmd: &Command) -> (f64, f64) {
    let l = decoupling_matrix(h13, h33, model);
    let r = l * nalgebra::Vector2::new(cmd.v, cmd.omega);
    (r.x, r.y)
}

/// The control law (method §8, 5.16–5.20): with u1 = ḣ13ᵈ + k13 (h13ᵈ − h13) and
/// u2 = ḣ33ᵈ + k33 (h33ᵈ − h33),
/// v = (h13 d / (αx² h33 nz)) u1 + (d/nz) u2,  ω = u1 / (αx h33),
/// that is [v, ω]ᵀ = L⁻¹ [u1, u2]ᵀ.
pub fn control_law(
    h13: f64,
    h33: f64,
    desired: &Desired,
    gains: &Gains,
    model: &LawModel,
) -> Result<Command, LawError> {
    if ![h13, h33].iter().all(|v| v.is_finite()) {
        return Err(LawError::NonFinite {
            what: "measured h13 or h33",
        });
    }
    if !desired.is_finite() {
        return Err(LawError::NonFinite {
            what: "desired trajectory",
        });
    }
    let ax = model.alpha_x;
    let nd = model.nz_over_d;
    if h33 <= 0.0 {
        return Err(LawError::H33NotPositive { h33 });
    }
    if h33 < H33_MIN || nd == 0.0 || ax == 0.0 || !nd.is_finite() || !ax.is_finite() {
        return Err(LawError::Singular {
            h33,
            nz_over_d: nd,
            alpha_x: ax,
        });
    }
    // L⁻¹ (method §8) with the reciprocals taken first: they depend on the measurement only, so
    // they are computed while the desired values are still being worked out.
    let inv_ax_h33 = 1.0 / (ax * h33);
    let (inv_ax, d_over_nz) = (1.0 / ax, 1.0 / nd);
    let u1 = desired.h13_dot + gains.k13 * (desired.h13 - h13);
    let u2 = desired.h33_dot + gains.k33 * (desired.h33 - h33);
    // ω = u1/(αx h33), v = (h13/αx) ω d/nz + u2 d/nz.
    let omega = u1 * inv_ax_h33;
    let cmd = Command {
        v: (h13 * inv_ax * omega + u2) * d_over_nz,
        omega,
    };
    if cmd.is_finite() {
        Ok(cmd)
    } else {
        Err(LawError::NonFinite { what: "command" })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn law_inverts_the_decoupling_matrix(
            h13 in -2000.0f64..2000.0, h33 in 0.05f64..5.0,
            ax in 200.0f64..2000.0, nd in -1.0f64..-0.01,
            a in -50.0f64..50.0, b in -50.0f64..50.0, c in -2.0f64..2.0, e in -2.0f64..2.0,
        ) {
            let model = LawModel { alpha_x: ax, nz_over_d: nd };
            let l = decoupling_matrix(h13, h33, &model);
            let l_inv = l.try_inverse().unwrap();
            let prod = l * l_inv;
            prop_assert!((prod - Matrix2::identity()).norm() < 1e-9);
            // det L = −αx h33 nz/d (method §7).
            prop_assert!((l.determinant() - (-ax * h33 * nd)).abs() < 1e-9 * (1.0 + (ax * h33 * nd).abs()));
            // The closed-form law equals L⁻¹ [u1, u2] and makes ẏ = u.
            let des = Desired { h13: a, h13_dot: b, h33: c, h33_dot: e };
            let g = Gains { k13: 0.7, k33: 1.3 };
            let cmd = control_law(h13, h33, &des, &g, &model).unwrap();
            let u1 = b + 0.7 * (a - h13);
            let u2 = e + 1.3 * (c - h33);
            let (r13, r33) = output_rates(h13, h33, &model, &cmd);
            prop_assert!((r13 - u1).abs() < 1e-8 * (1.0 + u1.abs()));
            prop_assert!((r33 - u2).abs() < 1e-8 * (1.0 + u2.abs()));
            let vw = l_inv * nalgebra::Vector2::new(u1, u2);
            prop_assert!((vw.x - cmd.v).abs() < 1e-8 * (1.0 + cmd.v.abs()));
            prop_assert!((vw.y - cmd.omega).abs() < 1e-8 * (1.0 + cmd.omega.abs()));
        }
    }

    #[test]
    fn singular_cases_are_errors() {
        let d = Desired {
            h13: 0.0,
            h13_dot: 0.0,
            h33: 1.0,
            h33_dot: 0.0,
        };
        let g = Gains::default();
        let m = LawModel {
            alpha_x: 800.0,
            nz_over_d: -0.1,
        };
        assert!(matches!(
            control_law(10.0, 1e-9, &d, &g, &m),
            Err(LawError::Singular { .. })
        ));
        assert!(matches!(
            control_law(10.0, 0.0, &d, &g, &m),
            Err(LawError::H33NotPositive { .. })
        ));
        assert!(matches!(
            control_law(10.0, -0.5, &d, &g, &m),
            Err(LawError::H33NotPositive { .. })
        ));
        let m0 = LawModel {
            alpha_x: 800.0,
            nz_over_d: 0.0,
        };
        assert!(matches!(
            control_law(10.0, 1.0, &d, &g, &m0),
            Err(LawError::Singular { .. })
        ));
        assert!(matches!(
            control_law(f64::NAN, 1.0, &d, &g, &m),
            Err(LawError::NonFinite { .. })
        ));
        let at_goal = control_law(0.0, 1.0, &d, &g, &m).unwrap();
        assert_relative_eq!(at_goal.v, 0.0);
        assert_relative_eq!(at_goal.omega, 0.0);
    }
}
