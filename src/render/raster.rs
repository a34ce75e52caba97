//! One row of pixels at a time: where its samples look in the ideal image, which quad each
//! sample sees (coverage, n × n samples a pixel), and each pixel's value, shaded once for each
//! quad it shows at the pixel's own footprint and weighted by that quad's share of the samples
//! (multisample anti-aliasing: edges are resolved by the samples, textures filtered by the
//! mip-map).

use std::ops::Range;

use nalgebra::{Matrix3, Vector3};

use super::{level_of_detail, Projected};

/// Samples within this many ideal pixels of a quad's projected outline are tested against it
/// (far more than the rounding of the projection).
const OUTLINE_MARGIN_PX: f64 = 1.0;

/// No quad: the sample sees the background.
pub(super) const BACKGROUND: u32 = u32::MAX;

/// A pixel whose samples see more than one quad (or a quad and the background).
const MIXED: u32 = u32::MAX - 1;

/// Nearest distance along a ray that is drawn, in units of the ray's length (the viewing
/// direction K⁻¹p has a unit third component, so this is a depth in metres).
const NEAR: f64 = 1e-6;

/// The coverage test of one quad for one frame, in single precision and without a division:
/// a sample (u, v) of the ideal image hits the quad where its texel (hx/hz, hy/hz) is on the
/// texture and the ray meets the quad's plane in front of the camera; the larger the inverse
/// depth, the nearer the hit.
#[derive(Debug, Clone, Copy)]
pub(super) struct Cover {
    /// The rows of the pixel → texel homography, scaled so that hz > 0 where the ray meets the
    /// quad in front of the camera.
    pub(super) g: [[f32; 3]; 3],
    /// The linear form of the inverse depth: 1/t(p) = (w · p) / k.
    inverse_depth: [f32; 3],
    /// The texture's width and height in texels.
    size: [f32; 2],
}

impl Cover {
    /// The test for the quad whose pixel → texel homography is `g`, with `plane_to_texture` its
    /// plane → texel map, `centre` a point of the quad in plane coordinates, and (w, k) the
    /// depth form t(p) = k / (w · p). `None` for a camera on the quad's plane (k = 0).
    pub(super) fn new(
        g: &Matrix3<f64>,
        plane_to_texture: &Matrix3<f64>,
        centre: (f64, f64),
        w: &Vector3<f64>,
        k: f64,
        size: (usize, usize),
    ) -> Option<Cover> {
        // In front of the camera, hz = (w · p) · (third row of plane_to_texture at the plane
        // point); the homogeneous plane coordinates carry the factor (w · p), whose sign is k's.
        let third = plane_to_texture[(2, 0)] * centre.0
            + plane_to_texture[(2, 1)] * centre.1
            + plane_to_texture[(2, 2)];
        if k == 0.0 || !k.is_finite() || third == 0.0 || !third.is_finite() {
            return None;
        }
        let s = (k * third).signum();
        let row = |r: usize| [0, 1, 2].map(|c| (s * g[(r, c)]) as f32);
        Some(Cover {
            g: [row(0), row(1), row(2)],
            inverse_depth: [w.x / k, w.y / k, w.z / k].map(|v| v as f32),
            size: [size.0 as f32, size.1 as f32],
        })
    }

    /// The inverse depth of the quad's plane along the ray of sample (u, v), hit or not.
    #[inline(always)]
    fn inverse_depth(&self, u: f32, v: f32) -> f32 {
        let d = &self.inverse_depth;
        d[0] * u + d[1] * v + d[2]
    }

    /// The inverse depth of the hit of sample (u, v) on the quad, 0 where it misses.
    #[inline(always)]
    fn hit(&self, u: f32, v: f32) -> f32 {
        let g = &self.g;
        let hx = g[0][0] * u + g[0][1] * v + g[0][2];
        let hy = g[1][0] * u + g[1][1] * v + g[1][2];
        let hz = g[2][0] * u + g[2][1] * v + g[2][2];
        let inv_t = self.inverse_depth(u, v);
        // A texel on the texture has hz > 0 (the quad is the texture's only preimage), so these
        // four comparisons are 0 ≤ hx/hz < W and 0 ≤ hy/hz < H.
        // `&`, not `&&`: no branches, so that the loop over samples vectorises.
        let on_texture =
            (hx >= 0.0) & (hx < self.size[0] * hz) & (hy >= 0.0) & (hy < self.size[1] * hz);
        let in_front = (inv_t > 0.0) & (inv_t < (1.0 / NEAR) as f32);
        if on_texture & in_front {
            inv_t
        } else {
            0.0
        }
    }
}

/// Relative error within which [`Cover::hit`]'s single-precision forms are trusted, per unit
/// of the size of their terms: each form a u + b v + c is two products and two sums, four
/// roundings of at most 2⁻²⁴ (6 · 10⁻⁸) of that size, and the comparison with W · hz rounds
/// once more, so about 3 · 10⁻⁷ in all; 10⁻⁶ is three times that.
const SURE_MARGIN: f64 = 1e-6;

impl Cover {
    /// The pixels of `pixels` whose every sample surely hits the quad, when the samples lie
    /// within half a pixel of their pixel's centre (u) and in the band `v0 ..= v1`: where each
    /// of the hit's six conditions (0 ≤ hx < W hz, 0 ≤ hy < H hz, 0 < 1/t < 1/near) holds,
    /// in exact arithmetic, by more than f32 rounding can take away (see [`SURE_MARGIN`]), so
    /// that [`Cover::hit`] is the inverse depth there. Each condition is linear in (u, v), so
    /// it holds over a box of samples when it holds at the box's corners: a half-line of u for
    /// each of v0 and v1. Empty when there is no such pixel.
    fn sure_pixels(&self, pixels: Range<usize>, v0: f64, v1: f64) -> Range<usize> {
        let row = |r: [f32; 3]| r.map(f64::from);
        let [gx, gy, gz, d] = [self.g[0], self.g[1], self.g[2], self.inverse_depth].map(row);
        let [w, h] = self.size.map(f64::from);
        let far = f64::from((1.0 / NEAR) as f32);
        let scaled = |a: [f64; 3], k: f64| a.map(|c| c * k);
        let minus = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        // The largest |u| and |v| over the samples, for the size of the terms.
        let (u_lo, u_hi) = (pixels.start as f64 - 0.5, pixels.end as f64 - 0.5);
        let (u_max, v_max) = (u_lo.abs().max(u_hi.abs()), v0.abs().max(v1.abs()));
        let size = |a: [f64; 3]| a[0].abs() * u_max + a[1].abs() * v_max + a[2].abs();
        // Each condition as a form c (c · (u, v, 1) > 0) and the error its f32 test may make.
        let conditions = [
            (gx, size(gx)),
            (gy, size(gy)),
            (minus(scaled(gz, w), gx), size(gx) + w * size(gz)),
            (minus(scaled(gz, h), gy), size(gy) + h * size(gz)),
            (d, size(d)),
            (minus([0.0, 0.0, far], d), size(d) + far),
        ];
        let (mut lo, mut hi) = (u_lo, u_hi);
        for (c, terms) in conditions {
            let margin = SURE_MARGIN * terms;
            for v in [v0, v1] {
                // c0 u + rest > margin.
                let rest = c[1] * v + c[2] - margin;
                if c[0] > 0.0 {
                    lo = lo.max(-rest / c[0]);
                } else if c[0] < 0.0 {
                    hi = hi.min(-rest / c[0]);
                } else if rest <= 0.0 {
                    return pixels.start..pixels.start;
                }
            }
        }
        // Pixel x's samples lie within (x − ½, x + ½); strictly inside (lo, hi) they are sure.
        let first = (lo + 0.5).floor() + 1.0;
        let last = (hi - 0.5).ceil() - 1.0;
        // (NaN, from a degenerate quad's coefficients: no sure pixel.)
        let ordered = first.partial_cmp(&last).is_some_and(|o| o.is_le());
        if !ordered || first >= pixels.end as f64 || last < pixels.start as f64 {
            return pixels.start..pixels.start;
        }
        let first = (first as usize).max(pixels.start);
        let last = (last as usize).min(pixels.end - 1);
        first..last + 1
    }
}

/// The u-extent of the convex polygon `corners` (ideal pixels) within the band v0 ≤ v ≤ v1:
/// its corners inside the band and its edges' crossings of the band's two lines.
pub(super) fn band_extent(corners: &[[f64; 2]; 4], v0: f64, v1: f64) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..4 {
        let (a, b) = (corners[i], corners[(i + 1) % 4]);
        if a[1] >= v0 && a[1] <= v1 {
            (lo, hi) = (lo.min(a[0]), hi.max(a[0]));
        }
        for line in [v0, v1] {
            if (a[1] - line) * (b[1] - line) < 0.0 {
                let u = a[0] + (line - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                (lo, hi) = (lo.min(u), hi.max(u));
            }
        }
    }
    (lo <= hi).then_some((lo, hi))
}

/// Where a row's samples look: the ideal image position of each and the footprint of one
/// distorted pixel there, in ideal pixels; NaN where the lens has no inverse.
pub(super) struct RowSamples {
    /// Samples a pixel (n × n).
    pub(super) per_pixel: usize,
    /// Whether the samples are the pinhole's regular grid (a pixel's samples within half a
    /// pixel of its centre), so that a quad's outline bounds the pixels it can cover.
    pub(super) regular: bool,
    /// The pixel row.
    pub(super) row: usize,
    /// Ideal u of each sample, pixel by pixel (single precision: 10⁻⁴ px at 4 000 px).
    pub(super) u: Vec<f32>,
    /// Ideal v of each sample.
    pub(super) v: Vec<f32>,
    /// Footprint of a distorted pixel at each sample, ideal pixels (1 for the pinhole).
    pub(super) stretch: Vec<f32>,
    /// The supersampling of the regular grid that `u`, `v_offset` and `stretch` hold, if they
    /// hold one (each row then sets only `v`).
    pub(super) grid: Option<usize>,
    /// Per sample of the regular grid, its v less the row's.
    pub(super) v_offset: Vec<f32>,
}

/// A row's buffers, reused from row to row by a thread.
pub(super) struct Row {
    pub(super) samples: RowSamples,
    nearest: Vec<f32>,
    quad: Vec<u32>,
    /// Per pixel: see [`Row::pixel_quads`].
    uniform: Vec<u32>,
}

impl Row {
    /// Buffers for rows of `width` pixels of `per_pixel` samples each.
    pub(super) fn new(width: usize, per_pixel: usize) -> Row {
        let n = width * per_pixel;
        Row {
            samples: RowSamples {
                per_pixel,
                regular: true,
                row: 0,
                u: vec![0.0; n],
                v: vec![0.0; n],
                stretch: vec![1.0; n],
                grid: None,
                v_offset: vec![0.0; n],
            },
            nearest: vec![0.0; n],
            quad: vec![BACKGROUND; n],
            uniform: vec![BACKGROUND; width],
        }
    }

    /// What each sample saw at the last [`Row::cover`]: a quad's index or [`BACKGROUND`].
    #[cfg(test)]
    pub(super) fn seen(&self) -> &[u32] {
        &self.quad
    }

    /// Which quad each sample sees: the nearest hit, the first of `quads` on a tie.
    #[inline(always)]
    pub(super) fn cover(&mut self, quads: &[Projected]) {
        let s = &self.samples;
        self.nearest.fill(0.0);
        self.quad.fill(BACKGROUND);
        let (v_lo, v_hi) = if s.regular {
            // The first pixel's first and last samples: the band is the same for every pixel.
            (s.v[0] as f64, s.v[s.per_pixel - 1] as f64)
        } else {
            s.v.iter()
                .filter(|v| !v.is_nan())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                    (a.min(v as f64), b.max(v as f64))
                })
        };
        let pixels = s.u.len() / s.per_pixel;
        let m = OUTLINE_MARGIN_PX;
        for (q, p) in quads.iter().enumerate() {
            let Some(cover) = &p.cover else { continue };
            let range = match &p.corners_px {
                Some(c) => match band_extent(c, v_lo - m, v_hi + m) {
                    None => continue,
                    Some(_) if !s.regular => 0..pixels,
                    Some((lo, hi)) => {
                        // Pixel x's samples lie within (x − ½, x + ½).
                        let first = (lo - m - 0.5).ceil().max(0.0);
                        let last = (hi + m + 0.5).floor().min(pixels as f64 - 1.0);
                        if first > last {
                            continue;
                        }
                        first as usize..last as usize + 1
                    }
                },
                None => 0..pixels,
            };
            // Where every sample surely hits, only the depth is compared (the same values).
            let sure = if s.regular {
                cover.sure_pixels(range.clone(), v_lo, v_hi)
            } else {
                range.start..range.start
            };
            let n = s.per_pixel;
            for (pixels, test) in [
                (range.start..sure.start, true),
                (sure.clone(), false),
                (sure.end..range.end, true),
            ] {
                let samples = pixels.start * n..pixels.end * n;
                let (u, v) = (&s.u[samples.clone()], &s.v[samples.clone()]);
                let (nearest, quad) = (&mut self.nearest[samples.clone()], &mut self.quad[samples]);
                // A sample without an ideal point (NaN) hits nothing: every comparison is false.
                if test {
                    cover_span(cover, q as u32, u, v, nearest, quad);
                } else {
                    cover_span_sure(cover, q as u32, u, v, nearest, quad);
                }
            }
        }
    }

    /// The row's pixel values: each pixel the mean of its samples, where the samples that see
    /// one quad share one texture lookup at their mean position and the pixel's footprint.
    #[inline(always)]
    pub(super) fn shade(
        &mut self,
        quads: &[Projected],
        background: f32,
        out: &mut [f32],
        gathers: bool,
    ) {
        self.pixel_quads();
        let s = &self.samples;
        let uniform = &self.uniform;
        let mut x = 0;
        while x < out.len() {
            let q = uniform[x];
            if s.regular && q != MIXED {
                // A run of pinhole pixels that each show one quad (or none) and only it.
                let end = uniform[x + 1..]
                    .iter()
                    .position(|&e| e != q)
                    .map_or(out.len(), |k| x + 1 + k);
                match quads.get(q as usize) {
                    Some(p) => shade_run(p, s.row as f32, x, &mut out[x..end], gathers),
                    None => out[x..end].fill(background),
                }
                x = end;
                continue;
            }
            out[x] = self.shade_pixel(quads, background, x);
            x += 1;
        }
    }

    /// Per pixel, the quad all its samples see ([`BACKGROUND`] for none), or [`MIXED`].
    #[inline(always)]
    fn pixel_quads(&mut self) {
        let n = self.samples.per_pixel;
        let pixels = self.uniform.iter_mut().zip(self.quad.chunks_exact(n));
        if n == 4 {
            // The default 2 × 2, without a loop of unknown length.
            // Two comparisons a pixel: (s0, s1) = (s2, s3) as 64 bits, and s0 = s1. Written as
            // three comparisons with s0, the compiler vectorised it with a transposition of
            // eight pixels' samples that cost more.
            for (u, c) in pixels {
                let pair = |a: u32, b: u32| u64::from(a) | u64::from(b) << 32;
                let same = (pair(c[0], c[1]) == pair(c[2], c[3])) & (c[0] == c[1]);
                *u = if same { c[0] } else { MIXED };
            }
        } else {
            for (u, c) in pixels {
                let same = c.iter().fold(true, |all, &q| all & (q == c[0]));
                *u = if same { c[0] } else { MIXED };
            }
        }
    }

    /// Pixel `x`: each quad it shows shaded once, at the mean of its samples there, weighted by
    /// their number.
    #[inline(always)]
    fn shade_pixel(&self, quads: &[Projected], background: f32, x: usize) -> f32 {
        let s = &self.samples;
        let n = s.per_pixel;
        let seen = &self.quad[x * n..(x + 1) * n];
        let mut acc = 0.0f32;
        for (j, &q) in seen.iter().enumerate() {
            if seen[..j].contains(&q) {
                continue; // counted with its first sample
            }
            let (mut count, mut u, mut v, mut stretch) = (0usize, 0.0, 0.0, 0.0);
            for (k, &other) in seen.iter().enumerate().skip(j) {
                if other == q {
                    let i = x * n + k;
                    count += 1;
                    (u, v) = (u + s.u[i] as f64, v + s.v[i] as f64);
                    stretch += s.stretch[i] as f64;
                }
            }
            let c = count as f64;
            let shaded = if q == BACKGROUND {
                background
            } else {
                quads[q as usize].shade(u / c, v / c, stretch / c)
            };
            acc += count as f32 * shaded;
        }
        acc / n as f32
    }
}

/// Pixels computed together: their texels and mip levels lane by lane (a loop the compiler
/// vectorises), then each pixel's texture lookups.
const LANES: usize = 8;

/// Pinhole pixels (`first`.., `row`), each of which shows the quad `p` and only it: the
/// texture at the pixel's centre, filtered at the pixel's footprint.
#[inline(always)]
fn shade_run(p: &Projected, row: f32, first: usize, out: &mut [f32], gathers: bool) {
    let Some(cover) = &p.cover else {
        return; // never hit, so never called for it
    };
    let g = &cover.g;
    let texture = &p.quad.texture;
    for (b, block) in out.chunks_mut(LANES).enumerate() {
        let x0 = (first + b * LANES) as f32;
        let (mut tx, mut ty, mut lod) = ([0.0f32; LANES], [0.0f32; LANES], [0.0f32; LANES]);
        for l in 0..LANES {
            let (u, v) = (x0 + l as f32, row);
            let hx = g[0][0] * u + g[0][1] * v + g[0][2];
            let hy = g[1][0] * u + g[1][1] * v + g[1][2];
            let inv_hz = 1.0 / (g[2][0] * u + g[2][1] * v + g[2][2]);
            (tx[l], ty[l]) = (hx * inv_hz, hy * inv_hz);
            // The Jacobian of the pixel → texel map: the texel steps of the two image axes.
            let dxu = (g[0][0] - tx[l] * g[2][0]) * inv_hz;
            let dyu = (g[1][0] - ty[l] * g[2][0]) * inv_hz;
            let dxv = (g[0][1] - tx[l] * g[2][1]) * inv_hz;
            let dyv = (g[1][1] - ty[l] * g[2][1]) * inv_hz;
            lod[l] = level_of_detail((dxu * dxu + dyu * dyu).max(dxv * dxv + dyv * dyv));
        }
        #[cfg(target_arch = "x86_64")]
        if gathers && block.len() == LANES {
            // SAFETY: `gathers` is set only where the CPU has AVX2.
            if let Some(v) = unsafe { trilinear_gathered(texture, &tx, &ty, &lod) } {
                block.copy_from_slice(&v);
                continue;
            }
        }
        for (l, value) in block.iter_mut().enumerate() {
            *value = texture.trilinear(tx[l], ty[l], lod[l]);
        }
    }
}

/// [`MipMap::trilinear`] of eight pixels whose mip levels have one integer part, in AVX2 with
/// their texels gathered ([`gather`]): the same operations in the same order, so the same
/// values bit for bit. `None` where the levels differ or a level is too large for 32-bit
/// indices (the caller then looks up pixel by pixel).
///
/// [`MipMap::trilinear`]: super::MipMap::trilinear
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn trilinear_gathered(
    texture: &super::MipMap,
    tx: &[f32; LANES],
    ty: &[f32; LANES],
    lod: &[f32; LANES],
) -> Option<[f32; LANES]> {
    use std::arch::x86_64::*;
    let zero = _mm256_setzero_ps();
    // As in `trilinear`: `max` first (NaN becomes 0), then the coarsest level.
    let lod = _mm256_min_ps(
        _mm256_max_ps(_mm256_loadu_ps(lod.as_ptr()), zero),
        _mm256_set1_ps(texture.coarsest()),
    );
    let l0 = _mm256_cvttps_epi32(lod);
    let first = _mm256_cvtsi256_si32(l0);
    let same = _mm256_cmpeq_epi32(l0, _mm256_set1_epi32(first));
    if _mm256_movemask_epi8(same) != -1 {
        return None;
    }
    let l0 = first as usize;
    let f = _mm256_sub_ps(lod, _mm256_cvtepi32_ps(_mm256_set1_epi32(first)));
    let (x, y) = (_mm256_loadu_ps(tx.as_ptr()), _mm256_loadu_ps(ty.as_ptr()));
    let s = f32::from_bits((127 - l0 as u32) << 23);
    let fine = bilinear_gathered(texture, l0, x, y, s)?;
    let mut out = [0.0f32; LANES];
    if l0 + 1 >= texture.levels.len() {
        _mm256_storeu_ps(out.as_mut_ptr(), fine);
        return Some(out);
    }
    let coarse = bilinear_gathered(texture, l0 + 1, x, y, 0.5 * s)?;
    let one = _mm256_set1_ps(1.0);
    let blend = _mm256_add_ps(
        _mm256_mul_ps(fine, _mm256_sub_ps(one, f)),
        _mm256_mul_ps(coarse, f),
    );
    // f = 0: the fine level alone, as `trilinear` returns it.
    let only_fine = _mm256_cmp_ps::<_CMP_EQ_OQ>(f, zero);
    _mm256_storeu_ps(out.as_mut_ptr(), _mm256_blendv_ps(blend, fine, only_fine));
    Some(out)
}

/// The bilinear lookups of eight pixels at level `l` (`s` = 2^-l), as [`bilinear`] makes them.
///
/// [`bilinear`]: super::bilinear
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn bilinear_gathered(
    texture: &super::MipMap,
    l: usize,
    x: std::arch::x86_64::__m256,
    y: std::arch::x86_64::__m256,
    s: f32,
) -> Option<std::arch::x86_64::__m256> {
    use std::arch::x86_64::*;
    let img = &texture.levels[l];
    if img.data.len() > i32::MAX as usize {
        return None;
    }
    let [last_x, last_y] = texture.last[l];
    let (s, half, zero) = (_mm256_set1_ps(s), _mm256_set1_ps(0.5), _mm256_setzero_ps());
    let x = _mm256_sub_ps(_mm256_mul_ps(x, s), half);
    let y = _mm256_sub_ps(_mm256_mul_ps(y, s), half);
    let (lx, ly) = (_mm256_set1_ps(last_x), _mm256_set1_ps(last_y));
    let x = _mm256_min_ps(_mm256_max_ps(x, zero), lx);
    let y = _mm256_min_ps(_mm256_max_ps(y, zero), ly);
    let (x0, y0) = (_mm256_cvttps_epi32(x), _mm256_cvttps_epi32(y));
    let fx = _mm256_sub_ps(x, _mm256_cvtepi32_ps(x0));
    let fy = _mm256_sub_ps(y, _mm256_cvtepi32_ps(y0));
    let width = _mm256_set1_epi32(img.width as i32);
    let one = _mm256_set1_epi32(1);
    let dx = _mm256_and_si256(_mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(x, lx)), one);
    let dy = _mm256_and_si256(
        _mm256_castps_si256(_mm256_cmp_ps::<_CMP_LT_OQ>(y, ly)),
        width,
    );
    let i = _mm256_add_epi32(_mm256_mullo_epi32(y0, width), x0);
    let base = img.data.as_ptr();
    // SAFETY (of the loads): x0 + dx ≤ width − 1 and y0 + dy/width ≤ height − 1, so every
    // index is inside the level's texels.
    let at = |k: __m256i| gather(base, k);
    let (a, b) = (at(i), at(_mm256_add_epi32(i, dx)));
    let i1 = _mm256_add_epi32(i, dy);
    let (c, d) = (at(i1), at(_mm256_add_epi32(i1, dx)));
    let top = _mm256_add_ps(a, _mm256_mul_ps(_mm256_sub_ps(b, a), fx));
    let bot = _mm256_add_ps(c, _mm256_mul_ps(_mm256_sub_ps(d, c), fx));
    Some(_mm256_add_ps(
        top,
        _mm256_mul_ps(_mm256_sub_ps(bot, top), fy),
    ))
}

/// The eight values of `base` at the indices `k`: the lanes of a gather, each loaded on its own.
/// On AMD Zen 1, where this was measured, that is faster than `vgatherdps`, which the CPU splits
/// into many micro-operations (BENCHMARKS.md).
///
/// # Safety
/// Every index must be inside the slice `base` points into.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn gather(base: *const f32, k: std::arch::x86_64::__m256i) -> std::arch::x86_64::__m256 {
    use std::arch::x86_64::*;
    let mut i = [0i32; LANES];
    _mm256_storeu_si256(i.as_mut_ptr().cast(), k);
    let at = |l: usize| *base.offset(i[l] as isize);
    _mm256_setr_ps(at(0), at(1), at(2), at(3), at(4), at(5), at(6), at(7))
}

/// The coverage test of one quad over a span of samples: where it is hit nearer than what the
/// samples saw so far, it becomes what they see.
#[inline(always)]
fn cover_span(cover: &Cover, q: u32, u: &[f32], v: &[f32], nearest: &mut [f32], quad: &mut [u32]) {
    for (((&u, &v), nearest), quad) in u.iter().zip(v).zip(nearest).zip(quad) {
        let d = cover.hit(u, v);
        let nearer = d > *nearest;
        *nearest = if nearer { d } else { *nearest };
        *quad = if nearer { q } else { *quad };
    }
}

/// [`cover_span`] over samples that all surely hit the quad ([`Cover::sure_pixels`]): the
/// hit's inverse depth without its tests, the same values.
#[inline(always)]
fn cover_span_sure(
    cover: &Cover,
    q: u32,
    u: &[f32],
    v: &[f32],
    nearest: &mut [f32],
    quad: &mut [u32],
) {
    for (((&u, &v), nearest), quad) in u.iter().zip(v).zip(nearest).zip(quad) {
        let d = cover.inverse_depth(u, v);
        let nearer = d > *nearest;
        *nearest = if nearer { d } else { *nearest };
        *quad = if nearer { q } else { *quad };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    /// The quads' coverage of a row of regular samples with every sample tested
    /// ([`Cover::hit`]), none skipped or taken as surely hit: what each sample sees.
    fn tested_coverage(row: &Row, quads: &[Projected]) -> Vec<u32> {
        let s = &row.samples;
        let mut seen = vec![BACKGROUND; s.u.len()];
        let mut nearest = vec![0.0f32; s.u.len()];
        for (q, p) in quads.iter().enumerate() {
            let Some(cover) = &p.cover else { continue };
            cover_span(cover, q as u32, &s.u, &s.v, &mut nearest, &mut seen);
        }
        seen
    }

    /// The surely hit spans change nothing: every sample sees what testing it against every
    /// quad finds, bit for bit, at 2 × 2 and 3 × 3 samples a pixel, from random poses (a quad
    /// reaching behind the camera among them); and those spans hold most of the samples.
    #[test]
    fn samples_taken_as_surely_hit_see_what_their_tests_find() {
        use super::super::tests::{random_pose, test_world};
        use super::super::{place_samples, project_quads, Camera};
        let world = test_world();
        let camera = Camera::seed();
        let mut rng = Rng::new(11);
        let (mut samples, mut sure) = (0usize, 0usize);
        for ss in [2, 3] {
            let mut row = Row::new(camera.width as usize, ss * ss);
            for _ in 0..12 {
                let pose = random_pose(&mut rng);
                let quads = project_quads(&world.quads, &pose, &camera);
                for y in (0..camera.height as usize).step_by(3) {
                    place_samples(&mut row.samples, y, ss, None, None);
                    row.cover(&quads);
                    assert_eq!(row.quad, tested_coverage(&row, &quads), "{pose:?} row {y}");
                    let s = &row.samples;
                    let band = (f64::from(s.v[0]), f64::from(s.v[ss * ss - 1]));
                    for p in &quads {
                        let Some(cover) = &p.cover else { continue };
                        let all = 0..camera.width as usize;
                        sure += cover.sure_pixels(all, band.0, band.1).len() * ss * ss;
                    }
                    samples += s.u.len();
                }
            }
        }
        assert!(2 * sure > samples, "{sure} of {samples} samples surely hit");
    }

    /// Per pixel, what its samples saw is one quad only when every sample saw it: with 2 × 2
    /// samples (the written-out comparison) and 3 × 3 (the general loop), on rows where pixels
    /// differ in one sample, in several, or not at all.
    #[test]
    fn a_pixel_shows_one_quad_only_when_all_its_samples_see_it() {
        let mut rng = Rng::new(3);
        for per_pixel in [4, 9] {
            let width = 257;
            let mut row = Row::new(width, per_pixel);
            for _ in 0..20 {
                for x in 0..width {
                    let first = [0, 1, 7, BACKGROUND][rng.below(4)];
                    let samples = &mut row.quad[x * per_pixel..(x + 1) * per_pixel];
                    samples.fill(first);
                    // Some pixels differ in one sample, anywhere; some are any mix of two
                    // quads (such as 0, 1, 0, 1).
                    match rng.below(4) {
                        0 => samples[rng.below(per_pixel)] = [2, 1, BACKGROUND][rng.below(3)],
                        1 => samples.iter_mut().for_each(|s| *s = rng.below(2) as u32),
                        _ => {}
                    }
                }
                row.pixel_quads();
                for x in 0..width {
                    let c = &row.quad[x * per_pixel..(x + 1) * per_pixel];
                    let expected = if c.iter().all(|&q| q == c[0]) {
                        c[0]
                    } else {
                        MIXED
                    };
                    assert_eq!(row.uniform[x], expected, "pixel {x} of {c:?}");
                }
            }
        }
    }
}
