//! A small deterministic random number generator (SplitMix64) with Gaussian samples, so that
//! noisy runs are repeatable from a seed whatever the platform or thread count.

/// SplitMix64 generator (Steele, Lea and Flood 2014): 64-bit state, full period, good enough
/// for simulation noise; not for cryptography.
#[derive(Debug, Clone)]
pub struct Rng {
    state: u64,
    spare: Option<f64>,
}

impl Rng {
    /// A generator from a seed.
    pub fn new(seed: u64) -> Self {
        Rng {
            state: seed,
            spare: None,
        }
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// An index in 0..n, by the remainder of the next 64 bits (bias below n / 2⁶⁴); `n` > 0.
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }

    /// A uniform sample in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform sample in [lo, hi).
    pub fn uniform_in(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }

    /// A standard normal sample (Box–Muller, both values used).
    pub fn gaussian(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = 1.0 - self.uniform(); // (0, 1]
        let u2 = self.uniform();
        let r = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare = Some(r * s);
        r * c
    }
}

/// The seed of item `run` at value index `i` under `base`, for items of one base: distinct
/// for distinct (i, run) with run < 2³², but not across bases (base ^ run is what is mixed, so
/// bases s and s' give the same seeds to runs r and r' where s ^ r = s' ^ r'). The
/// generalisation set's pairs are defined by it; draws a user reseeds use [`run_seed`].
pub fn index_seed(base: u64, value_index: usize, run: usize) -> u64 {
    let mut z = base ^ ((value_index as u64) << 32) ^ run as u64;
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z ^ (z >> 27)
}

/// The seed of run `run` at value index `i` of a study seeded by `base` (a Monte Carlo's starts
/// and noise, a sweep's noise): [`index_seed`] under the base first spread over all 64 bits by
/// one SplitMix64 step, so that studies of different seeds draw independent runs (seeds 7 and
/// 8 shared 192 of 200 Monte Carlo starts under `index_seed` alone).
pub fn run_seed(base: u64, value_index: usize, run: usize) -> u64 {
    index_seed(Rng::new(base).next_u64(), value_index, run)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    /// Seeds whose bits differ only low down share no run seed, at either value index; under
    /// one base, (i, run) pairs stay distinct.
    #[test]
    fn studies_of_different_seeds_draw_different_runs() {
        let runs = 1000;
        for (a, b) in [(7u64, 8u64), (1, 2), (0, 1), (7, 7 + 4096)] {
            for i in 0..2 {
                let sa: HashSet<u64> = (0..runs).map(|r| run_seed(a, i, r)).collect();
                let shared = (0..runs)
                    .filter(|&r| sa.contains(&run_seed(b, i, r)))
                    .count();
                assert_eq!(
                    shared, 0,
                    "seeds {a} and {b} share {shared} runs at index {i}"
                );
            }
        }
        let all: HashSet<u64> = (0..3)
            .flat_map(|i| (0..runs).map(move |r| run_seed(7, i, r)))
            .collect();
        assert_eq!(all.len(), 3 * runs);
        // What the spreading is for: index_seed alone gives seeds 7 and 8 common runs.
        let s7: HashSet<u64> = (0..200).map(|r| index_seed(7, 0, r)).collect();
        assert!(
            (0..200)
                .filter(|&r| s7.contains(&index_seed(8, 0, r)))
                .count()
                > 150
        );
    }

    #[test]
    fn gaussian_moments() {
        let mut r = Rng::new(42);
        let n = 200_000;
        let xs: Vec<f64> = (0..n).map(|_| r.gaussian()).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
    }

    #[test]
    fn same_seed_same_stream() {
        let a: Vec<u64> = {
            let mut r = Rng::new(7);
            (0..5).map(|_| r.next_u64()).collect()
        };
        let b: Vec<u64> = {
            let mut r = Rng::new(7);
            (0..5).map(|_| r.next_u64()).collect()
        };
        assert_eq!(a, b);
        assert_ne!(Rng::new(8).next_u64(), a[0]);
    }
}
