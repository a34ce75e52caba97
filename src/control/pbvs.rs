//! Position-based visual servoing (PBVS) from the homography (method §21): the pose is read from
//! the homography's decomposition (method §20) and driven to the goal by a unicycle
//! pose-stabilising law in polar coordinates (Aicardi, Casalino, Bicchi and Balestrino, "Closed
//! loop steering of unicycle-like vehicles via Lyapunov techniques", 1995).
//!
//! **The pose.** The measured homography (centred, h22 = 1) is taken through the controller's
//! diag(αx, αy, 1) to the Euclidean one and decomposed; of its two solutions the one whose plane
//! normal is nearest the scene's normal as estimated so far is kept ([`Pbvs::normal`]: the
//! controller's belief, a plane facing the target camera, and the normals chosen before, each
//! weighted by its frame's squared baseline |c/d|²). The scene's normal is fixed in the target
//! frame, so the true solution keeps it while the other's moves with the robot (it is the
//! direction of the translation); the weighting keeps the frames near the goal, where both
//! solutions' normals are noise, from dragging the estimate. The heading is φ = atan2(r13, r11) of
//! the rotation, the position (x, z) the decomposition's c/d times the believed distance
//! d = 1/|nz/d| (the one thing of the plane the homography law also needs).
//!
//! **The law.** In the goal's frame with its heading along +z, e = |(x, z)| is the distance to
//! the goal, θ = atan2(x, −z) the direction of the line from the robot to the goal (the heading
//! the robot would have driving straight in) and α = θ − φ the angle of that line off the
//! robot's heading. With ė = −v cos α, α̇ = −ω + v sin α / e, θ̇ = v sin α / e, the law
//!
//!   v = γ e cos α, ω = k α + γ (cos α sin α / α) (α + h θ)
//!
//! makes V = ½ (e² + α² + h θ²) decrease as −γ cos²α e² − k α²: the robot reaches the goal with
//! the goal's heading (α, θ → 0), backing up when the goal is behind it.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use crate::geometry::decompose::{closest_to_normal, decompose};
use crate::pose::{wrap_angle, Pose};
use crate::robot::Command;

/// Gains of the polar law (the module documentation's γ, k, h).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PbvsGains {
    /// γ, 1/s: v = γ e cos α.
    pub gamma: f64,
    /// k, 1/s: the turn's gain on α.
    pub k: f64,
    /// h: the weight of θ (the approach direction) against α.
    pub h: f64,
}

impl Default for PbvsGains {
    /// γ = 1 /s, k = 2 /s, h = 1.5 (chosen on Monte Carlo seed 7 inside a Pioneer's limits,
    /// 2.5 times below the γ at which the saturated loop stops arriving; BENCHMARKS.md, "The
    /// baselines").
    fn default() -> Self {
        PbvsGains {
            gamma: 1.0,
            k: 2.0,
            h: 1.5,
        }
    }
}

/// The PBVS configuration: the polar law's gains and the controller's αy.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PbvsConfig {
    /// γ, k, h.
    pub gains: PbvsGains,
    /// The controller's αy, px.
    pub alpha_y: f64,
}

/// The polar law (the module documentation) for the robot at `pose` relative to the goal.
pub fn polar_law(pose: &Pose, g: &PbvsGains) -> Command {
    let e = pose.x.hypot(pose.z);
    if e == 0.0 {
        // At the goal's position only the heading is left: turn it to zero.
        return Command {
            v: 0.0,
            omega: -g.k * wrap_angle(pose.phi),
        };
    }
    let theta = pose.x.atan2(-pose.z);
    let alpha = wrap_angle(theta - pose.phi);
    let (s, c) = alpha.sin_cos();
    // cos α sin α / α, with its limit 1 at α = 0.
    let sinc = if alpha.abs() < 1e-9 { 1.0 } else { s / alpha };
    Command {
        v: g.gamma * e * c,
        omega: g.k * alpha + g.gamma * c * sinc * (alpha + g.h * theta),
    }
}

/// The robot's pose relative to the goal read from a homography, and the plane normal chosen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseEstimate {
    /// x, z in m (over the believed plane distance), φ.
    pub pose: Pose,
    /// The chosen solution's plane normal (target frame).
    pub normal: Vector3<f64>,
    /// The chosen solution's c/d: the camera's centre over the plane's distance.
    pub centre_over_d: Vector3<f64>,
}

/// The pose from the centred homography `h` (h22 = 1, target image → current image) with the
/// controller's αx, αy and nz/d, choosing the decomposition whose normal is nearest `prior`;
/// `None` where the homography has no decomposition (singular, not finite).
pub fn pose_from_homography(
    h: &Matrix3<f64>,
    alpha_x: f64,
    alpha_y: f64,
    nz_over_d: f64,
    prior: &Vector3<f64>,
) -> Option<PoseEstimate> {
    let (k, k_inv) = crate::geometry::homography::centred_intrinsics(alpha_x, alpha_y);
    let euclidean = k_inv * h * k;
    let chosen = closest_to_normal(&decompose(&euclidean), prior)?;
    let r = &chosen.rotation;
    let phi = r[(0, 2)].atan2(r[(0, 0)]);
    let centre_over_d = chosen.centre_over_d();
    let c = centre_over_d / nz_over_d.abs();
    let pose = Pose {
        x: c.x,
        z: c.z,
        phi,
    };
    // A pure rotation leaves the normal undetermined: the prior stands.
    let normal = if chosen.normal == Vector3::zeros() {
        *prior
    } else {
        chosen.normal
    };
    (pose.x.is_finite() && pose.z.is_finite() && pose.phi.is_finite()).then_some(PoseEstimate {
        pose,
        normal,
        centre_over_d,
    })
}

/// The weight of the believed normal in the normal's estimate, in units of |c/d|² (one frame at
/// a tenth of the plane's distance from the goal).
const BELIEF_WEIGHT: f64 = 0.01;

/// The PBVS controller's state: its estimate of the scene's normal.
#[derive(Debug, Clone)]
pub struct Pbvs {
    config: PbvsConfig,
    /// The believed normal (a plane facing the target camera).
    belief: Vector3<f64>,
    /// Σ |c/d|² n over the frames: the normals chosen, each weighted by the squared baseline.
    evidence: Vector3<f64>,
}

/// Why PBVS has no pose.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("the homography has no decomposition into a rotation and a translation (singular or not finite)")]
pub struct NoPose;

impl Pbvs {
    /// PBVS of `config`, starting from the belief that the plane faces the target camera
    /// (n = (0, 0, −1), method §4).
    pub fn new(config: PbvsConfig) -> Self {
        Pbvs {
            config,
            belief: Vector3::new(0.0, 0.0, -1.0),
            evidence: Vector3::zeros(),
        }
    }

    /// The normal the next frame's solution is chosen by: the belief and the normals chosen so
    /// far, each weighted by its frame's squared baseline |c/d|² (a homography's normal is
    /// determined in proportion to the baseline: near the goal both solutions' normals are
    /// noise).
    pub fn normal(&self) -> Vector3<f64> {
        let n = self.belief * BELIEF_WEIGHT + self.evidence;
        let norm = n.norm();
        if norm > 0.0 && norm.is_finite() {
            n / norm
        } else {
            self.belief
        }
    }

    /// The command for the homography `h` (centred, h22 = 1) with the controller's αx and nz/d.
    pub fn command(
        &mut self,
        h: &Matrix3<f64>,
        alpha_x: f64,
        nz_over_d: f64,
    ) -> Result<Command, NoPose> {
        let est = pose_from_homography(h, alpha_x, self.config.alpha_y, nz_over_d, &self.normal())
            .ok_or(NoPose)?;
        self.evidence += est.centre_over_d.norm_squared() * est.normal;
        Ok(polar_law(&est.pose, &self.config.gains))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{homography_centred, Plane};
    use crate::rng::Rng;
    use crate::robot::step;

    /// The pose read back from the homography of a known pose, for the believed plane equal to
    /// the true one (frontal) and for a turned plane with a tracked prior.
    #[test]
    fn the_pose_is_read_back_from_the_homography() {
        let mut rng = Rng::new(3);
        let plane = Plane::seed();
        for _ in 0..500 {
            let pose = Pose {
                x: rng.uniform_in(-5.0, 5.0),
                z: rng.uniform_in(-9.0, -0.2),
                phi: rng.uniform_in(-0.8, 0.8),
            };
            let h = homography_centred(&pose, &plane, 800.0, 780.0);
            let h = h / h[(1, 1)];
            let est = pose_from_homography(
                &h,
                800.0,
                780.0,
                plane.normal.z / plane.d,
                &Vector3::new(0.0, 0.0, -1.0),
            )
            .unwrap();
            assert!((est.pose.x - pose.x).abs() < 1e-7, "{pose:?} {est:?}");
            assert!((est.pose.z - pose.z).abs() < 1e-7, "{pose:?} {est:?}");
            assert!((est.pose.phi - pose.phi).abs() < 1e-9, "{pose:?} {est:?}");
        }
    }

    /// A plane turned 8° about y, the prior frontal: along a path the tracked normal stays the
    /// truth once it has been picked, and where the frontal prior alone would pick the other
    /// solution the tracked one still reads the true pose.
    #[test]
    fn the_tracked_normal_stays_with_the_scene() {
        let normal = Vector3::new(8f64.to_radians().sin(), 0.0, -8f64.to_radians().cos());
        let plane = Plane { normal, d: 10.0 };
        let frontal = Vector3::new(0.0, 0.0, -1.0);
        let mut prior = normal;
        let mut frontal_wrong = 0;
        let mut rng = Rng::new(11);
        let mut pose = Pose::from_degrees(-2.0, -8.0, 10.0);
        for _ in 0..400 {
            pose = Pose {
                x: (pose.x + rng.uniform_in(-0.05, 0.05)).clamp(-4.0, 4.0),
                z: (pose.z + rng.uniform_in(-0.05, 0.05)).clamp(-9.0, -1.0),
                phi: (pose.phi + rng.uniform_in(-0.02, 0.02)).clamp(-0.6, 0.6),
            };
            let h = homography_centred(&pose, &plane, 800.0, 800.0);
            let nzd = plane.normal.z / plane.d;
            let est = pose_from_homography(&h, 800.0, 800.0, nzd, &prior).unwrap();
            assert!((est.normal - normal).norm() < 1e-7, "{pose:?}");
            // The position is over the believed distance along the axis: exact for x, z scaled
            // by |nz| here (the belief's d/|nz| against the true d).
            assert!((est.pose.phi - pose.phi).abs() < 1e-9);
            prior = est.normal;
            let f = pose_from_homography(&h, 800.0, 800.0, nzd, &frontal).unwrap();
            if (f.normal - normal).norm() > 1e-3 {
                frontal_wrong += 1;
            }
        }
        eprintln!("the frontal prior alone picked the other solution {frontal_wrong} of 400 times");
        assert!(
            frontal_wrong > 0,
            "the test should include poses the frontal prior gets wrong"
        );
    }

    /// The polar law on the exact kinematics drives starts near the goal and far from it to the
    /// goal with the goal's heading, backing up when the goal is behind.
    #[test]
    fn the_polar_law_stabilises_the_pose() {
        let g = PbvsGains::default();
        for start in [
            Pose::from_degrees(0.3, -0.5, 10.0),
            Pose::from_degrees(-3.0, -6.0, 30.0),
            Pose::from_degrees(2.0, 1.0, -20.0),
            Pose::from_degrees(0.0, -4.0, 0.0),
        ] {
            let mut q = start;
            for _ in 0..12_000 {
                q = step(&q, &polar_law(&q, &g), 0.01);
            }
            assert!(q.x.hypot(q.z) < 1e-3, "{start:?} → {q:?}");
            assert!(q.phi.abs() < 1e-3, "{start:?} → {q:?}");
        }
        // At the goal: no command.
        let c = polar_law(&Pose::ORIGIN, &g);
        assert_eq!((c.v, c.omega), (0.0, 0.0));
    }

    /// The Lyapunov function V = ½ (e² + α² + h θ²) falls along the closed loop away from the
    /// goal line's discontinuity (α, θ inside (−π, π)).
    #[test]
    fn the_lyapunov_function_falls() {
        let g = PbvsGains::default();
        let v_of = |q: &Pose| {
            let e = q.x.hypot(q.z);
            let theta = q.x.atan2(-q.z);
            let alpha = wrap_angle(theta - q.phi);
            0.5 * (e * e + alpha * alpha + g.h * theta * theta)
        };
        let mut q = Pose::from_degrees(-2.0, -5.0, 40.0);
        let mut last = v_of(&q);
        for _ in 0..5000 {
            q = step(&q, &polar_law(&q, &g), 0.001);
            let now = v_of(&q);
            assert!(now <= last + 1e-12, "V rose at {q:?}");
            last = now;
        }
    }

    /// Along a noisy approach (σ = 0.002 on every entry of the Euclidean homography) the normal
    /// estimate stays within 2° of the scene's: the frames near the goal, where a single
    /// frame's normal is noise, carry little weight.
    #[test]
    fn the_normal_estimate_holds_near_the_goal() {
        let plane = Plane::seed();
        let mut rng = Rng::new(21);
        let mut p = Pbvs::new(PbvsConfig {
            gains: PbvsGains::default(),
            alpha_y: 800.0,
        });
        let mut worst_single = 0.0f64;
        for k in 0..400 {
            let f = 1.0 - k as f64 / 400.0;
            let pose = Pose::from_degrees(-1.5 * f, -8.0 * f - 0.05, 6.0 * f);
            let mut h = crate::geometry::homography::euclidean_homography(&pose, &plane);
            for v in h.iter_mut() {
                *v += 0.002 * rng.gaussian();
            }
            let k_px = Matrix3::new(800.0, 0.0, 0.0, 0.0, 800.0, 0.0, 0.0, 0.0, 1.0);
            let hc = k_px * h * k_px.try_inverse().unwrap();
            let before = p.normal();
            p.command(&(hc / hc[(1, 1)]), 800.0, -0.1).unwrap();
            let single = pose_from_homography(&hc, 800.0, 800.0, -0.1, &before).unwrap();
            worst_single = worst_single.max(single.normal.angle(&plane.normal));
            let err = p.normal().angle(&plane.normal).to_degrees();
            assert!(
                err < 2.0,
                "step {k} at {pose:?}: the estimate is {err:.2}° off"
            );
        }
        // The single frames near the goal are far worse: the weighting is what holds it.
        assert!(
            worst_single.to_degrees() > 5.0,
            "{}",
            worst_single.to_degrees()
        );
    }

    /// Bad homographies give no pose, not a NaN command.
    #[test]
    fn no_pose_from_a_singular_homography() {
        let mut p = Pbvs::new(PbvsConfig {
            gains: PbvsGains::default(),
            alpha_y: 800.0,
        });
        assert_eq!(p.command(&Matrix3::zeros(), 800.0, -0.1), Err(NoPose));
        let mut h = Matrix3::identity();
        h[(0, 2)] = f64::INFINITY;
        assert_eq!(p.command(&h, 800.0, -0.1), Err(NoPose));
    }
}
