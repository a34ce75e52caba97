//! Photometric refinement of the homography (method §5, item 5). A keypoint is located to a fraction
//! of its scale, and under sensor noise or compression to less; the image patch around it holds
//! far more evidence of where it went. For each inlier, A's patch around the keypoint, mapped by
//! the homography, is aligned with B by Gauss–Newton on a shift and an affine change of
//! brightness (gain and offset). A's point then has a B position measured from the whole
//! patch, and the homography is fitted again to those positions with Huber weights.
//!
//! Both images are taken at the first octave's base blur (σ0 in input pixels,
//! [`Features::base`](super::Features::base)). Where H enlarges (or shrinks) by a factor s, the
//! image that is the sharper in the other's pixels is blurred to the same scale first, so
//! that the two patches compare like with like. The scale is rounded to a sixteenth of an
//! octave, and the image keeps its last blurred copies ([`BaseImage`]): a cached target is
//! blurred once for each step its scale passes through, not once a frame.

use std::sync::Arc;

use nalgebra::{Matrix2, Matrix3, Matrix4, Vector2, Vector4};
use rayon::prelude::*;

use super::alignment::{residual_sums, AlignmentPatch};
use super::image::GrayImage;
use super::scale_space::BaseImage;
use super::simd::LANES;
use crate::estimate::homography::refine_homography_weighted;
use crate::estimate::{apply, transfer_error, Correspondence};

/// Parameters of the photometric refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhotometricParams {
    /// A patch's radius per unit of its keypoint's scale σ, in A's pixels.
    pub radius_per_sigma: f64,
    /// Smallest patch radius, px.
    pub min_radius: i32,
    /// Largest patch radius, px.
    pub max_radius: i32,
    /// Largest patch radius sampled at every pixel; a larger patch is sampled every second
    /// pixel (every third past twice this radius, …), over the same extent and window. The
    /// default, 5, costs 55–65 % of sampling every patch densely (`max_radius`), with the
    /// same accuracy and arrivals within noise (BENCHMARKS.md). Below 1 it is taken as 1.
    pub dense_radius: i32,
    /// Largest shift from H's prediction that an alignment may find, px (beyond it the point
    /// is dropped).
    pub max_shift_px: f64,
    /// Gauss–Newton iterations at most per point.
    pub iterations: usize,
    /// Fewest aligned points with which the homography is fitted again (else it is kept).
    pub min_points: usize,
    /// Huber's constant in units of the residuals' robust scale.
    pub huber: f64,
}

impl Default for PhotometricParams {
    fn default() -> Self {
        PhotometricParams {
            radius_per_sigma: 2.0,
            min_radius: 4,
            max_radius: 12,
            dense_radius: 5,
            max_shift_px: 3.0,
            iterations: 10,
            min_points: 20,
            huber: 1.5,
        }
    }
}

/// Blur σ (in input pixels) of the images the refinement reads: the first octave's base.
pub(crate) const BASE_SIGMA: f64 = 1.6;

/// A step of the shift below which the alignment has settled, px.
const SETTLED_PX: f64 = 1e-2;

/// Scale change from which the sharper image is blurred to match (2^¼: a quarter octave).
const BLUR_FROM: f64 = 1.189_207_115;

/// Largest scale change between the images (either way) at which the patches are compared:
/// beyond it the blur that matches them would cost more than the cycle, and a homography that
/// scales this much is no estimate to refine.
const MAX_SCALE: f64 = 4.0;

/// The local Jacobian of x ↦ H x (inhomogeneous) at `x`.
fn jacobian(h: &Matrix3<f64>, x: &Vector2<f64>) -> Matrix2<f64> {
    let w = h[(2, 0)] * x.x + h[(2, 1)] * x.y + h[(2, 2)];
    let p = apply(h, x);
    Matrix2::new(
        (h[(0, 0)] - p.x * h[(2, 0)]) / w,
        (h[(0, 1)] - p.x * h[(2, 1)]) / w,
        (h[(1, 0)] - p.y * h[(2, 0)]) / w,
        (h[(1, 1)] - p.y * h[(2, 1)]) / w,
    )
}

/// A's patch mapped into B, sample by sample in lanes of [`LANES`] (the last lane group padded
/// with samples of zero weight): where H maps each sample in B, relative to `origin`, A's value,
/// its gradient carried into B's pixels and its window weight; with the box in B (absolute)
/// that holds the mapped samples.
struct Patch {
    x: Vec<f32>,
    y: Vec<f32>,
    value: Vec<f32>,
    gx: Vec<f32>,
    gy: Vec<f32>,
    weight: Vec<f32>,
    /// The pixel of B that `x` and `y` are measured from: far enough above and left of the
    /// box that every position read, shifted by up to the largest shift, is at least 1.
    origin: (usize, usize),
    /// The smallest and largest mapped coordinates.
    low: Vector2<f64>,
    high: Vector2<f64>,
}

impl Patch {
    /// The samples as the alignment's inner loop reads them, in an image of `width`.
    fn lanes(&self, width: usize) -> AlignmentPatch<'_> {
        AlignmentPatch {
            x: &self.x,
            y: &self.y,
            value: &self.value,
            gx: &self.gx,
            gy: &self.gy,
            weight: &self.weight,
            base: self.origin.1 * width + self.origin.0,
        }
    }
}

/// Where a patch samples A's pixels: every `step`-th pixel (on both axes) within `radius` of
/// the pixel nearest its point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PatchGrid {
    /// Half the patch's side, px.
    pub radius: i32,
    /// Pixels between samples.
    pub step: i32,
}

impl PatchGrid {
    /// The grid of a patch of `radius` under `p`: dense up to `p.dense_radius`, then every
    /// second pixel (and so on), so that a side holds about `2 · p.dense_radius + 1` samples at
    /// most.
    pub fn new(radius: i32, p: &PhotometricParams) -> Self {
        let dense = p.dense_radius.max(1);
        PatchGrid {
            radius,
            step: ((radius + dense - 1) / dense).max(1),
        }
    }
}

/// Whether `p` lies inside `img` with the pixels to spare that a cubic sample reads
/// ([`residual_sums`]): one before it and two after, on both axes.
fn inside(img: &GrayImage, p: &Vector2<f64>) -> bool {
    // In floats, so that an image narrower than 3 pixels holds no point instead of wrapping.
    p.x >= 1.0 && p.y >= 1.0 && p.x <= img.width as f64 - 3.0 && p.y <= img.height as f64 - 3.0
}

/// A's patch on `grid` around the pixel nearest `xa`, mapped into B by `h`
/// (`to_b`: the transpose of the inverse of H's local Jacobian, which carries A's gradient into
/// B's pixels), with the Gaussian window centred on `xa`; `None` when it leaves A, or when H's
/// denominator changes sign over it or maps it to infinity.
fn patch(
    a: &GrayImage,
    h: &Matrix3<f64>,
    to_b: &Matrix2<f64>,
    xa: &Vector2<f64>,
    grid: PatchGrid,
    max_shift: f64,
) -> Option<Patch> {
    // The samples on a side: k each way of the centre, `step` apart, reaching r ≤ the radius.
    let step = i64::from(grid.step.max(1));
    let k = i64::from(grid.radius) / step;
    let r = k * step;
    let (cx, cy) = (xa.x.round() as i64, xa.y.round() as i64);
    let (w, ht) = (a.width as i64, a.height as i64);
    if cx - r < 1 || cy - r < 1 || cx + r > w - 2 || cy + r > ht - 2 {
        return None;
    }
    // The window is separable: exp(−d²/s) = exp(−dx²/s) · exp(−dy²/s).
    let spread = 2.0 * (f64::from(grid.radius) / 2.0).powi(2);
    let window = |c: i64, x: f64| -> Vec<f64> {
        (c - r..=c + r)
            .step_by(step as usize)
            .map(|i| (-(i as f64 - x).powi(2) / spread).exp())
            .collect()
    };
    let (wx, wy) = (window(cx, xa.x), window(cy, xa.y));
    // Where H maps the patch's corners. With w (H's third row) of one sign over the patch, the
    // mapped patch is the convex quadrilateral of the mapped corners, so their box is the
    // samples' box.
    let (x0, y0, x1, y1) = (
        (cx - r) as f64,
        (cy - r) as f64,
        (cx + r) as f64,
        (cy + r) as f64,
    );
    let corners = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)];
    let depth = |(x, y): (f64, f64)| h[(2, 0)] * x + h[(2, 1)] * y + h[(2, 2)];
    if !corners.iter().all(|&c| depth(c) * depth(corners[0]) > 0.0) {
        return None;
    }
    let (low, high) = corners.iter().fold(
        (
            Vector2::repeat(f64::INFINITY),
            Vector2::repeat(f64::NEG_INFINITY),
        ),
        |(lo, hi), &(x, y)| {
            let q = apply(h, &Vector2::new(x, y));
            (lo.inf(&q), hi.sup(&q))
        },
    );
    let margin = max_shift.ceil() + 2.0;
    let (ox, oy) = (low.x - margin, low.y - margin);
    if !(ox.is_finite() && oy.is_finite() && high.x.is_finite() && high.y.is_finite()) {
        return None;
    }
    let origin = (ox.max(0.0) as usize, oy.max(0.0) as usize);
    let (ox, oy) = (origin.0 as f64, origin.1 as f64);
    let side = (2 * k + 1) as usize;
    let n = (side * side).div_ceil(LANES) * LANES;
    let lanes = || vec![0f32; n];
    let mut p = Patch {
        x: lanes(),
        y: lanes(),
        value: lanes(),
        gx: lanes(),
        gy: lanes(),
        weight: lanes(),
        origin,
        low,
        high,
    };
    // A's row y from one pixel left of the patch to one right of it.
    let row = |y: i64| &a.data[(y * w + cx - r - 1) as usize..][..2 * r as usize + 3];
    let to_b = [to_b[(0, 0)], to_b[(0, 1)], to_b[(1, 0)], to_b[(1, 1)]];
    for (j, (y, &wy)) in (cy - r..=cy + r)
        .step_by(step as usize)
        .zip(&wy)
        .enumerate()
    {
        let yf = y as f64;
        let source = RowSource {
            rows: [row(y - 1), row(y), row(y + 1)],
            wx: &wx,
            wy,
            stride: step as usize,
            // H's numerators and denominator at the row's first sample; a sample steps them
            // by `step` times H's first column.
            start: [0, 1, 2].map(|i| h[(i, 0)] * x0 + h[(i, 1)] * yf + h[(i, 2)]),
            step: [0, 1, 2].map(|i| step as f64 * h[(i, 0)]),
            origin: [ox, oy],
            to_b,
        };
        let at = j * side..(j + 1) * side;
        let mut samples = RowSamples {
            x: &mut p.x[at.clone()],
            y: &mut p.y[at.clone()],
            value: &mut p.value[at.clone()],
            gx: &mut p.gx[at.clone()],
            gy: &mut p.gy[at.clone()],
            weight: &mut p.weight[at],
        };
        fill_row(&source, &mut samples);
    }
    // The padding repeats the first sample's position with zero weight.
    for k in side * side..n {
        p.x[k] = p.x[0];
        p.y[k] = p.y[0];
    }
    Some(p)
}

/// What one row of a patch is made from: A's rows above, at and below it (from one pixel left
/// of the patch to one right of it), the window's weights along the row and its weight across,
/// the pixels between samples, H's numerators and denominator at the row's first sample and
/// their step per sample, the origin the positions are measured from, and the matrix that
/// carries A's gradient into B (row-major).
struct RowSource<'a> {
    rows: [&'a [f32]; 3],
    wx: &'a [f64],
    wy: f64,
    stride: usize,
    start: [f64; 3],
    step: [f64; 3],
    origin: [f64; 2],
    to_b: [f64; 4],
}

/// One row of a patch's samples, as [`Patch`] holds them.
struct RowSamples<'a> {
    x: &'a mut [f32],
    y: &'a mut [f32],
    value: &'a mut [f32],
    gx: &'a mut [f32],
    gy: &'a mut [f32],
    weight: &'a mut [f32],
}

/// The samples of one row: where H maps each, A's value and central-difference gradient
/// carried into B, and the window weight (f64 arithmetic, the same bits in either build).
#[inline(always)]
fn fill_row_impl(src: &RowSource<'_>, out: &mut RowSamples<'_>) {
    let (n, s) = (src.wx.len(), src.stride);
    let [up, mid, down] = src.rows.map(|r| &r[..(n - 1) * s + 3]);
    let (xs, ys, vs) = (&mut out.x[..n], &mut out.y[..n], &mut out.value[..n]);
    let (gxs, gys, ws) = (&mut out.gx[..n], &mut out.gy[..n], &mut out.weight[..n]);
    let ([u0, v0, d0], [du, dv, dd]) = (src.start, src.step);
    let ([ox, oy], [t00, t01, t10, t11]) = (src.origin, src.to_b);
    for i in 0..n {
        let t = i as f64;
        let d = d0 + t * dd;
        xs[i] = ((u0 + t * du) / d - ox) as f32;
        ys[i] = ((v0 + t * dv) / d - oy) as f32;
        let m = s * i;
        let (gx, gy) = (
            0.5 * f64::from(mid[m + 2] - mid[m]),
            0.5 * f64::from(down[m + 1] - up[m + 1]),
        );
        vs[i] = mid[m + 1];
        gxs[i] = (t00 * gx + t01 * gy) as f32;
        gys[i] = (t10 * gx + t11 * gy) as f32;
        ws[i] = (src.wy * src.wx[i]) as f32;
    }
}

crate::vision::simd::multiversion!(
    /// [`fill_row_impl`], with AVX2 when the CPU has it.
    fn fill_row(src: &RowSource<'_>, out: &mut RowSamples<'_>) => fill_row_impl / fill_row_avx2
);

/// Σ w j jᵀ over the patch's samples, j = (g_x, g_y, −A, −1): the Gauss–Newton normal matrix
/// at gain 1, its ten distinct sums kept in registers.
fn normal_matrix(p: &Patch) -> Matrix4<f64> {
    let mut s = [0.0; 10];
    for (((&gx, &gy), &v), &w) in p.gx.iter().zip(&p.gy).zip(&p.value).zip(&p.weight) {
        let (gx, gy, v, w) = (f64::from(gx), f64::from(gy), f64::from(v), f64::from(w));
        let (wx, wy, wv) = (w * gx, w * gy, w * v);
        s[0] += wx * gx;
        s[1] += wx * gy;
        s[2] += wy * gy;
        s[3] += wx * v;
        s[4] += wy * v;
        s[5] += wv * v;
        s[6] += wx;
        s[7] += wy;
        s[8] += wv;
        s[9] += w;
    }
    Matrix4::new(
        s[0], s[1], -s[3], -s[6], //
        s[1], s[2], -s[4], -s[7], //
        -s[3], -s[4], s[5], s[8], //
        -s[6], -s[7], s[8], s[9],
    )
}

/// B's position of A's point `xa`: A's patch on `grid` (on A's pixel grid, around the pixel
/// nearest `xa`), mapped by `h`, aligned with B by Gauss–Newton on a shift δ (B's pixels)
/// and B ≈ gain · A + offset; `xa` then lies at H(xa) + δ. The Jacobian is A's gradient carried
/// into B by H's local Jacobian, so the normal matrix is summed once and only scaled by the
/// gain over the iterations. `None` when the patch leaves an image, the system is singular,
/// the iterations do not settle, the shift exceeds `max_shift`, or the gain is not positive.
pub fn align_point(
    a: &GrayImage,
    b: &GrayImage,
    h: &Matrix3<f64>,
    xa: &Vector2<f64>,
    grid: PatchGrid,
    max_shift: f64,
    iterations: usize,
) -> Option<Vector2<f64>> {
    let to_b = jacobian(h, xa).try_inverse()?.transpose();
    let patch = patch(a, h, &to_b, xa, grid, max_shift)?;
    // The normal matrix at gain 1: Σ w jjᵀ with j = (g_x, g_y, −A, −1); the shift's rows scale
    // with the gain.
    let normal = normal_matrix(&patch);
    let (mut shift, mut gain, mut offset) = (Vector2::zeros(), 1.0, 0.0);
    for _ in 0..iterations {
        // The mapped samples are inside B when their box is.
        if !inside(b, &(patch.low + shift)) || !inside(b, &(patch.high + shift)) {
            return None;
        }
        // Σ w r j, with r = B(q + δ) − gain · A − offset, B read by cubic convolution (Keys
        // 1981): unlike bilinear interpolation, whose smoothing varies with the sub-pixel phase
        // and pulls alignments towards whole pixels, it is exact on quadratics.
        let [sx, sy, sv, s1] = residual_sums(
            &b.data,
            b.width,
            &patch.lanes(b.width),
            [shift.x as f32, shift.y as f32],
            [gain as f32, offset as f32],
        );
        let jtr = Vector4::new(gain * sx, gain * sy, -sv, -s1);
        let mut jtj = normal;
        for i in 0..4 {
            for k in 0..4 {
                jtj[(i, k)] *= if i < 2 { gain } else { 1.0 } * if k < 2 { gain } else { 1.0 };
            }
        }
        let step = jtj.cholesky()?.solve(&jtr);
        shift -= Vector2::new(step[0], step[1]);
        gain -= step[2];
        offset -= step[3];
        let moved = shift.norm();
        if moved.is_nan() || moved > max_shift || gain.is_nan() || gain <= 0.0 {
            return None;
        }
        let moved = step[0].hypot(step[1]);
        if moved < SETTLED_PX {
            return Some(apply(h, xa) + shift);
        }
    }
    None
}

/// Steps per octave to which the scale of the blur that matches the images is rounded: the
/// blur's σ is then within 2.2 % of the exact one (half a step, 1/32 octave), and a target
/// whose features are cached is blurred once for each step its scale passes through
/// ([`BaseImage::blurred`]), not once a frame.
const BLUR_STEPS_PER_OCTAVE: f64 = 16.0;

/// `img` blurred from σ0 to about σ0 · `factor` (`factor` ≥ 1: the factor rounded to
/// [`BLUR_STEPS_PER_OCTAVE`]), or `None` when there is nothing to add.
fn blurred_to(img: &BaseImage, factor: f64) -> Option<Arc<GrayImage>> {
    (factor > BLUR_FROM).then(|| {
        let steps = (factor.log2() * BLUR_STEPS_PER_OCTAVE).round();
        let factor = (steps / BLUR_STEPS_PER_OCTAVE).exp2();
        img.blurred((BASE_SIGMA * (factor * factor - 1.0).sqrt()) as f32)
    })
}

/// What the photometric refinement did for one pair
/// ([`PairEstimate::photometric`](super::PairEstimate::photometric); `photometric` in
/// `homing match --json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "state", rename_all = "snake_case")]
pub enum PhotometricOutcome {
    /// Not asked for: H is the keypoints' estimate.
    Off,
    /// H was fitted again to the aligned points.
    Applied {
        /// Patches aligned, to which H was fitted.
        aligned: usize,
        /// Inliers whose patches were tried.
        points: usize,
    },
    /// Asked for, but H is the keypoints' estimate.
    Declined {
        /// Why.
        reason: String,
    },
}

/// The homography refined from `points` (A's keypoint positions and scales σ, inliers of `h`),
/// between the images `a` and `b` at the base blur: each point aligned ([`align_point`]), then
/// Levenberg–Marquardt from `h` on the aligned pairs, three times reweighted by Huber's rule
/// (scale: the median residual); with the number of points aligned. `Err` says why there is
/// no refinement: too few points, a scale change past 4×, or fewer than `p.min_points`
/// aligned.
pub fn refine_homography_photometric(
    a: &BaseImage,
    b: &BaseImage,
    h: &Matrix3<f64>,
    points: &[(Vector2<f64>, f64)],
    p: &PhotometricParams,
) -> Result<(Matrix3<f64>, usize), String> {
    if points.len() < p.min_points {
        return Err(format!(
            "only {} inliers to align (at least {} needed)",
            points.len(),
            p.min_points
        ));
    }
    // H's scale at the median point: the sharper image (in the other's pixels) is blurred to
    // match.
    let mut scales: Vec<f64> = points
        .iter()
        .map(|(x, _)| jacobian(h, x).determinant().abs().sqrt())
        .filter(|s| s.is_finite() && *s > 0.0)
        .collect();
    if scales.is_empty() {
        return Err("the homography is degenerate at its inliers".into());
    }
    scales.sort_by(f64::total_cmp);
    let scale = scales[scales.len() / 2];
    if !(1.0 / MAX_SCALE..=MAX_SCALE).contains(&scale) {
        return Err(format!(
            "the homography scales the image by {scale:.2} (patches are compared within {MAX_SCALE}× either way)"
        ));
    }
    let (a_blurred, b_blurred) = (blurred_to(a, 1.0 / scale), blurred_to(b, scale));
    let (a, b) = (
        a_blurred.as_deref().unwrap_or(a.image()),
        b_blurred.as_deref().unwrap_or(b.image()),
    );
    // Each point on its own (over the threads there are; the order, and so the fit, is the
    // same with any number).
    let aligned: Vec<Correspondence> = points
        .par_iter()
        .filter_map(|(xa, sigma)| {
            let radius = (p.radius_per_sigma * sigma)
                .round()
                .clamp(f64::from(p.min_radius), f64::from(p.max_radius))
                as i32;
            let grid = PatchGrid::new(radius, p);
            align_point(a, b, h, xa, grid, p.max_shift_px, p.iterations).map(|xb| (*xa, xb))
        })
        .collect();
    if aligned.len() < p.min_points {
        return Err(format!(
            "only {} of {} patches aligned (at least {} needed)",
            aligned.len(),
            points.len(),
            p.min_points
        ));
    }
    Ok((huber_fit(h, &aligned, p.huber), aligned.len()))
}

/// Levenberg–Marquardt from `h` on `c`, then three rounds reweighted by Huber's rule: weight 1
/// up to `k` robust scales of the transfer error, k s / e beyond. The robust scale is the
/// median error over 1.177 (a 2-D Gaussian error's median in units of its σ per axis).
fn huber_fit(h: &Matrix3<f64>, c: &[Correspondence], k: f64) -> Matrix3<f64> {
    let mut model = refine_homography_weighted(h, c, None, 30);
    for _ in 0..3 {
        let errors: Vec<f64> = c.iter().map(|m| transfer_error(&model, m).sqrt()).collect();
        let mut sorted = errors.clone();
        sorted.sort_by(f64::total_cmp);
        let cut = k * sorted[sorted.len() / 2] / 1.177;
        if cut.is_nan() || cut <= 0.0 {
            break;
        }
        let weights: Vec<f64> = errors
            .iter()
            .map(|&e| if e <= cut { 1.0 } else { cut / e })
            .collect();
        model = refine_homography_weighted(&model, c, Some(&weights), 30);
    }
    model
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// A smooth texture known everywhere: a sum of Gaussian blobs, so that a warped view of it
    /// can be made exactly, with no interpolation.
    struct Texture(Vec<(f64, f64, f64)>);

    impl Texture {
        fn new(seed: u64, w: f64, h: f64) -> Self {
            let mut rng = Rng::new(seed);
            Texture(
                (0..400)
                    .map(|_| {
                        (
                            rng.uniform_in(-10.0, w + 10.0),
                            rng.uniform_in(-10.0, h + 10.0),
                            rng.uniform_in(-0.3, 0.3),
                        )
                    })
                    .collect(),
            )
        }

        fn at(&self, p: &Vector2<f64>) -> f64 {
            0.5 + self
                .0
                .iter()
                .map(|(x, y, a)| a * (-((p.x - x).powi(2) + (p.y - y).powi(2)) / 18.0).exp())
                .sum::<f64>()
        }

        /// The image whose pixel x shows the texture at `warp⁻¹ x`, times `gain`, plus
        /// `offset` and Gaussian noise of `noise`.
        fn image(&self, warp: &Matrix3<f64>, gain: f64, offset: f64, noise: f64) -> GrayImage {
            let (w, h) = (160, 120);
            let inv = warp.try_inverse().unwrap();
            // The noise's own seed per view (a fixed pattern shared by both would pull the
            // alignment towards no motion).
            let mut rng = Rng::new(7 + (1e4 * (gain + offset)) as u64);
            let data = (0..w * h)
                .map(|i| {
                    let p = Vector2::new((i % w) as f64, (i / w) as f64);
                    (gain * self.at(&apply(&inv, &p)) + offset + noise * rng.gaussian()) as f32
                })
                .collect();
            GrayImage::new(w, h, data)
        }
    }

    fn corner_error(a: &Matrix3<f64>, b: &Matrix3<f64>) -> f64 {
        [(0.0, 0.0), (159.0, 0.0), (159.0, 119.0), (0.0, 119.0)]
            .iter()
            .map(|&(x, y)| {
                let p = Vector2::new(x, y);
                (apply(a, &p) - apply(b, &p)).norm()
            })
            .fold(0.0, f64::max)
    }

    #[test]
    fn a_patch_holds_where_h_maps_its_samples_within_its_box() {
        let tex = Texture::new(9, 160.0, 120.0);
        let a = tex.image(&Matrix3::identity(), 1.0, 0.0, 0.0);
        let pixel = |x: f64, y: f64| a.data[y as usize * a.width + x as usize];
        // Strongly projective: the mapped patch is far from a square.
        let h = Matrix3::new(0.9, 0.2, 15.0, -0.1, 1.1, 4.0, 2e-3, -1.5e-3, 1.0);
        let xa = Vector2::new(70.4, 55.7);
        let to_b = jacobian(&h, &xa).try_inverse().unwrap().transpose();
        // Dense, then every second pixel over ±8 of a radius of 9, then every third over ±9.
        for (step, side, reach) in [(1, 19usize, 9.0), (2, 9, 8.0), (3, 7, 9.0)] {
            let grid = PatchGrid { radius: 9, step };
            let p = patch(&a, &h, &to_b, &xa, grid, 3.0).unwrap();
            assert_eq!(p.x.len(), (side * side).div_ceil(LANES) * LANES);
            let (ox, oy) = (p.origin.0 as f64, p.origin.1 as f64);
            let mut worst: f64 = 0.0;
            for k in 0..side * side {
                let (i, j) = ((k % side) as f64, (k / side) as f64);
                let s = f64::from(step);
                let (x, y) = (xa.x.round() - reach + s * i, xa.y.round() - reach + s * j);
                let q = apply(&h, &Vector2::new(x, y));
                let at = Vector2::new(f64::from(p.x[k]) + ox, f64::from(p.y[k]) + oy);
                worst = worst.max((q - at).norm());
                assert!(
                    (p.low - q).max() <= 1e-9 && (q - p.high).max() <= 1e-9,
                    "{q} outside {} – {}",
                    p.low,
                    p.high
                );
                // Shifted by the largest shift, a position keeps a tap to its left.
                assert!(f64::from(p.x[k]) - 3.0 >= 1.0 && f64::from(p.y[k]) - 3.0 >= 1.0);
                // A's value and its central differences there, carried into B.
                assert_eq!(p.value[k], pixel(x, y));
                let g = Vector2::new(
                    0.5 * f64::from(pixel(x + 1.0, y) - pixel(x - 1.0, y)),
                    0.5 * f64::from(pixel(x, y + 1.0) - pixel(x, y - 1.0)),
                );
                let gb = to_b * g;
                assert!((f64::from(p.gx[k]) - gb.x).abs() < 1e-6);
                assert!((f64::from(p.gy[k]) - gb.y).abs() < 1e-6);
            }
            assert!(worst < 1e-4, "{worst} px");
            // The padding weighs nothing.
            assert!(p.weight[side * side..].iter().all(|&w| w == 0.0));
        }
        // A patch across H's horizon is no patch.
        let horizon = Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0 / 70.0, 0.0, 1.0);
        let grid = PatchGrid { radius: 9, step: 1 };
        assert!(patch(&a, &horizon, &Matrix2::identity(), &xa, grid, 3.0).is_none());
    }

    #[test]
    fn a_grid_is_dense_up_to_the_dense_radius_and_coarser_past_it() {
        let steps = |dense_radius| {
            let p = PhotometricParams {
                dense_radius,
                ..PhotometricParams::default()
            };
            (4..=12)
                .map(|r| PatchGrid::new(r, &p).step)
                .collect::<Vec<_>>()
        };
        assert_eq!(steps(12), vec![1; 9]);
        assert_eq!(steps(5), vec![1, 1, 2, 2, 2, 2, 2, 3, 3]);
        assert_eq!(steps(0), (4..=12).collect::<Vec<_>>());
    }

    #[test]
    fn a_shift_and_a_change_of_brightness_are_recovered() {
        let tex = Texture::new(3, 160.0, 120.0);
        let a = tex.image(&Matrix3::identity(), 1.0, 0.0, 0.0);
        let shift = Vector2::new(0.37, -0.21);
        let moved = Matrix3::new(1.0, 0.0, shift.x, 0.0, 1.0, shift.y, 0.0, 0.0, 1.0);
        let b = tex.image(&moved, 0.7, 0.1, 0.0);
        // Dense and every second pixel.
        for step in [1, 2] {
            let grid = PatchGrid { radius: 8, step };
            let mut worst: f64 = 0.0;
            for (x, y) in [(40.3, 50.8), (80.0, 60.0), (120.6, 70.2)] {
                let xa = Vector2::new(x, y);
                let xb = align_point(&a, &b, &Matrix3::identity(), &xa, grid, 3.0, 20).unwrap();
                worst = worst.max((xb - (xa + shift)).norm());
            }
            assert!(worst < 0.02, "step {step}: {worst}");
        }
        // A blank image gives no alignment (the system is singular), not a made-up point.
        let blank = GrayImage::filled(160, 120, 0.5);
        let xa = Vector2::new(80.0, 60.0);
        let grid = PatchGrid { radius: 8, step: 1 };
        assert!(align_point(&blank, &b, &Matrix3::identity(), &xa, grid, 3.0, 20).is_none());
    }

    #[test]
    fn a_perturbed_homography_is_brought_to_the_truth() {
        let tex = Texture::new(5, 160.0, 120.0);
        let truth = Matrix3::new(1.05, 0.03, 2.0, -0.02, 0.98, 1.5, 1e-4, -5e-5, 1.0);
        // Sensor noise of 0.3 % of the range in both views, B darker and offset.
        let a = tex.image(&Matrix3::identity(), 1.0, 0.0, 0.003);
        let b = tex.image(&truth, 0.8, 0.05, 0.003);
        let start = Matrix3::new(1.0, 0.0, 0.6, 0.0, 1.0, -0.4, 0.0, 0.0, 1.0) * truth;
        let points: Vec<(Vector2<f64>, f64)> = (0..8)
            .flat_map(|i| (0..6).map(move |j| (20.0 + 17.0 * i as f64, 15.0 + 17.0 * j as f64)))
            .map(|(x, y)| (Vector2::new(x + 0.3, y - 0.2), 2.5))
            .collect();
        let p = PhotometricParams::default();
        let (a, b) = (BaseImage::new(a), BaseImage::new(b));
        let (refined, aligned) =
            refine_homography_photometric(&a, &b, &start, &points, &p).unwrap();
        assert!(aligned > 40 && aligned <= points.len(), "{aligned}");
        let (before, after) = (
            corner_error(&start, &truth),
            corner_error(&(refined / refined[(2, 2)]), &truth),
        );
        assert!(after < 0.1 && after < before / 5.0, "{before} → {after}");
        // Too few points for a fit: no refinement.
        let few = refine_homography_photometric(&a, &b, &start, &points[..10], &p);
        assert_eq!(
            few,
            Err("only 10 inliers to align (at least 20 needed)".to_string())
        );
    }

    #[test]
    fn a_zoomed_view_is_refined_against_its_blurred_copy() {
        use crate::vision::scale_space::{blur, BufferPool};
        // Both views at the base blur in their own pixels, as the features give them; B shows
        // A enlarged 1.6 times, so B is the sharper and is blurred to A's scale first.
        let tex = Texture::new(11, 160.0, 120.0);
        let truth = Matrix3::new(1.6, 0.02, -40.0, -0.01, 1.6, -30.0, 0.0, 0.0, 1.0);
        let at_base = |img: GrayImage| {
            let data = blur(
                &img.data,
                img.width,
                img.height,
                BASE_SIGMA as f32,
                &BufferPool::default(),
            );
            BaseImage::new(GrayImage::new(img.width, img.height, data))
        };
        let a = at_base(tex.image(&Matrix3::identity(), 1.0, 0.0, 0.002));
        let b = at_base(tex.image(&truth, 0.9, 0.02, 0.002));
        let start = Matrix3::new(1.0, 0.0, 0.5, 0.0, 1.0, -0.3, 0.0, 0.0, 1.0) * truth;
        // Points whose patches stay inside B (A's central region, which B shows).
        let points: Vec<(Vector2<f64>, f64)> = (0..7)
            .flat_map(|i| (0..5).map(move |j| (38.0 + 14.0 * i as f64, 30.0 + 13.0 * j as f64)))
            .map(|(x, y)| (Vector2::new(x + 0.3, y - 0.2), 2.0))
            .collect();
        let p = PhotometricParams::default();
        let (refined, aligned) =
            refine_homography_photometric(&a, &b, &start, &points, &p).unwrap();
        assert!(aligned >= p.min_points, "{aligned}");
        // The error over A's central region (the corners of A leave B).
        let err = [(38.0, 30.0), (122.0, 30.0), (122.0, 82.0), (38.0, 82.0)]
            .iter()
            .map(|&(x, y)| {
                let q = Vector2::new(x, y);
                (apply(&(refined / refined[(2, 2)]), &q) - apply(&truth, &q)).norm()
            })
            .fold(0.0, f64::max);
        assert!(err < 0.1, "{err}");
        // A second refinement reads B's kept copy, with the same result.
        let again = refine_homography_photometric(&a, &b, &start, &points, &p).unwrap();
        assert_eq!(again, (refined, aligned));
    }
}
