//! SIFT keypoints and descriptors after Lowe (2004): DoG extrema over 26 neighbours, sub-pixel
//! and sub-scale quadratic refinement, low-contrast and edge rejection, 36-bin orientation
//! histograms with extra keypoints for peaks within 80 %, and 4×4×8 descriptors (normalised,
//! clipped at 0.2, renormalised). method §5.1. Constants follow Lowe and OpenCV's defaults.

use rayon::prelude::*;

use super::image::GrayImage;
use super::scale_space::{build, recycle, BaseImage, BufferPool, Octave, ScaleSpaceParams};
use super::simd;

/// Descriptor length, 4 × 4 × 8.
pub const DESCRIPTOR_LEN: usize = 128;
const BORDER: usize = 5;
const MAX_REFINE_STEPS: usize = 5;
const ORI_BINS: usize = 36;
const ORI_PEAK_RATIO: f32 = 0.8;
const ORI_SIGMA_FACTOR: f32 = 1.5;
const DESCR_WIDTH: usize = simd::DESCRIPTOR_CELLS;
const DESCR_SCALE_FACTOR: f32 = 3.0;
const DESCR_CLIP: f32 = 0.2;
/// How many rows ahead of its use a descriptor window's row is prefetched.
const PREFETCH_ROWS: i64 = 4;

/// Detector and descriptor parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SiftParams {
    /// Scale-space parameters (layers, σ0, input blur, doubling).
    pub scale_space: ScaleSpaceParams,
    /// Contrast threshold on |D(x̂)| for images in [0, 1], divided by the number of layers as
    /// OpenCV does (OpenCV 0.04 with a doubled first octave; here 0.017 at input resolution,
    /// a quarter of the cost of the doubled octave; on the Oxford pairs 0.016–0.018 meet the
    /// accuracy goal for every sampler seed tried and 0.02 misses one pair — BENCHMARKS.md).
    pub contrast_threshold: f32,
    /// Edge threshold r on the ratio of principal curvatures (Lowe: 10).
    pub edge_threshold: f32,
    /// Keep at most this many keypoints, the strongest by |D(x̂)| (0: all).
    pub max_keypoints: usize,
    /// Detect again with the first octave doubled when an image gives fewer keypoints than this
    /// at input resolution (0: never): a low-texture view gets the fine scales it lacks, at four
    /// to five times the features' time (the first pass included), and a textured view costs
    /// nothing more. Not for images over 3 MP, whose doubled octave would be larger than the
    /// largest image accepted.
    pub double_below: usize,
    /// Keypoints of at least this σ in their octave's pixels take their descriptor from every
    /// second pixel of every second row of their layer's gradients, the window centred on the
    /// keypoint's sub-pixel position: a quarter of the samples. A layer that carries keypoints
    /// is blurred by σ ≥ 1.8 px and a descriptor's cells are 3 σ wide, so the halved grid still
    /// has 2.7 or more samples a cell. 0 (the default, [`COARSE_SIGMA`]): every keypoint;
    /// `f32::INFINITY` (or NaN): none, every pixel about the nearest pixel, as Lowe and OpenCV
    /// sample.
    pub coarse_sigma: f32,
}

/// The default of [`SiftParams::double_below`]. Tuned on the generalisation set
/// ([`crate::app::generalisation`]): 200, 300 and 600 all double the octave of the low-texture
/// texture (rocket, 100–250 keypoints at 640 × 480) and of dim views, and none of the Oxford
/// pairs' images (580 and more); 200 leaves the fewest pairs worse than OpenCV and doubles the
/// fewest frames (BENCHMARKS.md).
pub const DOUBLE_BELOW: usize = 200;

/// The default of [`SiftParams::coarse_sigma`]: every keypoint's descriptor on the halved grid.
/// On the Oxford pairs (held out) the median corner error goes from 0.983 to 0.992 px, none
/// worse than OpenCV's RANSAC; on the generalisation set 33 → 34 pairs worse than OpenCV's best,
/// the median 0.157 px either way; the features take about 0.8 of their time (BENCHMARKS.md).
pub const COARSE_SIGMA: f32 = 0.0;

impl Default for SiftParams {
    fn default() -> Self {
        SiftParams {
            scale_space: ScaleSpaceParams {
                layers: 3,
                sigma: 1.6,
                initial_sigma: 0.5,
                upsample: false,
            },
            contrast_threshold: 0.017,
            edge_threshold: 10.0,
            max_keypoints: 0,
            double_below: DOUBLE_BELOW,
            coarse_sigma: COARSE_SIGMA,
        }
    }
}

/// A keypoint in input-image pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    /// Column, pixels (pixel centres at integers).
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// Scale σ in input-image pixels.
    pub sigma: f32,
    /// Orientation in radians, atan2(dy, dx) in image coordinates (y down).
    pub angle: f32,
    /// |D(x̂)|, the DoG response.
    pub response: f32,
    /// Octave index.
    pub octave: i32,
    /// Integer layer within the octave (1 ..= layers).
    pub layer: usize,
    /// σ in this octave's pixels.
    pub octave_sigma: f32,
}

/// Keypoints and their descriptors (row `i` of `descriptors` belongs to keypoint `i`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Features {
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Keypoints.
    pub keypoints: Vec<Keypoint>,
    /// Unit-length descriptors, `DESCRIPTOR_LEN` values each.
    pub descriptors: Vec<[f32; DESCRIPTOR_LEN]>,
    /// The index of the scale space's first octave: −1 when it was the doubled image
    /// ([`ScaleSpaceParams::upsample`], or fewer keypoints than [`SiftParams::double_below`] at
    /// input resolution), else 0.
    pub first_octave: i32,
    /// The image at the first octave's base blur (σ0 = 1.6 input pixels, the input's size),
    /// which the photometric refinement of the homography reads ([`super::refine`]); `None`
    /// when the keypoints are not in this image's pixels (undistorted, or made up in a test).
    pub base: Option<std::sync::Arc<BaseImage>>,
}

impl Features {
    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }
}

/// Gradient magnitude and orientation of one Gaussian image, at every pixel or at every
/// `step`-th pixel of every `step`-th row (`width` × `height` samples).
struct Gradients {
    mag: Vec<f32>,
    ori: Vec<f32>,
    width: usize,
    height: usize,
    step: usize,
}

/// The smallest side of a layer whose gradients are also kept on every second pixel: the
/// halved grid keeps 8 samples a side, as an octave does.
const MIN_COARSE_SIDE: usize = 16;

/// Gradients of the Gaussian image `g` (`w` × `h`) at every pixel, and with `coarse` also at
/// every second pixel of every second row ([`SiftParams::coarse_sigma`]), picked from each
/// even row while it is in cache: None for a layer smaller than [`MIN_COARSE_SIDE`].
fn gradients(
    g: &[f32],
    (w, h): (usize, usize),
    coarse: bool,
    pool: &BufferPool,
) -> (Gradients, Option<Gradients>) {
    let mut mag = pool.take(w * h);
    let mut ori = pool.take(w * h);
    let row = |y: usize, m: &mut [f32], o: &mut [f32]| {
        // The border has no central difference; its values are set, never used.
        if y == 0 || y + 1 == h {
            m.fill(0.0);
            o.fill(0.0);
            return;
        }
        for i in [0, w - 1] {
            m[i] = 0.0;
            o[i] = 0.0;
        }
        simd::gradient_row(
            m,
            o,
            &g[(y - 1) * w..y * w],
            &g[y * w..(y + 1) * w],
            &g[(y + 1) * w..(y + 2) * w],
        );
    };
    let full = |mag, ori| Gradients {
        mag,
        ori,
        width: w,
        height: h,
        step: 1,
    };
    if !coarse || w.min(h) < MIN_COARSE_SIDE {
        mag.par_chunks_mut(w)
            .zip(ori.par_chunks_mut(w))
            .enumerate()
            .for_each(|(y, (m, o))| row(y, m, o));
        return (full(mag, ori), None);
    }
    let (cw, ch) = (w / 2, h / 2);
    let (mut cmag, mut cori) = (pool.take(cw * ch), pool.take(cw * ch));
    // Rows 2Y and 2Y + 1, and coarse row Y from row 2Y.
    mag[..2 * ch * w]
        .par_chunks_mut(2 * w)
        .zip(ori[..2 * ch * w].par_chunks_mut(2 * w))
        .zip(cmag.par_chunks_mut(cw).zip(cori.par_chunks_mut(cw)))
        .enumerate()
        .for_each(|(y, ((m, o), (cm, co)))| {
            let (m0, m1) = m.split_at_mut(w);
            let (o0, o1) = o.split_at_mut(w);
            row(2 * y, m0, o0);
            row(2 * y + 1, m1, o1);
            for (x, (a, b)) in cm.iter_mut().zip(co.iter_mut()).enumerate() {
                *a = m0[2 * x];
                *b = o0[2 * x];
            }
        });
    // An odd height's last row: the border.
    if h % 2 == 1 {
        let (m, o) = (&mut mag[(h - 1) * w..], &mut ori[(h - 1) * w..]);
        row(h - 1, m, o);
    }
    let coarse = Gradients {
        mag: cmag,
        ori: cori,
        width: cw,
        height: ch,
        step: 2,
    };
    (full(mag, ori), Some(coarse))
}

/// A SIFT detector that keeps its image buffers from one frame to the next (for a control
/// loop: the same results as [`detect_and_describe`], without fresh allocations per frame).
#[derive(Debug, Default)]
pub struct Detector {
    /// The parameters.
    pub params: SiftParams,
    pool: BufferPool,
}

impl Detector {
    /// A detector with these parameters.
    pub fn new(params: SiftParams) -> Self {
        Detector {
            params,
            pool: BufferPool::default(),
        }
    }

    /// Keypoints and descriptors of `img`.
    pub fn detect(&self, img: &GrayImage) -> Features {
        detect_with_pool(img, &self.params, &self.pool)
    }
}

/// Detects keypoints and computes their descriptors.
pub fn detect_and_describe(img: &GrayImage, params: &SiftParams) -> Features {
    detect_with_pool(img, params, &BufferPool::default())
}

fn detect_with_pool(img: &GrayImage, params: &SiftParams, pool: &BufferPool) -> Features {
    let features = detect_at_scales(img, params, pool);
    if !detect_again_doubled(params, features.len(), img.width, img.height) {
        return features;
    }
    let mut doubled = *params;
    doubled.scale_space.upsample = true;
    detect_at_scales(img, &doubled, pool)
}

/// Whether an image of `width` × `height` that gave `keypoints` at input resolution is detected
/// again with its first octave doubled ([`SiftParams::double_below`]): not when the doubled
/// image would have more pixels than the largest image accepted ([`super::image::MAX_PIXELS`]),
/// whose scale space already takes about 1 GB.
fn detect_again_doubled(p: &SiftParams, keypoints: usize, width: usize, height: usize) -> bool {
    let doubled_pixels = 4 * width as u64 * height as u64;
    !p.scale_space.upsample
        && keypoints < p.double_below
        && doubled_pixels <= super::image::MAX_PIXELS
}

/// Keypoints and descriptors of `img` over the octaves `params` asks for.
fn detect_at_scales(img: &GrayImage, params: &SiftParams, pool: &BufferPool) -> Features {
    let octaves = build(img, &params.scale_space, pool);
    let layers = params.scale_space.layers;
    // Gradients of the Gaussian layers that carry keypoints (1 ..= layers), per octave.
    let jobs: Vec<(usize, usize)> = (0..octaves.len())
        .flat_map(|o| (1..=layers).map(move |l| (o, l)))
        .collect();
    // With coarse descriptors, the same on every second pixel as well.
    let (grads, coarse): (Vec<Gradients>, Vec<Option<Gradients>>) = jobs
        .par_iter()
        .map(|&(o, l)| {
            let oc = &octaves[o];
            let coarse = params.coarse_sigma.is_finite();
            gradients(&oc.gauss[l], (oc.width, oc.height), coarse, pool)
        })
        .unzip();
    let grad = |o: usize, l: usize| &grads[o * layers + (l - 1)];
    let descriptor_grid = |kp: &Keypoint, o: usize| {
        let on_coarse = kp.octave_sigma >= params.coarse_sigma;
        match coarse.get(o * layers + (kp.layer - 1)) {
            Some(Some(g)) if on_coarse => g,
            _ => grad(o, kp.layer),
        }
    };

    let mut candidates: Vec<Keypoint> = jobs
        .par_iter()
        .flat_map_iter(|&(o, l)| find_extrema(&octaves[o], l, params))
        .collect();
    if params.max_keypoints > 0 && candidates.len() > params.max_keypoints {
        candidates.sort_by(|a, b| b.response.total_cmp(&a.response));
        candidates.truncate(params.max_keypoints);
    }
    let oriented: Vec<Keypoint> = candidates
        .par_iter()
        .flat_map_iter(|kp| {
            let o = octave_slot(&octaves, kp.octave);
            orientations(kp, grad(o, kp.layer), octaves[o].scale())
        })
        .collect();
    let descriptors: Vec<[f32; DESCRIPTOR_LEN]> = oriented
        .par_iter()
        .map(|kp| {
            let o = octave_slot(&octaves, kp.octave);
            descriptor(kp, descriptor_grid(kp, o), octaves[o].scale())
        })
        .collect();
    for g in coarse.into_iter().flatten() {
        pool.give(g.mag);
        pool.give(g.ori);
    }
    for g in grads {
        pool.give(g.mag);
        pool.give(g.ori);
    }
    let base = octaves.iter().find(|o| o.index == 0).map(|o| {
        let mut data = Vec::with_capacity(o.width * o.height);
        data.extend_from_slice(&o.gauss[0]);
        std::sync::Arc::new(BaseImage::new(GrayImage::new(o.width, o.height, data)))
    });
    let first_octave = octaves.first().map_or(0, |o| o.index);
    recycle(octaves, pool);
    Features {
        width: img.width,
        height: img.height,
        keypoints: oriented,
        descriptors,
        first_octave,
        base,
    }
}

fn octave_slot(octaves: &[Octave], index: i32) -> usize {
    (index - octaves[0].index) as usize
}

/// Extrema of DoG layer `l` of an octave, refined and filtered.
fn find_extrema(oc: &Octave, l: usize, p: &SiftParams) -> Vec<Keypoint> {
    let (w, h) = (oc.width, oc.height);
    let mut out = Vec::new();
    if w <= 2 * BORDER || h <= 2 * BORDER {
        return out;
    }
    let layers = p.scale_space.layers as f32;
    let threshold = 0.5 * p.contrast_threshold / layers;
    let (prev, cur, next) = (&oc.dog[l - 1], &oc.dog[l], &oc.dog[l + 1]);
    let (x0, x1) = (BORDER - 1, w - BORDER + 1);
    fn rows(img: &[f32], w: usize, y: usize, x0: usize, x1: usize) -> simd::RowTriple<'_> {
        [y - 1, y, y + 1].map(|r| &img[r * w + x0..r * w + x1])
    }
    let mut flags = vec![0u8; w - 2 * BORDER];
    for y in BORDER..h - BORDER {
        simd::extremum_flags_row(
            &mut flags,
            rows(prev, w, y, x0, x1),
            rows(cur, w, y, x0, x1),
            rows(next, w, y, x0, x1),
            threshold,
        );
        for i in flagged(&flags) {
            if let Some(kp) = refine(oc, BORDER + i, y, l, p) {
                out.push(kp);
            }
        }
    }
    out
}

/// The indices of the non-zero bytes of `flags`, in order. Eight bytes are tested at once:
/// nearly all flags are 0, and a byte-by-byte scan cost as much as computing them.
fn flagged(flags: &[u8]) -> impl Iterator<Item = usize> + '_ {
    flags.chunks(8).enumerate().flat_map(|(c, chunk)| {
        let mut word = [0u8; 8];
        word[..chunk.len()].copy_from_slice(chunk);
        let mut bits = u64::from_le_bytes(word);
        std::iter::from_fn(move || {
            (bits != 0).then(|| {
                let byte = bits.trailing_zeros() as usize / 8;
                bits &= !(0xff << (8 * byte));
                8 * c + byte
            })
        })
    })
}

/// Quadratic refinement in (x, y, σ) (Lowe §4; Brown and Lowe 2002), contrast and edge tests.
fn refine(
    oc: &Octave,
    mut x: usize,
    mut y: usize,
    mut l: usize,
    p: &SiftParams,
) -> Option<Keypoint> {
    let (w, h) = (oc.width, oc.height);
    let layers = p.scale_space.layers;
    let mut offset = [0.0f32; 3];
    let mut converged = false;
    let mut grad = [0.0f32; 3];
    let mut hess = [[0.0f32; 3]; 3];
    for _ in 0..MAX_REFINE_STEPS {
        let (d0, d1, d2) = (&oc.dog[l - 1], &oc.dog[l], &oc.dog[l + 1]);
        let at = |img: &[f32], xx: usize, yy: usize| img[yy * w + xx];
        let c = at(d1, x, y);
        grad = [
            0.5 * (at(d1, x + 1, y) - at(d1, x - 1, y)),
            0.5 * (at(d1, x, y + 1) - at(d1, x, y - 1)),
            0.5 * (at(d2, x, y) - at(d0, x, y)),
        ];
        let dxx = at(d1, x + 1, y) + at(d1, x - 1, y) - 2.0 * c;
        let dyy = at(d1, x, y + 1) + at(d1, x, y - 1) - 2.0 * c;
        let dss = at(d2, x, y) + at(d0, x, y) - 2.0 * c;
        let dxy = 0.25
            * (at(d1, x + 1, y + 1) - at(d1, x - 1, y + 1) - at(d1, x + 1, y - 1)
                + at(d1, x - 1, y - 1));
        let dxs =
            0.25 * (at(d2, x + 1, y) - at(d2, x - 1, y) - at(d0, x + 1, y) + at(d0, x - 1, y));
        let dys =
            0.25 * (at(d2, x, y + 1) - at(d2, x, y - 1) - at(d0, x, y + 1) + at(d0, x, y - 1));
        hess = [[dxx, dxy, dxs], [dxy, dyy, dys], [dxs, dys, dss]];
        offset = solve3(&hess, &grad)?;
        offset.iter_mut().for_each(|v| *v = -*v);
        if offset.iter().all(|v| v.abs() < 0.5) {
            converged = true;
            break;
        }
        if offset.iter().any(|v| v.abs() > 1e6) {
            return None;
        }
        let nx = x as i64 + offset[0].round() as i64;
        let ny = y as i64 + offset[1].round() as i64;
        let nl = l as i64 + offset[2].round() as i64;
        if nl < 1
            || nl > layers as i64
            || nx < BORDER as i64
            || nx >= (w - BORDER) as i64
            || ny < BORDER as i64
            || ny >= (h - BORDER) as i64
        {
            return None;
        }
        x = nx as usize;
        y = ny as usize;
        l = nl as usize;
    }
    if !converged {
        return None;
    }
    let c = oc.dog[l][y * w + x];
    let contrast = c + 0.5 * (grad[0] * offset[0] + grad[1] * offset[1] + grad[2] * offset[2]);
    if contrast.abs() * (layers as f32) < p.contrast_threshold {
        return None;
    }
    let (dxx, dyy, dxy) = (hess[0][0], hess[1][1], hess[0][1]);
    let tr = dxx + dyy;
    let det = dxx * dyy - dxy * dxy;
    let r = p.edge_threshold;
    if det <= 0.0 || tr * tr * r >= (r + 1.0) * (r + 1.0) * det {
        return None;
    }
    let scale = oc.scale();
    let octave_sigma = p.scale_space.sigma * 2f32.powf((l as f32 + offset[2]) / layers as f32);
    Some(Keypoint {
        x: (x as f32 + offset[0]) * scale,
        y: (y as f32 + offset[1]) * scale,
        sigma: octave_sigma * scale,
        angle: 0.0,
        response: contrast.abs(),
        octave: oc.index,
        layer: l,
        octave_sigma,
    })
}

/// Solves the 3×3 system A x = b by Cramer's rule; `None` when singular.
fn solve3(a: &[[f32; 3]; 3], b: &[f32; 3]) -> Option<[f32; 3]> {
    let det3 = |m: &[[f32; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det3(a);
    if d.abs() < 1e-12 || !d.is_finite() {
        return None;
    }
    let mut out = [0.0f32; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let mut m = *a;
        for r in 0..3 {
            m[r][c] = b[r];
        }
        *o = det3(&m) / d;
    }
    Some(out)
}

/// Dominant orientations (Lowe §5): a 36-bin histogram of gradient orientations weighted by
/// magnitude and a Gaussian of σ = 1.5 σ_kp, smoothed; every peak within 80 % of the highest
/// gives a keypoint, its angle interpolated by a parabola.
fn orientations(kp: &Keypoint, g: &Gradients, scale: f32) -> Vec<Keypoint> {
    debug_assert_eq!(g.step, 1, "orientations are sampled at every pixel");
    let (w, h) = (g.width as i64, g.height as i64);
    let cx = (kp.x / scale).round() as i64;
    let cy = (kp.y / scale).round() as i64;
    let sigma_w = ORI_SIGMA_FACTOR * kp.octave_sigma;
    let radius = (3.0 * sigma_w).round() as i64;
    let exp_scale = -1.0 / (2.0 * sigma_w * sigma_w);
    let mut hist = [0.0f32; ORI_BINS];
    let bin_per_rad = ORI_BINS as f32 / std::f32::consts::TAU;
    const _: () = assert!(ORI_BINS == simd::ORIENTATION_BINS);
    // The Gaussian weight is separable: exp(−dx²/2σ²) · exp(−dy²/2σ²).
    let wtab: Vec<f32> = (-radius..=radius)
        .map(|d| (((d * d) as f32) * exp_scale).exp())
        .collect();
    // Columns inside the image's interior (where the gradient is defined).
    let (x0, x1) = ((cx - radius).max(1), (cx + radius).min(w - 2));
    let len = (x1 - x0 + 1).max(0) as usize;
    let (mut bins, mut weights) = (vec![0u32; len], vec![0.0f32; len]);
    for dy in -radius..=radius {
        let y = cy + dy;
        if y <= 0 || y >= h - 1 || len == 0 {
            continue;
        }
        let row = (y * w + x0) as usize;
        simd::orientation_samples_row(
            &mut bins,
            &mut weights,
            &g.ori[row..row + len],
            &g.mag[row..row + len],
            wtab[(dy + radius) as usize],
            &wtab[(x0 - cx + radius) as usize..],
        );
        for (&b, &v) in bins.iter().zip(&weights) {
            hist[b as usize] += v;
        }
    }
    let n = ORI_BINS;
    let smooth: Vec<f32> = (0..n)
        .map(|i| {
            let at = |k: isize| hist[(i as isize + k).rem_euclid(n as isize) as usize];
            (at(-2) + at(2)) * (1.0 / 16.0) + (at(-1) + at(1)) * (4.0 / 16.0) + at(0) * (6.0 / 16.0)
        })
        .collect();
    let max = smooth.iter().cloned().fold(0.0f32, f32::max);
    if max <= 0.0 {
        return Vec::new();
    }
    let mut out = Vec::new();
    for i in 0..n {
        let l = smooth[(i + n - 1) % n];
        let r = smooth[(i + 1) % n];
        let c = smooth[i];
        if c > l && c > r && c >= ORI_PEAK_RATIO * max {
            let denom = l - 2.0 * c + r;
            let off = if denom.abs() > 0.0 {
                0.5 * (l - r) / denom
            } else {
                0.0
            };
            let mut bin = i as f32 + off;
            bin = bin.rem_euclid(n as f32);
            let mut angle = bin / bin_per_rad;
            if angle > std::f32::consts::PI {
                angle -= std::f32::consts::TAU;
            }
            out.push(Keypoint { angle, ..*kp });
        }
    }
    out
}

/// The 4×4×8 descriptor (Lowe §6): gradients in a window of 4 × 4 cells of 3 σ each, rotated
/// to the keypoint's orientation, Gaussian-weighted, distributed by trilinear interpolation;
/// normalised, clipped at 0.2 and renormalised. `g` is the keypoint's layer's gradients, on
/// every pixel or every second one; `scale` is its octave's ([`Octave::scale`]). On every
/// pixel the window is centred on the keypoint's nearest pixel, as Lowe and OpenCV have it; on
/// a coarser grid, on the keypoint itself (the nearest grid point may be a pixel away).
fn descriptor(kp: &Keypoint, g: &Gradients, scale: f32) -> [f32; DESCRIPTOR_LEN] {
    let d = DESCR_WIDTH;
    let (w, h) = (g.width as i64, g.height as i64);
    let step = g.step as f32;
    // The keypoint in grid samples, its nearest grid point and its offset from it.
    let (xg, yg) = (kp.x / scale / step, kp.y / scale / step);
    let (cx, cy) = (xg.round() as i64, yg.round() as i64);
    let (fx, fy) = if g.step == 1 {
        (0.0, 0.0)
    } else {
        (xg - cx as f32, yg - cy as f32)
    };
    let hist_width = DESCR_SCALE_FACTOR * kp.octave_sigma;
    let diag = ((w * w + h * h) as f32).sqrt() * step;
    let radius_px = (hist_width * std::f32::consts::SQRT_2 * (d as f32 + 1.0) * 0.5)
        .round()
        .min(diag);
    // In samples; on a coarser grid one more, for the keypoint's offset from its grid point.
    let radius = if g.step == 1 {
        radius_px as i64
    } else {
        (radius_px / step).ceil() as i64 + 1
    };
    let (sin_t, cos_t) = kp.angle.sin_cos();
    let (cos_t, sin_t) = (cos_t * step / hist_width, sin_t * step / hist_width);
    let exp_scale = -1.0 / (d as f32 * d as f32 * 0.5);
    // The Gaussian weight is separable in the offsets from the keypoint, tabulated per row and
    // per column. The columns' table is padded with zeros to a whole vector past the window:
    // rows are padded to whole vectors.
    let gauss = |i: i64, f: f32| {
        let t = (i as f32 - f) * step;
        ((t * t) / (hist_width * hist_width) * exp_scale).exp()
    };
    let wrow: Vec<f32> = (-radius..=radius).map(|i| gauss(i, fy)).collect();
    let wcol: Vec<f32> = (-radius..=radius)
        .map(|j| gauss(j, fx))
        .chain([0.0; simd::LANES])
        .collect();
    let mut hist = simd::AnchorHistogram::default();
    let frame = simd::DescriptorFrame::new(cos_t, sin_t, kp.angle, (fx, fy));
    let span = (2 * radius + 1) as usize + simd::LANES;
    let (mut at0, mut at1) = (vec![0u32; span], vec![0u32; span]);
    let mut fo = vec![0.0f32; span];
    let mut corner = vec![[0.0f32; 4]; span];
    for i in -radius..=radius {
        let y = cy + i;
        prefetch_row(g, cx, y + PREFETCH_ROWS, radius);
        if y <= 0 || y >= h - 1 {
            continue;
        }
        let Some((j0, j1)) = window_columns(i, cx, radius, &frame, w) else {
            continue;
        };
        let valid = (j1 - j0 + 1) as usize;
        // A whole number of vectors, the samples past `valid` weighted 0: no scalar remainder.
        // They read the gradients further along the image (y < h − 1: inside it).
        let len = valid.next_multiple_of(simd::LANES);
        let row = (y * w + cx + j0) as usize;
        simd::descriptor_samples_row(
            &mut simd::DescriptorSamples {
                at: [&mut at0[..len], &mut at1[..len]],
                fo: &mut fo[..len],
                corner: &mut corner[..len],
            },
            &frame,
            &simd::DescriptorRow {
                i: i as f32,
                j0,
                valid,
                wi: wrow[(i + radius) as usize],
                mag: &g.mag[row..row + len],
                ori: &g.ori[row..row + len],
                wcol: &wcol[(j0 + radius) as usize..],
            },
        );
        simd::descriptor_scatter(
            &mut hist,
            &simd::DescriptorSamples {
                at: [&mut at0[..valid], &mut at1[..valid]],
                fo: &mut fo[..valid],
                corner: &mut corner[..valid],
            },
        );
    }
    let mut out = hist.fold();
    normalise_clip(&mut out);
    out
}

/// Asks for window row `y`'s gradients ahead of their use (rows far apart in memory, which the
/// CPU's own prefetching does not foresee).
fn prefetch_row(g: &Gradients, cx: i64, y: i64, radius: i64) {
    let (w, h) = (g.width as i64, g.height as i64);
    if y > 0 && y < h - 1 {
        let (x0, x1) = ((cx - radius).max(0), (cx + radius + 1).min(w));
        let range = (y * w + x0) as usize..(y * w + x1) as usize;
        simd::prefetch(&g.mag[range.clone()]);
        simd::prefetch(&g.ori[range]);
    }
}

/// The columns j of window row `i` whose rotated coordinates both stay inside the d × d cells
/// (bins in (−1, d), [`simd::DescriptorFrame`]): an interval per constraint, intersected with
/// the window and the grid's interior (where gradients are defined). None when empty.
fn window_columns(
    i: i64,
    cx: i64,
    radius: i64,
    f: &simd::DescriptorFrame,
    w: i64,
) -> Option<(i64, i64)> {
    let lim = DESCR_WIDTH as f32 / 2.0 + 0.5;
    let half = DESCR_WIDTH as f32 / 2.0 - 0.5;
    let (cos_t, sin_t) = (f.cos_t, f.sin_t);
    let (mut jlo, mut jhi) = (-radius as f32, radius as f32);
    for (a, b) in [
        (cos_t, i as f32 * sin_t + (f.c_half - half)),
        (-sin_t, i as f32 * cos_t + (f.r_half - half)),
    ] {
        // Need |a j + b| < lim.
        if a.abs() < 1e-12 {
            if b.abs() >= lim {
                return None;
            }
        } else {
            let (p, q) = ((-lim - b) / a, (lim - b) / a);
            jlo = jlo.max(p.min(q));
            jhi = jhi.min(p.max(q));
        }
    }
    if jlo > jhi {
        return None;
    }
    let j0 = (jlo.floor() as i64).max(-radius).max(1 - cx);
    let j1 = (jhi.ceil() as i64).min(radius).min(w - 2 - cx);
    (j0 <= j1).then_some((j0, j1))
}

/// Unit length, clip at 0.2, unit length again (Lowe §6.1).
fn normalise_clip(v: &mut [f32; DESCRIPTOR_LEN]) {
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if norm <= 0.0 {
        return;
    }
    let thr = DESCR_CLIP * norm;
    v.iter_mut().for_each(|x| *x = x.min(thr));
    let norm = v
        .iter()
        .map(|x| x * x)
        .sum::<f32>()
        .sqrt()
        .max(f32::MIN_POSITIVE);
    v.iter_mut().for_each(|x| *x /= norm);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_image_with_few_keypoints_is_detected_again_on_the_doubled_octave() {
        let img = crate::vision::synthetic::texture(160, 120, 3);
        let plain = SiftParams {
            double_below: 0,
            ..SiftParams::default()
        };
        let once = detect_and_describe(&img, &plain);
        let mut upsampled = plain;
        upsampled.scale_space.upsample = true;
        let doubled = detect_and_describe(&img, &upsampled);
        assert!(
            doubled.len() > once.len(),
            "{} {}",
            doubled.len(),
            once.len()
        );
        let below = |n: usize| {
            detect_and_describe(
                &img,
                &SiftParams {
                    double_below: n,
                    ..plain
                },
            )
        };
        // One short of the bound: detected again, as with the octave doubled from the start.
        let again = below(once.len() + 1);
        assert_eq!(again.keypoints, doubled.keypoints);
        assert_eq!(again.descriptors, doubled.descriptors);
        assert_eq!((again.first_octave, doubled.first_octave), (-1, -1));
        // At the bound: the first detection stands.
        let stands = below(once.len());
        assert_eq!(stands.keypoints, once.keypoints);
        assert_eq!((stands.first_octave, once.first_octave), (0, 0));
    }

    #[test]
    fn the_octave_is_doubled_below_the_bound_and_within_the_largest_image() {
        let p = SiftParams {
            double_below: 200,
            ..SiftParams::default()
        };
        assert!(detect_again_doubled(&p, 199, 640, 480));
        assert!(!detect_again_doubled(&p, 200, 640, 480));
        assert!(!detect_again_doubled(
            &SiftParams {
                double_below: 0,
                ..p
            },
            0,
            640,
            480
        ));
        let mut upsampled = p;
        upsampled.scale_space.upsample = true;
        assert!(
            !detect_again_doubled(&upsampled, 0, 640, 480),
            "doubled already"
        );
        // 3 MP doubled is the largest image accepted; a blank 12 MP photograph is not doubled.
        let most = crate::vision::image::MAX_PIXELS as usize;
        assert!(detect_again_doubled(&p, 0, most / 4 / 1000, 1000));
        assert!(!detect_again_doubled(&p, 0, most / 4 / 1000 + 1, 1000));
        assert!(!detect_again_doubled(&p, 0, 4000, 3000));
    }

    #[test]
    fn flagged_finds_every_non_zero_byte_in_order() {
        let mut rng = crate::rng::Rng::new(5);
        for len in 0..40 {
            let flags: Vec<u8> = (0..len)
                .map(|_| {
                    if rng.uniform() < 0.3 {
                        1 + (rng.uniform() * 254.0) as u8
                    } else {
                        0
                    }
                })
                .collect();
            let direct: Vec<usize> = (0..len).filter(|&i| flags[i] != 0).collect();
            assert_eq!(flagged(&flags).collect::<Vec<_>>(), direct, "{flags:?}");
        }
        assert_eq!(
            flagged(&[255; 17]).collect::<Vec<_>>(),
            (0..17).collect::<Vec<_>>()
        );
    }

    /// Lowe's descriptor as written (Lowe §6, OpenCV's calcSIFTDescriptor), in f64, sample by
    /// sample over the whole square window, with its own gradients and `atan2`. With `step` 2,
    /// the samples are the pixels (2X, 2Y) of the grid points (X, Y) inside the halved grid's
    /// interior, and their offsets are taken from the keypoint itself, not from a pixel.
    fn reference_descriptor(g: &[f32], w: usize, h: usize, kp: &Keypoint, step: i64) -> Vec<f64> {
        let (d, n) = (DESCR_WIDTH as i64, simd::CELL_BINS as i64);
        let hw = 3.0 * kp.octave_sigma as f64;
        let radius = (hw * std::f64::consts::SQRT_2 * (d as f64 + 1.0) * 0.5).round() as i64;
        let (cx, cy) = (
            (kp.x as f64 / step as f64).round() as i64,
            (kp.y as f64 / step as f64).round() as i64,
        );
        let (ox, oy) = if step == 1 {
            (cx as f64, cy as f64)
        } else {
            (kp.x as f64, kp.y as f64)
        };
        let (gw, gh) = (w as i64 / step, h as i64 / step);
        let (sin_t, cos_t) = (kp.angle as f64).sin_cos();
        let at = |x: i64, y: i64| g[y as usize * w + x as usize] as f64;
        let mut hist = vec![0.0f64; (d * d * n) as usize];
        let reach = radius / step + 2;
        for gi in -reach..=reach {
            for gj in -reach..=reach {
                let (gx, gy) = (cx + gj, cy + gi);
                if gx < 1 || gy < 1 || gx >= gw - 1 || gy >= gh - 1 {
                    continue;
                }
                let (x, y) = (gx * step, gy * step);
                let (j, i) = (x as f64 - ox, y as f64 - oy);
                if step == 1 && (j.abs() > radius as f64 || i.abs() > radius as f64) {
                    continue;
                }
                let c_rot = (j * cos_t + i * sin_t) / hw;
                let r_rot = (-j * sin_t + i * cos_t) / hw;
                let (rbin, cbin) = (r_rot + d as f64 / 2.0 - 0.5, c_rot + d as f64 / 2.0 - 0.5);
                if !(rbin > -1.0 && rbin < d as f64 && cbin > -1.0 && cbin < d as f64) {
                    continue;
                }
                let (dx, dy) = (at(x + 1, y) - at(x - 1, y), at(x, y + 1) - at(x, y - 1));
                let mag = dx.hypot(dy);
                let weight =
                    (-(c_rot * c_rot + r_rot * r_rot) / (2.0 * (d as f64 / 2.0).powi(2))).exp();
                let obin = (dy.atan2(dx) - kp.angle as f64).rem_euclid(std::f64::consts::TAU)
                    * n as f64
                    / std::f64::consts::TAU;
                let (r0, c0, o0) = (rbin.floor(), cbin.floor(), obin.floor());
                let (fr, fc, fo) = (rbin - r0, cbin - c0, obin - o0);
                for (dr, wr) in [(0, 1.0 - fr), (1, fr)] {
                    for (dc, wc) in [(0, 1.0 - fc), (1, fc)] {
                        for (dn, wo) in [(0, 1.0 - fo), (1, fo)] {
                            let (r, c) = (r0 as i64 + dr, c0 as i64 + dc);
                            if (0..d).contains(&r) && (0..d).contains(&c) {
                                let o = (o0 as i64 + dn).rem_euclid(n);
                                hist[((r * d + c) * n + o) as usize] += mag * weight * wr * wc * wo;
                            }
                        }
                    }
                }
            }
        }
        let norm = hist.iter().map(|v| v * v).sum::<f64>().sqrt();
        hist.iter_mut()
            .for_each(|v| *v = v.min(DESCR_CLIP as f64 * norm));
        let norm = hist.iter().map(|v| v * v).sum::<f64>().sqrt();
        hist.iter().map(|v| v / norm).collect()
    }

    #[test]
    fn descriptor_agrees_with_the_textbook_computation() {
        let (w, h) = (120usize, 100usize);
        // A smooth texture with detail at several scales (deterministic).
        let g: Vec<f32> = (0..w * h)
            .map(|k| {
                let (x, y) = ((k % w) as f32, (k / w) as f32);
                0.5 + 0.2 * (0.31 * x + 0.17 * y).sin()
                    + 0.15 * (0.09 * x - 0.23 * y + 1.0).cos()
                    + 0.1 * (0.7 * x * 0.13 + 0.05 * y * y * 0.01).sin()
                    + 0.05 * ((x * 12.9898 + y * 78.233).sin() * 43758.545).fract()
            })
            .collect();
        let pool = BufferPool::default();
        let (grads, coarse) = gradients(&g, (w, h), true, &pool);
        let coarse = coarse.expect("a layer of 120 × 100 has coarse gradients");
        let mut worst = [0.0f64; 2];
        // Centred and clipped by the border; angles on and off the axes; small and large σ; on
        // and off the grid's points.
        for (x, y) in [
            (60.0, 50.0),
            (8.0, 50.0),
            (113.0, 94.0),
            (40.0, 3.0),
            (61.3, 48.6),
            (57.8, 51.1),
        ] {
            for angle in [0.0f32, 0.7, -1.9, std::f32::consts::FRAC_PI_2, 3.1] {
                for octave_sigma in [1.6f32, 2.3, 3.2] {
                    let kp = Keypoint {
                        x,
                        y,
                        sigma: octave_sigma,
                        angle,
                        response: 0.0,
                        octave: 0,
                        layer: 1,
                        octave_sigma,
                    };
                    for (k, (grid, step)) in [(&grads, 1), (&coarse, 2)].into_iter().enumerate() {
                        let ours = descriptor(&kp, grid, 1.0);
                        let want = reference_descriptor(&g, w, h, &kp, step);
                        for (a, b) in ours.iter().zip(&want) {
                            worst[k] = worst[k].max((*a as f64 - b).abs());
                        }
                    }
                }
            }
        }
        // Values are up to 0.2 (the clip) in a unit vector; single precision, a polynomial
        // atan2 and sums in another order differ by far less than this.
        assert!(
            worst[0] < 1e-5,
            "every pixel: largest difference {}",
            worst[0]
        );
        assert!(
            worst[1] < 1e-5,
            "every second: largest difference {}",
            worst[1]
        );
    }

    #[test]
    fn the_coarse_gradients_are_the_full_ones_at_even_pixels() {
        for (w, h) in [(40usize, 33usize), (41, 32), (16, 16)] {
            let g: Vec<f32> = (0..w * h)
                .map(|k| ((k * 7919) % 101) as f32 / 100.0)
                .collect();
            let pool = BufferPool::default();
            let (alone, none) = gradients(&g, (w, h), false, &pool);
            assert!(none.is_none());
            let (full, coarse) = gradients(&g, (w, h), true, &pool);
            let coarse = coarse.expect("coarse gradients");
            assert_eq!((full.mag.clone(), full.ori.clone()), (alone.mag, alone.ori));
            assert_eq!(
                (coarse.width, coarse.height, coarse.step),
                (w / 2, h / 2, 2)
            );
            for y in 0..h / 2 {
                for x in 0..w / 2 {
                    let (c, f) = (y * (w / 2) + x, 2 * y * w + 2 * x);
                    assert_eq!(coarse.mag[c], full.mag[f], "{w} × {h} at ({x}, {y})");
                    assert_eq!(coarse.ori[c], full.ori[f], "{w} × {h} at ({x}, {y})");
                }
            }
        }
        let small = vec![0.5; 15 * 20];
        let (_, none) = gradients(&small, (20, 15), true, &BufferPool::default());
        assert!(none.is_none(), "a side under 16 px has none");
    }

    #[test]
    fn solve3_solves() {
        let a = [[4.0, 1.0, 0.5], [1.0, 3.0, 0.2], [0.5, 0.2, 2.0]];
        let x = [0.3, -1.2, 2.0];
        let b = [
            a[0][0] * x[0] + a[0][1] * x[1] + a[0][2] * x[2],
            a[1][0] * x[0] + a[1][1] * x[1] + a[1][2] * x[2],
            a[2][0] * x[0] + a[2][1] * x[1] + a[2][2] * x[2],
        ];
        let s = solve3(&a, &b).unwrap();
        for k in 0..3 {
            assert!((s[k] - x[k]).abs() < 1e-5);
        }
    }
}
