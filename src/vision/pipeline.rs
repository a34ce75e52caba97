//! One vision cycle (method §11): features of the current image, matching against the cached
//! target features, robust homography and fundamental matrix, epipoles, in pixels. What the
//! controller makes of them (centring, h22 = 1, ψ) is `Measurement::from_estimate`'s, on the
//! control side.

use std::time::Instant;

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::Serialize;

use super::matching::{guided_matches, match_features, GuidedParams, Match, MatchParams};
use super::refine::{refine_homography_photometric, PhotometricOutcome, PhotometricParams};
use super::sift::{Features, SiftParams};
use crate::estimate::fundamental::plane_parallax_epipoles;
use crate::estimate::ransac::{estimate_homography_weighted, RobustFit};
use crate::estimate::{estimate_fundamental, transfer_error, Correspondence, RansacParams};

/// All parameters of the front end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrontEndParams {
    /// SIFT detector and descriptor.
    pub sift: SiftParams,
    /// Matching.
    pub matching: MatchParams,
    /// Guided matching with the estimated homography and re-estimation, in rounds
    /// ([`guided_matches`]); `None`: the homography is estimated from the ratio-test matches
    /// alone.
    pub guided: Option<GuidedParams>,
    /// Photometric refinement of the homography from its inliers' image patches
    /// ([`super::refine`]), where both images' features carry their base image; `None` (the
    /// default, for its cost: BENCHMARKS.md): the homography is fitted to the keypoint
    /// positions alone.
    pub photometric: Option<PhotometricParams>,
    /// Robust homography (threshold 3 px).
    pub homography: RansacParams,
    /// Robust fundamental matrix (threshold 1 px Sampson).
    pub fundamental: RansacParams,
    /// Fewest matches with which an estimate is attempted.
    pub min_matches: usize,
    /// Fewest homography inliers of the first, ratio-test estimate for the guided rounds to
    /// start from it.
    pub min_inliers: usize,
    /// Fewest points supporting the homography reported (its inliers after the guided rounds,
    /// each distinct keypoint position once: [`PairEstimate::support_points`]): below it the
    /// consensus is too thin to tell a homography from chance, and no estimate is reported
    /// (chosen on the generalisation set, BENCHMARKS.md).
    pub min_support: usize,
    /// Fewest inliers of F off the homography's plane (transfer error above `off_plane_px`) for
    /// F to count as determined; also at least 5 % of F's inliers.
    pub min_off_plane: usize,
    /// Transfer error by the homography above which an inlier of F counts as off the plane, px
    /// (6: twice the homography's default threshold). Its own parameter, so that a tighter
    /// homography threshold does not make F count as determined on less parallax.
    pub off_plane_px: f64,
    /// `Some(m)`: where F is determined and the median parallax of its inliers off the plane
    /// (their distance from H) is at least m px, the epipoles and F come from H and that
    /// parallax ([`plane_parallax_epipoles`], method §6) instead of the 8-point F. With shorter
    /// parallax (near the goal) H's own error is a large part of each parallax line's, and the
    /// 8-point F, which does not use H, is the better. Off (`None`) by default: with 15 px, ψ is
    /// several times closer to the truth from 0.5 m out, but in the Monte Carlo on images the
    /// final distances have a longer tail (BENCHMARKS.md).
    pub plane_parallax_px: Option<f64>,
    /// In a loop over frames ([`crate::runtime::VisualSensor`]): remember the target keypoints
    /// that a frame shows off the plane (a match that is an inlier of a determined F and lies
    /// more than `off_plane_px` off H), and leave them out of H from then on
    /// ([`estimate_pair_off_plane`]). Near the goal the parallax of points off the plane falls
    /// under the homography's threshold, and they would pull H off the plane (BENCHMARKS.md).
    /// An H that shares fewer than half of its inliers with the last frame learnt from is of
    /// another plane: the estimate is made again without its inliers, and nothing is learnt
    /// from a frame whose H stays of another plane (method §11). On by default: in the
    /// Monte Carlo on images more starts arrive, and closer (BENCHMARKS.md).
    pub plane_memory: bool,
}

impl Default for FrontEndParams {
    fn default() -> Self {
        FrontEndParams {
            sift: SiftParams::default(),
            matching: MatchParams::default(),
            guided: Some(GuidedParams::default()),
            photometric: None,
            homography: RansacParams::homography(),
            fundamental: RansacParams::fundamental(),
            min_matches: 12,
            min_inliers: 10,
            min_support: 25,
            min_off_plane: 15,
            off_plane_px: 6.0,
            plane_parallax_px: None,
            plane_memory: true,
        }
    }
}

impl FrontEndParams {
    /// The same parameters with every random seed set to `seed`.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.homography.seed = seed;
        self.fundamental.seed = seed;
        self
    }
}

/// Why no estimate could be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VisionError {
    /// Too few keypoints in an image (an image without texture).
    #[error("{image}: only {found} keypoints (at least {needed} needed): the image has too little texture")]
    TooFewKeypoints {
        /// Which image.
        image: String,
        /// How many were found.
        found: usize,
        /// How many are needed.
        needed: usize,
    },
    /// Too few descriptor matches.
    #[error("only {found} matches between the images (at least {needed} needed)")]
    TooFewMatches {
        /// How many.
        found: usize,
        /// Needed.
        needed: usize,
    },
    /// The robust homography found too few inliers.
    #[error("the homography has only {found} inliers (at least {needed} needed)")]
    TooFewInliers {
        /// How many.
        found: usize,
        /// Needed.
        needed: usize,
    },
    /// The homography's inliers lie at too few distinct points
    /// ([`PairEstimate::support_points`]).
    #[error("the homography's {inliers} inliers lie at only {points} distinct points of an image (at least {needed} needed)")]
    TooFewSupportPoints {
        /// Distinct points.
        points: usize,
        /// Inliers.
        inliers: usize,
        /// Points needed.
        needed: usize,
    },
}

/// Whether F (and so the epipoles) is determined by the matches.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum FundamentalState {
    /// Determined: enough inliers of F lie off the homography's plane.
    Determined {
        /// Inliers of F.
        inliers: usize,
        /// Of them, off the plane.
        off_plane: usize,
    },
    /// The matches are (close to) one plane, or the motion a pure rotation: F is not determined.
    Planar {
        /// Inliers of F.
        inliers: usize,
        /// Of them, off the plane.
        off_plane: usize,
    },
    /// Too few matches for the 8-point algorithm or no consensus.
    Failed {
        /// Why.
        reason: String,
    },
}

/// Stage times of one cycle, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Timing {
    /// Features of image A (0 when cached).
    pub features_a: f64,
    /// Features of image B.
    pub features_b: f64,
    /// Matching.
    pub matching: f64,
    /// Robust homography.
    pub homography: f64,
    /// Robust fundamental matrix.
    pub fundamental: f64,
    /// Everything.
    pub total: f64,
}

/// The estimates between image A (the target) and image B (the current image), in pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct PairEstimate {
    /// Descriptor matches (A → B) by the ratio test; F is estimated from them.
    pub matches: Vec<Match>,
    /// H with x_B ≅ H x_A, scaled so that `H[2][2] = 1`.
    pub homography: Matrix3<f64>,
    /// Inlier flag of the homography per descriptor match (`matches`).
    pub homography_inliers: Vec<bool>,
    /// The matches of the last round of guided matching, from which H was estimated (empty
    /// when guided matching is off or did not improve on the ratio-test matches).
    pub guided: Vec<Match>,
    /// Inlier flag of the homography per guided match.
    pub guided_inliers: Vec<bool>,
    /// RMS transfer error of the inliers of the set H was estimated from, px.
    pub homography_rms_px: f64,
    /// The points that support H: of the inliers of the set it was estimated from, the
    /// distinct keypoint positions in A or in B, whichever are fewer. A keypoint with several
    /// orientations, or several keypoints of one image matched to one of the other, count
    /// once: inliers that repeat a point add no evidence that H is right.
    pub support_points: usize,
    /// F with x_Bᵀ F x_A = 0, unit norm, when determined.
    pub fundamental: Option<Matrix3<f64>>,
    /// Inlier flag of F per match (empty when F failed).
    pub fundamental_inliers: Vec<bool>,
    /// Whether F is determined.
    pub fundamental_state: FundamentalState,
    /// The inliers of F as pixel correspondences (x_A, x_B), when F is determined: what the
    /// epipoles' signs are decided from (`Measurement::from_estimate`).
    pub fundamental_points: Vec<Correspondence>,
    /// Epipole in A (F e_A = 0), homogeneous, when F is determined.
    pub epipole_a: Option<Vector3<f64>>,
    /// Epipole in B (Fᵀ e_B = 0), homogeneous, when F is determined.
    pub epipole_b: Option<Vector3<f64>>,
    /// What the photometric refinement did: off, applied (with how many patches aligned), or
    /// declined with why, in which case H is the keypoints' estimate.
    pub photometric: PhotometricOutcome,
    /// Stage times; `features_*` are filled in by the caller that computed them.
    pub timing: Timing,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// Matches B against A, then estimates H and F (method §5–§6). The features are computed by
/// the caller, so that the target's can be cached.
pub fn estimate_pair(
    a: &Features,
    b: &Features,
    p: &FrontEndParams,
) -> Result<PairEstimate, VisionError> {
    estimate_pair_off_plane(a, b, p, &[])
}

/// [`estimate_pair`] with the keypoints of A flagged in `off_plane` (indexed as `a.keypoints`;
/// shorter or empty: the rest unflagged) left out of the homography: of its sample, its guided
/// rounds and its refinement, and of its inliers. They are kept for F, which needs points off
/// the plane. When fewer than `p.min_matches` matches are left, or the estimate without them
/// fails (too few inliers or support points), every match is used.
pub fn estimate_pair_off_plane(
    a: &Features,
    b: &Features,
    p: &FrontEndParams,
    off_plane: &[bool],
) -> Result<PairEstimate, VisionError> {
    let start = Instant::now();
    for (name, f) in [("image A", a), ("image B", b)] {
        if f.len() < p.min_matches {
            return Err(VisionError::TooFewKeypoints {
                image: name.into(),
                found: f.len(),
                needed: p.min_matches,
            });
        }
    }
    let t = Instant::now();
    let matches = match_features(a, b, &p.matching);
    let t_match = ms(t);
    let (c, weights) = correspondences(a, b, &matches);
    let t = Instant::now();
    let flagged = |m: &Match| off_plane.get(m.a).copied().unwrap_or(false);
    let kept = matches.iter().filter(|m| !flagged(m)).count();
    // Left out only when some are flagged and enough are left for an estimate; when the
    // estimate without them fails, they are taken back (the memory is a hint, not a limit).
    let none = |_: &Match| false;
    let matched = Matched {
        a,
        b,
        matches: &matches,
        c: &c,
        weights: &weights,
    };
    let mut est = if kept < matches.len() && kept >= p.min_matches {
        estimate_matched(&matched, p, &flagged).or_else(|_| estimate_matched(&matched, p, &none))
    } else {
        estimate_matched(&matched, p, &none)
    }?;
    est.matches = matches;
    est.timing.matching = t_match;
    est.timing.homography = ms(t) - est.timing.fundamental;
    est.timing.total = ms(start);
    Ok(est)
}

/// Two images' features, their ratio-test matches and the matches' correspondences and
/// weights ([`correspondences`]).
struct Matched<'a> {
    a: &'a Features,
    b: &'a Features,
    matches: &'a [Match],
    c: &'a [Correspondence],
    weights: &'a [f64],
}

/// The estimate of [`estimate_pair_off_plane`] from the matches of `m`, with the matches
/// `left_out` accepts kept out of H (of its sample, guided rounds, refinement and inliers), or
/// why there is none. Its `matches` are left empty and only the fundamental matrix is timed.
fn estimate_matched(
    m: &Matched,
    p: &FrontEndParams,
    left_out: &dyn Fn(&Match) -> bool,
) -> Result<PairEstimate, VisionError> {
    let Matched {
        a,
        b,
        matches,
        c,
        weights,
    } = *m;
    let keep = |m: &Match| !left_out(m);
    let on_plane = |i: usize| keep(&matches[i]);
    let excluding = matches.iter().any(left_out);
    let mut hfit = if excluding {
        let kept: Vec<usize> = (0..matches.len()).filter(|&i| on_plane(i)).collect();
        let c_h: Vec<Correspondence> = kept.iter().map(|&i| c[i]).collect();
        let w_h: Vec<f64> = kept.iter().map(|&i| weights[i]).collect();
        let mut fit = robust_homography(&c_h, Some(&w_h), p)?;
        fit.inliers = plane_inliers(&fit.model, c, p, &on_plane);
        fit
    } else {
        robust_homography(c, Some(weights), p)?
    };
    let mut guided = (Vec::new(), Vec::new());
    if let Some(g) = &p.guided {
        let first = hfit.n_inliers;
        if let Some((set, fit)) = guided_rounds(a, b, &hfit.model, first, p, g, &keep) {
            hfit.model = fit.model / fit.model[(2, 2)];
            hfit.inliers = plane_inliers(&hfit.model, c, p, &on_plane);
            hfit.rms_px = fit.rms_px;
            guided = (set, fit.inliers);
        }
    }
    let photometric = match photometric(a, b, &hfit.model, matches, &hfit.inliers, &guided, p) {
        Ok(Some((refined, aligned, points))) => {
            // The refined model replaces the keypoints' one: its inlier flags and RMS over the
            // set H is estimated from.
            hfit.model = refined;
            hfit.inliers = plane_inliers(&refined, c, p, &on_plane);
            if guided.0.is_empty() {
                hfit.rms_px = inlier_rms(&refined, c, &hfit.inliers);
            } else {
                let set = correspondences(a, b, &guided.0).0;
                guided.1 = inlier_flags(&refined, &set, p);
                hfit.rms_px = inlier_rms(&refined, &set, &guided.1);
            }
            PhotometricOutcome::Applied { aligned, points }
        }
        Ok(None) => PhotometricOutcome::Off,
        Err(reason) => PhotometricOutcome::Declined { reason },
    };
    let mut est = with_fundamental(c, hfit, p);
    if !guided.0.is_empty() {
        est.support_points = distinct_points(&correspondences(a, b, &guided.0).0, &guided.1);
    }
    (est.guided, est.guided_inliers) = guided;
    let points = est.support_points;
    if points < p.min_support {
        return Err(VisionError::TooFewSupportPoints {
            points,
            inliers: est.n_homography_inliers(),
            needed: p.min_support,
        });
    }
    est.photometric = photometric;
    Ok(est)
}

/// [`inlier_flags`] of `c` under `h`, false where `on_plane` is (a point left out of H).
fn plane_inliers(
    h: &Matrix3<f64>,
    c: &[Correspondence],
    p: &FrontEndParams,
    on_plane: &dyn Fn(usize) -> bool,
) -> Vec<bool> {
    let mut flags = inlier_flags(h, c, p);
    for (i, f) in flags.iter_mut().enumerate() {
        *f &= on_plane(i);
    }
    flags
}

/// Inlier flags of `c` under `h`: transfer error within the homography's threshold.
fn inlier_flags(h: &Matrix3<f64>, c: &[Correspondence], p: &FrontEndParams) -> Vec<bool> {
    let t2 = p.homography.threshold_px.powi(2);
    c.iter().map(|m| transfer_error(h, m) < t2).collect()
}

/// RMS transfer error under `h` of the correspondences of `c` flagged in `inliers`, px.
fn inlier_rms(h: &Matrix3<f64>, c: &[Correspondence], inliers: &[bool]) -> f64 {
    let errors: Vec<f64> = c
        .iter()
        .zip(inliers)
        .filter(|(_, &i)| i)
        .map(|(m, _)| transfer_error(h, m))
        .collect();
    (errors.iter().sum::<f64>() / errors.len().max(1) as f64).sqrt()
}

/// The homography `h` refined photometrically ([`refine_homography_photometric`]) from the
/// inliers of the set it was estimated from (the guided matches when there are, else the
/// ratio-test `matches`), with the patches aligned and tried, when `p` asks for it. The refined
/// model is taken only if it keeps at least nine tenths of those inliers within the threshold
/// (a refinement gone astray is dropped). `Ok(None)`: not asked for; `Err`: asked for and
/// declined, with why (keep `h`).
fn photometric(
    a: &Features,
    b: &Features,
    h: &Matrix3<f64>,
    matches: &[Match],
    inliers: &[bool],
    guided: &(Vec<Match>, Vec<bool>),
    p: &FrontEndParams,
) -> Result<Option<(Matrix3<f64>, usize, usize)>, String> {
    let Some(params) = p.photometric.as_ref() else {
        return Ok(None);
    };
    let (Some(ia), Some(ib)) = (a.base.as_ref(), b.base.as_ref()) else {
        return Err("the features carry no base image (undistorted keypoints)".into());
    };
    let (set, flags) = if guided.0.is_empty() {
        (matches, inliers)
    } else {
        (&guided.0[..], &guided.1[..])
    };
    let chosen: Vec<&Match> = set
        .iter()
        .zip(flags)
        .filter(|(_, &f)| f)
        .map(|(m, _)| m)
        .collect();
    let points: Vec<(Vector2<f64>, f64)> = chosen
        .iter()
        .map(|m| {
            let k = &a.keypoints[m.a];
            (
                Vector2::new(f64::from(k.x), f64::from(k.y)),
                f64::from(k.sigma),
            )
        })
        .collect();
    let (refined, aligned) = refine_homography_photometric(ia, ib, h, &points, params)?;
    if !refined.iter().all(|v| v.is_finite()) || refined[(2, 2)].abs() <= 1e-12 {
        return Err("the refitted homography is degenerate".into());
    }
    let refined = refined / refined[(2, 2)];
    let c = correspondences(a, b, &chosen.into_iter().copied().collect::<Vec<_>>()).0;
    let kept = inlier_flags(&refined, &c, p).iter().filter(|&&i| i).count();
    if 10 * kept < 9 * c.len() {
        return Err(format!(
            "the refitted homography keeps only {kept} of {} inliers within the threshold (nine tenths needed)",
            c.len()
        ));
    }
    Ok(Some((refined, aligned, points.len())))
}

/// Of the correspondences flagged in `inliers`, the distinct positions in the first image or in
/// the second, whichever are fewer ([`PairEstimate::support_points`]).
fn distinct_points(c: &[Correspondence], inliers: &[bool]) -> usize {
    let distinct = |side: fn(&Correspondence) -> &Vector2<f64>| {
        let mut seen: Vec<(u64, u64)> = c
            .iter()
            .zip(inliers)
            .filter(|(_, &inlier)| inlier)
            .map(|(m, _)| (side(m).x.to_bits(), side(m).y.to_bits()))
            .collect();
        seen.sort_unstable();
        seen.dedup();
        seen.len()
    };
    distinct(|m| &m.0).min(distinct(|m| &m.1))
}

/// The pixel correspondences of `matches` and their weights 2/(σ_A² + σ_B²): a keypoint's
/// position is known to a fraction of its scale σ, so the inverse of the two keypoints'
/// variances added.
pub(crate) fn correspondences(
    a: &Features,
    b: &Features,
    matches: &[Match],
) -> (Vec<Correspondence>, Vec<f64>) {
    matches
        .iter()
        .map(|m| {
            let (ka, kb) = (&a.keypoints[m.a], &b.keypoints[m.b]);
            let (sa, sb) = (ka.sigma as f64, kb.sigma as f64);
            (
                (
                    Vector2::new(ka.x as f64, ka.y as f64),
                    Vector2::new(kb.x as f64, kb.y as f64),
                ),
                2.0 / (sa * sa + sb * sb),
            )
        })
        .unzip()
}

/// Rounds of guided matching and re-estimation (Hartley and Zisserman 2004, algorithm 4.6
/// (v)–(vi), "iterated until the number of correspondences is stable"): match within the
/// homography's inlier threshold of the transfer by the current H, estimate H robustly from those
/// matches, and go on while the matches change and the inliers grow (a round that keeps their
/// number is taken and ends the rounds; one that loses inliers is dropped). From a homography
/// fitted to a few, clustered inliers (a strong viewpoint change) the rounds spread the support
/// over the image, which makes the result much less dependent on the sampler's seed
/// (BENCHMARKS.md). Only the guided matches that `keep` accepts take part (the others are of
/// keypoints left out of H). `first` is the inlier count of `h` on the ratio-test matches; `None` when no
/// round reached it.
fn guided_rounds(
    a: &Features,
    b: &Features,
    h: &Matrix3<f64>,
    first: usize,
    p: &FrontEndParams,
    g: &GuidedParams,
    keep: &dyn Fn(&Match) -> bool,
) -> Option<(Vec<Match>, RobustFit)> {
    let mut h = *h;
    let mut best: Option<(Vec<Match>, RobustFit)> = None;
    let mut n_best = first;
    for _ in 0..g.max_rounds {
        let mut set = guided_matches(a, b, &h, p.homography.threshold_px, g);
        set.retain(keep);
        if best.as_ref().is_some_and(|(prev, _)| *prev == set) {
            break;
        }
        let (c, w) = correspondences(a, b, &set);
        let Some(fit) = estimate_homography_weighted(&c, Some(&w), &p.homography) else {
            break;
        };
        if fit.n_inliers < n_best || fit.model[(2, 2)].abs() <= 1e-12 {
            break;
        }
        let grew = fit.n_inliers > n_best;
        n_best = fit.n_inliers;
        h = fit.model / fit.model[(2, 2)];
        best = Some((set, fit));
        if !grew {
            break;
        }
    }
    best
}

/// The robust homography and fundamental matrix of pixel correspondences x_A ↔ x_B, with the
/// plane test of F (method §5–§6); `matches` of the result is left empty.
pub fn estimate_from_correspondences(
    c: &[Correspondence],
    p: &FrontEndParams,
) -> Result<PairEstimate, VisionError> {
    estimate_from_weighted(c, None, p)
}

/// [`estimate_from_correspondences`] with a weight per correspondence for the homography's
/// final refinement.
pub fn estimate_from_weighted(
    c: &[Correspondence],
    weights: Option<&[f64]>,
    p: &FrontEndParams,
) -> Result<PairEstimate, VisionError> {
    let t = Instant::now();
    let hfit = robust_homography(c, weights, p)?;
    let t_h = ms(t);
    let mut est = with_fundamental(c, hfit, p);
    est.timing.homography = t_h;
    est.timing.total += t_h;
    Ok(est)
}

/// The robust homography of `c` (method §5), scaled so that h33 = 1, or why there is none.
fn robust_homography(
    c: &[Correspondence],
    weights: Option<&[f64]>,
    p: &FrontEndParams,
) -> Result<RobustFit, VisionError> {
    if c.len() < p.min_matches {
        return Err(VisionError::TooFewMatches {
            found: c.len(),
            needed: p.min_matches,
        });
    }
    match estimate_homography_weighted(c, weights, &p.homography) {
        Some(mut f) if f.n_inliers >= p.min_inliers && f.model[(2, 2)].abs() > 1e-12 => {
            f.model /= f.model[(2, 2)];
            Ok(f)
        }
        other => Err(VisionError::TooFewInliers {
            found: other.map_or(0, |f| f.n_inliers),
            needed: p.min_inliers,
        }),
    }
}

/// The median distance of the correspondences `c` from the homography `h`, px (None for none).
fn median_parallax(h: &Matrix3<f64>, c: &[Correspondence]) -> Option<f64> {
    let mut d: Vec<f64> = c.iter().map(|m| transfer_error(h, m).sqrt()).collect();
    d.sort_by(f64::total_cmp);
    d.get(d.len() / 2).copied()
}

/// Whether the correspondence `c` lies off the plane of the homography `h`: transfer error above
/// `p.off_plane_px` (F's determination and the plane's memory both ask this).
pub(crate) fn lies_off_plane(h: &Matrix3<f64>, c: &Correspondence, p: &FrontEndParams) -> bool {
    transfer_error(h, c) > p.off_plane_px.powi(2)
}

/// The estimate with the homography `hfit` (h33 = 1) and the robust fundamental matrix of `c`
/// (method §6), which counts as determined only when enough of its inliers lie off the plane of
/// that homography (transfer error above `off_plane_px`); with
/// [`FrontEndParams::plane_parallax_px`] its epipoles and F are then those of H and the
/// parallax of those inliers where it is long ([`plane_parallax_epipoles`]). Times: the
/// fundamental matrix.
fn with_fundamental(c: &[Correspondence], hfit: RobustFit, p: &FrontEndParams) -> PairEstimate {
    let h = hfit.model;
    let t = Instant::now();
    let ffit = estimate_fundamental(c, &p.fundamental);
    let (fundamental, fundamental_inliers, state, epipoles) = match ffit {
        None => (
            None,
            Vec::new(),
            FundamentalState::Failed {
                reason: "no consensus for the 8-point algorithm".into(),
            },
            None,
        ),
        Some(f) => {
            let off: Vec<Correspondence> = c
                .iter()
                .zip(&f.inliers)
                .filter(|(m, &inl)| inl && lies_off_plane(&h, m, p))
                .map(|(m, _)| *m)
                .collect();
            let off_plane = off.len();
            let enough = off_plane >= p.min_off_plane && off_plane * 20 >= f.n_inliers;
            if enough {
                // The epipoles from H and the parallax of F's inliers off its plane where asked
                // and it is long (method §6); the 8-point F's null vectors otherwise, or where
                // the parallax lines do not fix a point.
                let long = p
                    .plane_parallax_px
                    .is_some_and(|min| median_parallax(&h, &off).is_some_and(|m| m >= min));
                let (fm, e) = match long.then(|| plane_parallax_epipoles(&h, &off)).flatten() {
                    Some((ea, eb, fm)) => (fm, Some((ea, eb))),
                    None => (f.model, crate::estimate::epipoles(&f.model)),
                };
                (
                    Some(fm),
                    f.inliers,
                    FundamentalState::Determined {
                        inliers: f.n_inliers,
                        off_plane,
                    },
                    e,
                )
            } else {
                (
                    None,
                    f.inliers,
                    FundamentalState::Planar {
                        inliers: f.n_inliers,
                        off_plane,
                    },
                    None,
                )
            }
        }
    };
    let t_f = ms(t);
    let fundamental_points = if fundamental.is_some() {
        c.iter()
            .zip(&fundamental_inliers)
            .filter(|(_, &inl)| inl)
            .map(|(m, _)| *m)
            .collect()
    } else {
        Vec::new()
    };
    let support_points = distinct_points(c, &hfit.inliers);
    PairEstimate {
        matches: Vec::new(),
        homography: h,
        fundamental_points,
        support_points,
        homography_inliers: hfit.inliers,
        guided: Vec::new(),
        guided_inliers: Vec::new(),
        homography_rms_px: hfit.rms_px,
        fundamental,
        fundamental_inliers,
        fundamental_state: state,
        epipole_a: epipoles.map(|e| e.0),
        epipole_b: epipoles.map(|e| e.1),
        photometric: PhotometricOutcome::Off,
        timing: Timing {
            fundamental: t_f,
            total: t_f,
            ..Timing::default()
        },
    }
}

impl PairEstimate {
    /// The matches H was estimated from and their inlier flags: the guided matches when there
    /// are any, else the ratio-test matches.
    pub fn homography_support(&self) -> (&[Match], &[bool]) {
        if self.guided.is_empty() {
            (&self.matches, &self.homography_inliers)
        } else {
            (&self.guided, &self.guided_inliers)
        }
    }

    /// Number of homography inliers among the matches it was estimated from.
    pub fn n_homography_inliers(&self) -> usize {
        self.homography_support().1.iter().filter(|&&b| b).count()
    }
}

/// Features of an image, timed (ms).
pub fn timed_features(img: &super::GrayImage, p: &SiftParams) -> (Features, f64) {
    let t = Instant::now();
    let f = super::sift::detect_and_describe(img, p);
    (f, ms(t))
}
