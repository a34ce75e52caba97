//! The front end's parameters for a bench run, with the experiment overrides read from the
//! environment: `HOMING_UPSAMPLE=1` (the doubled first octave), `HOMING_DOUBLE_BELOW`
//! (keypoints: the doubled first octave for an image with fewer), `HOMING_RATIO`,
//! `HOMING_THRESHOLD` (the homography's, px), `HOMING_CONTRAST`, `HOMING_NO_GUIDED=1`,
//! `HOMING_SEED` (the sampler's), `HOMING_MIN_SUPPORT` (points), `HOMING_COARSE_SIGMA` (the σ
//! from which descriptors are sampled on every second pixel; `inf`: none),
//! `HOMING_PHOTOMETRIC=1` (the photometric refinement of the homography); and
//! `HOMING_UPSAMPLE_TARGET=1`, the doubled first octave for the target image only
//! ([`target_sift`]); `HOMING_RUNS` ([`runs`]).

use homing::vision::{FrontEndParams, SiftParams};

/// The value of the environment variable `k`, parsed; a value that does not parse stops the
/// bench with a message naming the variable (a typo must not run the defaults).
pub fn parsed<T: std::str::FromStr>(k: &str) -> Option<T> {
    let v = std::env::var(k).ok()?;
    match v.parse() {
        Ok(x) => Some(x),
        Err(_) => {
            eprintln!("error: {k}={v:?} is not a valid value");
            std::process::exit(2)
        }
    }
}

/// The repetitions a bench makes (`HOMING_RUNS`, at least 1), `default` if unset.
#[allow(dead_code)] // not every bench repeats its measurements
pub fn runs(default: usize) -> usize {
    match parsed("HOMING_RUNS") {
        Some(0) => {
            eprintln!("error: HOMING_RUNS=0: at least one run is needed");
            std::process::exit(2)
        }
        Some(n) => n,
        None => default,
    }
}

/// The default parameters with the overrides the environment names.
pub fn front_end_params() -> FrontEndParams {
    let var = |k: &str| std::env::var(k).ok();
    let mut params = FrontEndParams::default();
    if var("HOMING_UPSAMPLE").is_some_and(|v| v == "1") {
        params.sift.scale_space.upsample = true;
    }
    if let Some(r) = parsed("HOMING_RATIO") {
        params.matching.ratio = r;
    }
    if let Some(t) = parsed("HOMING_THRESHOLD") {
        params.homography.threshold_px = t;
    }
    if let Some(c) = parsed("HOMING_CONTRAST") {
        params.sift.contrast_threshold = c;
    }
    if let Some(n) = parsed("HOMING_DOUBLE_BELOW") {
        params.sift.double_below = n;
    }
    if let Some(s) = parsed("HOMING_COARSE_SIGMA") {
        params.sift.coarse_sigma = s;
    }
    if let Some(n) = parsed("HOMING_MIN_SUPPORT") {
        params.min_support = n;
    }
    if var("HOMING_PHOTOMETRIC").is_some_and(|v| v == "1") {
        params.photometric = Some(homing::vision::refine::PhotometricParams::default());
    }
    if var("HOMING_NO_GUIDED").is_some_and(|v| v == "1") {
        params.guided = None;
    }
    if let Some(s) = parsed("HOMING_SEED") {
        params = params.with_seed(s);
    }
    params
}

/// The detector of the target image (the first of a pair): `params`' own, with the first octave
/// doubled under `HOMING_UPSAMPLE_TARGET=1`.
pub fn target_sift(params: &FrontEndParams) -> SiftParams {
    let mut s = params.sift;
    if std::env::var("HOMING_UPSAMPLE_TARGET").is_ok_and(|v| v == "1") {
        s.scale_space.upsample = true;
    }
    s
}
