//! Is the scene plane in view? A rectangular patch of the plane π (the textured part the vision
//! front end needs) and its margin to the image border as seen by a camera at a pose (method §3).

use nalgebra::{Matrix3, Vector2, Vector3};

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
        // X = R(φ) (X* − c) written out for the planar rotation of method §2 (y is unchanged),
        // the four corners side by side (the simulator calls this every control period: laid
        // out so, the arithmetic goes two corners to an instruction and the four divisions are
        // independent of each other).
        let (w, h) = (f64::from(camera.width), f64::from(camera.height));
        let mut xc = [0.0; 4];
        let mut zc = [0.0; 4];
        let mut yc = [0.0; 4];
        for i in 0..4 {
            let corner = &self.corners[i];
            let (dx, dz) = (corner.x - pose.x, corner.z - pose.z);
            xc[i] = c * dx + s * dz;
            zc[i] = -s * dx + c * dz;
            yc[i] = corner.y;
        }
        if zc.iter().any(|&z| z <= 0.0) {
            return f64::NEG_INFINITY;
        }
        let mut edge = [0.0; 4];
        for i in 0..4 {
            let inv = 1.0 / zc[i];
            let u = camera.alpha_x * xc[i] * inv + camera.x0;
            let v = camera.alpha_y * yc[i] * inv + camera.y0;
            edge[i] = smaller(smaller(u, w - u), smaller(v, h - v));
        }
        smaller(smaller(edge[0], edge[1]), smaller(edge[2], edge[3]))
    }
}

/// The smaller of two finite numbers in one instruction (`f64::min`'s NaN handling costs three
/// more in the simulator's loop; a NaN here is passed on, not dropped).
#[inline(always)]
fn smaller(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

/// The margin of [`PlanePatch::view_margin`] from a measured homography alone: the patch's
/// corners as the target image shows them, `target_px`, transferred into the current image by
/// `h` (pixels, target → current, method §4; any scale with the target's depth positive, as the
/// front end's h33 = 1), and the smallest distance to the border of `camera`'s image. −∞ when a
/// corner maps to or beyond the line at infinity (behind the camera). For the true homography it
/// is the patch's geometric margin at that pose.
pub fn transferred_margin(h: &Matrix3<f64>, target_px: &[Vector2<f64>; 4], camera: &Camera) -> f64 {
    let mut margin = f64::INFINITY;
    for p in target_px {
        let q = h * Vector3::new(p.x, p.y, 1.0);
        if q.z.is_nan() || q.z <= 0.0 || !q.iter().all(|v| v.is_finite()) {
            return f64::NEG_INFINITY;
        }
        margin = margin.min(camera.fov_margin(&Vector2::new(q.x / q.z, q.y / q.z)));
    }
    margin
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
        // The margin transferred by the true pixel homography is the geometric one, whatever
        // the homography's (positive) scale.
        let target_px: [Vector2<f64>; 4] =
            std::array::from_fn(|i| cam.project(&p.corners()[i]).unwrap());
        for q in [
            Pose::from_degrees(1.5, -9.0, 12.0),
            Pose::from_degrees(-3.0, -6.0, -25.0),
            Pose::from_degrees(0.5, -2.0, 35.0),
        ] {
            let h = crate::geometry::homography_pixel(&q, &Plane::seed(), &cam);
            let expected = p.view_margin(&q, &cam);
            for scale in [1.0, 2.5 / h[(2, 2)]] {
                let m = transferred_margin(&(h * scale), &target_px, &cam);
                assert!((m - expected).abs() < 1e-6, "{q:?}: {m} against {expected}");
            }
        }
        let behind = crate::geometry::homography_pixel(
            &Pose::from_degrees(0.0, 12.0, 0.0),
            &Plane::seed(),
            &cam,
        );
        assert_eq!(
            transferred_margin(&behind, &target_px, &cam),
            f64::NEG_INFINITY
        );
        // Beyond the plane, corners are behind the camera.
        assert_eq!(
            p.view_margin(&Pose::from_degrees(0.0, 12.0, 0.0), &Camera::seed()),
            f64::NEG_INFINITY
        );
    }
}
