//! MSAC with local optimisation (LO-RANSAC, Chum et al. 2003) and an adaptive iteration count,
//! shared by the homography and the fundamental matrix. Minimal and least-squares fits are made
//! in Hartley-normalised coordinates; models are scored in pixels with a truncated quadratic
//! (MSAC). Seeded, so results are repeatable.

use nalgebra::Matrix3;

use super::fundamental::{self, sampson_error};
use super::homography::{self, refine_homography_weighted, transfer_error};
use super::{apply, normalising_transform, Correspondence};
use crate::rng::Rng;

/// Parameters of the robust estimators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    /// Inlier threshold in pixels (transfer error for H, Sampson distance for F).
    pub threshold_px: f64,
    /// Probability of drawing at least one all-inlier sample, for the adaptive count.
    pub confidence: f64,
    /// Upper bound on iterations.
    pub max_iterations: usize,
    /// Seed of the sampler.
    pub seed: u64,
}

impl RansacParams {
    /// Defaults for the homography: 3 px (as OpenCV's RANSAC), 0.999, 10 000 iterations.
    pub fn homography() -> Self {
        RansacParams {
            threshold_px: 3.0,
            confidence: 0.999,
            max_iterations: 10_000,
            seed: 1,
        }
    }

    /// Defaults for the fundamental matrix: 1 px Sampson distance, 0.999, 5 000 iterations.
    pub fn fundamental() -> Self {
        RansacParams {
            threshold_px: 1.0,
            confidence: 0.999,
            max_iterations: 5_000,
            seed: 1,
        }
    }
}

/// A robust estimate: the model (pixels), its inlier mask and figures.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFit {
    /// The model, unit Frobenius norm.
    pub model: Matrix3<f64>,
    /// Inlier flag per correspondence.
    pub inliers: Vec<bool>,
    /// Number of inliers.
    pub n_inliers: usize,
    /// Samples drawn.
    pub iterations: usize,
    /// RMS error of the inliers, pixels.
    pub rms_px: f64,
}

/// H or F from normalised data and the two normalising transforms.
type Denormalise = fn(&Matrix3<f64>, &Matrix3<f64>, &Matrix3<f64>) -> Option<Matrix3<f64>>;

struct Kind {
    sample: usize,
    minimal: fn(&[Correspondence]) -> Option<Matrix3<f64>>,
    lsq: fn(&[Correspondence]) -> Option<Matrix3<f64>>,
    denormalise: Denormalise,
    error: fn(&Matrix3<f64>, &Correspondence) -> f64,
}

const HOMOGRAPHY: Kind = Kind {
    sample: 4,
    minimal: homography::minimal_homography,
    lsq: homography::dlt_normalised,
    denormalise: homography::denormalise,
    error: transfer_error,
};

const FUNDAMENTAL: Kind = Kind {
    sample: 8,
    minimal: fundamental::minimal_fundamental,
    lsq: fundamental::eight_point_normalised,
    denormalise: fundamental::denormalise,
    error: sampson_error,
};

/// Robust homography x_b ≅ H x_a: MSAC + LO, then Levenberg–Marquardt on the inliers.
pub fn estimate_homography(c: &[Correspondence], p: &RansacParams) -> Option<RobustFit> {
    estimate_homography_weighted(c, None, p)
}

/// [`estimate_homography`] whose refinement on the re-selected matches weights each
/// correspondence by `weights[i]`, the inverse variance of its keypoints' positions up to a
/// common factor (SIFT keypoints are located to a fraction of their scale, so 1/σ²): the
/// maximum-likelihood fit when the noise is Gaussian with those variances.
///
/// Levenberg–Marquardt on the consensus set, then twice more, weighted, on the matches
/// re-selected at 1.5× the consensus set's RMS error (at least 0.5 px, at most the threshold),
/// which drops near-miss matches. The refined model is kept unless it has lost more than a tenth
/// of the consensus set at the threshold (a refinement gone astray): the truncated MSAC score
/// that chose the consensus set is not the accuracy criterion, and comparing by it kept the
/// unrefined model on pairs where the refinement is better (BENCHMARKS.md).
pub fn estimate_homography_weighted(
    c: &[Correspondence],
    weights: Option<&[f64]>,
    p: &RansacParams,
) -> Option<RobustFit> {
    let fit = robust(&HOMOGRAPHY, c, p)?;
    Some(polish_homography(&fit.model, c, weights, p, fit.iterations))
}

/// The refinement of [`estimate_homography_weighted`] from a given model `h`: its consensus set
/// at `p.threshold_px`, Levenberg–Marquardt on it, twice more weighted on the re-selected
/// matches; `h` is kept if the refinement lost more than a tenth of the consensus set.
/// `iterations` is reported as the samples drawn.
pub fn polish_homography(
    h: &Matrix3<f64>,
    c: &[Correspondence],
    weights: Option<&[f64]>,
    p: &RansacParams,
    iterations: usize,
) -> RobustFit {
    let t2 = p.threshold_px * p.threshold_px;
    let set: Vec<Correspondence> = c
        .iter()
        .filter(|m| transfer_error(h, m) < t2)
        .copied()
        .collect();
    let mut refined = refine_homography_weighted(h, &set, None, 30);
    for _ in 0..2 {
        let rms = (set.iter().map(|m| transfer_error(&refined, m)).sum::<f64>()
            / set.len().max(1) as f64)
            .sqrt();
        // At least 0.5 px, at most the threshold (which may itself be below 0.5 px).
        let tf = (1.5 * rms).max(0.5).min(p.threshold_px);
        let fine: Vec<usize> = (0..c.len())
            .filter(|&i| transfer_error(&refined, &c[i]) < tf * tf)
            .collect();
        if fine.len() < 8 {
            break;
        }
        let fine_set: Vec<Correspondence> = fine.iter().map(|&i| c[i]).collect();
        let w: Option<Vec<f64>> = weights.map(|w| fine.iter().map(|&i| w[i]).collect());
        refined = refine_homography_weighted(&refined, &fine_set, w.as_deref(), 30);
    }
    let (_, n_old) = score(&HOMOGRAPHY, h, c, t2);
    let (_, n_new) = score(&HOMOGRAPHY, &refined, c, t2);
    let sane = refined.iter().all(|v| v.is_finite()) && 10 * n_new >= 9 * n_old;
    let model = if sane { refined } else { *h };
    finish(&HOMOGRAPHY, model, c, t2, iterations)
}

/// Robust fundamental matrix x_bᵀ F x_a = 0: MSAC + LO with the 8-point algorithm.
pub fn estimate_fundamental(c: &[Correspondence], p: &RansacParams) -> Option<RobustFit> {
    robust(&FUNDAMENTAL, c, p)
}

/// MSAC score Σ min(e², t²) and inlier count.
fn score(k: &Kind, m: &Matrix3<f64>, c: &[Correspondence], t2: f64) -> (f64, usize) {
    let mut s = 0.0;
    let mut n = 0;
    for x in c {
        let e = (k.error)(m, x);
        if e < t2 {
            s += e;
            n += 1;
        } else {
            s += t2;
        }
    }
    (s, n)
}

fn finish(
    k: &Kind,
    model: Matrix3<f64>,
    c: &[Correspondence],
    t2: f64,
    iterations: usize,
) -> RobustFit {
    let errs: Vec<f64> = c.iter().map(|x| (k.error)(&model, x)).collect();
    let inliers: Vec<bool> = errs.iter().map(|&e| e < t2).collect();
    let n = inliers.iter().filter(|&&b| b).count();
    let rms = if n > 0 {
        (errs.iter().filter(|&&e| e < t2).sum::<f64>() / n as f64).sqrt()
    } else {
        f64::INFINITY
    };
    RobustFit {
        model,
        inliers,
        n_inliers: n,
        iterations,
        rms_px: rms,
    }
}

fn sample_indices(rng: &mut Rng, n: usize, k: usize, out: &mut Vec<usize>) {
    out.clear();
    while out.len() < k {
        let i = rng.below(n);
        if !out.contains(&i) {
            out.push(i);
        }
    }
}

fn robust(k: &Kind, c: &[Correspondence], p: &RansacParams) -> Option<RobustFit> {
    let n = c.len();
    if n < k.sample {
        return None;
    }
    let t2 = p.threshold_px * p.threshold_px;
    let ta = normalising_transform(c.iter().map(|m| m.0));
    let tb = normalising_transform(c.iter().map(|m| m.1));
    let norm: Vec<Correspondence> = c
        .iter()
        .map(|(a, b)| (apply(&ta, a), apply(&tb, b)))
        .collect();
    let mut rng = Rng::new(p.seed);
    let mut best: Option<(f64, Matrix3<f64>)> = None;
    let mut best_inliers = 0usize;
    let mut needed = p.max_iterations;
    let mut idx = Vec::with_capacity(k.sample);
    let mut sample = Vec::with_capacity(k.sample);
    let mut it = 0;
    while it < needed.min(p.max_iterations) {
        it += 1;
        sample_indices(&mut rng, n, k.sample, &mut idx);
        sample.clear();
        sample.extend(idx.iter().map(|&i| norm[i]));
        let Some(mn) = (k.minimal)(&sample) else {
            continue;
        };
        let Some(m) = (k.denormalise)(&mn, &ta, &tb) else {
            continue;
        };
        let (s, ni) = score(k, &m, c, t2);
        if best.as_ref().is_none_or(|(bs, _)| s < *bs) {
            // Local optimisation: least squares on the inliers, repeated while it improves.
            let (mut s_best, mut m_best, mut n_best) = (s, m, ni);
            for _ in 0..4 {
                let inl: Vec<Correspondence> = c
                    .iter()
                    .zip(&norm)
                    .filter(|(x, _)| (k.error)(&m_best, x) < t2)
                    .map(|(_, y)| *y)
                    .collect();
                if inl.len() <= k.sample {
                    break;
                }
                let Some(lm) = (k.lsq)(&inl).and_then(|h| (k.denormalise)(&h, &ta, &tb)) else {
                    break;
                };
                let (ls, ln) = score(k, &lm, c, t2);
                if ls < s_best {
                    s_best = ls;
                    m_best = lm;
                    n_best = ln;
                } else {
                    break;
                }
            }
            best = Some((s_best, m_best));
            best_inliers = n_best;
            let w = best_inliers as f64 / n as f64;
            let denom = (1.0 - w.powi(k.sample as i32)).ln();
            needed = if w >= 1.0 {
                it
            } else if denom < 0.0 {
                ((1.0 - p.confidence).ln() / denom).ceil().max(1.0) as usize
            } else {
                p.max_iterations
            };
        }
    }
    let (_, model) = best?;
    if best_inliers < k.sample {
        return None;
    }
    Some(finish(k, model, c, t2, it))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector2, Vector3};

    fn lcg(state: &mut u64) -> f64 {
        *state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*state >> 11) as f64 / (1u64 << 53) as f64
    }

    #[test]
    fn homography_exact_with_half_outliers() {
        let h = Matrix3::new(0.9, 0.1, 25.0, -0.05, 1.05, -10.0, 1e-4, 2e-4, 1.0);
        let mut s = 5u64;
        let mut c = Vec::new();
        for i in 0..200 {
            let a = Vector2::new(lcg(&mut s) * 640.0, lcg(&mut s) * 480.0);
            let b = if i % 2 == 0 {
                apply(&h, &a)
            } else {
                Vector2::new(lcg(&mut s) * 640.0, lcg(&mut s) * 480.0)
            };
            c.push((a, b));
        }
        let fit = estimate_homography(&c, &RansacParams::homography()).unwrap();
        let m = fit.model / fit.model[(2, 2)];
        assert!((m - h).norm() < 1e-8, "{m}");
        for (i, &inl) in fit.inliers.iter().enumerate() {
            if i % 2 == 0 {
                assert!(inl);
            }
        }
        assert!(fit.n_inliers >= 100 && fit.n_inliers < 110);
        // Repeatable from its seed.
        assert_eq!(
            estimate_homography(&c, &RansacParams::homography()).unwrap(),
            fit
        );
    }

    #[test]
    fn fundamental_exact_with_half_outliers() {
        let k = Matrix3::new(700.0, 0.0, 320.0, 0.0, 700.0, 240.0, 0.0, 0.0, 1.0);
        let r = nalgebra::Rotation3::from_euler_angles(0.0, 0.2, 0.0).into_inner();
        let t = Vector3::new(0.8, 0.0, -0.3);
        let mut s = 9u64;
        let mut c = Vec::new();
        for i in 0..300 {
            let p = Vector3::new(
                lcg(&mut s) * 6.0 - 3.0,
                lcg(&mut s) * 3.0 - 1.5,
                4.0 + lcg(&mut s) * 8.0,
            );
            let pa = k * p;
            let pb = k * (r * p + t);
            let a = Vector2::new(pa.x / pa.z, pa.y / pa.z);
            let b = if i % 2 == 0 {
                Vector2::new(pb.x / pb.z, pb.y / pb.z)
            } else {
                Vector2::new(lcg(&mut s) * 640.0, lcg(&mut s) * 480.0)
            };
            c.push((a, b));
        }
        let fit = estimate_fundamental(&c, &RansacParams::fundamental()).unwrap();
        // The true F up to scale.
        let tx = Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0);
        let f_true = k.try_inverse().unwrap().transpose() * tx * r * k.try_inverse().unwrap();
        let f_true = f_true / f_true.norm();
        let f = fit.model;
        let d = (f - f_true).norm().min((f + f_true).norm());
        assert!(d < 1e-6, "{d}");
        for (i, &inl) in fit.inliers.iter().enumerate() {
            if i % 2 == 0 {
                assert!(inl);
            }
        }
    }
}
