//! Descriptor matching: nearest neighbours with Lowe's ratio test, an optional mutual check,
//! and the seed's angle criterion (SPEC §5.2).

use rayon::prelude::*;

use super::sift::{Features, DESCRIPTOR_LEN};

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

/// Dot product of two descriptors with eight accumulators, so that the loop vectorises.
#[inline]
pub fn dot(a: &[f32; DESCRIPTOR_LEN], b: &[f32; DESCRIPTOR_LEN]) -> f32 {
    let mut acc = [0.0f32; 8];
    for (ca, cb) in a.chunks_exact(8).zip(b.chunks_exact(8)) {
        for k in 0..8 {
            acc[k] += ca[k] * cb[k];
        }
    }
    acc.iter().sum()
}

/// For unit descriptors, ‖a − b‖² = 2 − 2 a·b.
#[inline]
fn distance_from_dot(d: f32) -> f32 {
    (2.0 - 2.0 * d).max(0.0).sqrt()
}

/// Best and second-best dot products of `q` over `set`: (index, best, second).
fn best_two(q: &[f32; DESCRIPTOR_LEN], set: &[[f32; DESCRIPTOR_LEN]]) -> (usize, f32, f32) {
    let (mut bi, mut b1, mut b2) = (usize::MAX, f32::NEG_INFINITY, f32::NEG_INFINITY);
    for (i, d) in set.iter().enumerate() {
        let v = dot(q, d);
        if v > b1 {
            b2 = b1;
            b1 = v;
            bi = i;
        } else if v > b2 {
            b2 = v;
        }
    }
    (bi, b1, b2)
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
