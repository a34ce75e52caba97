//! Image-based visual servoing (IBVS) on points for the unicycle (method §21, after §13).
//!
//! **Features.** The corners of the plane patch in the target image, p*ᵢ (centred px), are
//! transferred into the current image by the measured homography: sᵢ = H p*ᵢ, so the law needs
//! no matching of its own and runs on the analytic and the image sensor alike. Their desired
//! values are the p*ᵢ themselves.
//!
//! **Interaction.** A point X of the current camera frame moves, for a camera at `offset` l ahead
//! of the axle on the robot's axis, as Ẋ = ω (Z + l, 0, −X) − v e_z (method §2's R(φ),
//! c = (x, 0, z)); its normalised image x = X/Z, y = Y/Z therefore as
//!
//!   ẋ = (x/Z) v + (1 + x² + l/Z) ω, ẏ = (y/Z) v + x y ω,
//!
//! which is the free camera's interaction matrix taken through the two-column twist of a unicycle
//! (v along z, ω about y). In centred pixels the rows are scaled by αx and αy. The depth Z of each
//! point comes from the homography and the believed plane: the plane faces the target camera at
//! D = 1/|nz/d|, so Z*ᵢ = D and Zᵢ = Z*ᵢ (H p*ᵢ)_z (the third row of H = K R (I + c nᵀ/d) K⁻¹ is
//! the depth ratio). [`Interaction`] picks the matrix: the current one (shipped), the desired
//! one (L at s*, Z*) or their mean.
//!
//! **Law.** With the eight rows stacked into J and e = s − s*, the damped least-squares law
//! u = −λ (JᵀJ + μ I)⁻¹ Jᵀ e (μ a small fraction of the trace, only to keep the inverse defined).
//! Two inputs cannot null eight errors: a unicycle whose goal is to its side has no motion that
//! reduces all of them, and IBVS stalls where Jᵀ e = 0 short of the goal — the reason the seed
//! chose the homography's two outputs (method §13).

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};
use serde::Serialize;

use crate::robot::Command;

/// Which interaction matrix the law inverts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Interaction {
    /// At the current features with the depths estimated from the homography.
    Current,
    /// At the desired features and depths (constant).
    Desired,
    /// The mean of the two (Malis' choice for a free camera).
    Mean,
}

/// The law's parameters (`[ibvs]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IbvsParams {
    /// λ, 1/s.
    pub gain: f64,
    /// μ as a fraction of trace(JᵀJ)/2.
    pub damping: f64,
    /// The interaction matrix used.
    pub interaction: Interaction,
    /// The camera's forward offset from the axle, m (0 in this project's robot, method §2).
    pub offset: f64,
}

impl Default for IbvsParams {
    /// λ = 0.5 /s, μ = 10⁻⁶ of the trace, the current interaction, no offset (chosen on Monte
    /// Carlo seed 7; BENCHMARKS.md, "The baselines").
    fn default() -> Self {
        IbvsParams {
            gain: 0.5,
            damping: 1e-6,
            interaction: Interaction::Current,
            offset: 0.0,
        }
    }
}

/// The IBVS configuration: the target-image points, the law's parameters and the camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IbvsConfig {
    /// The features' desired positions, centred px (the plane patch's corners in the target
    /// image).
    pub points: [[f64; 2]; 4],
    /// λ, μ, the interaction, the offset.
    pub params: IbvsParams,
    /// The controller's αy, px.
    pub alpha_y: f64,
}

impl IbvsConfig {
    /// The default parameters for `points` and the controller's αy.
    pub fn new(points: [[f64; 2]; 4], alpha_y: f64) -> Self {
        IbvsConfig {
            points,
            params: IbvsParams::default(),
            alpha_y,
        }
    }
}

/// det(JᵀJ) below this times trace(JᵀJ)² is a rank-deficient interaction.
const RANK_TOLERANCE: f64 = 1e-12;

/// Why IBVS cannot produce a command.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IbvsError {
    /// A transferred point is behind the current camera or at infinity.
    #[error("a feature transferred by the homography is not in front of the camera ((H p*)_z = {depth_ratio:.3e})")]
    PointBehind {
        /// (H p*)_z.
        depth_ratio: f64,
    },
    /// JᵀJ + μI cannot be inverted, or a value is not finite.
    #[error("the interaction matrix cannot be inverted (degenerate features or non-finite input)")]
    Degenerate,
}

/// The 2 × 2 block [ṡ_u, ṡ_v]ᵀ = Lᵢ [v, ω]ᵀ of one point at centred pixel `s` and depth `z`
/// (the module documentation's interaction, scaled to pixels).
pub fn point_interaction(
    s: [f64; 2],
    z: f64,
    alpha_x: f64,
    alpha_y: f64,
    offset: f64,
) -> [[f64; 2]; 2] {
    let (x, y) = (s[0] / alpha_x, s[1] / alpha_y);
    [
        [alpha_x * x / z, alpha_x * (1.0 + x * x + offset / z)],
        [alpha_y * y / z, alpha_y * x * y],
    ]
}

/// The features sᵢ = H p*ᵢ (centred px) and their depth ratios (H p*ᵢ)_z = Zᵢ / Z*ᵢ.
pub fn transfer(
    h: &Matrix3<f64>,
    points: &[[f64; 2]; 4],
) -> Result<[([f64; 2], f64); 4], IbvsError> {
    let mut out = [([0.0; 2], 0.0); 4];
    for (o, p) in out.iter_mut().zip(points) {
        let q = h * Vector3::new(p[0], p[1], 1.0);
        if q.z.is_nan() || q.z <= 1e-9 {
            return Err(IbvsError::PointBehind { depth_ratio: q.z });
        }
        *o = ([q.x / q.z, q.y / q.z], q.z);
    }
    Ok(out)
}

/// The IBVS command for the centred homography `h` (h22 = 1) with the controller's αx and nz/d.
pub fn ibvs_law(
    h: &Matrix3<f64>,
    alpha_x: f64,
    nz_over_d: f64,
    c: &IbvsConfig,
) -> Result<Command, IbvsError> {
    let depth = 1.0 / nz_over_d.abs();
    let k = &c.params;
    let features = transfer(h, &c.points)?;
    let mut jtj = Matrix2::zeros();
    let mut jte = Vector2::zeros();
    for ((s, ratio), p) in features.iter().zip(&c.points) {
        let current = || point_interaction(*s, depth * ratio, alpha_x, c.alpha_y, k.offset);
        let desired = || point_interaction(*p, depth, alpha_x, c.alpha_y, k.offset);
        let l = match k.interaction {
            Interaction::Current => current(),
            Interaction::Desired => desired(),
            Interaction::Mean => {
                let (a, b) = (current(), desired());
                [
                    [0.5 * (a[0][0] + b[0][0]), 0.5 * (a[0][1] + b[0][1])],
                    [0.5 * (a[1][0] + b[1][0]), 0.5 * (a[1][1] + b[1][1])],
                ]
            }
        };
        let e = [s[0] - p[0], s[1] - p[1]];
        for (row, err) in l.iter().zip(e) {
            let r = Vector2::new(row[0], row[1]);
            jtj += r * r.transpose();
            jte += r * err;
        }
    }
    // Features that leave an input unobservable (all on the optical axis, say): no law.
    let det = jtj.determinant();
    if det.is_nan() || det <= RANK_TOLERANCE * jtj.trace().powi(2) {
        return Err(IbvsError::Degenerate);
    }
    let mu = k.damping * 0.5 * jtj.trace();
    let u = (jtj + Matrix2::identity() * mu)
        .try_inverse()
        .map(|inv| -k.gain * (inv * jte))
        .ok_or(IbvsError::Degenerate)?;
    if !(u.x.is_finite() && u.y.is_finite()) {
        return Err(IbvsError::Degenerate);
    }
    Ok(Command { v: u.x, omega: u.y })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{homography_centred, Plane};
    use crate::pose::Pose;
    use crate::rng::Rng;
    use crate::robot::step;

    /// The image of a target-frame point from a pose, centred px, and its depth; for a camera at
    /// `offset` ahead of the axle.
    fn project(q: &Pose, p: &Vector3<f64>, offset: f64, a: f64) -> ([f64; 2], f64) {
        let centre = q.centre() + offset * Vector3::new(-q.phi.sin(), 0.0, q.phi.cos());
        let x = q.rotation() * (p - centre);
        ([a * x.x / x.z, a * x.y / x.z], x.z)
    }

    /// The interaction against a central finite difference of the projection along the
    /// unicycle's motion (an exact arc over 1 µs), with and without a forward offset.
    #[test]
    fn the_interaction_matches_a_finite_difference_along_the_motion() {
        let mut rng = Rng::new(5);
        let a = 800.0;
        for _ in 0..500 {
            let q = Pose {
                x: rng.uniform_in(-3.0, 3.0),
                z: rng.uniform_in(-8.0, -1.0),
                phi: rng.uniform_in(-0.5, 0.5),
            };
            let p = Vector3::new(
                rng.uniform_in(-3.0, 3.0),
                rng.uniform_in(-1.5, 1.5),
                rng.uniform_in(2.0, 10.0),
            );
            let offset = if rng.uniform() < 0.5 { 0.0 } else { 0.25 };
            let (s, z) = project(&q, &p, offset, a);
            let l = point_interaction(s, z, a, a, offset);
            let dt = 1e-6;
            for (k, cmd) in [
                Command { v: 1.0, omega: 0.0 },
                Command { v: 0.0, omega: 1.0 },
            ]
            .iter()
            .enumerate()
            {
                let back = Command {
                    v: -cmd.v,
                    omega: -cmd.omega,
                };
                let (s1, _) = project(&step(&q, cmd, dt), &p, offset, a);
                let (s0, _) = project(&step(&q, &back, dt), &p, offset, a);
                for i in 0..2 {
                    let fd = (s1[i] - s0[i]) / (2.0 * dt);
                    assert!(
                        (fd - l[i][k]).abs() < 1e-4 * (1.0 + fd.abs()),
                        "{q:?} {p:?} l={offset}: row {i} input {k}: {fd} vs {}",
                        l[i][k]
                    );
                }
            }
        }
    }

    /// The transferred features and depth ratios are the projections and depths of the plane's
    /// points seen from the pose.
    #[test]
    fn transfer_gives_the_current_images_and_depths() {
        let plane = Plane::seed();
        let q = Pose::from_degrees(1.5, -4.0, 12.0);
        let h = homography_centred(&q, &plane, 800.0, 800.0);
        let got = transfer(&h, &PATCH).unwrap();
        for (p, (s, ratio)) in PATCH.iter().zip(got) {
            // The target-frame point on the plane z = 10 behind p*.
            let x = Vector3::new(p[0] / 800.0 * 10.0, p[1] / 800.0 * 10.0, 10.0);
            let (want, z) = project(&q, &x, 0.0, 800.0);
            assert!((s[0] - want[0]).abs() < 1e-9 && (s[1] - want[1]).abs() < 1e-9);
            assert!((ratio * 10.0 - z).abs() < 1e-9);
        }
    }

    /// The closed loop of `c` from `start` on exact homographies, the command applied at 100 Hz
    /// for `seconds`.
    fn servo(start: Pose, c: &IbvsConfig, seconds: f64) -> Pose {
        let plane = Plane::seed();
        let mut q = start;
        for _ in 0..(seconds * 100.0) as usize {
            let h = homography_centred(&q, &plane, 800.0, 800.0);
            let u = ibvs_law(&h, 800.0, -0.1, c).unwrap();
            q = step(&q, &u, 0.01);
        }
        q
    }

    const PATCH: [[f64; 2]; 4] = [
        [-200.0, -150.0],
        [200.0, -150.0],
        [200.0, 150.0],
        [-200.0, 150.0],
    ];

    /// From starts near the goal and near its axis, each interaction variant brings the robot
    /// within the arrival tolerance (1 cm, 0.1°).
    #[test]
    fn ibvs_drives_a_near_start_home() {
        for interaction in [
            Interaction::Current,
            Interaction::Desired,
            Interaction::Mean,
        ] {
            let mut c = IbvsConfig::new(PATCH, 800.0);
            c.params.interaction = interaction;
            for start in [
                Pose::from_degrees(0.0, -2.0, 0.0),
                Pose::from_degrees(0.0, 0.5, 0.0),
                Pose::from_degrees(0.004, -1.0, 0.3),
                Pose::from_degrees(-0.003, -0.5, -0.2),
            ] {
                let q = servo(start, &c, 60.0);
                assert!(q.x.hypot(q.z) < 0.01, "{interaction:?} {start:?} → {q:?}");
                assert!(
                    q.phi.abs() < 0.1f64.to_radians(),
                    "{interaction:?} {start:?} → {q:?}"
                );
            }
        }
    }

    /// The unicycle's limitation (method §13): from a start turned 5° on the axis IBVS turns the
    /// view straight and stalls off to the side, where Jᵀe = 0 with the image error not zero.
    #[test]
    fn ibvs_stalls_beside_the_goal_from_a_turned_start() {
        let c = IbvsConfig::new(PATCH, 800.0);
        let q = servo(Pose::from_degrees(0.0, -1.0, 5.0), &c, 60.0);
        let u = ibvs_law(
            &homography_centred(&q, &Plane::seed(), 800.0, 800.0),
            800.0,
            -0.1,
            &c,
        )
        .unwrap();
        assert!(u.v.abs() < 1e-4 && u.omega.abs() < 1e-4, "{u:?} at {q:?}");
        assert!(q.x.abs() > 0.02, "{q:?}");
    }

    /// A point behind the camera or non-finite input is an error, not a NaN command.
    #[test]
    fn bad_homographies_are_refused() {
        let c = IbvsConfig::new(PATCH, 800.0);
        let mut h = Matrix3::identity();
        h[(2, 2)] = -1.0;
        assert!(matches!(
            ibvs_law(&h, 800.0, -0.1, &c),
            Err(IbvsError::PointBehind { .. })
        ));
        h[(2, 2)] = f64::NAN;
        assert!(ibvs_law(&h, 800.0, -0.1, &c).is_err());
        // Every feature at the principal point: v is unobservable, no law.
        let centre = IbvsConfig::new([[0.0; 2]; 4], 800.0);
        assert_eq!(
            ibvs_law(&Matrix3::identity(), 800.0, -0.1, &centre),
            Err(IbvsError::Degenerate)
        );
    }
}
