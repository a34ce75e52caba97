//! One image's scale space (Gaussian and DoG pyramid) built N times on one thread with one
//! buffer pool, as the control loop builds it: a steady workload to time the blur on its own.
//! Prints the median and the fastest build, ms (BENCHMARKS.md, "Camera rate: the blur's taps
//! in registers", compares builds by the fastest of several alternating runs).
//! `cargo run --release --example pyramid_repeat -- IMAGE [N, default 15]`.

use homing::vision::{scale_space, GrayImage, SiftParams};
use std::process::ExitCode;
use std::time::Instant;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (path, times) = match args.as_slice() {
        [p] => (p, 15),
        [p, n] => match n.parse::<usize>() {
            Ok(n) if n > 0 => (p, n),
            _ => {
                eprintln!("error: repetitions {n:?}: a whole number of at least 1 is needed");
                return ExitCode::from(2);
            }
        },
        _ => {
            eprintln!("usage: pyramid_repeat IMAGE [N]");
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
    let pool = match rayon::ThreadPoolBuilder::new().num_threads(1).build() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: a one-thread pool: {e}");
            return ExitCode::from(1);
        }
    };
    let params = SiftParams::default().scale_space;
    let buffers = scale_space::BufferPool::default();
    let mut ms: Vec<f64> = pool.install(|| {
        // A first build fills the pool, as the loop's first frame does.
        scale_space::recycle(scale_space::build(&img, &params, &buffers), &buffers);
        (0..times)
            .map(|_| {
                let t = Instant::now();
                let pyramid = scale_space::build(&img, &params, &buffers);
                let elapsed = t.elapsed().as_secs_f64() * 1e3;
                scale_space::recycle(pyramid, &buffers);
                elapsed
            })
            .collect()
    });
    ms.sort_by(f64::total_cmp);
    println!(
        "{}×{} pyramid, {times} builds: median {:.2} ms, fastest {:.2} ms",
        img.width,
        img.height,
        ms[ms.len() / 2],
        ms[0]
    );
    ExitCode::SUCCESS
}
