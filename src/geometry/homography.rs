//! The homography induced by the scene plane between the target and the current view
//! (method §4, thesis 5.4 and 5.11).

use nalgebra::Matrix3;

use super::plane::Plane;
use crate::camera::Camera;
use crate::pose::Pose;

/// H in pixel coordinates from the target image to the current image, both taken by cameras
/// with the intrinsics `camera`: p ≅ K R (I + c nᵀ/d) K⁻¹ p* (method §4). `pose` is the current
/// pose relative to the target.
pub fn homography_pixel(pose: &Pose, plane: &Plane, camera: &Camera) -> Matrix3<f64> {
    let k = camera.k();
    let k_inv = k
        .try_inverse()
        .expect("K with αx, αy ≠ 0 is invertible by construction");
    k * euclidean_homography(pose, plane) * k_inv
}

/// H in coordinates centred on the principal point, H = K R (I + c nᵀ/d) K⁻¹ with
/// K = diag(αx, αy, 1) (method §4). At the goal H = I.
pub fn homography_centred(pose: &Pose, plane: &Plane, alpha_x: f64, alpha_y: f64) -> Matrix3<f64> {
    let (k, k_inv) = centred_intrinsics(alpha_x, alpha_y);
    k * euclidean_homography(pose, plane) * k_inv
}

/// K = diag(αx, αy, 1) of centred coordinates, and its inverse.
pub fn centred_intrinsics(alpha_x: f64, alpha_y: f64) -> (Matrix3<f64>, Matrix3<f64>) {
    (
        Matrix3::new(alpha_x, 0.0, 0.0, 0.0, alpha_y, 0.0, 0.0, 0.0, 1.0),
        Matrix3::new(
            1.0 / alpha_x,
            0.0,
            0.0,
            0.0,
            1.0 / alpha_y,
            0.0,
            0.0,
            0.0,
            1.0,
        ),
    )
}

/// The Euclidean homography R (I + c nᵀ/d) in normalised camera coordinates (method §4),
/// evaluated as R + (R c) nᵀ/d with R c = (a, 0, b), a = x cos φ + z sin φ,
/// b = −x sin φ + z cos φ.
pub fn euclidean_homography(pose: &Pose, plane: &Plane) -> Matrix3<f64> {
    let (s, c) = pose.phi.sin_cos();
    euclidean_homography_sc(pose, plane, s, c)
}

/// [`euclidean_homography`] with sin φ and cos φ given (the simulator computes them once a step).
#[inline(always)]
pub fn euclidean_homography_sc(pose: &Pose, plane: &Plane, s: f64, c: f64) -> Matrix3<f64> {
    let a = pose.x * c + pose.z * s;
    let b = -pose.x * s + pose.z * c;
    let n = plane.normal * (1.0 / plane.d);
    Matrix3::new(
        c + a * n.x,
        a * n.y,
        s + a * n.z,
        0.0,
        1.0,
        0.0,
        -s + b * n.x,
        b * n.y,
        c + b * n.z,
    )
}

/// The nine entries of the centred homography in the closed form of method §4, with
/// a = x cos φ + z sin φ and b = −x sin φ + z cos φ:
/// h11 = cos φ + a nx/d, h12 = (αx/αy) a ny/d, h13 = αx (sin φ + a nz/d); second row (0, 1, 0);
/// h31 = (−sin φ + b nx/d)/αx, h32 = b ny/(d αy), h33 = cos φ + b nz/d.
///
/// This is the form the simulator evaluates every step; [`homography_centred`] is the matrix
/// product it is tested against.
pub fn homography_entries(pose: &Pose, plane: &Plane, alpha_x: f64, alpha_y: f64) -> Matrix3<f64> {
    let (s, c) = pose.phi.sin_cos();
    let a = pose.x * c + pose.z * s;
    let b = -pose.x * s + pose.z * c;
    let n = plane.normal * (1.0 / plane.d);
    Matrix3::new(
        c + a * n.x,
        alpha_x / alpha_y * a * n.y,
        alpha_x * (s + a * n.z),
        0.0,
        1.0,
        0.0,
        (-s + b * n.x) / alpha_x,
        b * n.y / alpha_y,
        c + b * n.z,
    )
}

/// Scales a homography so that h22 = 1 (method §4–§5); `None` when h22 is zero or not finite.
#[inline(always)]
pub fn normalise_h22(h: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let h22 = h[(1, 1)];
    if h22 == 1.0 {
        // Already scaled (planar motion with ny = 0 gives exactly 1): skip the division.
        return h.iter().all(|v| v.is_finite()).then_some(*h);
    }
    if h22.abs() < 1e-12 || !h22.is_finite() {
        return None;
    }
    let mut out = h * (1.0 / h22);
    // h22 · (1/h22) may round to 1 − ulp; it is 1 by definition.
    out[(1, 1)] = 1.0;
    out.iter().all(|v| v.is_finite()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use nalgebra::{Vector2, Vector3};
    use proptest::prelude::*;

    fn plane_from(theta: f64, tilt: f64, d: f64) -> Plane {
        // A unit normal pointing back towards the target camera (nz < 0).
        let n = Vector3::new(
            theta.sin() * tilt.cos(),
            tilt.sin(),
            -theta.cos() * tilt.cos(),
        );
        Plane { normal: n, d }
    }

    #[test]
    fn identity_at_the_goal() {
        let h = homography_entries(&Pose::ORIGIN, &Plane::seed(), 800.0, 800.0);
        assert_relative_eq!(h, Matrix3::identity(), epsilon = 1e-15);
        let hp = homography_pixel(&Pose::ORIGIN, &Plane::seed(), &Camera::seed());
        assert_relative_eq!(hp, Matrix3::identity(), epsilon = 1e-12);
    }

    #[test]
    fn spec_normalisation_example_is_consistent() {
        // With the default plane the target image centre row maps to itself in height: the
        // second row (0, 1, 0) keeps v unchanged up to the projective scale of the third row.
        let q = Pose::from_degrees(-5.0, -15.0, 5.0);
        let h = homography_entries(&q, &Plane::seed(), 800.0, 800.0);
        assert!(h[(2, 2)] > 0.0);
        assert_relative_eq!(h[(1, 1)], 1.0);
    }

    proptest! {
        #[test]
        fn closed_form_equals_matrix_product(
            x in -20.0f64..20.0, z in -40.0f64..-0.5, phi in -1.3f64..1.3,
            theta in -0.8f64..0.8, tilt in -0.4f64..0.4, d in 1.0f64..30.0,
            ax in 300.0f64..1500.0, ay in 300.0f64..1500.0,
        ) {
            let q = Pose { x, z, phi };
            let p = plane_from(theta, tilt, d);
            let a = homography_entries(&q, &p, ax, ay);
            let b = homography_centred(&q, &p, ax, ay);
            // And both equal the matrix product K R (I + c nᵀ/d) K⁻¹ written out here.
            let k = Matrix3::new(ax, 0.0, 0.0, 0.0, ay, 0.0, 0.0, 0.0, 1.0);
            let m = q.rotation() * (Matrix3::identity() + q.centre() * p.normal.transpose() / p.d);
            let prod = k * m * k.try_inverse().unwrap();
            for (u, v) in b.iter().zip(prod.iter()) {
                prop_assert!((u - v).abs() <= 1e-9 * (1.0 + v.abs()), "{b} vs {prod}");
            }
            for (u, v) in a.iter().zip(b.iter()) {
                prop_assert!((u - v).abs() <= 1e-9 * (1.0 + v.abs()), "{a} vs {b}");
            }
        }

        #[test]
        fn second_row_is_planar_motion(
            x in -20.0f64..20.0, z in -40.0f64..-0.5, phi in -3.1f64..3.1,
            theta in -0.8f64..0.8, tilt in -0.4f64..0.4, d in 0.5f64..30.0,
        ) {
            let h = homography_centred(&Pose { x, z, phi }, &plane_from(theta, tilt, d), 800.0, 780.0);
            prop_assert!(h[(1, 0)].abs() < 1e-12);
            prop_assert!((h[(1, 1)] - 1.0).abs() < 1e-12);
            prop_assert!(h[(1, 2)].abs() < 1e-12);
        }

        #[test]
        fn plane_points_map_through_h(
            x in -10.0f64..10.0, z in -30.0f64..-1.0, phi in -0.6f64..0.6,
            theta in -0.6f64..0.6, tilt in -0.3f64..0.3, d in 2.0f64..20.0,
            su in -1.0f64..1.0, sv in -1.0f64..1.0,
        ) {
            // An independent computation: points of π projected into both cameras.
            let cam = Camera { width: 640, height: 480, alpha_x: 820.0, alpha_y: 790.0, x0: 315.0, y0: 247.0, distortion: Default::default() };
            let q = Pose { x, z, phi };
            let pl = plane_from(theta, tilt, d);
            // A point of the plane: the foot of the perpendicular from the target centre, moved
            // along two directions in the plane.
            let n = pl.normal;
            let e1 = n.cross(&Vector3::y()).normalize();
            let e2 = n.cross(&e1);
            let xs = -pl.d * n + 3.0 * su * e1 + 2.0 * sv * e2;
            let in_cur = q.to_camera(&xs);
            prop_assume!(xs.z > 0.1 && in_cur.z > 0.1);
            let p_star = cam.project(&xs).unwrap();
            let p = cam.project(&in_cur).unwrap();
            let h = homography_pixel(&q, &pl, &cam);
            let m = h * Vector3::new(p_star.x, p_star.y, 1.0);
            let mapped = Vector2::new(m.x / m.z, m.y / m.z);
            prop_assert!((mapped - p).norm() < 1e-6 * (1.0 + p.norm()), "{mapped} vs {p}");
            // Centred version agrees with the pixel version after centring.
            let hc = homography_centred(&q, &pl, cam.alpha_x, cam.alpha_y);
            let hpc = cam.centring() * h * cam.centring().try_inverse().unwrap();
            for (u, v) in hc.iter().zip(hpc.iter()) {
                prop_assert!((u - v).abs() <= 1e-9 * (1.0 + v.abs()));
            }
        }
    }

    #[test]
    fn normalise_h22_rejects_zero_scale() {
        assert!(normalise_h22(&Matrix3::zeros()).is_none());
        let h = normalise_h22(&(Matrix3::identity() * -2.0)).unwrap();
        assert_relative_eq!(h, Matrix3::identity());
    }
}
