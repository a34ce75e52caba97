//! One image's scale space (Gaussian and DoG pyramid) built N times on one thread with one
//! buffer pool, as the control loop builds it: a steady workload to time the blur on its own.
//! Prints the median and the fastest build, ms (BENCHMARKS.md, "Camera rate: the blur's taps
//! in registers", compares builds by the fastest of several alternating runs).
//! `cargo run --release --example pyramid_repeat -- IMAGE [N, default 15]`.

mod common;

use homing::vision::{scale_space, SiftParams};
use std::process::ExitCode;
use std::time::Instant;

fn main() -> ExitCode {
    let (img, times) = match common::image_and_repetitions("pyramid_repeat", 15) {
        Ok(v) => v,
        Err(code) => return code,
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
