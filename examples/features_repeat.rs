//! One image's SIFT features computed N times with one `Detector` (its buffers recycled, as in
//! the control loop): a steady workload to profile the features alone, e.g.
//! `RAYON_NUM_THREADS=1 perf record target/release/examples/features_repeat
//! ../shared/data/pairs/graf/img3.png 40` (BENCHMARKS.md, "Camera rate: the descriptors'
//! accumulation"). Prints the keypoints of one detection.
//! `cargo run --release --example features_repeat -- IMAGE [N, default 1]`.

mod common;

use homing::vision::{Detector, SiftParams};
use std::process::ExitCode;

fn main() -> ExitCode {
    let (img, times) = match common::image_and_repetitions("features_repeat", 1) {
        Ok(v) => v,
        Err(code) => return code,
    };
    let detector = Detector::new(SiftParams::default());
    let mut keypoints = 0;
    for _ in 0..times {
        keypoints = detector.detect(&img).len();
    }
    println!("{keypoints} keypoints");
    ExitCode::SUCCESS
}
