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

/// Pixels a convolution keeps in registers at once: four AVX2 vectors (a row's rest in one, then
/// pixel by pixel).
const CONV_BLOCK: usize = 32;

/// `acc[l] = kc · centre[l] + Σ_t k_t · (lo_t[l] + hi_t[l])`, the taps added in order t = 1, 2, …
/// (`taps(t)` gives k_t and the two slices): the one order of operations of both passes, so
/// that a block and the remainder, and every build, give the same bits.
#[inline(always)]
fn conv_block<'a, const N: usize, F: Fn(usize) -> (f32, &'a [f32], &'a [f32])>(
    acc: &mut [f32],
    kc: f32,
    centre: &[f32],
    r: usize,
    taps: F,
) {
    let (acc, centre) = (&mut acc[..N], &centre[..N]);
    let mut sum = [0.0f32; N];
    for (s, &v) in sum.iter_mut().zip(centre) {
        *s = kc * v;
    }
    for t in 1..=r {
        let (kt, lo, hi) = taps(t);
        for ((s, &a), &b) in sum.iter_mut().zip(&lo[..N]).zip(&hi[..N]) {
            *s += kt * (a + b);
        }
    }
    acc.copy_from_slice(&sum);
}

/// Runs [`conv_block`] along `out` in blocks of 32 pixels, the rest in blocks of 8 and then
/// one by one: `centre(x)` and `pair(x, t)` give the slices from output pixel x on.
#[inline(always)]
fn conv_blocks<'a>(
    out: &mut [f32],
    k: &[f32],
    centre: impl Fn(usize) -> &'a [f32],
    pair: impl Fn(usize, usize) -> (&'a [f32], &'a [f32]),
) {
    let r = k.len() / 2;
    let w = out.len();
    let mut x = 0;
    while x < w {
        let taps = |t: usize| {
            let (lo, hi) = pair(x, t);
            (k[r + t], lo, hi)
        };
        let (o, c) = (&mut out[x..], centre(x));
        x += match w - x {
            n if n >= CONV_BLOCK => {
                conv_block::<CONV_BLOCK, _>(o, k[r], c, r, taps);
                CONV_BLOCK
            }
            n if n >= LANES => {
                conv_block::<LANES, _>(o, k[r], c, r, taps);
                LANES
            }
            _ => {
                conv_block::<1, _>(o, k[r], c, r, taps);
                1
            }
        };
    }
}

#[inline(always)]
fn conv_row_impl(out: &mut [f32], padded: &[f32], k: &[f32]) {
    let r = k.len() / 2;
    conv_blocks(
        out,
        k,
        |x| &padded[r + x..],
        |x, t| (&padded[r + x - t..], &padded[r + x + t..]),
    );
}

multiversion! {
    /// `out[x] = Σ_t k[t] · padded[x + t]` for a symmetric kernel `k` of odd length 2r + 1, with
    /// `padded.len() == out.len() + 2r`: the centre tap first, then the pairs k_t (a + b).
    pub fn conv_row(out: &mut [f32], padded: &[f32], k: &[f32]) => conv_row_impl / conv_row_avx2
}

#[inline(always)]
fn conv_column_impl(out: &mut [f32], rows: &[&[f32]], k: &[f32]) {
    let r = k.len() / 2;
    conv_blocks(
        out,
        k,
        |x| &rows[r][x..],
        |x, t| (&rows[r - t][x..], &rows[r + t][x..]),
    );
}

multiversion! {
    /// `out[x] = Σ_t k[t] · rows[t][x]` for a symmetric kernel `k` of odd length 2r + 1 and as
    /// many rows, each at least `out.len()` long (the vertical pass of a separable blur, in the
    /// order of [`conv_row`]).
    pub fn conv_column(out: &mut [f32], rows: &[&[f32]], k: &[f32]) => conv_column_impl / conv_column_avx2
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

/// Columns of a row that [`extremum_flags_row`] takes at once: their nine rows' column maxima and
/// minima stay on the stack, in L1.
const EXTREMUM_BLOCK: usize = 64;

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
    // The 3 × 3 × 3 maximum is separable: the maximum over the nine rows of each column, then
    // over three columns; 10 comparisons a pixel, not 26. The same for the minimum.
    let (mut hi, mut lo) = ([0.0f32; EXTREMUM_BLOCK + 2], [0.0f32; EXTREMUM_BLOCK + 2]);
    let mut x0 = 0;
    while x0 < n {
        let m = EXTREMUM_BLOCK.min(n - x0);
        let cols = rows.map(|r| &r[x0..x0 + m + 2]);
        let (hi, lo) = (&mut hi[..m + 2], &mut lo[..m + 2]);
        for c in 0..m + 2 {
            let (mut h, mut l) = (cols[0][c], cols[0][c]);
            for col in &cols[1..] {
                let v = col[c];
                h = if v > h { v } else { h };
                l = if v < l { v } else { l };
            }
            hi[c] = h;
            lo[c] = l;
        }
        let (out, centre) = (&mut flags[x0..x0 + m], &cur[1][x0 + 1..x0 + m + 1]);
        for x in 0..m {
            // (Selects, not f32::max: no NaN handling, one instruction each.)
            let (h, l) = (hi[x], lo[x]);
            let h = if hi[x + 1] > h { hi[x + 1] } else { h };
            let h = if hi[x + 2] > h { hi[x + 2] } else { h };
            let l = if lo[x + 1] < l { lo[x + 1] } else { l };
            let l = if lo[x + 2] < l { lo[x + 2] } else { l };
            let v = centre[x];
            out[x] = ((v > threshold && v >= h) || (v < -threshold && v <= l)) as u8;
        }
        x0 += m;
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
        // Brought into [0, n) by a select (b < 2n), not a division.
        let b = if b >= ORIENTATION_BINS as i32 {
            b - ORIENTATION_BINS as i32
        } else {
            b
        };
        bins[k] = b as u32;
        weights[k] = wy * wcol[k] * mag[k];
    }
}

multiversion! {
    /// One row of a keypoint's orientation window: each pixel's histogram bin, the nearest to
    /// its orientation (in 0 .. `ORIENTATION_BINS`), and its gradient magnitude times the
    /// Gaussian window `wy · wcol`; as many as `bins` is long.
    pub fn orientation_samples_row(bins: &mut [u32], weights: &mut [f32], ori: &[f32], mag: &[f32], wy: f32, wcol: &[f32]) => orientation_samples_row_impl / orientation_samples_row_avx2
}

/// The rotated frame of a SIFT descriptor (method §5.1): the cosine and sine of the keypoint's
/// angle over the cell width, and the angle.
#[derive(Debug, Clone, Copy)]
pub struct DescriptorFrame {
    /// cos θ · sample spacing / cell width.
    pub cos_t: f32,
    /// sin θ · sample spacing / cell width.
    pub sin_t: f32,
    /// The keypoint's angle θ, radians.
    pub angle: f32,
    /// Added to a sample's rotated row coordinate, in cells, to give its row bin: d/2 − 1/2
    /// with the window centred on a grid point, plus the rotated offset of the keypoint from
    /// the grid point the rows are counted from.
    pub r_half: f32,
    /// The same for the column coordinate.
    pub c_half: f32,
}

impl DescriptorFrame {
    /// The frame for a keypoint of angle `angle` whose offset from the grid point the window's
    /// rows and columns are counted from is (`fx`, `fy`) samples, with `cos_t`, `sin_t` as in
    /// the fields.
    pub fn new(cos_t: f32, sin_t: f32, angle: f32, (fx, fy): (f32, f32)) -> Self {
        let half = DESCRIPTOR_CELLS as f32 / 2.0 - 0.5;
        DescriptorFrame {
            cos_t,
            sin_t,
            angle,
            r_half: half + (fx * sin_t - fy * cos_t),
            c_half: half - (fx * cos_t + fy * sin_t),
        }
    }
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
        let rbin = r_rot + f.r_half;
        let cbin = c_rot + f.c_half;
        // `&`, not `&&`, and a product, not a select: with either, the compiler masked the
        // loads of `mag` and `wcol`. m ≥ 0 and finite, so m · 1 = m and m · 0 = +0.
        let inside = (rbin > -1.0) & (rbin < d) & (cbin > -1.0) & (cbin < d);
        let m = mag[k] * wi * wcol[k];
        let m = m * f32::from(u8::from(inside & ((k as i32) < valid)));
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The convolution tap by tap over the whole row, centre first, then k_t (a + b) for
    /// t = 1, 2, …: the order both passes promise, written plainly.
    fn conv_reference(
        out: &mut [f32],
        centre: &[f32],
        k: &[f32],
        pair: impl Fn(usize, usize) -> (f32, f32),
    ) {
        let r = k.len() / 2;
        for (x, o) in out.iter_mut().enumerate() {
            *o = k[r] * centre[x];
        }
        for t in 1..=r {
            for (x, o) in out.iter_mut().enumerate() {
                let (a, b) = pair(x, t);
                *o += k[r + t] * (a + b);
            }
        }
    }

    #[test]
    fn convolutions_agree_with_the_plain_order_bit_for_bit() {
        for k in [
            vec![1.0f32],
            vec![0.25, 0.5, 0.25],
            crate::vision::scale_space::gaussian_kernel(3.1),
        ] {
            let r = k.len() / 2;
            // Widths below, at and past a block, with a remainder of every kind.
            for w in [1usize, 7, 31, 32, 33, 64, 70, 97] {
                let padded: Vec<f32> = (0..w + 2 * r).map(|i| (i as f32 * 0.37).sin()).collect();
                let (mut fast, mut base, mut plain) = (vec![0.0; w], vec![0.0; w], vec![0.0; w]);
                conv_row(&mut fast, &padded, &k);
                conv_row_impl(&mut base, &padded, &k);
                conv_reference(&mut plain, &padded[r..], &k, |x, t| {
                    (padded[r + x - t], padded[r + x + t])
                });
                assert_eq!(fast, plain, "row, width {w}, radius {r}");
                assert_eq!(base, plain, "row (portable), width {w}, radius {r}");
                for (x, v) in fast.iter().enumerate() {
                    let direct: f32 = k.iter().enumerate().map(|(t, kt)| kt * padded[x + t]).sum();
                    assert!((v - direct).abs() < 1e-6, "row, width {w}, x {x}");
                }
                let rows: Vec<Vec<f32>> = (0..k.len())
                    .map(|i| {
                        (0..w)
                            .map(|x| ((x * 31 + i * 17) % 23) as f32 / 23.0)
                            .collect()
                    })
                    .collect();
                let rows: Vec<&[f32]> = rows.iter().map(|v| v.as_slice()).collect();
                let (mut fast, mut base, mut plain) = (vec![0.0; w], vec![0.0; w], vec![0.0; w]);
                conv_column(&mut fast, &rows, &k);
                conv_column_impl(&mut base, &rows, &k);
                conv_reference(&mut plain, rows[r], &k, |x, t| {
                    (rows[r - t][x], rows[r + t][x])
                });
                assert_eq!(fast, plain, "column, width {w}, radius {r}");
                assert_eq!(base, plain, "column (portable), width {w}, radius {r}");
            }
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
        // Values on a coarse grid so that ties occur, both signs; rows shorter and longer than
        // a block, and a block and a remainder of one.
        for w in [
            29,
            EXTREMUM_BLOCK + 2,
            EXTREMUM_BLOCK + 3,
            2 * EXTREMUM_BLOCK + 21,
        ] {
            extremum_flags_at_width(w);
        }
    }

    fn extremum_flags_at_width(w: usize) {
        let h = 3;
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
                assert_eq!(flags[x - 1], (is_max || is_min) as u8, "x {x}, width {w}");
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
            assert_eq!(b1[k], want, "{k}");
        }
        // Off the grid point, as a window on every second pixel is.
        let f = DescriptorFrame::new(0.8 / 5.0, 0.6 / 5.0, 0.6435, (0.3, -0.45));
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
