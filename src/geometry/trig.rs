//! arctan and (sin, cos) for the simulator's per-step loop: the measurement of ψ (method §6,
//! 6.1) takes one arctan and the seed's cosine trajectories (method §9) one (sin, cos) per
//! control step, and the C library's correctly rounded functions, called out of line, were the
//! largest single costs there. Both are inlined here, within 2 units in the last place.
//!
//! arctan is Cephes' `atan` (S. L. Moshier): the argument is reduced to |x| ≤ 0.66 with
//! arctan x = π/2 − arctan(1/x) above tan(3π/8) and arctan x = π/4 + arctan((x−1)/(x+1))
//! between, then arctan x = x + x·z·P(z)/Q(z) with z = x² and a (4, 5) rational approximation.
//!
//! (sin, cos) reduces x by the nearest multiple k of π/2 (Cody and Waite: π/2 split in a
//! 33-bit head, whose multiples are exact, and a tail), evaluates the Taylor series of sin and
//! cos on |r| ≤ π/4 to the 17th and 18th power (truncation below 1e-19) and picks the quadrant
//! from k mod 4. Beyond |x| = 2¹⁶ it leaves the work to `f64::sin_cos`.
//!
//! Tests compare both with the library's functions.

use std::f64::consts::{FRAC_2_PI, FRAC_PI_2, FRAC_PI_4};

const P: [f64; 5] = [
    -8.750_608_600_031_904e-1,
    -1.615_753_718_733_365e1,
    -7.500_855_792_314_705e1,
    -1.228_866_684_490_136e2,
    -6.485_021_904_942_025e1,
];
const Q: [f64; 5] = [
    2.485_846_490_142_306e1,
    1.650_270_098_316_988e2,
    4.328_810_604_912_903e2,
    4.853_903_996_359_137e2,
    1.945_506_571_482_614e2,
];
/// tan(3π/8).
const TAN_3PI_8: f64 = 2.414_213_562_373_095;
/// π/2 − fl(π/2): the bits of π/2 beyond double precision.
const MORE_BITS: f64 = 6.123_233_995_736_766e-17;

/// arctan(x) in (−π/2, π/2), within 2 ulp of `f64::atan`; NaN for NaN.
pub fn atan(x: f64) -> f64 {
    let a = x.abs();
    let (base, r, extra) = if a > TAN_3PI_8 {
        (FRAC_PI_2, -1.0 / a, MORE_BITS)
    } else if a <= 0.66 {
        (0.0, a, 0.0)
    } else {
        (FRAC_PI_4, (a - 1.0) / (a + 1.0), 0.5 * MORE_BITS)
    };
    let z = r * r;
    let z2 = z * z;
    // P (degree 4) and Q (monic, degree 5) in Estrin's scheme: a shorter dependency chain than
    // Horner's, for the simulator's serial loop.
    let p = ((P[0] * z + P[1]) * z2 + (P[2] * z + P[3])) * z + P[4];
    let q = ((z + Q[0]) * z2 + (Q[1] * z + Q[2])) * z2 + (Q[3] * z + Q[4]);
    let y = base + (r * (z * p / q) + r + extra);
    y.copysign(x)
}

/// The largest |x| reduced here (k < 2¹⁶, far inside the 2²⁰ for which k·π/2's head is exact).
const REDUCED_RANGE: f64 = 65_536.0;
/// 1.5·2⁵²: adding and subtracting it rounds a smaller number to the nearest integer.
const ROUNDING_SHIFT: f64 = 6_755_399_441_055_744.0;
/// π/2's first 33 bits and the rest (fdlibm's `pio2_1`, `pio2_1t`).
const PIO2_HEAD: f64 = 1.570_796_326_734_125_6;
const PIO2_TAIL: f64 = 6.077_100_506_506_192e-11;
/// sin r = r + r·z·Σ S[i] zⁱ with z = r²: the Taylor coefficients −1/3!, 1/5!, …, 1/17!.
const S: [f64; 8] = [
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5_040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
    1.0 / 355_687_428_096_000.0,
];
/// cos r = 1 − z/2 + z²·Σ C[i] zⁱ: the Taylor coefficients 1/4!, −1/6!, …, 1/18!.
const C: [f64; 8] = [
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
    -1.0 / 6_402_373_705_728_000.0,
];

/// Σ c[i] zⁱ for eight coefficients in Estrin's scheme (a short dependency chain).
#[inline(always)]
fn poly8(c: &[f64; 8], z: f64) -> f64 {
    let z2 = z * z;
    let z4 = z2 * z2;
    let lo = (c[0] + c[1] * z) + z2 * (c[2] + c[3] * z);
    let hi = (c[4] + c[5] * z) + z2 * (c[6] + c[7] * z);
    lo + z4 * hi
}

/// (sin x, cos x), within 2 ulp of `f64::sin_cos` (and within 2⁻⁵² absolute where a value is
/// near 0).
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    let within = x.abs() <= REDUCED_RANGE;
    if !within {
        // Large, infinite or NaN.
        return x.sin_cos();
    }
    // The nearest integer by the 1.5·2⁵² shift (|x·2/π| < 2⁵¹): `f64::round` is a library
    // call on x86-64 without SSE4.1.
    let k = (x * FRAC_2_PI + ROUNDING_SHIFT) - ROUNDING_SHIFT;
    let r = (x - k * PIO2_HEAD) - k * PIO2_TAIL;
    let z = r * r;
    let s = r + r * z * poly8(&S, z);
    let c = (1.0 - 0.5 * z) + z * z * poly8(&C, z);
    match (k as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f64, b: f64) -> f64 {
        (a - b).abs() / (f64::EPSILON * b.abs().max(f64::MIN_POSITIVE))
    }

    #[test]
    fn agrees_with_the_library_atan() {
        let mut worst: f64 = 0.0;
        // Dense over the reduction boundaries and a wide log-spaced range, both signs.
        let mut xs: Vec<f64> = (0..200_000).map(|i| i as f64 * 2e-5).collect();
        xs.extend((0..200_000).map(|i| 10f64.powf(-12.0 + i as f64 * 24.0 / 200_000.0)));
        xs.extend([
            0.66,
            0.66 + 1e-16,
            TAN_3PI_8,
            TAN_3PI_8 * (1.0 + 1e-16),
            1.0,
            1e300,
        ]);
        for &x in &xs {
            for x in [x, -x] {
                let e = ulps(atan(x), x.atan());
                worst = worst.max(if x == 0.0 { atan(x).abs() } else { e });
            }
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        assert_eq!(atan(f64::INFINITY), FRAC_PI_2);
        assert_eq!(atan(f64::NEG_INFINITY), -FRAC_PI_2);
        assert!(atan(f64::NAN).is_nan());
        assert_eq!(atan(0.0), 0.0);
    }

    /// Error in units of the last place of the larger of |value| and 2⁻¹ (so that near a zero
    /// of sin or cos the absolute error counts, as the reduction's rounding sets it).
    fn ulps_or_abs(a: f64, b: f64) -> f64 {
        (a - b).abs() / (f64::EPSILON * b.abs().max(0.5))
    }

    #[test]
    fn sin_cos_agrees_with_the_library() {
        let mut worst: f64 = 0.0;
        // Dense over a few turns (every quadrant boundary), near the multiples of π/2, far out
        // to the end of the reduced range and beyond it, both signs.
        let mut xs: Vec<f64> = (0..400_000).map(|i| i as f64 * 5e-5).collect();
        xs.extend((0..100_000).map(|i| 10f64.powf(-10.0 + i as f64 * 15.0 / 100_000.0)));
        for k in 1..2000 {
            let m = k as f64 * FRAC_PI_2;
            xs.extend([m, m * (1.0 + 1e-15), m * (1.0 - 1e-15), m + 1e-9]);
        }
        xs.extend([REDUCED_RANGE, REDUCED_RANGE * 1.5, 1e300, 0.0]);
        for &x in &xs {
            for x in [x, -x] {
                let (s, c) = sin_cos(x);
                let (s0, c0) = x.sin_cos();
                worst = worst.max(ulps_or_abs(s, s0)).max(ulps_or_abs(c, c0));
            }
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        // Within the first quadrant (the seed's trajectories) the relative error counts too.
        for i in 1..100_000 {
            let x = i as f64 * 1.5e-5;
            let (s, c) = sin_cos(x);
            assert!(ulps(s, x.sin()) <= 2.0 && ulps(c, x.cos()) <= 2.0, "{x}");
        }
        let (s, c) = sin_cos(f64::NAN);
        assert!(s.is_nan() && c.is_nan());
        assert!(sin_cos(f64::INFINITY).0.is_nan());
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
    }
}
