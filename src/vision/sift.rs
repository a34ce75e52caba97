//! SIFT keypoints and descriptors after Lowe (2004): DoG extrema over 26 neighbours, sub-pixel
//! and sub-scale quadratic refinement, low-contrast and edge rejection, 36-bin orientation
//! histograms with extra keypoints for peaks within 80 %, and 4×4×8 descriptors (normalised,
//! clipped at 0.2, renormalised). method §5.1. Constants follow Lowe and OpenCV's defaults.

use rayon::prelude::*;

use super::image::GrayImage;
use super::scale_space::{build, recycle, BufferPool, Octave, ScaleSpaceParams};
use super::simd;

/// Descriptor length, 4 × 4 × 8.
pub const DESCRIPTOR_LEN: usize = 128;
const BORDER: usize = 5;
const MAX_REFINE_STEPS: usize = 5;
const ORI_BINS: usize = 36;
const ORI_PEAK_RATIO: f32 = 0.8;
const ORI_SIGMA_FACTOR: f32 = 1.5;
const DESCR_WIDTH: usize = 4;
const DESCR_BINS: usize = 8;
const DESCR_SCALE_FACTOR: f32 = 3.0;
const DESCR_CLIP: f32 = 0.2;
/// The descriptor's histogram, padded by one cell and two orientation bins: strides of a cell
/// and of a row of cells, and the span from a bin to the far corner of its 2 × 2 × 2 block.
const STRIDE_C: usize = DESCR_BINS + 2;
const STRIDE_R: usize = (DESCR_WIDTH + 2) * STRIDE_C;
const CORNER_SPAN: usize = STRIDE_R + STRIDE_C + 2;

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
}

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

/// Gradient magnitude and orientation of one Gaussian image.
struct Gradients {
    mag: Vec<f32>,
    ori: Vec<f32>,
}

fn gradients(g: &[f32], w: usize, h: usize, pool: &BufferPool) -> Gradients {
    let mut mag = pool.take(w * h);
    let mut ori = pool.take(w * h);
    mag.par_chunks_mut(w)
        .zip(ori.par_chunks_mut(w))
        .enumerate()
        .for_each(|(y, (m, o))| {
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
        });
    Gradients { mag, ori }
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
    let octaves = build(img, &params.scale_space, pool);
    let layers = params.scale_space.layers;
    // Gradients of the Gaussian layers that carry keypoints (1 ..= layers), per octave.
    let jobs: Vec<(usize, usize)> = (0..octaves.len())
        .flat_map(|o| (1..=layers).map(move |l| (o, l)))
        .collect();
    let grads: Vec<Gradients> = jobs
        .par_iter()
        .map(|&(o, l)| {
            let oc = &octaves[o];
            gradients(&oc.gauss[l], oc.width, oc.height, pool)
        })
        .collect();
    let grad = |o: usize, l: usize| &grads[o * layers + (l - 1)];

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
            let oc = &octaves[o];
            orientations(kp, grad(o, kp.layer), oc)
        })
        .collect();
    let descriptors: Vec<[f32; DESCRIPTOR_LEN]> = oriented
        .par_iter()
        .map(|kp| {
            let o = octave_slot(&octaves, kp.octave);
            let oc = &octaves[o];
            descriptor(kp, grad(o, kp.layer), oc)
        })
        .collect();
    for g in grads {
        pool.give(g.mag);
        pool.give(g.ori);
    }
    recycle(octaves, pool);
    Features {
        width: img.width,
        height: img.height,
        keypoints: oriented,
        descriptors,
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
        for (i, _) in flags.iter().enumerate().filter(|(_, &f)| f != 0) {
            if let Some(kp) = refine(oc, BORDER + i, y, l, p) {
                out.push(kp);
            }
        }
    }
    out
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
fn orientations(kp: &Keypoint, g: &Gradients, oc: &Octave) -> Vec<Keypoint> {
    let (w, h) = (oc.width as i64, oc.height as i64);
    let scale = oc.scale();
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
            hist[b as usize % ORI_BINS] += v;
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
/// normalised, clipped at 0.2 and renormalised.
fn descriptor(kp: &Keypoint, g: &Gradients, oc: &Octave) -> [f32; DESCRIPTOR_LEN] {
    let d = DESCR_WIDTH;
    let n = DESCR_BINS;
    let (w, h) = (oc.width as i64, oc.height as i64);
    let scale = oc.scale();
    let cx = (kp.x / scale).round() as i64;
    let cy = (kp.y / scale).round() as i64;
    let hist_width = DESCR_SCALE_FACTOR * kp.octave_sigma;
    let diag = ((w * w + h * h) as f32).sqrt();
    let radius =
        ((hist_width * std::f32::consts::SQRT_2 * (d as f32 + 1.0) * 0.5).round()).min(diag) as i64;
    let (sin_t, cos_t) = kp.angle.sin_cos();
    let (cos_t, sin_t) = (cos_t / hist_width, sin_t / hist_width);
    let exp_scale = -1.0 / (d as f32 * d as f32 * 0.5);
    // The Gaussian weight depends on i² + j² only: separable, tabulated per offset.
    let wtab: Vec<f32> = (-radius..=radius)
        .map(|i| (((i * i) as f32) / (hist_width * hist_width) * exp_scale).exp())
        .collect();
    let (stride_c, stride_r) = (STRIDE_C, STRIDE_R);
    let mut hist = vec![0.0f32; (d + 2) * stride_r];
    let frame = simd::DescriptorFrame {
        cos_t,
        sin_t,
        cells: d,
        bins: n,
        angle: kp.angle,
        stride_r,
        stride_c,
    };
    let span = (2 * radius + 1) as usize;
    let (mut slot, mut weight) = (vec![0u32; span], vec![0.0f32; span]);
    let (mut fr, mut fc, mut fo) = (vec![0.0f32; span], vec![0.0f32; span], vec![0.0f32; span]);
    for i in -radius..=radius {
        let y = cy + i;
        if y <= 0 || y >= h - 1 {
            continue;
        }
        let wi = wtab[(i + radius) as usize];
        // The j for which both rotated coordinates stay inside the 4 × 4 cells (|·| < d/2 + 0.5):
        // an interval per constraint, intersected with the window and the image.
        let lim = d as f32 / 2.0 + 0.5;
        let (mut jlo, mut jhi) = (-radius as f32, radius as f32);
        for (a, b) in [(cos_t, i as f32 * sin_t), (-sin_t, i as f32 * cos_t)] {
            // Need |a j + b| < lim.
            if a.abs() < 1e-12 {
                if b.abs() >= lim {
                    jlo = 1.0;
                    jhi = 0.0;
                }
            } else {
                let (p, q) = ((-lim - b) / a, (lim - b) / a);
                jlo = jlo.max(p.min(q));
                jhi = jhi.min(p.max(q));
            }
        }
        if jlo > jhi {
            continue;
        }
        let j0 = (jlo.floor() as i64).max(-radius).max(1 - cx);
        let j1 = (jhi.ceil() as i64).min(radius).min(w - 2 - cx);
        if j1 < j0 {
            continue;
        }
        let len = (j1 - j0 + 1) as usize;
        let row = (y * w + cx + j0) as usize;
        let mut samples = simd::DescriptorSamples {
            slot: &mut slot[..len],
            frac: [&mut fr[..len], &mut fc[..len], &mut fo[..len]],
            weight: &mut weight[..len],
        };
        simd::descriptor_samples_row(
            &mut samples,
            &frame,
            &simd::DescriptorRow {
                i: i as f32,
                j0,
                wi,
                mag: &g.mag[row..row + len],
                ori: &g.ori[row..row + len],
                wcol: &wtab[(j0 + radius) as usize..],
            },
        );
        for k in 0..len {
            let (mag, fr, fc, fo) = (weight[k], fr[k], fc[k], fo[k]);
            let s0 = slot[k] as usize;
            let v_r1 = mag * fr;
            let v_r0 = mag - v_r1;
            let v_rc11 = v_r1 * fc;
            let v_rc10 = v_r1 - v_rc11;
            let v_rc01 = v_r0 * fc;
            let v_rc00 = v_r0 - v_rc01;
            // The 2 × 2 × 2 bins from (r0, c0, o0) lie in one window of the histogram.
            let bins: &mut [f32; CORNER_SPAN] = (&mut hist[s0..s0 + CORNER_SPAN])
                .try_into()
                .expect("the slot leaves room for its corner");
            for (offset, v) in [
                (0, v_rc00),
                (STRIDE_C, v_rc01),
                (STRIDE_R, v_rc10),
                (STRIDE_R + STRIDE_C, v_rc11),
            ] {
                let v1 = v * fo;
                bins[offset] += v - v1;
                bins[offset + 1] += v1;
            }
        }
    }
    let mut out = [0.0f32; DESCRIPTOR_LEN];
    for r in 0..d {
        for c in 0..d {
            let base = (r + 1) * stride_r + (c + 1) * stride_c;
            // Orientation bins wrap: bin n folds onto 0 (and n + 1 onto 1).
            for o in 0..n {
                let mut v = hist[base + o];
                if o == 0 {
                    v += hist[base + n];
                }
                if o == 1 {
                    v += hist[base + n + 1];
                }
                out[(r * d + c) * n + o] = v;
            }
        }
    }
    normalise_clip(&mut out);
    out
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
