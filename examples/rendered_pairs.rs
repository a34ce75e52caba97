//! The front end's homography on rendered pairs of the embedded world: the goal's image against
//! views from 200 poses (x ∈ [−1.5, 1.5] m, z ∈ [−6, −0.5] m, φ ∈ ±10°, a fixed draw), each
//! estimate's mean corner error against the wall's analytic homography. It measures what a
//! change of the renderer does to the images the vision sees (BENCHMARKS.md, "Camera rate: the
//! renderer"). `cargo run --release --example rendered_pairs`.

use homing::camera::Camera;
use homing::estimate::apply;
use homing::geometry::{homography_pixel, Plane};
use homing::pose::Pose;
use homing::render::{render, RenderOptions, World};
use homing::vision::{detect_and_describe, estimate_pair, FrontEndParams};
use nalgebra::Vector2;

/// Poses drawn.
const POSES: usize = 200;

fn main() {
    let world = World::default_world();
    let cam = Camera::seed();
    let opts = RenderOptions::default();
    let mut params = FrontEndParams::default();
    // The servo scenarios' inlier threshold on rendered images.
    params.homography.threshold_px = 1.5;
    let goal = render(&world, &Pose::ORIGIN, &cam, &opts, &[]);
    let fa = detect_and_describe(&goal, &params.sift);
    // A 64-bit linear congruential draw, fixed so that any renderer sees the same poses.
    let mut state = 12345u64;
    let mut next = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let corners = [(0.0, 0.0), (639.0, 0.0), (639.0, 479.0), (0.0, 479.0)];
    let mut errors = Vec::with_capacity(POSES);
    for _ in 0..POSES {
        let q = Pose {
            x: -1.5 + 3.0 * next(),
            z: -6.0 + 5.5 * next(),
            phi: (-10.0 + 20.0 * next()).to_radians(),
        };
        let img = render(&world, &q, &cam, &opts, &[]);
        let fb = detect_and_describe(&img, &params.sift);
        let h = homography_pixel(&q, &Plane::seed(), &cam);
        errors.push(match estimate_pair(&fa, &fb, &params) {
            Ok(e) => {
                let off = |&(x, y): &(f64, f64)| {
                    let p = Vector2::new(x, y);
                    (apply(&e.homography, &p) - apply(&h, &p)).norm()
                };
                corners.iter().map(off).sum::<f64>() / 4.0
            }
            Err(_) => f64::INFINITY,
        });
    }
    errors.sort_by(|a, b| a.total_cmp(b));
    let refused = errors.iter().filter(|v| !v.is_finite()).count();
    println!(
        "{POSES} pairs: median corner error {:.3} px, 90th percentile {:.3} px, worst {:.3} px, {refused} refused",
        errors[POSES / 2],
        errors[POSES * 9 / 10],
        errors[POSES - 1],
    );
}
