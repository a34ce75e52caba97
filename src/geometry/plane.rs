//! The scene plane π (method §4).

use crate::pose::Pose;
use nalgebra::Vector3;

/// Scene plane π in the target frame: unit normal n and distance d > 0 from the target camera
/// centre, with nᵀX* = −d for its points X* (method §4). nz < 0 for a plane ahead that faces
/// the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal n = (nx, ny, nz).
    pub normal: Vector3<f64>,
    /// Distance d > 0 from the target camera centre, in metres.
    pub d: f64,
}

impl Plane {
    /// The seed's default plane (method §4): n = (0, 0, −1), d = 10 m, a wall 10 m ahead of the goal.
    pub fn seed() -> Self {
        Plane {
            normal: Vector3::new(0.0, 0.0, -1.0),
            d: 10.0,
        }
    }

    /// nz / d, the one plane parameter the control law needs (method §7–§8).
    pub fn nz_over_d(&self) -> f64 {
        self.normal.z / self.d
    }

    /// The plane as seen from the camera at `pose`: normal R n and distance d + nᵀc, so that
    /// points X in that camera's frame satisfy (R n)ᵀ X = −(d + nᵀc).
    pub fn in_camera(&self, pose: &Pose) -> Plane {
        Plane {
            normal: pose.rotation() * self.normal,
            d: self.d + self.normal.dot(&pose.centre()),
        }
    }

    /// Whether the camera at `pose` sees the front of the plane ahead of it: the camera is on the
    /// same side as the target camera (d + nᵀc > 0) and its optical axis meets the plane at a
    /// positive depth ((R n)_z < 0).
    pub fn is_ahead_of(&self, pose: &Pose) -> bool {
        let p = self.in_camera(pose);
        p.d > 0.0 && p.normal.z < 0.0
    }

    /// Depth along the optical axis of the camera at `pose` at which the plane is met, or `None`
    /// when the axis does not meet the plane in front of the camera.
    pub fn depth_on_axis(&self, pose: &Pose) -> Option<f64> {
        let p = self.in_camera(pose);
        if p.normal.z < 0.0 && p.d > 0.0 {
            Some(-p.d / p.normal.z)
        } else {
            None
        }
    }
}
