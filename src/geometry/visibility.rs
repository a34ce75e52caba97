//! Is the scene plane in view? A rectangular patch of the plane π (the textured part the vision
//! front end needs) and its margin to the image border as seen by a camera at a pose (SPEC §3).

use nalgebra::Vector3;

use super::plane::Plane;
use crate::camera::Camera;
use crate::pose::Pose;

/// A rectangle on the plane π, centred where the target camera's optical axis meets π, with one
/// side horizontal (along n × y) and the other in the plane's vertical direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanePatch {
    corners: [Vector3<f64>; 4],
}

impl PlanePatch {
    /// The patch of `width` × `height` metres on `plane` (which must have nz < 0, so that the
    /// target camera's optical axis meets it at depth −d/nz).
    pub fn centred_on_axis(plane: &Plane, width: f64, height: f64) -> PlanePatch {
        let n = plane.normal;
        let centre = Vector3::new(0.0, 0.0, -plane.d / n.z);
        let mut e_h = n.cross(&Vector3::y());
        if e_h.norm() < 1e-9 {
            // A floor or ceiling plane (n ∥ y): take the lateral axis.
            e_h = Vector3::x();
        }
        let e_h = e_h.normalize();
        let e_v = n.cross(&e_h).normalize();
        let (hw, hh) = (0.5 * width, 0.5 * height);
        PlanePatch {
            corners: [
                centre - hw * e_h - hh * e_v,
                centre + hw * e_h - hh * e_v,
                centre + hw * e_h + hh * e_v,
                centre - hw * e_h + hh * e_v,
            ],
        }
    }

    /// The four corners in the target frame.
    pub fn corners(&self) -> &[Vector3<f64>; 4] {
        &self.corners
    }

    /// The smallest distance in pixels from a projected corner to the image border, positive
    /// when the whole patch is inside the image; −∞ when a corner is behind the camera.
    pub fn view_margin(&self, pose: &Pose, camera: &Camera) -> f64 {
        let (s, c) = pose.phi.sin_cos();
        self.view_margin_with_heading(pose, s, c, camera)
    }

    /// [`PlanePatch::view_margin`] with `s` = sin φ and `c` = cos φ of the pose given.
    #[inline]
    pub fn view_margin_with_heading(&self, pose: &Pose, s: f64, c: f64, camera: &Camera) -> f64 {
        // X = R(φ) (X* − c) written out for the planar rotation of SPEC §2 (y is unchanged).
        let (w, h) = (f64::from(camera.width), f64::from(camera.height));
        let mut margin = f64::INFINITY;
        for x in &self.corners {
            let (dx, dz) = (x.x - pose.x, x.z - pose.z);
            let zc = -s * dx + c * dz;
            if zc <= 0.0 {
                return f64::NEG_INFINITY;
            }
            let inv = 1.0 / zc;
            let u = camera.alpha_x * (c * dx + s * dz) * inv + camera.x0;
            let v = camera.alpha_y * x.y * inv + camera.y0;
            margin = margin.min(u.min(w - u).min(v).min(h - v));
        }
        margin
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_lie_on_the_plane_and_margin_is_geometric() {
        let plane = Plane {
            normal: Vector3::new(0.3, 0.0, -1.0).normalize(),
            d: 8.0,
        };
        let patch = PlanePatch::centred_on_axis(&plane, 4.0, 2.0);
        for x in patch.corners() {
            assert!((plane.normal.dot(x) + plane.d).abs() < 1e-12);
        }
        // Seed plane, 6 m × 4 m at 10 m seen from the goal with αx = 800: corners at
        // u = 320 ± 240, v = 240 ± 160, so the margin is min(80, 80) = 80 px.
        let p = PlanePatch::centred_on_axis(&Plane::seed(), 6.0, 4.0);
        let m = p.view_margin(&Pose::ORIGIN, &Camera::seed());
        assert!((m - 80.0).abs() < 1e-9, "{m}");
        // Turned 90°, the patch is out of view.
        let away = p.view_margin(&Pose::from_degrees(0.0, 0.0, 90.0), &Camera::seed());
        assert!(away < 0.0);
        // The written-out rotation agrees with Pose::to_camera.
        let q = Pose::from_degrees(1.5, -9.0, 12.0);
        let cam = Camera::seed();
        let direct = p
            .corners()
            .iter()
            .map(|x| cam.fov_margin(&cam.project(&q.to_camera(x)).unwrap()))
            .fold(f64::INFINITY, f64::min);
        assert!((p.view_margin(&q, &cam) - direct).abs() < 1e-9);
        // Beyond the plane, corners are behind the camera.
        assert_eq!(
            p.view_margin(&Pose::from_degrees(0.0, 12.0, 0.0), &Camera::seed()),
            f64::NEG_INFINITY
        );
    }
}
