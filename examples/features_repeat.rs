//! One image's SIFT features computed N times with one `Detector` (its buffers recycled, as in
//! the control loop): a steady workload to profile the features alone, e.g.
//! `RAYON_NUM_THREADS=1 perf record target/release/examples/features_repeat
//! ../shared/data/pairs/graf/img3.png 40` (BENCHMARKS.md, "Camera rate: the descriptors'
//! accumulation"). Prints the keypoints of one detection.
//! `cargo run --release --example features_repeat -- IMAGE [N, default 1]`.

use homing::vision::{Detector, GrayImage, SiftParams};
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (path, times) = match args.as_slice() {
        [p] => (p, 1),
        [p, n] => match n.parse::<usize>() {
            Ok(n) if n > 0 => (p, n),
            _ => {
                eprintln!("error: repetitions {n:?}: a whole number of at least 1 is needed");
                return ExitCode::from(2);
            }
        },
        _ => {
            eprintln!("usage: features_repeat IMAGE [N]");
            return ExitCode::from(2);
        }
    };
    let img = match GrayImage::load(std::path::Path::new(path)) {
        Ok(img) => img,
        Err(e) => {
            eprintln!("error: {path}: {e}");
            return ExitCode::from(2);
        }
    };
    let detector = Detector::new(SiftParams::default());
    let mut keypoints = 0;
    for _ in 0..times {
        keypoints = detector.detect(&img).len();
    }
    println!("{keypoints} keypoints");
    ExitCode::SUCCESS
}
