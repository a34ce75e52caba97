//! A renderer of scenes made of textured planar quads, seen by the robot's camera (method §3),
//! so that the closed loop can run on pixels (method §11). Textures are mip-mapped and every
//! pixel is supersampled, so distant textures do not alias; photometric changes (gain, offset),
//! Gaussian sensor noise and occluders are applied on request.

pub mod world;

pub use world::{Quad, World, WorldError};

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::camera::Camera;
use crate::pose::Pose;
use crate::rng::Rng;
use crate::vision::GrayImage;

/// Samples per pixel along each axis unless asked otherwise.
pub const DEFAULT_SUPERSAMPLING: usize = 2;
/// Most samples per pixel along each axis.
pub const MAX_SUPERSAMPLING: usize = 8;

/// How an image is rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Supersampling: n × n samples per pixel.
    pub supersampling: usize,
    /// Multiplicative photometric change.
    pub gain: f32,
    /// Additive photometric change.
    pub offset: f32,
    /// σ of white Gaussian sensor noise (image values in [0, 1]).
    pub noise_sigma: f32,
    /// Seed of the noise (combine with the frame number for a sequence).
    pub noise_seed: u64,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            supersampling: DEFAULT_SUPERSAMPLING,
            gain: 1.0,
            offset: 0.0,
            noise_sigma: 0.0,
            noise_seed: 1,
        }
    }
}

/// Per quad and frame: the homography G from pixel coordinates to texture coordinates, and the
/// linear form whose reciprocal gives the ray depth, t(p) = k / (w · p).
struct Projected<'a> {
    quad: &'a Quad,
    g: Matrix3<f64>,
    w: Vector3<f64>,
    k: f64,
    /// The ideal image's box (u_min, u_max, v_min, v_max) around the quad's projected corners,
    /// widened by a pixel, when all four are in front of the camera: a sample outside it cannot
    /// hit the quad. `None` (test every sample) otherwise.
    bounds: Option<[f64; 4]>,
}

/// Margin of [`Projected::bounds`], px: far more than the rounding of the projection.
const BOUNDS_MARGIN_PX: f64 = 1.0;

/// The box of `corners` (world frame) in the ideal image of `camera` at `pose`, if all are in
/// front of it.
fn image_bounds(corners: &[Vector3<f64>; 4], pose: &Pose, camera: &Camera) -> Option<[f64; 4]> {
    let r = pose.rotation();
    let c = pose.centre();
    let mut b = [
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    ];
    for x in corners {
        let p = r * (x - c);
        if p.z.is_nan() || p.z <= 1e-9 {
            return None;
        }
        let (u, v) = (
            camera.alpha_x * p.x / p.z + camera.x0,
            camera.alpha_y * p.y / p.z + camera.y0,
        );
        b = [b[0].min(u), b[1].max(u), b[2].min(v), b[3].max(v)];
    }
    let m = BOUNDS_MARGIN_PX;
    let bounds = [b[0] - m, b[1] + m, b[2] - m, b[3] + m];
    bounds.iter().all(|v| v.is_finite()).then_some(bounds)
}

fn project_quad<'a>(q: &'a Quad, pose: &Pose, camera: &Camera) -> Option<Projected<'a>> {
    // Ray through pixel p = (u, v, 1): d = Rᵀ K⁻¹ p from the centre c.
    let m = pose.rotation().transpose() * camera.k().try_inverse()?;
    let c = pose.centre();
    let n = q.normal;
    let k = q.offset - n.dot(&c);
    let a1 = q.e1.dot(&(c - q.corners[0]));
    let a2 = q.e2.dot(&(c - q.corners[0]));
    let n_m = m.transpose() * n;
    let e1_m = m.transpose() * q.e1;
    let e2_m = m.transpose() * q.e2;
    let plane = Matrix3::from_rows(&[
        (a1 * n_m + k * e1_m).transpose(),
        (a2 * n_m + k * e2_m).transpose(),
        n_m.transpose(),
    ]);
    Some(Projected {
        quad: q,
        g: q.plane_to_texture * plane,
        w: n_m,
        k,
        bounds: image_bounds(&q.corners, pose, camera),
    })
}

/// Renders the world as seen by `camera` at `pose` (world frame), through its lens: each
/// sample of the distorted image is traced along the ray of its undistorted point.
pub fn render(
    world: &World,
    pose: &Pose,
    camera: &Camera,
    opts: &RenderOptions,
    extra: &[Quad],
) -> GrayImage {
    render_through(world, pose, camera, opts, extra, None)
}

/// Most samples a [`LensMap`] holds (24 bytes each: 96 MB); beyond it the rendered camera
/// computes each sample's inverse every frame (the same images, slower).
pub const MAX_LENS_MAP_SAMPLES: usize = 4 << 20;

/// Where each sample of a distorted image looks in the ideal one, computed once for a camera
/// and a supersampling (a Newton inverse a sample is most of a lens rendering's cost).
#[derive(Debug, Clone, PartialEq)]
pub struct LensMap {
    camera: Camera,
    supersampling: usize,
    /// Per sample, row by row and sample by sample within a pixel: the ideal pixel and the
    /// inverse map's stretch; NaN where the lens has no inverse.
    samples: Vec<[f64; 3]>,
}

impl LensMap {
    /// The map of `camera`'s lens at `supersampling` × `supersampling` samples a pixel;
    /// `None` for a camera without distortion or beyond [`MAX_LENS_MAP_SAMPLES`].
    pub fn new(camera: &Camera, supersampling: usize) -> Option<LensMap> {
        let ss = supersampling.max(1);
        let (w, h) = (camera.width as usize, camera.height as usize);
        if camera.distortion.is_none() || w * h * ss * ss > MAX_LENS_MAP_SAMPLES {
            return None;
        }
        let mut samples = vec![[f64::NAN; 3]; w * h * ss * ss];
        samples
            .par_chunks_mut(w * ss * ss)
            .enumerate()
            .for_each(|(y, row)| {
                for (i, out) in row.iter_mut().enumerate() {
                    let (u, v) = sample_position(y, i, ss);
                    if let Some((ui, vi, stretch)) = ideal_sample(camera, u, v) {
                        *out = [ui, vi, stretch];
                    }
                }
            });
        Some(LensMap {
            camera: *camera,
            supersampling: ss,
            samples,
        })
    }
}

/// The distorted image position of sample `i` (pixel by pixel, then sy, sx) of row `y`.
fn sample_position(y: usize, i: usize, ss: usize) -> (f64, f64) {
    let (x, s) = (i / (ss * ss), i % (ss * ss));
    let (sy, sx) = (s / ss, s % ss);
    (
        x as f64 + (sx as f64 + 0.5) / ss as f64 - 0.5,
        y as f64 + (sy as f64 + 0.5) / ss as f64 - 0.5,
    )
}

/// [`render`] with the lens's sample positions taken from `map` where it is the map of this
/// camera and supersampling (the same image, faster); computed per sample otherwise.
pub fn render_through(
    world: &World,
    pose: &Pose,
    camera: &Camera,
    opts: &RenderOptions,
    extra: &[Quad],
    map: Option<&LensMap>,
) -> GrayImage {
    let quads: Vec<Projected> = world
        .quads
        .iter()
        .chain(extra)
        .filter_map(|q| project_quad(q, pose, camera))
        .collect();
    let (w, h) = (camera.width as usize, camera.height as usize);
    let ss = opts.supersampling.max(1);
    let inv = 1.0 / (ss * ss) as f32;
    let lens = (!camera.distortion.is_none()).then_some(camera);
    let map = map.filter(|m| m.camera == *camera && m.supersampling == ss);
    let per_pixel = ss as f64;
    let mut data = vec![0.0f32; w * h];
    data.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        for (x, out) in row.iter_mut().enumerate() {
            let mut acc = 0.0f32;
            for s in 0..ss * ss {
                let i = x * ss * ss + s;
                let (u, v) = sample_position(y, i, ss);
                let ideal = match (lens, map) {
                    (None, _) => Some((u, v, 1.0)),
                    (Some(_), Some(m)) => {
                        let [ui, vi, stretch] = m.samples[y * w * ss * ss + i];
                        (!ui.is_nan()).then_some((ui, vi, stretch))
                    }
                    (Some(c), None) => ideal_sample(c, u, v),
                };
                acc += match ideal {
                    Some((ui, vi, stretch)) => {
                        sample(&quads, ui, vi, per_pixel / stretch, world.background)
                    }
                    None => world.background,
                };
            }
            *out = acc * inv;
        }
    });
    if opts.gain != 1.0 || opts.offset != 0.0 || opts.noise_sigma > 0.0 {
        let mut rng = Rng::new(opts.noise_seed);
        for v in &mut data {
            let n = if opts.noise_sigma > 0.0 {
                opts.noise_sigma * rng.gaussian() as f32
            } else {
                0.0
            };
            *v = opts.gain * *v + opts.offset + n;
        }
    }
    // An 8-bit camera: clamp and quantise.
    for v in &mut data {
        *v = (v.clamp(0.0, 1.0) * 255.0).round() / 255.0;
    }
    GrayImage::new(w, h, data)
}

/// The ideal pinhole pixel of the distorted sample (u, v) and the inverse map's stretch there.
fn ideal_sample(camera: &Camera, u: f64, v: f64) -> Option<(f64, f64, f64)> {
    let xd = camera.normalise(&nalgebra::Vector2::new(u, v));
    let (x, stretch) = camera.distortion.undistort_with_stretch(&xd)?;
    let p = camera.pixel(&x);
    Some((p.x, p.y, stretch))
}

/// The nearest quad hit by the ray through the ideal pixel (u, v), filtered from its mip-map at
/// the footprint of one sample (`per_pixel` samples to an ideal pixel); the background where
/// nothing is hit.
fn sample(quads: &[Projected], u: f64, v: f64, per_pixel: f64, background: f32) -> f32 {
    // The nearest hit first (its texel position and the pixel → texel map's denominator), then
    // one filtered texture lookup for it: a farther quad's texture is never read.
    let mut best_t = f64::INFINITY;
    let mut hit = None;
    for p in quads {
        if let Some([u0, u1, v0, v1]) = p.bounds {
            if u < u0 || u > u1 || v < v0 || v > v1 {
                continue;
            }
        }
        let den = p.w.x * u + p.w.y * v + p.w.z;
        let t = p.k / den;
        if !(t > 1e-6 && t < best_t) {
            continue;
        }
        let g = &p.g;
        let hx = g[(0, 0)] * u + g[(0, 1)] * v + g[(0, 2)];
        let hy = g[(1, 0)] * u + g[(1, 1)] * v + g[(1, 2)];
        let hz = g[(2, 0)] * u + g[(2, 1)] * v + g[(2, 2)];
        let (tx, ty) = (hx / hz, hy / hz);
        let tex = &p.quad.texture;
        if !(tx >= 0.0 && ty >= 0.0 && tx < tex.width() as f64 && ty < tex.height() as f64) {
            continue;
        }
        best_t = t;
        hit = Some((p, tx, ty, hz));
    }
    let Some((p, tx, ty, hz)) = hit else {
        return background;
    };
    // Footprint: the Jacobian of the pixel → texel map, scaled to one sample.
    let g = &p.g;
    let dxu = (g[(0, 0)] - tx * g[(2, 0)]) / hz;
    let dyu = (g[(1, 0)] - ty * g[(2, 0)]) / hz;
    let dxv = (g[(0, 1)] - tx * g[(2, 1)]) / hz;
    let dyv = (g[(1, 1)] - ty * g[(2, 1)]) / hz;
    // The longer of the two image axes' texel steps (one square root, not two `hypot` calls).
    let rho = (dxu * dxu + dyu * dyu).max(dxv * dxv + dyv * dyv).sqrt() / per_pixel;
    p.quad.texture.sample(tx, ty, rho)
}

/// A texture with its mip-map (each level the 2 × 2 box average of the one before).
#[derive(Debug, Clone, PartialEq)]
pub struct MipMap {
    levels: Vec<GrayImage>,
}

impl MipMap {
    /// The mip-map of an image.
    pub fn new(base: GrayImage) -> Self {
        let mut levels = vec![base];
        loop {
            let l = levels.last().expect("non-empty");
            if l.width < 2 || l.height < 2 {
                break;
            }
            let (w, h) = (l.width / 2, l.height / 2);
            let mut d = Vec::with_capacity(w * h);
            for y in 0..h {
                for x in 0..w {
                    d.push(
                        0.25 * (l.at(2 * x, 2 * y)
                            + l.at(2 * x + 1, 2 * y)
                            + l.at(2 * x, 2 * y + 1)
                            + l.at(2 * x + 1, 2 * y + 1)),
                    );
                }
            }
            levels.push(GrayImage::new(w, h, d));
        }
        MipMap { levels }
    }

    /// Width of level 0 in texels.
    pub fn width(&self) -> usize {
        self.levels[0].width
    }

    /// Height of level 0 in texels.
    pub fn height(&self) -> usize {
        self.levels[0].height
    }

    /// Trilinear sample at level-0 texel coordinates (x, y) (texel centres at +0.5) for a
    /// footprint of `rho` level-0 texels.
    pub fn sample(&self, x: f64, y: f64, rho: f64) -> f32 {
        let lod = if rho > 1.0 { rho.log2() } else { 0.0 };
        let max = (self.levels.len() - 1) as f64;
        let lod = lod.min(max);
        // lod ≥ 0: the cast is the floor.
        let l0 = lod as usize;
        let f = (lod - l0 as f64) as f32;
        let at = |l: usize| {
            let s = (1u64 << l) as f64;
            self.levels[l].bilinear(x / s - 0.5, y / s - 0.5)
        };
        if f == 0.0 || l0 + 1 >= self.levels.len() {
            at(l0)
        } else {
            at(l0) * (1.0 - f) + at(l0 + 1) * f
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every point of a quad in front of the camera projects inside its bounds; a quad with a
    /// corner behind the camera has none (every sample is tested).
    #[test]
    fn quad_points_project_inside_the_bounds() {
        let camera = Camera::seed();
        let corners = [
            Vector3::new(-3.0, -2.0, 10.0),
            Vector3::new(3.0, -2.0, 10.0),
            Vector3::new(3.0, 2.0, 12.0),
            Vector3::new(-3.0, 2.0, 12.0),
        ];
        let mut rng = Rng::new(3);
        for _ in 0..200 {
            let pose = Pose {
                x: rng.uniform_in(-2.0, 2.0),
                z: rng.uniform_in(-6.0, 0.0),
                phi: rng.uniform_in(-0.3, 0.3),
            };
            let [u0, u1, v0, v1] = image_bounds(&corners, &pose, &camera).unwrap();
            for _ in 0..50 {
                let (a, b) = (rng.uniform_in(0.0, 1.0), rng.uniform_in(0.0, 1.0));
                let x = (corners[0] * (1.0 - a) + corners[1] * a) * (1.0 - b)
                    + (corners[3] * (1.0 - a) + corners[2] * a) * b;
                let p = pose.rotation() * (x - pose.centre());
                let (u, v) = (
                    camera.alpha_x * p.x / p.z + camera.x0,
                    camera.alpha_y * p.y / p.z + camera.y0,
                );
                assert!(u > u0 && u < u1 && v > v0 && v < v1, "{pose:?}");
            }
        }
        let behind = Pose::from_degrees(0.0, 11.0, 0.0);
        assert_eq!(image_bounds(&corners, &behind, &camera), None);
    }

    #[test]
    fn mipmap_levels_average() {
        let base = GrayImage::new(4, 4, (0..16).map(|i| i as f32 / 15.0).collect());
        let m = MipMap::new(base);
        assert_eq!(m.levels.len(), 3);
        let l1 = &m.levels[1];
        assert!((l1.at(0, 0) - (0.0 + 1.0 + 4.0 + 5.0) / 4.0 / 15.0).abs() < 1e-6);
        // The coarsest level is the mean.
        let mean: f32 = (0..16).map(|i| i as f32 / 15.0).sum::<f32>() / 16.0;
        assert!((m.levels[2].at(0, 0) - mean).abs() < 1e-6);
        assert!((m.sample(2.0, 2.0, 100.0) - mean).abs() < 1e-6);
    }
}
