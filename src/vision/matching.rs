//! Descriptor matching: nearest neighbours with Lowe's ratio test, an optional mutual check,
//! the seed's angle criterion (method §5.2), and guided matching with an estimated homography.

use nalgebra::Matrix3;
use rayon::prelude::*;

use super::sift::Features;
use super::simd::{best_two_quantised, quantise, Quantised, QUANTISED_ONE};

/// Matching options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchParams {
    /// Lowe's ratio: accept when d1 < ratio · d2 ([`LOWE_RATIO`]).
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
            ratio: LOWE_RATIO,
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

/// The distances of the nearest and second-nearest descriptors from their dot products `d1`,
/// `d2` (a missing second, d2 = −∞, is infinitely far).
#[inline]
fn two_distances(d1: f32, d2: f32) -> (f32, f32) {
    let dist2 = if d2.is_finite() {
        distance_from_dot(d2)
    } else {
        f32::INFINITY
    };
    (distance_from_dot(d1), dist2)
}

/// Matches every descriptor of `a` against `b` (in parallel over `a`). The nearest two are
/// found with the descriptors quantised to 16 bits (their dot products exact in integers, within
/// √128 / 32767 ≈ 3.5 · 10⁻⁴ of the float ones), which halves the memory a search streams through.
pub fn match_features(a: &Features, b: &Features, p: &MatchParams) -> Vec<Match> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let quantised =
        |f: &Features| -> Vec<Quantised> { f.descriptors.par_iter().map(quantise).collect() };
    let (qa, qb) = (quantised(a), quantised(b));
    let backward: Option<Vec<usize>> = p.mutual.then(|| {
        qb.par_iter()
            .map(|q| best_two_quantised(q, &qa).0)
            .collect()
    });
    let cos_max = p.max_angle_deg.map(|d| d.to_radians().cos());
    let dot = |v: i32| v as f32 / (QUANTISED_ONE * QUANTISED_ONE);
    qa.par_iter()
        .enumerate()
        .filter_map(|(i, q)| {
            let (j, d1, d2) = best_two_quantised(q, &qb);
            if j == usize::MAX {
                return None;
            }
            let (d1, d2) = (
                dot(d1),
                if d2 == i32::MIN {
                    f32::NEG_INFINITY
                } else {
                    dot(d2)
                },
            );
            let (dist1, dist2) = two_distances(d1, d2);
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

/// Lowe's ratio of the nearest to the second-nearest descriptor distance, 0.8 as in Lowe 2004
/// and OpenCV's samples: the one default of every ratio test here.
pub const LOWE_RATIO: f32 = 0.8;

/// Options of guided matching ([`guided_matches`]) and of the rounds of guided matching and
/// re-estimation the front end makes with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuidedParams {
    /// Largest descriptor distance accepted (unit descriptors: 0 … 2; 0.7 ≈ 41° between them).
    pub max_distance: f32,
    /// Ratio test among the candidates inside the search region.
    pub ratio: f32,
    /// Largest ratio between a candidate's scale and the scale H predicts (either way).
    pub max_scale_ratio: f32,
    /// Most rounds of guided matching and re-estimation; they stop earlier when the matches no
    /// longer change or the inliers no longer grow.
    pub max_rounds: usize,
}

impl Default for GuidedParams {
    fn default() -> Self {
        GuidedParams {
            max_distance: 0.7,
            ratio: LOWE_RATIO,
            max_scale_ratio: 1.5,
            max_rounds: 10,
        }
    }
}

/// Guided matching (Hartley and Zisserman 2004, algorithm 4.6 (v)): given an estimated
/// homography `h` (x_B ≅ H x_A, pixels), each keypoint of `a` is matched only among the
/// keypoints of `b` within `radius_px` of its transfer H x_A whose scale agrees, within
/// `max_scale_ratio`, with the scale H predicts there (σ_A |det J|^½, J the Jacobian of the
/// transfer). The descriptor-nearest of those is accepted when its distance is below
/// `max_distance` and it passes the ratio test against the second-nearest candidate of the
/// region, if there is one; each keypoint of `b` keeps its nearest partner only. This recovers
/// the correspondences that the global ratio test discards because a look-alike elsewhere in
/// the image (repeated texture, a strong viewpoint change) comes close in descriptor space.
/// Sorted by the index in `a`.
pub fn guided_matches(
    a: &Features,
    b: &Features,
    h: &Matrix3<f64>,
    radius_px: f64,
    p: &GuidedParams,
) -> Vec<Match> {
    if a.is_empty() || b.is_empty() || !(radius_px > 0.0 && radius_px.is_finite()) {
        return Vec::new();
    }
    let grid = Grid::new(b, radius_px);
    let r2 = radius_px * radius_px;
    let scale_max = p.max_scale_ratio as f64;
    let mut found: Vec<Match> = a
        .keypoints
        .par_iter()
        .enumerate()
        .filter_map(|(i, ka)| {
            let (x, y) = (ka.x as f64, ka.y as f64);
            let w = h[(2, 0)] * x + h[(2, 1)] * y + h[(2, 2)];
            if w.is_nan() || w.abs() <= 1e-12 {
                return None;
            }
            let u = (h[(0, 0)] * x + h[(0, 1)] * y + h[(0, 2)]) / w;
            let v = (h[(1, 0)] * x + h[(1, 1)] * y + h[(1, 2)]) / w;
            // The transfer's Jacobian: ∂(u, v)/∂(x, y) = (H₂ₓ₂ − (u, v)ᵀ (h31, h32)) / w.
            let det = ((h[(0, 0)] - u * h[(2, 0)]) * (h[(1, 1)] - v * h[(2, 1)])
                - (h[(0, 1)] - u * h[(2, 1)]) * (h[(1, 0)] - v * h[(2, 0)]))
                / (w * w);
            let sigma_predicted = ka.sigma as f64 * det.abs().sqrt();
            let q = &a.descriptors[i];
            let (mut best, mut d1, mut d2) = (usize::MAX, f32::NEG_INFINITY, f32::NEG_INFINITY);
            for j in grid.near(u, v) {
                let kb = &b.keypoints[j];
                if (kb.x as f64 - u).powi(2) + (kb.y as f64 - v).powi(2) >= r2 {
                    continue;
                }
                let s = kb.sigma as f64 / sigma_predicted;
                if !(s < scale_max && s * scale_max > 1.0) {
                    continue;
                }
                let d: f32 = q.iter().zip(&b.descriptors[j]).map(|(x, y)| x * y).sum();
                if d > d1 {
                    (d2, d1, best) = (d1, d, j);
                } else if d > d2 {
                    d2 = d;
                }
            }
            if best == usize::MAX {
                return None;
            }
            let (dist1, dist2) = two_distances(d1, d2);
            (dist1 < p.max_distance && dist1 < p.ratio * dist2).then_some(Match {
                a: i,
                b: best,
                distance: dist1,
            })
        })
        .collect();
    // One partner per keypoint of b: the nearest in descriptor space.
    found.sort_by(|m, n| m.b.cmp(&n.b).then(m.distance.total_cmp(&n.distance)));
    found.dedup_by_key(|m| m.b);
    found.sort_by_key(|m| m.a);
    found
}

/// The keypoints of one image bucketed in square cells, for the neighbours of a point.
struct Grid {
    cell: f64,
    cols: usize,
    rows: usize,
    cells: Vec<Vec<usize>>,
}

impl Grid {
    fn new(f: &Features, cell: f64) -> Grid {
        let cols = ((f.width as f64 / cell).ceil() as usize).max(1);
        let rows = ((f.height as f64 / cell).ceil() as usize).max(1);
        let mut cells = vec![Vec::new(); cols * rows];
        for (j, k) in f.keypoints.iter().enumerate() {
            let (c, r) = (k.x as f64 / cell, k.y as f64 / cell);
            let c = (c.max(0.0) as usize).min(cols - 1);
            let r = (r.max(0.0) as usize).min(rows - 1);
            cells[r * cols + c].push(j);
        }
        Grid {
            cell,
            cols,
            rows,
            cells,
        }
    }

    /// The keypoints in the cells that a disc of radius `cell` about (u, v) touches (a
    /// superset of those within the radius).
    fn near(&self, u: f64, v: f64) -> impl Iterator<Item = usize> + '_ {
        let span = |t: f64, n: usize| {
            let lo = ((t - self.cell) / self.cell).floor();
            let hi = ((t + self.cell) / self.cell).floor();
            if hi < 0.0 || lo >= n as f64 || !t.is_finite() {
                (1, 0)
            } else {
                (lo.max(0.0) as usize, (hi as usize).min(n - 1))
            }
        };
        let (c0, c1) = span(u, self.cols);
        let (r0, r1) = span(v, self.rows);
        (r0..=r1).flat_map(move |r| {
            (c0..=c1).flat_map(move |c| self.cells[r * self.cols + c].iter().copied())
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use crate::vision::sift::{Keypoint, DESCRIPTOR_LEN};

    fn keypoint(x: f64, y: f64, sigma: f64) -> Keypoint {
        Keypoint {
            x: x as f32,
            y: y as f32,
            sigma: sigma as f32,
            angle: 0.0,
            response: 0.1,
            octave: 0,
            layer: 1,
            octave_sigma: sigma as f32,
        }
    }

    fn unit(rng: &mut Rng) -> [f32; DESCRIPTOR_LEN] {
        let mut d: [f32; DESCRIPTOR_LEN] = std::array::from_fn(|_| rng.gaussian().powi(2) as f32);
        let n = d.iter().map(|v| v * v).sum::<f32>().sqrt();
        d.iter_mut().for_each(|v| *v /= n);
        d
    }

    /// Repeated texture: every descriptor of A occurs twice, at two places 200 px apart, and
    /// B is A seen through `h` with its scales changed by |det J|^½, the descriptors perturbed.
    fn repeated_scene(h: &Matrix3<f64>) -> (Features, Features) {
        let mut rng = Rng::new(5);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        let (mut da, mut db) = (Vec::new(), Vec::new());
        for _ in 0..60 {
            let d = unit(&mut rng);
            let (x, y) = (rng.uniform_in(20.0, 300.0), rng.uniform_in(20.0, 400.0));
            let sigma = rng.uniform_in(1.5, 6.0);
            for dx in [0.0, 200.0] {
                let p = crate::estimate::apply(h, &nalgebra::Vector2::new(x + dx, y));
                let det = h.fixed_view::<2, 2>(0, 0).determinant();
                a.push(keypoint(x + dx, y, sigma));
                b.push(keypoint(p.x + 0.3, p.y - 0.2, sigma * det.sqrt()));
                da.push(d);
                let mut e = d;
                e.iter_mut()
                    .for_each(|v| *v += 0.003 * rng.gaussian() as f32);
                let n = e.iter().map(|v| v * v).sum::<f32>().sqrt();
                e.iter_mut().for_each(|v| *v /= n);
                db.push(e);
            }
        }
        let f = |k, d| Features {
            width: 640,
            height: 480,
            keypoints: k,
            descriptors: d,
            first_octave: 0,
            base: None,
        };
        (f(a, da), f(b, db))
    }

    #[test]
    fn guided_matching_finds_what_the_ratio_test_rejects() {
        let h = Matrix3::new(1.1, 0.05, 12.0, -0.04, 1.05, -7.0, 0.0, 0.0, 1.0);
        let (a, b) = repeated_scene(&h);
        // Each descriptor has a twin: the global ratio test rejects (nearly) every match.
        let plain = match_features(&a, &b, &MatchParams::default());
        assert!(plain.len() < 5, "{} ratio-test matches", plain.len());
        let g = guided_matches(&a, &b, &h, 3.0, &GuidedParams::default());
        assert_eq!(g.len(), a.len());
        assert!(g.iter().all(|m| m.a == m.b), "a match to the twin");
        // A homography 10 px off finds nothing within 3 px.
        let mut off = h;
        off[(0, 2)] += 10.0;
        assert!(guided_matches(&a, &b, &off, 3.0, &GuidedParams::default()).is_empty());
        // Scales that disagree with the transfer's (here by 2×) are not candidates.
        let mut big = b.clone();
        big.keypoints.iter_mut().for_each(|k| k.sigma *= 2.0);
        let n_big = guided_matches(&a, &big, &h, 3.0, &GuidedParams::default()).len();
        assert_eq!(n_big, 0);
        // Descriptors farther apart than max_distance are not accepted.
        let strict = GuidedParams {
            max_distance: 0.01,
            ..GuidedParams::default()
        };
        assert!(guided_matches(&a, &b, &h, 3.0, &strict).len() < a.len() / 4);
    }

    #[test]
    fn guided_matching_keeps_one_partner_per_keypoint() {
        let h = Matrix3::identity();
        let (mut a, b) = repeated_scene(&h);
        // A second keypoint of A at the same place with the same descriptor: one of the two
        // gets B's keypoint, the one whose descriptor is nearer.
        a.keypoints.push(a.keypoints[0]);
        let mut d = a.descriptors[0];
        d[0] += 0.05;
        let n = d.iter().map(|v| v * v).sum::<f32>().sqrt();
        d.iter_mut().for_each(|v| *v /= n);
        a.descriptors.push(d);
        let g = guided_matches(&a, &b, &h, 3.0, &GuidedParams::default());
        let to0: Vec<_> = g.iter().filter(|m| m.b == 0).collect();
        assert_eq!(to0.len(), 1);
        assert_eq!(to0[0].a, 0);
        let mut bs: Vec<usize> = g.iter().map(|m| m.b).collect();
        bs.dedup();
        assert_eq!(bs.len(), g.len());
        // Points that H sends outside the image, or to infinity, find nothing and do not panic.
        let away = Matrix3::new(1.0, 0.0, 5000.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert!(guided_matches(&a, &b, &away, 3.0, &GuidedParams::default()).is_empty());
        let line = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 0.0, -100.0);
        let _ = guided_matches(&a, &b, &line, 3.0, &GuidedParams::default());
        assert!(guided_matches(&a, &b, &h, f64::NAN, &GuidedParams::default()).is_empty());
    }
}
