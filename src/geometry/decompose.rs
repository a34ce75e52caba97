//! The homography's decomposition into rotation, translation over depth and plane normal
//! (method §20): what position-based servoing (PBVS) reads its pose from.
//!
//! A Euclidean homography (the pixel one taken through K⁻¹ · K) of the plane nᵀX* = −d is
//! H = R (I + c nᵀ/d) = R + t nᵀ with t = R c / d (method §4). Given H up to a positive
//! scale, [`decompose`] returns the solutions (R, t, n) of Ma, Soatto, Košecká and Sastry
//! (*An Invitation to 3-D Vision*, 2004, §5.3.3): H is scaled to its middle singular value 1,
//! HᵀH = V diag(σ1², 1, σ3²) Vᵀ, and with
//! u± = (√(1 − σ3²) v1 ± √(σ1² − 1) v3) / √(σ1² − σ3²) the rotations are
//! R = [H v2, H u, H v2 × H u] [v2, u, v2 × u]ᵀ, the normals n = v2 × u and t = (H − R) n, each
//! also with (−n, −t): four solutions, of which the plane being in front of the target camera
//! (nᵀ e_z < 0 in this project's sign, the plane ahead and facing it) leaves two. Which of those
//! two is the scene, one homography does not say: [`closest_to_normal`] takes the one nearer a
//! believed normal, which is right only when the belief is much nearer the truth than the
//! other solution's normal is (method §20 has the figures).

use nalgebra::{Matrix3, Vector3};

/// One solution of H = R + t nᵀ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decomposition {
    /// The rotation from the target frame to the current one.
    pub rotation: Matrix3<f64>,
    /// t = R c / d: the current camera's centre c in the target frame, rotated and over the
    /// plane's distance d. Zero for a pure rotation.
    pub translation: Vector3<f64>,
    /// The plane's unit normal in the target frame (undetermined, and zero, for a pure
    /// rotation).
    pub normal: Vector3<f64>,
}

impl Decomposition {
    /// The current camera's centre in the target frame over the plane's distance, c / d.
    pub fn centre_over_d(&self) -> Vector3<f64> {
        self.rotation.transpose() * self.translation
    }
}

/// σ1² − σ3² below this (times σ2²) is a pure rotation: the translation is zero and the normal
/// undetermined.
const ROTATION_ONLY: f64 = 1e-12;

/// The solutions of H = λ (R + t nᵀ), λ > 0, with the plane in front of the target camera
/// (n_z < 0): two in general, one (t = 0) for a pure rotation; none if `h` is not finite or
/// singular.
pub fn decompose(h: &Matrix3<f64>) -> Vec<Decomposition> {
    if !h.iter().all(|v| v.is_finite()) {
        return Vec::new();
    }
    let sv = h.singular_values();
    let mut s = [sv[0], sv[1], sv[2]];
    s.sort_by(|a, b| b.total_cmp(a));
    if s[1].is_nan() || s[1] <= 0.0 {
        return Vec::new();
    }
    let h = h / s[1];
    let hth = h.transpose() * h;
    let eig = nalgebra::SymmetricEigen::new(hth);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let (l1, l3) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[2]]);
    let v = |i: usize| eig.eigenvectors.column(order[i]).into_owned();
    let (v1, v2, v3) = (v(0), v(1), v(2));
    if l1 - l3 < ROTATION_ONLY {
        // Pure rotation: H itself (scaled) is R.
        return vec![Decomposition {
            rotation: h,
            translation: Vector3::zeros(),
            normal: Vector3::zeros(),
        }];
    }
    let (a, b) = ((1.0 - l3).max(0.0).sqrt(), (l1 - 1.0).max(0.0).sqrt());
    let norm = (l1 - l3).sqrt();
    let mut out = Vec::with_capacity(2);
    for u in [(a * v1 + b * v3) / norm, (a * v1 - b * v3) / norm] {
        let (hv2, hu) = (h * v2, h * u);
        let uu = Matrix3::from_columns(&[v2, u, v2.cross(&u)]);
        let ww = Matrix3::from_columns(&[hv2, hu, hv2.cross(&hu)]);
        let rotation = ww * uu.transpose();
        let n = v2.cross(&u);
        let t = (h - rotation) * n;
        // Of (n, t) and (−n, −t), the plane ahead of the target camera and facing it.
        let (normal, translation) = if n.z <= 0.0 { (n, t) } else { (-n, -t) };
        out.push(Decomposition {
            rotation,
            translation,
            normal,
        });
    }
    out
}

/// Of `solutions`, the one whose normal is nearest the expected `normal` (a unit vector: the
/// scene plane's as the controller believes it); the pure rotation if that is the only one.
pub fn closest_to_normal(
    solutions: &[Decomposition],
    normal: &Vector3<f64>,
) -> Option<Decomposition> {
    solutions
        .iter()
        .copied()
        .max_by(|a, b| a.normal.dot(normal).total_cmp(&b.normal.dot(normal)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::homography::euclidean_homography;
    use crate::geometry::Plane;
    use crate::pose::Pose;
    use crate::rng::Rng;

    /// For random poses and planes, the true (R, t, n) is one of the two solutions, and each
    /// solution reproduces H (at its middle singular value 1) with a rotation and a plane ahead.
    #[test]
    fn the_true_pose_and_plane_are_among_the_solutions() {
        let mut rng = Rng::new(7);
        for _ in 0..2000 {
            let pose = Pose {
                x: rng.uniform_in(-8.0, 8.0),
                z: rng.uniform_in(-25.0, -0.5),
                phi: rng.uniform_in(-1.2, 1.2),
            };
            let normal = Vector3::new(rng.uniform_in(-0.5, 0.5), rng.uniform_in(-0.3, 0.3), -1.0)
                .normalize();
            let plane = Plane {
                normal,
                d: rng.uniform_in(3.0, 20.0),
            };
            let h = euclidean_homography(&pose, &plane) * rng.uniform_in(0.2, 5.0);
            let sols = decompose(&h);
            assert_eq!(sols.len(), 2, "{pose:?}");
            let h1 = h / middle_singular_value(&h);
            for s in &sols {
                let back = s.rotation + s.translation * s.normal.transpose();
                assert!((back - h1).norm() < 1e-9, "{pose:?}");
                assert!((s.rotation.determinant() - 1.0).abs() < 1e-9);
                assert!((s.rotation.transpose() * s.rotation - Matrix3::identity()).norm() < 1e-9);
                assert!(s.normal.z < 0.0);
            }
            let r = pose.rotation();
            let t = r * pose.centre() / plane.d;
            let truth = sols.iter().find(|s| {
                (s.rotation - r).norm() + (s.translation - t).norm() + (s.normal - normal).norm()
                    < 1e-7
            });
            let truth = truth.unwrap_or_else(|| panic!("{pose:?} {plane:?}: {sols:?}"));
            assert!((truth.centre_over_d() - pose.centre() / plane.d).norm() < 1e-7);
            // Told the true normal, the choice is the truth.
            assert_eq!(closest_to_normal(&sols, &normal).as_ref(), Some(truth));
        }
    }

    /// The figures of method §20: a prior near the true normal picks the truth often, not always
    /// (the other solution is a plane as plausible): vertical planes turned up to 10° about y,
    /// the prior a frontal plane.
    #[test]
    fn a_prior_near_the_normal_is_not_always_enough() {
        let mut rng = Rng::new(7);
        let n = 2000;
        let mut picked = 0;
        for _ in 0..n {
            let pose = Pose {
                x: rng.uniform_in(-8.0, 8.0),
                z: rng.uniform_in(-25.0, -0.5),
                phi: rng.uniform_in(-1.2, 1.2),
            };
            let normal = Vector3::new(rng.uniform_in(-0.17, 0.17), 0.0, -1.0).normalize();
            let plane = Plane {
                normal,
                d: rng.uniform_in(3.0, 20.0),
            };
            let sols = decompose(&euclidean_homography(&pose, &plane));
            let best = closest_to_normal(&sols, &Vector3::new(0.0, 0.0, -1.0)).unwrap();
            if (best.normal - normal).norm() < 1e-7 {
                picked += 1;
            }
        }
        eprintln!("a frontal prior picked the truth {picked} of {n} times");
        assert!(picked > n / 2 && picked < n, "{picked} of {n}");
    }

    fn middle_singular_value(h: &Matrix3<f64>) -> f64 {
        let sv = h.singular_values();
        let mut s = [sv[0], sv[1], sv[2]];
        s.sort_by(|a, b| b.total_cmp(a));
        s[1]
    }

    /// A pure rotation has one solution, R itself, with no translation; bad input none.
    #[test]
    fn pure_rotations_and_bad_input() {
        let pose = Pose::from_degrees(0.0, 0.0, 25.0);
        let h = euclidean_homography(&pose, &Plane::seed()) * 3.0;
        let sols = decompose(&h);
        assert_eq!(sols.len(), 1);
        assert!((sols[0].rotation - pose.rotation()).norm() < 1e-9);
        assert_eq!(sols[0].translation, Vector3::zeros());
        assert!(decompose(&Matrix3::zeros()).is_empty());
        let mut nan = Matrix3::identity();
        nan[(0, 1)] = f64::NAN;
        assert!(decompose(&nan).is_empty());
    }
}
