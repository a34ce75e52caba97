//! Synthetic test images: a deterministic multi-scale texture (sums of Gaussian blobs and
//! edges), and warping by a homography with bilinear sampling.

use nalgebra::{Matrix3, Vector2};

use super::image::GrayImage;
use crate::rng::Rng;

/// A textured image with blobs and bars at several scales, values in [0, 1], from `seed`.
pub fn texture(width: usize, height: usize, seed: u64) -> GrayImage {
    let mut rng = Rng::new(seed);
    let mut data = vec![0.5f32; width * height];
    let area = (width * height) as f64;
    for &(count_per_mpx, r_lo, r_hi) in &[(600.0, 2.0, 5.0), (200.0, 5.0, 12.0), (60.0, 12.0, 30.0)]
    {
        let n = (count_per_mpx * area / 1e6 * 4.0) as usize + 4;
        for _ in 0..n {
            let cx = rng.uniform_in(0.0, width as f64);
            let cy = rng.uniform_in(0.0, height as f64);
            let sx = rng.uniform_in(r_lo, r_hi);
            let sy = sx * rng.uniform_in(0.4, 1.0);
            let th = rng.uniform_in(0.0, std::f64::consts::PI);
            let amp = rng.uniform_in(-0.35, 0.35) as f32;
            let (s, c) = th.sin_cos();
            let rad = (3.0 * sx) as i64;
            let (x0, y0) = (cx as i64, cy as i64);
            for y in (y0 - rad).max(0)..(y0 + rad).min(height as i64) {
                for x in (x0 - rad).max(0)..(x0 + rad).min(width as i64) {
                    let dx = x as f64 - cx;
                    let dy = y as f64 - cy;
                    let u = (c * dx + s * dy) / sx;
                    let v = (-s * dx + c * dy) / sy;
                    let g = (-0.5 * (u * u + v * v)).exp() as f32;
                    data[y as usize * width + x as usize] += amp * g;
                }
            }
        }
    }
    for v in &mut data {
        *v = v.clamp(0.0, 1.0);
    }
    GrayImage::new(width, height, data)
}

/// The image B with B(x) = A(H⁻¹ x): A warped by the homography `h` (x_B ≅ H x_A); pixels that
/// come from outside A take `fill`.
pub fn warp(a: &GrayImage, h: &Matrix3<f64>, width: usize, height: usize, fill: f32) -> GrayImage {
    let inv = h.try_inverse().expect("invertible homography");
    let mut data = Vec::with_capacity(width * height);
    for y in 0..height {
        for x in 0..width {
            let p = crate::estimate::apply(&inv, &Vector2::new(x as f64, y as f64));
            let inside = p.x >= 0.0
                && p.y >= 0.0
                && p.x <= (a.width - 1) as f64
                && p.y <= (a.height - 1) as f64;
            data.push(if inside { a.bilinear(p.x, p.y) } else { fill });
        }
    }
    GrayImage::new(width, height, data)
}
