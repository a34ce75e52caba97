//! arctan for the per-step measurement of ψ (method §6, 6.1): the simulator evaluates one per
//! control step, and the C library's correctly rounded `atan` is the largest single cost there.
//!
//! The method is Cephes' `atan` (S. L. Moshier): the argument is reduced to |x| ≤ 0.66 with
//! arctan x = π/2 − arctan(1/x) above tan(3π/8) and arctan x = π/4 + arctan((x−1)/(x+1))
//! between, then arctan x = x + x·z·P(z)/Q(z) with z = x² and a (4, 5) rational approximation.
//! Tests compare it with `f64::atan` to within 2 units in the last place.

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};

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
}
