//! Inner loops of the front end, written so that the compiler vectorises them, and compiled
//! twice on x86-64: for the baseline and, chosen at run time when the CPU has it, for AVX2.
//! The results are the same either way (no fused multiply–add is used).

/// Defines `fn $name(args) -> ret` (of the visibility given) that dispatches to an AVX2 build of `$imp` when available.
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($a:ident: $t:ty),*) $(-> $r:ty)? => $imp:ident / $avx:ident) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx($($a: $t),*) $(-> $r)? {
            $imp($($a),*)
        }

        $(#[$m])*
        $vis fn $name($($a: $t),*) $(-> $r)? {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU supports AVX2, checked just above.
                    return unsafe { $avx($($a),*) };
                }
            }
            $imp($($a),*)
        }
    };
}
/// The renderer's rows are built the same way.
pub(crate) use multiversion;

#[inline(always)]
fn conv_row_impl(out: &mut [f32], padded: &[f32], k: &[f32]) {
    let r = k.len() / 2;
    let w = out.len();
    let kc = k[r];
    for (o, &v) in out.iter_mut().zip(&padded[r..r + w]) {
        *o = kc * v;
    }
    for t in 1..=r {
        let kt = k[r + t];
        let left = &padded[r - t..r - t + w];
        let right = &padded[r + t..r + t + w];
        for ((o, &a), &b) in out.iter_mut().zip(left).zip(right) {
            *o += kt * (a + b);
        }
    }
}

multiversion! {
    /// `out[x] = Σ_t k[t] · padded[x + t]` for a symmetric kernel `k` of odd length 2r + 1, with
    /// `padded.len() == out.len() + 2r`.
    pub fn conv_row(out: &mut [f32], padded: &[f32], k: &[f32]) => conv_row_impl / conv_row_avx2
}

#[inline(always)]
fn axpy_pair_impl(out: &mut [f32], k: f32, a: &[f32], b: &[f32]) {
    for ((o, &x), &y) in out.iter_mut().zip(a).zip(b) {
        *o += k * (x + y);
    }
}

multiversion! {
    /// out += k · (a + b), elementwise.
    pub fn axpy_pair(out: &mut [f32], k: f32, a: &[f32], b: &[f32]) => axpy_pair_impl / axpy_pair_avx2
}

#[inline(always)]
fn scale_into_impl(out: &mut [f32], k: f32, a: &[f32]) {
    for (o, &x) in out.iter_mut().zip(a) {
        *o = k * x;
    }
}

multiversion! {
    /// out = k · a, elementwise.
    pub fn scale_into(out: &mut [f32], k: f32, a: &[f32]) => scale_into_impl / scale_into_avx2
}

/// atan2 with a minimax polynomial, |error| < 3e-5 rad, in (−π, π]; branch-free so that loops
/// over it vectorise.
#[inline(always)]
pub fn fast_atan2(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, PI};
    let ax = x.abs();
    let ay = y.abs();
    let mn = ax.min(ay);
    let mx = ax.max(ay);
    let z = mn / (mx + 1e-30);
    let z2 = z * z;
    let mut a = z
        * (0.999_977_26
            + z2 * (-0.332_623_47
                + z2 * (0.193_543_46
                    + z2 * (-0.116_432_87 + z2 * (0.052_653_32 - 0.011_721_2 * z2)))));
    a = if ay > ax { FRAC_PI_2 - a } else { a };
    a = if x < 0.0 { PI - a } else { a };
    if y < 0.0 {
        -a
    } else {
        a
    }
}

#[inline(always)]
fn gradient_row_impl(mag: &mut [f32], ori: &mut [f32], up: &[f32], row: &[f32], dn: &[f32]) {
    let w = row.len();
    for x in 1..w - 1 {
        let dx = row[x + 1] - row[x - 1];
        let dy = dn[x] - up[x];
        mag[x] = (dx * dx + dy * dy).sqrt();
        ori[x] = fast_atan2(dy, dx);
    }
}

multiversion! {
    /// Central-difference gradient magnitude and orientation atan2(dy, dx) of one row (y down),
    /// given the rows above and below; the first and last entries are left untouched.
    pub fn gradient_row(mag: &mut [f32], ori: &mut [f32], up: &[f32], row: &[f32], dn: &[f32]) => gradient_row_impl / gradient_row_avx2
}

/// The rows above, at and below a row of one image.
pub type RowTriple<'a> = [&'a [f32]; 3];

#[inline(always)]
fn extremum_flags_row_impl(
    flags: &mut [u8],
    prev: RowTriple,
    cur: RowTriple,
    next: RowTriple,
    threshold: f32,
) {
    let n = flags.len();
    // Column x of the output is column x + 1 of the rows; its 3 × 3 window starts at x.
    let rows = [
        prev[0], prev[1], prev[2], cur[0], cur[1], cur[2], next[0], next[1], next[2],
    ];
    let cols: [[&[f32]; 3]; 9] = rows.map(|r| [&r[..n], &r[1..n + 1], &r[2..n + 2]]);
    let centre = &cur[1][1..n + 1];
    for x in 0..n {
        let mut hi = centre[x];
        let mut lo = hi;
        for r in &cols {
            for c in r {
                let v = c[x];
                hi = if v > hi { v } else { hi };
                lo = if v < lo { v } else { lo };
            }
        }
        let v = centre[x];
        flags[x] = ((v > threshold && v >= hi) || (v < -threshold && v <= lo)) as u8;
    }
}

multiversion! {
    /// For each pixel of a DoG row, 1 when it exceeds `threshold` in magnitude and is a maximum
    /// (positive) or minimum (negative) of its 3 × 3 × 3 neighbourhood, ties included, else 0.
    /// `flags[x]` is column x + 1 of the rows, which are `flags.len() + 2` long.
    pub fn extremum_flags_row(flags: &mut [u8], prev: RowTriple, cur: RowTriple, next: RowTriple, threshold: f32) => extremum_flags_row_impl / extremum_flags_row_avx2
}

/// Bins of the orientation histogram (method §5.1).
pub const ORIENTATION_BINS: usize = 36;

#[inline(always)]
fn orientation_samples_row_impl(
    bins: &mut [u32],
    weights: &mut [f32],
    ori: &[f32],
    mag: &[f32],
    wy: f32,
    wcol: &[f32],
) {
    let n = bins.len();
    let (weights, ori, mag, wcol) = (&mut weights[..n], &ori[..n], &mag[..n], &wcol[..n]);
    let nb = ORIENTATION_BINS as f32;
    let bin_per_rad = nb / std::f32::consts::TAU;
    for k in 0..n {
        // ori ∈ [−π, π], so ori · bins/rad + n + 0.5 ∈ [n/2, 3n/2 + 1): positive, and its
        // truncation rounds ori · bins/rad to the nearest bin, n too many.
        // SAFETY: the value is finite and between 18 and 55, inside i32's range.
        let b = unsafe { (ori[k] * bin_per_rad + nb + 0.5).to_int_unchecked::<i32>() };
        bins[k] = b as u32;
        weights[k] = wy * wcol[k] * mag[k];
    }
}

multiversion! {
    /// One row of a keypoint's orientation window: each pixel's histogram bin plus
    /// `ORIENTATION_BINS` (reduce it modulo the bins) and its gradient magnitude times the
    /// Gaussian window `wy · wcol`; as many as `bins` is long.
    pub fn orientation_samples_row(bins: &mut [u32], weights: &mut [f32], ori: &[f32], mag: &[f32], wy: f32, wcol: &[f32]) => orientation_samples_row_impl / orientation_samples_row_avx2
}

/// The rotated frame of a SIFT descriptor (method §5.1): the cosine and sine of the keypoint's
/// angle over the cell width, and the angle.
#[derive(Debug, Clone, Copy)]
pub struct DescriptorFrame {
    /// cos θ / cell width.
    pub cos_t: f32,
    /// sin θ / cell width.
    pub sin_t: f32,
    /// The keypoint's angle θ, radians.
    pub angle: f32,
}

/// Where one row of a descriptor's window falls, per pixel: the weights of the 2 × 2 cells
/// whose centres surround it (gradient magnitude times the Gaussian window times the spatial
/// interpolation; 0 outside the cells), its fraction between its two orientation bins, and
/// where in the [`AnchorHistogram`] its block for each of them is.
pub struct DescriptorSamples<'a> {
    /// Block index for bin o0 and for bin o0 + 1 (mod n).
    pub at: [&'a mut [u32]; 2],
    /// Fraction towards bin o0 + 1.
    pub fo: &'a mut [f32],
    /// Weights of cells (r0, c0), (r0, c0 + 1), (r0 + 1, c0), (r0 + 1, c0 + 1).
    pub corner: &'a mut [[f32; 4]],
}

/// One row of a descriptor's window: its offset `i` from the keypoint, its first column `j0`,
/// its Gaussian weight `wi`, and from `j0` on the gradient magnitudes, orientations and the
/// columns' Gaussian weights.
pub struct DescriptorRow<'a> {
    /// Row offset from the keypoint, pixels.
    pub i: f32,
    /// Column offset of the first sample.
    pub j0: i64,
    /// How many samples are real; those after them get weight 0.
    pub valid: usize,
    /// Gaussian weight of the row.
    pub wi: f32,
    /// Gradient magnitudes.
    pub mag: &'a [f32],
    /// Gradient orientations.
    pub ori: &'a [f32],
    /// Gaussian weights of the columns.
    pub wcol: &'a [f32],
}

#[inline(always)]
fn descriptor_samples_row_impl(
    out: &mut DescriptorSamples,
    f: &DescriptorFrame,
    row: &DescriptorRow,
) {
    let DescriptorRow {
        i,
        j0,
        valid,
        wi,
        mag,
        ori,
        wcol,
    } = *row;
    let n = out.fo.len();
    let (d, nb) = (DESCRIPTOR_CELLS as f32, CELL_BINS as f32);
    let half = d / 2.0 - 0.5;
    let bins_per_rad = nb / std::f32::consts::TAU;
    let (mag, ori, wcol) = (&mag[..n], &ori[..n], &wcol[..n]);
    let [at0, at1] = &mut out.at;
    let (at0, at1) = (&mut at0[..n], &mut at1[..n]);
    let (fo_out, corner) = (&mut out.fo[..n], &mut out.corner[..n]);
    // i32 counters: their conversion to f32 vectorises (i64's does not on AVX2).
    let (j0, valid) = (j0 as i32, valid as i32);
    for k in 0..n {
        let j = (j0 + k as i32) as f32;
        // Offset (j, i) in the keypoint's rotated frame, in cell units.
        let c_rot = j * f.cos_t + i * f.sin_t;
        let r_rot = -j * f.sin_t + i * f.cos_t;
        let rbin = r_rot + half;
        let cbin = c_rot + half;
        let inside = rbin > -1.0 && rbin < d && cbin > -1.0 && cbin < d;
        let m = mag[k] * wi * wcol[k];
        let m = if inside && (k as i32) < valid { m } else { 0.0 };
        // ori − angle ∈ (−2π, 2π): one wrap brings the bin into [0, n].
        let mut obin = (ori[k] - f.angle) * bins_per_rad;
        obin = if obin < 0.0 { obin + nb } else { obin };
        obin = if obin >= nb { obin - nb } else { obin };
        // rbin, cbin > −1: truncating rbin + 1 is its floor + 1, the padded cell index.
        // (min: rbin + 1 may round up to d + 1 in f32 when rbin is just below d.) Outside the
        // cells the anchor is clamped and the weights 0.
        // SAFETY (the three conversions): the values are finite and far inside i32's range —
        // |rbin|, |cbin| ≤ radius / cell width + d, obin ∈ [0, n] — so truncation is defined;
        // the unchecked form vectorises where `as` (saturating) does not.
        let (r0, c0, o0) = unsafe {
            (
                (rbin + 1.0).to_int_unchecked::<i32>(),
                (cbin + 1.0).to_int_unchecked::<i32>(),
                obin.to_int_unchecked::<i32>(),
            )
        };
        let r0 = r0.clamp(0, DESCRIPTOR_CELLS as i32);
        let c0 = c0.clamp(0, DESCRIPTOR_CELLS as i32);
        let (fr, fc) = (rbin + 1.0 - r0 as f32, cbin + 1.0 - c0 as f32);
        // obin = n (rounding) is bin n − 1 with all of its weight on the next, bin 0.
        let o0 = o0.min(CELL_BINS as i32 - 1);
        fo_out[k] = obin - o0 as f32;
        let o1 = (o0 + 1) % CELL_BINS as i32;
        let block = (r0 * ANCHOR_SIDE as i32 + c0) as u32 * 4 + (k as u32 % 2) * ANCHOR_COPY as u32;
        at0[k] = block + (o0 as u32) * ANCHOR_PLANE as u32;
        at1[k] = block + (o1 as u32) * ANCHOR_PLANE as u32;
        let v_r1 = m * fr;
        let v_r0 = m - v_r1;
        let (w11, w01) = (v_r1 * fc, v_r0 * fc);
        corner[k] = [v_r0 - w01, w01, v_r1 - w11, w11];
    }
}

multiversion! {
    /// One row of a descriptor's samples, as many as `out.weight` is long.
    pub fn descriptor_samples_row(out: &mut DescriptorSamples, f: &DescriptorFrame, row: &DescriptorRow) => descriptor_samples_row_impl / descriptor_samples_row_avx2
}

/// f32 lanes of an AVX2 vector: buffers padded to a multiple of it leave no scalar remainder.
pub const LANES: usize = 8;

/// Asks the CPU to bring `data`'s cache lines towards L1 (a hint; no effect on results).
#[inline(always)]
pub fn prefetch(data: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    for line in data.chunks(16) {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        // SAFETY: SSE is part of x86_64; a prefetch reads nothing and faults on no address.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(line.as_ptr() as *const i8) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}

/// Orientation bins of a descriptor cell, n.
pub const CELL_BINS: usize = 8;

/// Cells per side of the descriptor, d.
pub const DESCRIPTOR_CELLS: usize = 4;
/// Anchors per side: the padded index (0 ..= d) of the first of a sample's two cell rows (and
/// columns).
const ANCHOR_SIDE: usize = DESCRIPTOR_CELLS + 1;
/// One orientation bin's blocks: four sums (one per cell of the 2 × 2) per anchor.
const ANCHOR_PLANE: usize = ANCHOR_SIDE * ANCHOR_SIDE * 4;
/// One copy of the histogram; consecutive samples alternate between two (a sample's
/// read-modify-write then waits on the one two samples back, not on the last).
const ANCHOR_COPY: usize = CELL_BINS * ANCHOR_PLANE;

/// A descriptor's histogram as its samples fill it: per orientation bin and anchor (the 2 × 2
/// cells a sample's interpolation reaches), the sums for those four cells. A sample so adds
/// two blocks of four, one per orientation bin; [`AnchorHistogram::fold`] gives the cells.
pub struct AnchorHistogram([f32; 2 * ANCHOR_COPY]);

impl Default for AnchorHistogram {
    fn default() -> Self {
        AnchorHistogram([0.0; 2 * ANCHOR_COPY])
    }
}

impl AnchorHistogram {
    /// The d × d × n histogram, cell-major then orientation: cell (r, c) gathers its share
    /// from the four anchors whose 2 × 2 cells include it.
    pub fn fold(&self) -> [f32; DESCRIPTOR_CELLS * DESCRIPTOR_CELLS * CELL_BINS] {
        let mut out = [0.0; DESCRIPTOR_CELLS * DESCRIPTOR_CELLS * CELL_BINS];
        let h = &self.0;
        for r in 0..DESCRIPTOR_CELLS {
            for c in 0..DESCRIPTOR_CELLS {
                // Padded (r + 1, c + 1) is corner 0 of anchor (r + 1, c + 1), corner 1 of
                // (r + 1, c), corner 2 of (r, c + 1) and corner 3 of (r, c).
                let anchor = |ar: usize, ac: usize| (ar * ANCHOR_SIDE + ac) * 4;
                let parts = [
                    anchor(r + 1, c + 1),
                    anchor(r + 1, c) + 1,
                    anchor(r, c + 1) + 2,
                    anchor(r, c) + 3,
                ];
                for o in 0..CELL_BINS {
                    let mut v = 0.0;
                    for copy in 0..2 {
                        for p in parts {
                            v += h[copy * ANCHOR_COPY + o * ANCHOR_PLANE + p];
                        }
                    }
                    out[(r * DESCRIPTOR_CELLS + c) * CELL_BINS + o] = v;
                }
            }
        }
        out
    }
}

#[inline(always)]
fn descriptor_scatter_impl(hist: &mut AnchorHistogram, s: &DescriptorSamples) {
    let n = s.fo.len();
    let [at0, at1] = &s.at;
    let (at0, at1, fo, corner) = (&at0[..n], &at1[..n], &s.fo[..n], &s.corner[..n]);
    for k in 0..n {
        let f1 = fo[k];
        let f0 = 1.0 - f1;
        for (at, f) in [(at0[k], f0), (at1[k], f1)] {
            let block: &mut [f32; 4] = (&mut hist.0[at as usize..at as usize + 4])
                .try_into()
                .expect("a block of four");
            for (b, w) in block.iter_mut().zip(corner[k]) {
                *b += w * f;
            }
        }
    }
}

multiversion! {
    /// Adds a row of samples into a descriptor's histogram.
    pub fn descriptor_scatter(hist: &mut AnchorHistogram, s: &DescriptorSamples) => descriptor_scatter_impl / descriptor_scatter_avx2
}

/// Scale of the quantised descriptors: a unit descriptor's values times this, rounded, fit in
/// i16, and the dot product of two of them in i32 (|a·b| ≤ 1, so |Σ| ≤ 32767² + rounding).
pub const QUANTISED_ONE: f32 = 32767.0;

/// A descriptor quantised to i16 for matching, `round(v · QUANTISED_ONE / max(‖v‖, 1))`:
/// scaled down if longer than unit length, so that no dot product can overflow.
pub type Quantised = [i16; 128];

/// The quantised form of a descriptor (see [`Quantised`]).
pub fn quantise(v: &[f32; 128]) -> Quantised {
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    let scale = QUANTISED_ONE / norm.max(1.0);
    // |x · scale| ≤ QUANTISED_ONE: in range; NaN (a broken descriptor) becomes 0.
    v.map(|x| {
        let y = x * scale;
        (if y < 0.0 { y - 0.5 } else { y + 0.5 }) as i16
    })
}

#[inline(always)]
fn dot_i16(a: &Quantised, b: &Quantised) -> i32 {
    // Exact in i32 (see QUANTISED_ONE), so every order of summation gives the same value.
    a.iter().zip(b).map(|(&x, &y)| x as i32 * y as i32).sum()
}

/// (index of the largest, largest, second largest) of `dot` over the rows of `set`.
#[inline(always)]
fn best_two_by(set: &[Quantised], dot: impl Fn(&Quantised) -> i32) -> (usize, i32, i32) {
    let (mut bi, mut b1, mut b2) = (usize::MAX, i32::MIN, i32::MIN);
    for (i, d) in set.iter().enumerate() {
        let v = dot(d);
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

fn best_two_quantised_portable(q: &Quantised, set: &[Quantised]) -> (usize, i32, i32) {
    best_two_by(set, |d| dot_i16(q, d))
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn best_two_quantised_avx2(q: &Quantised, set: &[Quantised]) -> (usize, i32, i32) {
    use std::arch::x86_64::*;
    // SAFETY: every load reads 16 of a descriptor's 128 i16 (8 loads each, unaligned loads).
    let load = |d: &Quantised, c: usize| unsafe {
        _mm256_loadu_si256(d.as_ptr().add(16 * c) as *const __m256i)
    };
    let qv: [__m256i; 8] = std::array::from_fn(|c| load(q, c));
    best_two_by(set, |d| {
        let mut acc = _mm256_madd_epi16(qv[0], load(d, 0));
        for (c, qc) in qv.iter().enumerate().skip(1) {
            acc = _mm256_add_epi32(acc, _mm256_madd_epi16(*qc, load(d, c)));
        }
        let s = _mm_add_epi32(
            _mm256_castsi256_si128(acc),
            _mm256_extracti128_si256(acc, 1),
        );
        let s = _mm_add_epi32(s, _mm_shuffle_epi32(s, 0b01_00_11_10));
        let s = _mm_add_epi32(s, _mm_shuffle_epi32(s, 0b10_11_00_01));
        _mm_cvtsi128_si32(s)
    })
}

/// The largest and second-largest dot products of quantised `q` with the rows of `set`, in
/// units of `QUANTISED_ONE²`: (index of the largest, largest, second; `usize::MAX` and
/// `i32::MIN` where there are none). Integer arithmetic, so the AVX2 build and the portable
/// one agree exactly.
pub fn best_two_quantised(q: &Quantised, set: &[Quantised]) -> (usize, i32, i32) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { best_two_quantised_avx2(q, set) };
        }
    }
    best_two_quantised_portable(q, set)
}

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

    #[test]
    fn dispatch_and_baseline_agree() {
        let k = [0.1f32, 0.2, 0.4, 0.2, 0.1];
        let padded: Vec<f32> = (0..37).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut a = vec![0.0; 33];
        let mut b = vec![0.0; 33];
        conv_row(&mut a, &padded, &k);
        conv_row_impl(&mut b, &padded, &k);
        assert_eq!(a, b);
        for x in 0..33 {
            let direct: f32 = (0..5).map(|t| k[t] * padded[x + t]).sum();
            assert!((a[x] - direct).abs() < 1e-6);
        }
    }

    #[test]
    fn quantised_search_agrees_between_builds_and_with_floats() {
        let unit = |j: usize| -> [f32; 128] {
            let v: [f32; 128] = std::array::from_fn(|i| ((i * 7 + j * 13) % 29) as f32 + 0.1);
            let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
            v.map(|x| x / n)
        };
        let set: Vec<[f32; 128]> = (0..29).map(unit).collect();
        let qset: Vec<Quantised> = set.iter().map(quantise).collect();
        for j in [0, 7, 28] {
            let q = quantise(&set[j]);
            let fast = best_two_quantised(&q, &qset);
            assert_eq!(fast, best_two_quantised_portable(&q, &qset));
            assert_eq!(fast.0, j, "a descriptor's nearest is itself");
            let one = QUANTISED_ONE * QUANTISED_ONE;
            // Rounding moves a dot product by at most ½ (‖a‖₁ + ‖b‖₁) / QUANTISED_ONE ≤ √128 /
            // 32767 ≈ 3.5 · 10⁻⁴ (plus 128 / 4 in QUANTISED_ONE² units).
            let bound = 3.5e-4;
            assert!((fast.1 as f32 / one - 1.0).abs() < bound, "{}", fast.1);
            // The second: within the same bound of the float search's.
            let second = set
                .iter()
                .enumerate()
                .filter(|&(i, _)| i != j)
                .map(|(_, d)| d.iter().zip(&set[j]).map(|(a, b)| a * b).sum::<f32>())
                .fold(f32::NEG_INFINITY, f32::max);
            assert!(
                (fast.2 as f32 / one - second).abs() < 1e-4,
                "{} {second}",
                fast.2
            );
        }
        // Sets of every length from 0 to 41, with repeated rows (ties): the AVX2 search gives
        // the portable one's index, largest and second exactly.
        for len in 0..=41 {
            let rows: Vec<Quantised> = (0..len).map(|i| qset[(i * 5) % 11]).collect();
            for j in [0, 3, 10, 20] {
                let q = qset[j];
                assert_eq!(
                    best_two_quantised(&q, &rows),
                    best_two_quantised_portable(&q, &rows),
                    "length {len}, query {j}"
                );
            }
        }
        // Longer than unit, or broken: scaled into range, no overflow, NaN to 0.
        let long = quantise(&[1000.0; 128]);
        assert!(long.iter().all(|&v| v > 0 && v as f32 <= QUANTISED_ONE));
        let (_, d, _) = best_two_quantised(&long, &[long]);
        assert!(d > 0);
        assert_eq!(quantise(&[f32::NAN; 128]), [0; 128]);
        assert_eq!(
            best_two_quantised(&long, &[]),
            (usize::MAX, i32::MIN, i32::MIN)
        );
    }

    #[test]
    fn extremum_flags_match_a_direct_neighbour_test() {
        // Values on a coarse grid so that ties occur, both signs.
        let (w, h) = (29, 3);
        let img = |seed: usize| -> Vec<f32> {
            (0..w * h)
                .map(|i| (((i * 7919 + seed * 104_729) % 13) as f32 - 6.0) * 0.01)
                .collect()
        };
        let (p, c, n) = (img(1), img(2), img(3));
        let rows = |v: &[f32]| -> [Vec<f32>; 3] {
            std::array::from_fn(|y| v[y * w..(y + 1) * w].to_vec())
        };
        let (pt, ct, nt) = (rows(&p), rows(&c), rows(&n));
        for threshold in [0.0, 0.025] {
            let mut flags = vec![9u8; w - 2];
            extremum_flags_row(
                &mut flags,
                [&pt[0], &pt[1], &pt[2]],
                [&ct[0], &ct[1], &ct[2]],
                [&nt[0], &nt[1], &nt[2]],
                threshold,
            );
            let mut base = vec![9u8; w - 2];
            extremum_flags_row_impl(
                &mut base,
                [&pt[0], &pt[1], &pt[2]],
                [&ct[0], &ct[1], &ct[2]],
                [&nt[0], &nt[1], &nt[2]],
                threshold,
            );
            assert_eq!(flags, base);
            let mut found = 0;
            for x in 1..w - 1 {
                let v = c[w + x];
                let neighbours = (0..3).flat_map(|dy| (0..3).map(move |dx| (dy, dx)));
                let mut is_max = v > threshold;
                let mut is_min = v < -threshold;
                for (dy, dx) in neighbours {
                    let j = dy * w + x + dx - 1;
                    for (img, centre) in [(&p, false), (&c, true), (&n, false)] {
                        if centre && j == w + x {
                            continue;
                        }
                        is_max &= v >= img[j];
                        is_min &= v <= img[j];
                    }
                }
                assert_eq!(flags[x - 1], (is_max || is_min) as u8, "x {x}");
                found += flags[x - 1] as usize;
            }
            assert!(
                found > 0 && found < w - 2,
                "{found} extrema: the test needs both kinds at threshold {threshold}"
            );
        }
    }

    #[test]
    fn window_samples_agree_between_builds_and_stay_in_range() {
        let n = 23;
        let ori: Vec<f32> = (0..n)
            .map(|k| -std::f32::consts::PI + 0.2731 * k as f32)
            .collect();
        let mag: Vec<f32> = (0..n).map(|k| 0.01 * (k % 7) as f32).collect();
        let wcol: Vec<f32> = (0..n).map(|k| (-0.01 * (k * k) as f32).exp()).collect();
        let (mut b1, mut w1) = (vec![0u32; n], vec![0.0f32; n]);
        let (mut b2, mut w2) = (vec![0u32; n], vec![0.0f32; n]);
        orientation_samples_row(&mut b1, &mut w1, &ori, &mag, 0.7, &wcol);
        orientation_samples_row_impl(&mut b2, &mut w2, &ori, &mag, 0.7, &wcol);
        assert_eq!((&b1, &w1), (&b2, &w2));
        for k in 0..n {
            // The nearest bin centre to the orientation, modulo the bins.
            let want = (ori[k] / std::f32::consts::TAU * 36.0)
                .round()
                .rem_euclid(36.0) as u32;
            assert_eq!(b1[k] % 36, want, "{k}");
        }
        let f = DescriptorFrame {
            cos_t: 0.8 / 5.0,
            sin_t: 0.6 / 5.0,
            angle: 0.6435,
        };
        let valid = 21;
        let row = DescriptorRow {
            i: -4.0,
            j0: -11,
            valid,
            wi: 0.9,
            mag: &mag,
            ori: &ori,
            wcol: &wcol,
        };
        let run = |avx: bool| {
            let (mut at0, mut at1, mut fo) = ([0u32; 23], [0u32; 23], [0.0f32; 23]);
            let mut corner = [[0.0f32; 4]; 23];
            let mut out = DescriptorSamples {
                at: [&mut at0, &mut at1],
                fo: &mut fo,
                corner: &mut corner,
            };
            if avx {
                descriptor_samples_row(&mut out, &f, &row);
            } else {
                descriptor_samples_row_impl(&mut out, &f, &row);
            }
            (at0, at1, fo, corner)
        };
        let (at0, at1, fo, corner) = run(true);
        assert_eq!((at0, at1, fo, corner), run(false));
        let inside = corner
            .iter()
            .filter(|c| c.iter().sum::<f32>() > 0.0)
            .count();
        assert!(
            inside > 0 && inside < valid,
            "{inside} of {valid} samples inside the cells"
        );
        for k in 0..n {
            if k >= valid {
                assert_eq!(corner[k], [0.0; 4], "sample {k} is past the valid ones");
            }
            for at in [at0[k], at1[k]] {
                assert!(at as usize + 4 <= 2 * ANCHOR_COPY, "block {at} outside");
            }
            // The two blocks are one anchor in neighbouring orientation planes.
            let plane = |at: u32| (at as usize % ANCHOR_COPY) / ANCHOR_PLANE;
            assert_eq!((plane(at0[k]) + 1) % CELL_BINS, plane(at1[k]));
            assert_eq!(
                at0[k] as usize % ANCHOR_PLANE,
                at1[k] as usize % ANCHOR_PLANE
            );
            assert!((0.0..=1.0).contains(&fo[k]), "fraction {}", fo[k]);
            assert!(
                corner[k].iter().all(|&c| c >= 0.0),
                "weights {:?}",
                corner[k]
            );
        }
    }

    #[test]
    fn fast_atan2_is_accurate() {
        for i in 0..4000 {
            let a = i as f32 * 0.00157 - 3.1;
            let (s, c) = a.sin_cos();
            for r in [0.001f32, 1.0, 250.0] {
                let e = fast_atan2(r * s, r * c) - (r * s).atan2(r * c);
                let e = (e + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU)
                    - std::f32::consts::PI;
                assert!(e.abs() < 3e-5, "{a} {e}");
            }
        }
        assert_eq!(fast_atan2(0.0, 0.0), 0.0);
    }
}
