//! Image bytes as a user's file would give them → decoding → SIFT features → the pair estimate
//! of the image against itself with the photometric refinement (which runs the whole estimate
//! without it first, and keeps that one when it declines). Any input must give a value or a
//! clear error: no panic, no abort, no runaway allocation.
#![no_main]

use homing::vision::refine::{PhotometricOutcome, PhotometricParams};
use homing::vision::{estimate_pair, Detector, FrontEndParams, GrayImage};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(img) = GrayImage::decode(data, "fuzz") else {
        return;
    };
    // Keep each run short: the detector's time grows with the pixels.
    if img.width * img.height > 256 * 256 {
        return;
    }
    // One estimate a run, so that a minute of fuzzing gets past the corpus: the refinement
    // reads the images' patches, and it too must stay in bounds.
    let refined = FrontEndParams {
        photometric: Some(PhotometricParams::default()),
        ..FrontEndParams::default()
    };
    let f = Detector::new(refined.sift).detect(&img);
    if let Ok(est) = estimate_pair(&f, &f, &refined) {
        assert!(est.homography.iter().all(|v| v.is_finite()));
        if let PhotometricOutcome::Applied { aligned, points } = est.photometric {
            assert!(aligned <= points);
        }
    }
});
