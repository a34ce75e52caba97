//! Epipoles of planar motion and the angle ψ to the goal (method §6, thesis 6.1 and appendix A).

use nalgebra::Vector3;

use crate::camera::Camera;
use crate::pose::Pose;

/// Target epipole, the image of the current camera centre in the target image, in homogeneous
/// pixel coordinates: K c with c = (x, 0, z)ᵀ (method §6). In centred coordinates e_tx = αx x/z.
pub fn target_epipole(pose: &Pose, camera: &Camera) -> Vector3<f64> {
    camera.k() * pose.centre()
}

/// Current epipole, the image of the target camera centre in the current image, in homogeneous
/// pixel coordinates: K R (0 − c) (method §6). In centred coordinates
/// e_cx = αx (x cos φ + z sin φ)/(−x sin φ + z cos φ).
pub fn current_epipole(pose: &Pose, camera: &Camera) -> Vector3<f64> {
    camera.k() * (pose.rotation() * -pose.centre())
}

/// ψ from the pose, the angle of the line from the robot to the target in the target frame:
/// ψ = −arctan(x/z) (method §6).
pub fn psi_from_pose(pose: &Pose) -> f64 {
    psi_from_ratio(pose.x, pose.z)
}

/// ψ from the target epipole (method §6, 6.1): ψ = −arctan(e_tx / αx), with the epipole given in
/// homogeneous *centred* coordinates (e_x, e_y, e_w), so that an epipole at infinity (e_w = 0,
/// the robot level with the target) gives ψ = ∓90°. `None` for the zero vector.
#[inline(always)]
pub fn psi_from_epipole(e_centred: &Vector3<f64>, alpha_x: f64) -> Option<f64> {
    if e_centred.x == 0.0 && e_centred.z == 0.0 {
        return None;
    }
    // −arctan((e_x/αx)/e_z) with one division.
    Some(psi_from_ratio(e_centred.x, alpha_x * e_centred.z))
}

/// ψ from a centred homography (h22 = 1) when the epipoles are undetermined (near the goal, or
/// a scene without parallax): with a frontal plane (nx = ny = 0) method §4 gives h11 = cos φ and
/// αx h31 = −sin φ, then a = (h13/αx − sin φ)/(nz/d), b = (h33 − cos φ)/(nz/d), and
/// x = a cos φ − b sin φ, z = a sin φ + b cos φ, ψ = −arctan(x/z). Uses the controller's nz/d;
/// `None` at the goal itself (x = z = 0) or for non-finite input.
pub fn psi_from_homography(
    h: &nalgebra::Matrix3<f64>,
    alpha_x: f64,
    nz_over_d: f64,
) -> Option<f64> {
    if nz_over_d == 0.0 || alpha_x == 0.0 {
        return None;
    }
    let phi = (-alpha_x * h[(2, 0)]).atan2(h[(0, 0)]);
    let (s, c) = phi.sin_cos();
    let a = (h[(0, 2)] / alpha_x - s) / nz_over_d;
    let b = (h[(2, 2)] - c) / nz_over_d;
    let x = a * c - b * s;
    let z = a * s + b * c;
    if !(x.is_finite() && z.is_finite()) || (x == 0.0 && z == 0.0) {
        return None;
    }
    Some(psi_from_ratio(x, z))
}

/// −arctan(num/den), continuous through den = 0 and in (−π/2, π/2].
fn psi_from_ratio(num: f64, den: f64) -> f64 {
    if den == 0.0 {
        return if num == 0.0 {
            0.0
        } else {
            -num.signum() * std::f64::consts::FRAC_PI_2
        };
    }
    -super::trig::atan(num / den)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn epipoles_are_projected_camera_centres(
            x in -20.0f64..20.0, z in -40.0f64..-0.5, phi in -1.2f64..1.2,
        ) {
            let cam = Camera { width: 640, height: 480, alpha_x: 800.0, alpha_y: 760.0, x0: 330.0, y0: 250.0, distortion: Default::default() };
            let q = Pose { x, z, phi };
            // The current centre in the target frame is c: project it with the target camera
            // (which sits at the origin looking along z). It lies behind the target camera
            // (z < 0), so project the homogeneous point directly.
            let et = target_epipole(&q, &cam);
            let c = q.centre();
            let expect = cam.k() * c;
            prop_assert!((et - expect).norm() < 1e-9);
            prop_assert!((et.x / et.z - (cam.alpha_x * x / z + cam.x0)).abs() < 1e-6);
            // Target centre (origin) in the current camera frame.
            let o = q.to_camera(&Vector3::zeros());
            let ec = current_epipole(&q, &cam);
            prop_assert!((ec - cam.k() * o).norm() < 1e-9);
            let (s, co) = phi.sin_cos();
            let ecx = cam.alpha_x * (x * co + z * s) / (-x * s + z * co);
            prop_assert!((ec.x / ec.z - cam.x0 - ecx).abs() < 1e-6 * (1.0 + ecx.abs()));
        }

        #[test]
        fn psi_from_epipole_equals_psi_from_pose(
            x in -20.0f64..20.0, z in -40.0f64..-0.5, phi in -1.2f64..1.2,
        ) {
            let cam = Camera::seed();
            let q = Pose { x, z, phi };
            let e = cam.centring() * target_epipole(&q, &cam);
            let psi = psi_from_epipole(&e, cam.alpha_x).unwrap();
            prop_assert!((psi - psi_from_pose(&q)).abs() < 1e-12);
            prop_assert!((psi - (-(x / z).atan())).abs() < 1e-12);
        }
    }

    proptest! {
        #[test]
        fn psi_from_homography_equals_psi_from_pose(
            x in -10.0f64..10.0, z in -30.0f64..-0.2, phi in -1.2f64..1.2, d in 2.0f64..20.0,
        ) {
            let plane = crate::geometry::Plane { normal: Vector3::new(0.0, 0.0, -1.0), d };
            let q = Pose { x, z, phi };
            let h = crate::geometry::homography_entries(&q, &plane, 800.0, 800.0);
            let psi = psi_from_homography(&h, 800.0, -1.0 / d).unwrap();
            prop_assert!((psi - psi_from_pose(&q)).abs() < 1e-9);
        }
    }

    #[test]
    fn epipole_at_infinity() {
        let psi = psi_from_epipole(&Vector3::new(800.0, 0.0, 0.0), 800.0).unwrap();
        assert_relative_eq!(psi, -std::f64::consts::FRAC_PI_2);
        assert!(psi_from_epipole(&Vector3::zeros(), 800.0).is_none());
        assert_relative_eq!(
            psi_from_pose(&Pose::from_degrees(-5.0, -15.0, 0.0)),
            -(1.0f64 / 3.0).atan()
        );
    }
}
