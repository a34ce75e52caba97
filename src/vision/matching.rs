//! Descriptor matching: nearest neighbours with Lowe's ratio test, an optional mutual check,
//! and the seed's angle criterion (SPEC §5.2).

use rayon::prelude::*;

use super::sift::Features;
use super::simd::best_two;

/// Matching options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchParams {
    /// Lowe's ratio: accept when d1 < ratio · d2 (0.8 as in Lowe 2004 and OpenCV samples).
    pub ratio: f32,
    /// Keep only pairs that are each other's nearest neighbour.
    pub mutual: bool,
    /// The seed's criterion: accept only when the angle between the descriptors is below this
    /// many degrees (`None`: not applied).
    pub max_angle_deg: Option<f32>,
}

impl Default for MatchParams {
    fn default() -> Self {
        MatchParams {
            ratio: 0.8,
            mutual: false,
            max_angle_deg: None,
        }
    }
}

/// A match of keypoint `a` in the first set with keypoint `b` in the second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Index in the first set.
    pub a: usize,
    /// Index in the second set.
    pub b: usize,
    /// Euclidean descriptor distance.
    pub distance: f32,
}

/// For unit descriptors, ‖a − b‖² = 2 − 2 a·b.
#[inline]
fn distance_from_dot(d: f32) -> f32 {
    (2.0 - 2.0 * d).max(0.0).sqrt()
}

/// Matches every descriptor of `a` against `b` (in parallel over `a`).
pub fn match_features(a: &Features, b: &Features, p: &MatchParams) -> Vec<Match> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let backward: Option<Vec<usize>> = p.mutual.then(|| {
        b.descriptors
            .par_iter()
            .map(|q| best_two(q, &a.descriptors).0)
            .collect()
    });
    let cos_max = p.max_angle_deg.map(|d| d.to_radians().cos());
    a.descriptors
        .par_iter()
        .enumerate()
        .filter_map(|(i, q)| {
            let (j, d1, d2) = best_two(q, &b.descriptors);
            if j == usize::MAX {
                return None;
            }
            let dist1 = distance_from_dot(d1);
            let dist2 = if d2.is_finite() {
                distance_from_dot(d2)
            } else {
                f32::INFINITY
            };
            if dist1 >= p.ratio * dist2 {
                return None;
            }
            if cos_max.is_some_and(|c| d1 < c) {
                return None;
            }
            if backward.as_ref().is_some_and(|bw| bw[j] != i) {
                return None;
            }
            Some(Match {
                a: i,
                b: j,
                distance: dist1,
            })
        })
        .collect()
}
