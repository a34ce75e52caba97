//! The photometric alignment's inner loop (method §5, item 5; [`super::refine`]): the
//! template's residuals against the current image read by cubic convolution, summed over a
//! patch, in portable code and, chosen at run time, in AVX2, with the same results.

use super::simd::LANES;

/// Keys' cubic convolution (a = −½) as polynomials in the fraction t: the coefficients of t³,
/// t², t and 1 (rows) of the weights of the four taps around the point (columns), the point
/// lying at t past the second tap.
const CUBIC: [[f32; 4]; 4] = [
    [-0.5, 1.5, -1.5, 0.5],
    [1.0, -2.5, 2.0, -0.5],
    [-0.5, 0.0, 0.5, 0.0],
    [0.0, 1.0, 0.0, 0.0],
];

/// Keys' cubic weights of the four taps at fraction `t`, by Horner's rule.
#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn cubic_weights(t: f32) -> [f32; 4] {
    std::array::from_fn(|k| ((CUBIC[0][k] * t + CUBIC[1][k]) * t + CUBIC[2][k]) * t + CUBIC[3][k])
}

#[cfg(any(test, not(target_arch = "x86_64")))]
#[inline(always)]
fn cubic_sample_portable(taps: &[f32], width: usize, t: [f32; 2]) -> f32 {
    let (wx, wy) = (cubic_weights(t[0]), cubic_weights(t[1]));
    let row = |j: usize| -> &[f32] { &taps[j * width..][..4] };
    let (r0, r1, r2, r3) = (row(0), row(1), row(2), row(3));
    let column: [f32; 4] =
        std::array::from_fn(|k| wy[0] * r0[k] + wy[1] * r1[k] + wy[2] * r2[k] + wy[3] * r3[k]);
    column[0] * wx[0] + column[1] * wx[1] + column[2] * wx[2] + column[3] * wx[3]
}

/// The portable sample's arithmetic in the same order, four taps a row at a time (SSE, which
/// every x86-64 CPU has).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn cubic_sample_sse(taps: &[f32], width: usize, t: [f32; 2]) -> f32 {
    use std::arch::x86_64::*;
    assert!(taps.len() >= 3 * width + 4);
    // SAFETY: SSE is part of x86-64; every load reads 4 floats of `taps`, the last from
    // 3 · width, within the length asserted above; CUBIC's rows are 4 floats.
    unsafe {
        let horner = |t: f32| {
            let t = _mm_set1_ps(t);
            let mut w = _mm_loadu_ps(CUBIC[0].as_ptr());
            for c in &CUBIC[1..] {
                w = _mm_add_ps(_mm_mul_ps(w, t), _mm_loadu_ps(c.as_ptr()));
            }
            w
        };
        let (wx, wy) = (horner(t[0]), horner(t[1]));
        let row = |j: usize| _mm_loadu_ps(taps.as_ptr().add(j * width));
        let mut column = _mm_mul_ps(_mm_shuffle_ps::<0x00>(wy, wy), row(0));
        column = _mm_add_ps(column, _mm_mul_ps(_mm_shuffle_ps::<0x55>(wy, wy), row(1)));
        column = _mm_add_ps(column, _mm_mul_ps(_mm_shuffle_ps::<0xAA>(wy, wy), row(2)));
        column = _mm_add_ps(column, _mm_mul_ps(_mm_shuffle_ps::<0xFF>(wy, wy), row(3)));
        let p = _mm_mul_ps(column, wx);
        let s = _mm_add_ss(p, _mm_shuffle_ps::<0x55>(p, p));
        let s = _mm_add_ss(s, _mm_movehl_ps(p, p));
        _mm_cvtss_f32(_mm_add_ss(s, _mm_shuffle_ps::<0xFF>(p, p)))
    }
}

/// `img` (rows of `width` floats) by Keys' cubic convolution at the point whose top-left tap
/// (one column left of and one row above the pixel at its floor) is `first`, at fractions
/// `t` = (x, y) ∈ [0, 1)² past that pixel: Σⱼ wy[j] Σᵢ wx[i] img[first + j · width + i],
/// summed in the same order on every CPU.
#[inline(always)]
fn cubic_sample(img: &[f32], width: usize, first: usize, t: [f32; 2]) -> f32 {
    let taps = &img[first..first + 3 * width + 4];
    #[cfg(target_arch = "x86_64")]
    {
        cubic_sample_sse(taps, width, t)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        cubic_sample_portable(taps, width, t)
    }
}

/// A patch of the photometric alignment, sample by sample in lanes (a multiple of [`LANES`]
/// long, padded with zero weights): each sample's position in the image, relative to the pixel
/// `base` (a flat index), and the template's value, gradient and window weight there.
pub(crate) struct AlignmentPatch<'a> {
    /// Columns relative to `base`'s, each at least 1 when shifted (so that the cast is the
    /// floor and the tap left of it exists).
    pub x: &'a [f32],
    /// Rows relative to `base`'s, likewise.
    pub y: &'a [f32],
    /// The template's value.
    pub value: &'a [f32],
    /// The template's gradient, x.
    pub gx: &'a [f32],
    /// The template's gradient, y.
    pub gy: &'a [f32],
    /// The window weight.
    pub weight: &'a [f32],
    /// Flat index of the pixel the positions are relative to.
    pub base: usize,
}

/// Σ w r (g_x, g_y, A, 1) over `p`'s samples, r = img(q + shift) − gain · A − offset with
/// `model` = (gain, offset), the image read by [`cubic_sample`]: lane by lane in groups of
/// [`LANES`], in the same order on every CPU, then the lanes added in f64.
#[inline(always)]
fn residual_sums_portable(
    img: &[f32],
    width: usize,
    p: &AlignmentPatch,
    shift: [f32; 2],
    model: [f32; 2],
) -> [f64; 4] {
    let [gain, offset] = model;
    let mut sums = [[0f32; LANES]; 4];
    for g in 0..p.x.len() / LANES {
        let at = g * LANES;
        for l in at..at + LANES {
            let (qx, qy) = (p.x[l] + shift[0], p.y[l] + shift[1]);
            let (ix, iy) = (qx as usize, qy as usize);
            let first = p.base + (iy - 1) * width + ix - 1;
            let v = cubic_sample(img, width, first, [qx - ix as f32, qy - iy as f32]);
            let wr = p.weight[l] * (v - gain * p.value[l] - offset);
            sums[0][l - at] += wr * p.gx[l];
            sums[1][l - at] += wr * p.gy[l];
            sums[2][l - at] += wr * p.value[l];
            sums[3][l - at] += wr;
        }
    }
    sums.map(|s| s.iter().map(|&v| f64::from(v)).sum())
}

/// [`residual_sums_portable`] bit for bit, eight samples at once: each sample's four rows of
/// four taps read as 4-float loads (samples 0–3 in the low halves, 4–7 in the high) and
/// transposed, so that the weights and sums are eight-wide, in the portable order (no fused
/// multiply–add).
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn residual_sums_avx2(
    img: &[f32],
    width: usize,
    p: &AlignmentPatch,
    shift: [f32; 2],
    model: [f32; 2],
) -> [f64; 4] {
    use std::arch::x86_64::*;
    let n = p.x.len() / LANES * LANES;
    for v in [p.y, p.value, p.gx, p.gy, p.weight] {
        assert!(v.len() >= n);
    }
    // The largest first tap whose four rows of four lie in `img`.
    let last = img.len() as i64 - 3 * width as i64 - 4;
    assert!(last < i64::from(i32::MAX) && p.base < i32::MAX as usize);
    // SAFETY: AVX2 is the caller's guarantee. The lanes' loads read LANES floats at g · LANES
    // of vectors at least n long (asserted above). Every tap load reads 4 floats of `img` from
    // first + j · width, j ≤ 3, with 0 ≤ first ≤ last, checked per group below.
    unsafe {
        let lanes = |v: &[f32], g: usize| _mm256_loadu_ps(v.as_ptr().add(g * LANES));
        let horner = |t: __m256| -> [__m256; 4] {
            std::array::from_fn(|k| {
                let c = |r: usize| _mm256_set1_ps(CUBIC[r][k]);
                let w = _mm256_add_ps(_mm256_mul_ps(c(0), t), c(1));
                let w = _mm256_add_ps(_mm256_mul_ps(w, t), c(2));
                _mm256_add_ps(_mm256_mul_ps(w, t), c(3))
            })
        };
        let (sx, sy) = (_mm256_set1_ps(shift[0]), _mm256_set1_ps(shift[1]));
        let (gain, offset) = (_mm256_set1_ps(model[0]), _mm256_set1_ps(model[1]));
        let (w32, corner) = (
            _mm256_set1_epi32(width as i32),
            _mm256_set1_epi32(p.base as i32 - width as i32 - 1),
        );
        let (zero, last) = (_mm256_setzero_si256(), _mm256_set1_epi32(last as i32));
        let mut sums = [_mm256_setzero_ps(); 4];
        let base = img.as_ptr();
        for g in 0..n / LANES {
            let (qx, qy) = (
                _mm256_add_ps(lanes(p.x, g), sx),
                _mm256_add_ps(lanes(p.y, g), sy),
            );
            let (ix, iy) = (_mm256_cvttps_epi32(qx), _mm256_cvttps_epi32(qy));
            let (tx, ty) = (
                _mm256_sub_ps(qx, _mm256_cvtepi32_ps(ix)),
                _mm256_sub_ps(qy, _mm256_cvtepi32_ps(iy)),
            );
            let first = _mm256_add_epi32(corner, _mm256_add_epi32(_mm256_mullo_epi32(iy, w32), ix));
            let outside = _mm256_or_si256(
                _mm256_cmpgt_epi32(zero, first),
                _mm256_cmpgt_epi32(first, last),
            );
            assert!(
                _mm256_testz_si256(outside, outside) == 1,
                "a tap outside the image"
            );
            let mut at = [0i32; LANES];
            _mm256_storeu_si256(at.as_mut_ptr() as *mut __m256i, first);
            let (wx, wy) = (horner(tx), horner(ty));
            // Row j of every sample, as four vectors: the taps k = 0..3 of the eight samples.
            let row = |j: usize| -> [__m256; 4] {
                let r: [__m256; 4] = std::array::from_fn(|l| {
                    let low = _mm_loadu_ps(base.add(at[l] as usize + j * width));
                    let high = _mm_loadu_ps(base.add(at[l + 4] as usize + j * width));
                    _mm256_insertf128_ps(_mm256_castps128_ps256(low), high, 1)
                });
                let (t0, t1) = (
                    _mm256_unpacklo_ps(r[0], r[1]),
                    _mm256_unpackhi_ps(r[0], r[1]),
                );
                let (t2, t3) = (
                    _mm256_unpacklo_ps(r[2], r[3]),
                    _mm256_unpackhi_ps(r[2], r[3]),
                );
                [
                    _mm256_shuffle_ps::<0x44>(t0, t2),
                    _mm256_shuffle_ps::<0xEE>(t0, t2),
                    _mm256_shuffle_ps::<0x44>(t1, t3),
                    _mm256_shuffle_ps::<0xEE>(t1, t3),
                ]
            };
            let rows = [row(0), row(1), row(2), row(3)];
            // Written out: iterator adaptors here were left as calls, each clearing the upper
            // halves of the registers.
            let mul = |a, b| _mm256_mul_ps(a, b);
            let column: [__m256; 4] = std::array::from_fn(|k| {
                let c = _mm256_add_ps(mul(wy[0], rows[0][k]), mul(wy[1], rows[1][k]));
                let c = _mm256_add_ps(c, mul(wy[2], rows[2][k]));
                _mm256_add_ps(c, mul(wy[3], rows[3][k]))
            });
            let v = _mm256_add_ps(mul(column[0], wx[0]), mul(column[1], wx[1]));
            let v = _mm256_add_ps(v, mul(column[2], wx[2]));
            let v = _mm256_add_ps(v, mul(column[3], wx[3]));
            let value = lanes(p.value, g);
            let r = _mm256_sub_ps(_mm256_sub_ps(v, mul(gain, value)), offset);
            let wr = mul(lanes(p.weight, g), r);
            sums[0] = _mm256_add_ps(sums[0], mul(wr, lanes(p.gx, g)));
            sums[1] = _mm256_add_ps(sums[1], mul(wr, lanes(p.gy, g)));
            sums[2] = _mm256_add_ps(sums[2], mul(wr, value));
            sums[3] = _mm256_add_ps(sums[3], wr);
        }
        sums.map(|s| {
            let mut out = [0f32; LANES];
            _mm256_storeu_ps(out.as_mut_ptr(), s);
            out.iter().map(|&v| f64::from(v)).sum()
        })
    }
}

/// [`residual_sums_portable`], with AVX2 when the CPU has it (the same sums either way).
pub(crate) fn residual_sums(
    img: &[f32],
    width: usize,
    p: &AlignmentPatch,
    shift: [f32; 2],
    model: [f32; 2],
) -> [f64; 4] {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { residual_sums_avx2(img, width, p, shift, model) };
        }
    }
    residual_sums_portable(img, width, p, shift, model)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn alignment_sums_agree_between_builds() {
        let width = 41;
        let img: Vec<f32> = (0..width * 37)
            .map(|i| ((i * 7919) % 1013) as f32 / 1013.0)
            .collect();
        let n = 10 * LANES;
        let f = |k: usize, m: usize| ((k * m) % 101) as f32 / 101.0;
        let (x, y): (Vec<f32>, Vec<f32>) = (0..n)
            .map(|k| (2.0 + 25.0 * f(k, 37), 2.0 + 20.0 * f(k, 53)))
            .unzip();
        let [value, gx, gy, weight]: [Vec<f32>; 4] =
            [3, 7, 11, 13].map(|m| (0..n).map(|k| f(k, m) - 0.3).collect());
        let p = AlignmentPatch {
            x: &x,
            y: &y,
            value: &value,
            gx: &gx,
            gy: &gy,
            weight: &weight,
            base: 3 * width + 2,
        };
        for (shift, model) in [([0.0, 0.0], [1.0, 0.0]), ([-0.73, 1.21], [0.8, 0.05])] {
            let portable = residual_sums_portable(&img, width, &p, shift, model);
            assert!(portable.iter().all(|s| s.is_finite() && *s != 0.0));
            let dispatched = residual_sums(&img, width, &p, shift, model);
            assert_eq!(portable.map(f64::to_bits), dispatched.map(f64::to_bits));
        }
    }

    #[test]
    fn cubic_samples_agree_between_builds_and_reproduce_quadratics() {
        // Keys' kernel reproduces polynomials of degree 2 in each axis exactly.
        let width = 7;
        let f = |x: f32, y: f32| {
            0.3 + 0.02 * x - 0.05 * y + 0.01 * x * x - 0.004 * x * y + 0.006 * y * y * x / 3.0
        };
        let img: Vec<f32> = (0..width * 6)
            .map(|i| f((i % width) as f32, (i / width) as f32))
            .collect();
        let mut worst: f32 = 0.0;
        for k in 0..200 {
            let t = [(k % 20) as f32 / 20.0, (k / 20) as f32 / 10.0 + 0.013];
            for (cx, cy) in [(1usize, 1usize), (2, 1), (3, 2)] {
                let first = (cy - 1) * width + cx - 1;
                let taps = &img[first..first + 3 * width + 4];
                let v = cubic_sample(&img, width, first, t);
                assert_eq!(v.to_bits(), cubic_sample_portable(taps, width, t).to_bits());
                worst = worst.max((v - f(cx as f32 + t[0], cy as f32 + t[1])).abs());
            }
        }
        assert!(worst < 2e-6, "{worst}");
    }
}
