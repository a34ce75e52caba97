//! Robust two-view estimation, this project's own code: Hartley-normalised DLT for the
//! homography (method §5) and the normalised 8-point algorithm for the fundamental matrix with
//! rank 2 enforced (method §6), inside an MSAC/LO-RANSAC estimator with an adaptive iteration
//! count and a final Levenberg–Marquardt refinement of the homography.

pub mod fundamental;
pub mod homography;
pub(crate) mod linalg;
pub mod ransac;

pub use fundamental::{epipoles, fit_fundamental};
pub use homography::{fit_homography, refine_homography, transfer_error};
pub use ransac::{estimate_fundamental, estimate_homography, RansacParams, RobustFit};

use nalgebra::{Matrix3, Vector2};

/// A correspondence x_a ↔ x_b in pixels.
pub type Correspondence = (Vector2<f64>, Vector2<f64>);

/// Hartley normalisation (method §5.3): the similarity T with T x the points translated to their
/// centroid and scaled to a mean distance of √2.
pub fn normalising_transform(points: impl Iterator<Item = Vector2<f64>> + Clone) -> Matrix3<f64> {
    let n = points.clone().count().max(1) as f64;
    let c = points.clone().fold(Vector2::zeros(), |a, p| a + p) / n;
    let mean_dist = points.map(|p| (p - c).norm()).sum::<f64>() / n;
    let s = if mean_dist > 1e-12 {
        std::f64::consts::SQRT_2 / mean_dist
    } else {
        1.0
    };
    Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0)
}

/// Fits a two-view model in Hartley-normalised coordinates: normalises both images' points,
/// calls `fit` on them, and maps the result back with `denormalise(model, T_a, T_b)`.
pub fn fit_normalised(
    c: &[Correspondence],
    fit: impl Fn(&[Correspondence]) -> Option<Matrix3<f64>>,
    denormalise: impl Fn(&Matrix3<f64>, &Matrix3<f64>, &Matrix3<f64>) -> Option<Matrix3<f64>>,
) -> Option<Matrix3<f64>> {
    let ta = normalising_transform(c.iter().map(|m| m.0));
    let tb = normalising_transform(c.iter().map(|m| m.1));
    let n: Vec<Correspondence> = c
        .iter()
        .map(|(a, b)| (apply(&ta, a), apply(&tb, b)))
        .collect();
    denormalise(&fit(&n)?, &ta, &tb)
}

/// Applies a homogeneous transform to a point.
#[inline]
pub fn apply(t: &Matrix3<f64>, p: &Vector2<f64>) -> Vector2<f64> {
    let w = t[(2, 0)] * p.x + t[(2, 1)] * p.y + t[(2, 2)];
    Vector2::new(
        (t[(0, 0)] * p.x + t[(0, 1)] * p.y + t[(0, 2)]) / w,
        (t[(1, 0)] * p.x + t[(1, 1)] * p.y + t[(1, 2)]) / w,
    )
}
