//! Planar poses and the pose of the robot relative to its target (method §2).
//!
//! Frames: the world frame is the target camera frame, x lateral (right), y down, z forward.
//! A planar pose q = (x, z, φ) has φ measured from the world z-axis to the robot's z-axis; the
//! robot heads along (x, z) = (−sin φ, cos φ).

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

/// A planar pose q = (x, z, φ): position in metres, heading φ in radians (method §2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    /// Lateral position x in metres.
    pub x: f64,
    /// Forward position z in metres.
    pub z: f64,
    /// Heading φ in radians.
    pub phi: f64,
}

impl Pose {
    /// The goal pose q = (0, 0, 0).
    pub const ORIGIN: Pose = Pose {
        x: 0.0,
        z: 0.0,
        phi: 0.0,
    };

    /// A pose from x, z in metres and φ in degrees.
    pub fn from_degrees(x: f64, z: f64, phi_deg: f64) -> Self {
        Pose {
            x,
            z,
            phi: phi_deg.to_radians(),
        }
    }

    /// This pose expressed in the frame of `target` (method §2):
    /// x_r = cos φt (x−xt) + sin φt (z−zt), z_r = −sin φt (x−xt) + cos φt (z−zt), φ_r = φ − φt.
    pub fn relative_to(&self, target: &Pose) -> Pose {
        TargetFrame::new(*target).relative(self)
    }

    /// The body of [`Pose::relative_to`] with sin φt, cos φt given.
    fn relative_to_sc(&self, target: &Pose, s: f64, c: f64) -> Pose {
        let dx = self.x - target.x;
        let dz = self.z - target.z;
        Pose {
            x: c * dx + s * dz,
            z: -s * dx + c * dz,
            phi: wrap_angle(self.phi - target.phi),
        }
    }

    /// The inverse of [`Pose::relative_to`]: the world pose of a pose given relative to `target`.
    pub fn compose_from(&self, target: &Pose) -> Pose {
        let (s, c) = target.phi.sin_cos();
        Pose {
            x: target.x + c * self.x - s * self.z,
            z: target.z + s * self.x + c * self.z,
            phi: wrap_angle(self.phi + target.phi),
        }
    }

    /// Rotation R(φ) = [[cos φ, 0, sin φ], [0, 1, 0], [−sin φ, 0, cos φ]] (method §2, 5.12).
    pub fn rotation(&self) -> Matrix3<f64> {
        let (s, c) = self.phi.sin_cos();
        Matrix3::new(c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c)
    }

    /// Camera centre c = (x, 0, z)ᵀ in the target frame (method §2, 5.13).
    pub fn centre(&self) -> Vector3<f64> {
        Vector3::new(self.x, 0.0, self.z)
    }

    /// Coordinates in this (current) camera frame of a point with target-frame coordinates X*:
    /// X = R (X* − c) (method §2).
    pub fn to_camera(&self, p_target: &Vector3<f64>) -> Vector3<f64> {
        self.rotation() * (p_target - self.centre())
    }

    /// Heading direction (x, z) = (−sin φ, cos φ) of the robot (method §2).
    pub fn heading(&self) -> (f64, f64) {
        (-self.phi.sin(), self.phi.cos())
    }

    /// Whether all three components are finite numbers.
    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.z.is_finite() && self.phi.is_finite()
    }
}

/// The frame of a target pose with its sin φt and cos φt computed once, for expressing many
/// poses relative to it (method §2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetFrame {
    target: Pose,
    sin: f64,
    cos: f64,
}

impl TargetFrame {
    /// The frame of `target`.
    pub fn new(target: Pose) -> Self {
        let (sin, cos) = target.phi.sin_cos();
        TargetFrame { target, sin, cos }
    }

    /// `q` relative to the target, as [`Pose::relative_to`].
    pub fn relative(&self, q: &Pose) -> Pose {
        q.relative_to_sc(&self.target, self.sin, self.cos)
    }
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    if a > -std::f64::consts::PI && a <= std::f64::consts::PI {
        return a;
    }
    let two_pi = std::f64::consts::TAU;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// A planar pose error in report units.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PoseReport {
    /// Lateral, m.
    pub x_m: f64,
    /// Forward, m.
    pub z_m: f64,
    /// Heading, degrees.
    pub phi_deg: f64,
}

impl From<Pose> for PoseReport {
    fn from(p: Pose) -> Self {
        PoseReport {
            x_m: p.x,
            z_m: p.z,
            phi_deg: p.phi.to_degrees(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    #[test]
    fn relative_and_compose_are_inverse() {
        let target = Pose::from_degrees(-8.0, -5.0, -20.0);
        let q = Pose::from_degrees(12.0, -40.0, 45.0);
        let r = q.relative_to(&target);
        let back = r.compose_from(&target);
        assert_relative_eq!(back.x, q.x, epsilon = 1e-12);
        assert_relative_eq!(back.z, q.z, epsilon = 1e-12);
        assert_relative_eq!(back.phi, q.phi, epsilon = 1e-12);
        assert_relative_eq!(target.relative_to(&target).x, 0.0);
    }

    #[test]
    fn heading_is_the_rotated_optical_axis() {
        // The robot's optical axis (0,0,1) in its own frame is Rᵀ(0,0,1) in the target frame.
        let q = Pose::from_degrees(1.0, -3.0, 30.0);
        let axis = q.rotation().transpose() * Vector3::new(0.0, 0.0, 1.0);
        let (hx, hz) = q.heading();
        assert_relative_eq!(axis.x, hx, epsilon = 1e-12);
        assert_relative_eq!(axis.z, hz, epsilon = 1e-12);
        // The target camera centre seen from the current camera (method §2 transform).
        let p = q.to_camera(&q.centre());
        assert_relative_eq!(p.norm(), 0.0, epsilon = 1e-12);
    }

    #[test]
    fn wrap_angle_range() {
        assert_relative_eq!(wrap_angle(3.0 * std::f64::consts::PI), std::f64::consts::PI);
        assert_relative_eq!(wrap_angle(-0.5), -0.5);
        assert_relative_eq!(wrap_angle(7.0), 7.0 - std::f64::consts::TAU);
    }
}
