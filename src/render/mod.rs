//! A renderer of scenes made of textured planar quads, seen by the robot's camera (method §3),
//! so that the closed loop can run on pixels (method §11). Each pixel is multisampled: n × n
//! samples say which quad it shows where (so edges do not alias), and each quad it shows is
//! looked up once, in its mip-map at the pixel's footprint (so distant textures do not alias).
//! Photometric changes (gain, offset), Gaussian sensor noise and occluders are applied on
//! request.

mod raster;
pub mod world;

pub use world::{Quad, World, WorldError};

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use crate::camera::Camera;
use crate::pose::Pose;
use crate::rng::Rng;
use crate::vision::GrayImage;
use raster::{Cover, Row, RowSamples};

/// Samples per pixel along each axis unless asked otherwise.
pub const DEFAULT_SUPERSAMPLING: usize = 2;
/// Most samples per pixel along each axis.
pub const MAX_SUPERSAMPLING: usize = 8;

/// How an image is rendered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Multisampling: n × n coverage samples per pixel (the texture is looked up once per
    /// pixel and quad it shows).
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

/// Per quad and frame: the homography G from pixel coordinates to texture coordinates, the
/// coverage test, and the quad's outline in the ideal image.
struct Projected<'a> {
    quad: &'a Quad,
    g: Matrix3<f64>,
    /// `None` for a camera on the quad's plane (it sees the quad edge-on: never hit).
    cover: Option<Cover>,
    /// The ideal image positions of the quad's corners when all four are in front of the
    /// camera: a sample far from this outline cannot hit the quad. `None` (test every sample)
    /// otherwise.
    corners_px: Option<[[f64; 2]; 4]>,
}

/// The ideal image positions of `corners` (world frame) seen by `camera` at `pose`, if all are
/// in front of it.
fn image_corners(
    corners: &[Vector3<f64>; 4],
    pose: &Pose,
    camera: &Camera,
) -> Option<[[f64; 2]; 4]> {
    let r = pose.rotation();
    let c = pose.centre();
    let mut out = [[0.0; 2]; 4];
    for (x, o) in corners.iter().zip(&mut out) {
        let p = r * (x - c);
        if p.z.is_nan() || p.z <= 1e-9 {
            return None;
        }
        *o = [
            camera.alpha_x * p.x / p.z + camera.x0,
            camera.alpha_y * p.y / p.z + camera.y0,
        ];
    }
    out.iter().flatten().all(|v| v.is_finite()).then_some(out)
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
    let g = q.plane_to_texture * plane;
    // The quad's centroid in plane coordinates (along e1, e2 from corner 0).
    let centre = q.corners.iter().fold((0.0, 0.0), |(a, b), x| {
        let d = x - q.corners[0];
        (a + q.e1.dot(&d) / 4.0, b + q.e2.dot(&d) / 4.0)
    });
    let size = (q.texture.width(), q.texture.height());
    Some(Projected {
        quad: q,
        g,
        cover: Cover::new(&g, &q.plane_to_texture, centre, &n_m, k, size),
        corners_px: image_corners(&q.corners, pose, camera),
    })
}

/// The quads seen by `camera` at `pose` (all but those it cannot project).
fn project_quads<'a>(
    quads: impl IntoIterator<Item = &'a Quad>,
    pose: &Pose,
    camera: &Camera,
) -> Vec<Projected<'a>> {
    quads
        .into_iter()
        .filter_map(|q| project_quad(q, pose, camera))
        .collect()
}

impl Projected<'_> {
    /// The quad's texture at the ideal pixel (u, v), filtered from its mip-map at the footprint
    /// of `footprint` ideal pixels.
    #[inline(always)]
    fn shade(&self, u: f64, v: f64, footprint: f64) -> f32 {
        let g = &self.g;
        let hx = g[(0, 0)] * u + g[(0, 1)] * v + g[(0, 2)];
        let hy = g[(1, 0)] * u + g[(1, 1)] * v + g[(1, 2)];
        let inv_hz = 1.0 / (g[(2, 0)] * u + g[(2, 1)] * v + g[(2, 2)]);
        let (tx, ty) = (hx * inv_hz, hy * inv_hz);
        // Footprint: the Jacobian of the pixel → texel map, scaled to the footprint.
        let s = footprint * inv_hz;
        let dxu = (g[(0, 0)] - tx * g[(2, 0)]) * s;
        let dyu = (g[(1, 0)] - ty * g[(2, 0)]) * s;
        let dxv = (g[(0, 1)] - tx * g[(2, 1)]) * s;
        let dyv = (g[(1, 1)] - ty * g[(2, 1)]) * s;
        // The longer of the two image axes' texel steps, squared.
        let rho2 = (dxu * dxu + dyu * dyu).max(dxv * dxv + dyv * dyv);
        self.quad.texture.sample_squared(tx, ty, rho2)
    }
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
    let quads = project_quads(world.quads.iter().chain(extra), pose, camera);
    let (w, h) = (camera.width as usize, camera.height as usize);
    let ss = opts.supersampling.max(1);
    let lens = (!camera.distortion.is_none()).then_some(camera);
    let map = map.filter(|m| m.camera == *camera && m.supersampling == ss);
    let mut data = vec![0.0f32; w * h];
    let frame = Frame {
        quads: &quads,
        background: world.background,
        supersampling: ss,
        lens,
        map,
        gathers: has_avx2(),
    };
    data.par_chunks_mut(w).enumerate().for_each_init(
        || Row::new(w, ss * ss),
        |row, (y, out)| rasterise(row, &frame, y, out),
    );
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
        // Non-negative: adding ½ and truncating rounds (`round` is a library call on x86-64).
        // `clamp` keeps NaN, `max` makes it 0.
        let level = v.clamp(0.0, 1.0).max(0.0) * 255.0 + 0.5;
        // SAFETY: finite and in [0.5, 255.5], inside i32's range.
        *v = unsafe { level.to_int_unchecked::<i32>() } as f32 / 255.0;
    }
    GrayImage::new(w, h, data)
}

/// Whether this CPU has AVX2.
fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// What a frame's rows are rendered from.
struct Frame<'a> {
    quads: &'a [Projected<'a>],
    background: f32,
    supersampling: usize,
    lens: Option<&'a Camera>,
    map: Option<&'a LensMap>,
    /// Whether texture lookups may use AVX2, eight pixels at a time (the CPU has AVX2).
    gathers: bool,
}

#[inline(always)]
fn rasterise_impl(row: &mut Row, frame: &Frame, y: usize, out: &mut [f32]) {
    let ss = frame.supersampling;
    place_samples(&mut row.samples, y, ss, frame.lens, frame.map);
    row.cover(frame.quads);
    row.shade(frame.quads, frame.background, out, frame.gathers);
}

crate::vision::simd::multiversion!(
    /// Pixel row `y` of `frame` into `out`, with `row`'s buffers.
    fn rasterise(row: &mut Row, frame: &Frame<'_>, y: usize, out: &mut [f32]) => rasterise_impl / rasterise_avx2
);

/// Where the samples of pixel row `y` look in the ideal image: the pinhole's regular grid of
/// `ss` × `ss` samples a pixel, or through the lens (from `map` where given).
#[inline(always)]
fn place_samples(
    s: &mut RowSamples,
    y: usize,
    ss: usize,
    lens: Option<&Camera>,
    map: Option<&LensMap>,
) {
    (s.regular, s.row) = (lens.is_none(), y);
    let n = s.u.len();
    if lens.is_none() {
        if s.grid != Some(ss) {
            // The regular grid, the same on every row: sample (sy, sx) of pixel x at
            // (x + (sx + ½)/ss − ½, y + (sy + ½)/ss − ½).
            let offset = |k: usize| (k as f32 + 0.5) / ss as f32 - 0.5;
            for i in 0..n {
                let (x, k) = (i / (ss * ss), i % (ss * ss));
                (s.u[i], s.v_offset[i]) = (x as f32 + offset(k % ss), offset(k / ss));
            }
            s.stretch.fill(1.0);
            s.grid = Some(ss);
        }
        let y = y as f32;
        for (v, o) in s.v.iter_mut().zip(&s.v_offset) {
            *v = y + o;
        }
        return;
    }
    s.grid = None;
    for i in 0..n {
        let (u, v) = sample_position(y, i, ss);
        let ideal = match map {
            Some(m) => {
                let [ui, vi, stretch] = m.samples[y * n + i];
                (!ui.is_nan()).then_some((ui, vi, stretch))
            }
            None => lens.and_then(|c| ideal_sample(c, u, v)),
        };
        let (u, v, stretch) = ideal.unwrap_or((f64::NAN, f64::NAN, f64::NAN));
        (s.u[i], s.v[i], s.stretch[i]) = (u as f32, v as f32, stretch as f32);
    }
}

/// The ideal pinhole pixel of the distorted sample (u, v) and the inverse map's stretch there.
fn ideal_sample(camera: &Camera, u: f64, v: f64) -> Option<(f64, f64, f64)> {
    let xd = camera.normalise(&nalgebra::Vector2::new(u, v));
    let (x, stretch) = camera.distortion.undistort_with_stretch(&xd)?;
    let p = camera.pixel(&x);
    Some((p.x, p.y, stretch))
}

/// log₂ x for x ≥ 1 (a footprint's square), within 3·10⁻⁶: a degree-6 polynomial in the
/// mantissa reduced to [√½, √2) (a least-squares fit on Chebyshev nodes), branch-free so that a
/// loop over pixels vectorises. An infinite x gives 128, beyond every mip level.
#[inline(always)]
fn log2(x: f32) -> f32 {
    const C: [f32; 7] = [
        -1.593_166_2e-6,
        1.442_713_8,
        -0.721_039_03,
        0.479_392_3,
        -0.368_821_7,
        0.321_648_78,
        -0.200_985_63,
    ];
    let bits = x.to_bits();
    let e = ((bits >> 23) & 0xff) as i32 - 127;
    let m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    // Above √2, halve the mantissa and count one more in the exponent.
    let high = m > std::f32::consts::SQRT_2;
    let (m, e) = if high { (m * 0.5, e + 1) } else { (m, e) };
    let r = m - 1.0;
    let p = C.iter().rev().fold(0.0, |acc, c| acc * r + c);
    e as f32 + p
}

/// The mip level for a footprint of √`rho2` level-0 texels: 0 for footprints up to a texel.
#[inline(always)]
fn level_of_detail(rho2: f32) -> f32 {
    if rho2 > 1.0 {
        0.5 * log2(rho2)
    } else {
        0.0
    }
}

/// Bilinear sample of `img` at (x, y) (pixel centres at integers), clamped at the border, with
/// `last` = (width − 1, height − 1) as reals.
#[inline(always)]
fn bilinear(img: &GrayImage, last: [f32; 2], x: f32, y: f32) -> f32 {
    let x = x.max(0.0).min(last[0]);
    let y = y.max(0.0).min(last[1]);
    // Non-negative after the clamp (NaN becomes 0 in `max`): truncation is the floor.
    // SAFETY: finite and in [0, width − 1] (or height), so inside i64's range; the saturating
    // `as` costs more than the lookup.
    let (x0, y0) = unsafe { (x.to_int_unchecked::<i64>(), y.to_int_unchecked::<i64>()) };
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let (x0, y0) = (x0 as usize, y0 as usize);
    // The next texel right and down, or this one at the last column or row.
    let dx = usize::from(x < last[0]);
    let dy = if y < last[1] { img.width } else { 0 };
    let i = y0 * img.width + x0;
    let d = &img.data;
    let top = d[i] + (d[i + dx] - d[i]) * fx;
    let bot = d[i + dy] + (d[i + dy + dx] - d[i + dy]) * fx;
    top + (bot - top) * fy
}

/// A texture with its mip-map (each level the 2 × 2 box average of the one before).
#[derive(Debug, Clone, PartialEq)]
pub struct MipMap {
    levels: Vec<GrayImage>,
    /// Each level's last column and row, (width − 1, height − 1), as reals.
    last: Vec<[f32; 2]>,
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
        let last = levels
            .iter()
            .map(|l| [(l.width - 1) as f32, (l.height - 1) as f32])
            .collect();
        MipMap { levels, last }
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
        self.sample_squared(x, y, rho * rho)
    }

    /// The coarsest level's number.
    fn coarsest(&self) -> f32 {
        (self.levels.len() - 1) as f32
    }

    /// [`MipMap::sample`] for the footprint's square `rho2` (no square root).
    #[inline(always)]
    fn sample_squared(&self, x: f64, y: f64, rho2: f64) -> f32 {
        self.trilinear(x as f32, y as f32, level_of_detail(rho2 as f32))
    }

    /// Trilinear sample at level-0 texel coordinates (x, y) and mip level `lod` (clamped to
    /// the levels there are; NaN gives level 0).
    #[inline(always)]
    fn trilinear(&self, x: f32, y: f32, lod: f32) -> f32 {
        // `max` makes NaN 0.
        let lod = lod.max(0.0).min(self.coarsest());
        // SAFETY: finite and in [0, levels − 1], inside i32's range; truncation is the floor.
        let l0 = unsafe { lod.to_int_unchecked::<i32>() };
        let f = lod - l0 as f32;
        let l0 = l0 as usize;
        // 2^-l from its bits (l < 64): the product is the quotient x / 2^l, exactly.
        let s = f32::from_bits((127 - l0 as u32) << 23);
        let fine = bilinear(&self.levels[l0], self.last[l0], x * s - 0.5, y * s - 0.5);
        if f == 0.0 || l0 + 1 >= self.levels.len() {
            return fine;
        }
        let (s, l1) = (0.5 * s, l0 + 1);
        let coarse = bilinear(&self.levels[l1], self.last[l1], x * s - 0.5, y * s - 0.5);
        fine * (1.0 - f) + coarse * f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default world and a board that reaches behind the camera from some poses.
    pub(super) fn test_world() -> World {
        let mut world = World::default_world();
        let board = Quad::with_texture(
            "long",
            [
                [-3.0, 0.5, -8.0],
                [-2.0, 0.5, -8.0],
                [-2.0, 1.5, 9.0],
                [-3.0, 1.5, 9.0],
            ],
            world.quads[0].texture.clone(),
        )
        .unwrap();
        world.quads.push(board);
        world
    }

    pub(super) fn random_pose(rng: &mut Rng) -> Pose {
        Pose {
            x: rng.uniform_in(-2.0, 2.0),
            z: rng.uniform_in(-6.0, 0.0),
            phi: rng.uniform_in(-0.5, 0.5),
        }
    }

    /// What each sample of pixel row `y` sees, tested against the quads `quads`.
    fn coverage(quads: &[Projected], y: usize, camera: &Camera, ss: usize) -> Vec<u32> {
        let mut row = Row::new(camera.width as usize, ss * ss);
        let lens = (!camera.distortion.is_none()).then_some(camera);
        place_samples(&mut row.samples, y, ss, lens, None);
        row.cover(quads);
        row.seen().to_vec()
    }

    /// The outline only prunes: with every quad tested at every sample, every sample sees the
    /// same quad, on rows crossing every quad, for a quad partly behind the camera too.
    #[test]
    fn the_outline_prunes_only_samples_that_miss() {
        let world = test_world();
        let camera = Camera::seed();
        let mut rng = Rng::new(3);
        let mut seen_quads = std::collections::BTreeSet::new();
        for _ in 0..40 {
            let pose = random_pose(&mut rng);
            let pruned = project_quads(&world.quads, &pose, &camera);
            let full: Vec<Projected> = project_quads(&world.quads, &pose, &camera)
                .into_iter()
                .map(|p| Projected {
                    corners_px: None,
                    ..p
                })
                .collect();
            for y in (0..camera.height as usize).step_by(7) {
                let a = coverage(&pruned, y, &camera, 2);
                assert_eq!(a, coverage(&full, y, &camera, 2), "{pose:?} row {y}");
                seen_quads.extend(a);
            }
        }
        // Every quad and the background were seen.
        assert_eq!(seen_quads.len(), world.quads.len() + 1, "{seen_quads:?}");
    }

    /// The nearest hit of the ray through the ideal pixel (u, v) of `camera` at `pose`, traced
    /// on its own (the ray's intersection with each quad's plane, its plane coordinates carried
    /// to texels): the quad's index and the texel, or `None` for the background.
    fn traced(
        quads: &[Quad],
        pose: &Pose,
        camera: &Camera,
        u: f64,
        v: f64,
    ) -> Option<(usize, f64, f64)> {
        let d = pose.rotation().transpose()
            * camera.k().try_inverse().unwrap()
            * Vector3::new(u, v, 1.0);
        let c = pose.centre();
        let mut best = (f64::INFINITY, None);
        for (i, q) in quads.iter().enumerate() {
            let t = (q.offset - q.normal.dot(&c)) / q.normal.dot(&d);
            let x = c + t * d - q.corners[0];
            let texel = q.plane_to_texture * Vector3::new(q.e1.dot(&x), q.e2.dot(&x), 1.0);
            let (tx, ty) = (texel.x / texel.z, texel.y / texel.z);
            let (w, h) = (q.texture.width() as f64, q.texture.height() as f64);
            if t > 1e-6 && t < best.0 && tx >= 0.0 && ty >= 0.0 && tx < w && ty < h {
                best = (t, Some((i, tx, ty)));
            }
        }
        best.1
    }

    /// Each sample sees the quad the ray tracer finds, but for samples within the single
    /// precision's rounding of an edge (at most one in 10⁴).
    #[test]
    fn coverage_is_the_traced_nearest_hit() {
        let world = test_world();
        let camera = Camera::seed();
        let mut rng = Rng::new(5);
        let (mut samples, mut differ) = (0usize, 0usize);
        for _ in 0..10 {
            let pose = random_pose(&mut rng);
            let quads = project_quads(&world.quads, &pose, &camera);
            assert_eq!(quads.len(), world.quads.len());
            for y in (0..camera.height as usize).step_by(5) {
                for (i, q) in coverage(&quads, y, &camera, 2).into_iter().enumerate() {
                    let (u, v) = sample_position(y, i, 2);
                    let expected = traced(&world.quads, &pose, &camera, u, v).map(|h| h.0 as u32);
                    samples += 1;
                    differ += usize::from(expected != (q != raster::BACKGROUND).then_some(q));
                }
            }
        }
        assert!(
            differ * 10_000 <= samples,
            "{differ} of {samples} samples differ"
        );
    }

    /// The multisampled image against a supersampled ray tracing of the same view (each sample
    /// traced and filtered at its own footprint, by finite differences): close to it, though
    /// the texture filter differs (one lookup a pixel at the pixel's footprint, not n × n at a
    /// sample's).
    #[test]
    fn the_image_is_close_to_a_supersampled_ray_tracing() {
        let world = World::default_world();
        let camera = Camera::seed();
        let opts = RenderOptions::default();
        let ss = opts.supersampling;
        let mut rng = Rng::new(7);
        for _ in 0..3 {
            let pose = random_pose(&mut rng);
            let image = render(&world, &pose, &camera, &opts, &[]);
            let (mut sum, mut worst) = (0.0f64, 0.0f64);
            let mut pixels = 0usize;
            for y in (0..camera.height as usize).step_by(3) {
                for x in (0..camera.width as usize).step_by(3) {
                    let mut acc = 0.0;
                    for s in 0..ss * ss {
                        let (u, v) = sample_position(y, x * ss * ss + s, ss);
                        let step = 0.5 / ss as f64;
                        acc += match traced(&world.quads, &pose, &camera, u, v) {
                            None => world.background as f64,
                            Some((i, tx, ty)) => {
                                let at = |du: f64, dv: f64| {
                                    traced(&world.quads, &pose, &camera, u + du, v + dv)
                                        .filter(|h| h.0 == i)
                                        .map(|h| (h.1, h.2))
                                };
                                let rho = match (
                                    at(step, 0.0),
                                    at(-step, 0.0),
                                    at(0.0, step),
                                    at(0.0, -step),
                                ) {
                                    (Some(a), Some(b), Some(c), Some(d)) => {
                                        let du = ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt();
                                        let dv = ((c.0 - d.0).powi(2) + (c.1 - d.1).powi(2)).sqrt();
                                        du.max(dv)
                                    }
                                    _ => 1.0, // at an edge
                                };
                                world.quads[i].texture.sample(tx, ty, rho) as f64
                            }
                        };
                    }
                    let reference = (acc / (ss * ss) as f64).clamp(0.0, 1.0);
                    let d = (image.at(x, y) as f64 - reference).abs();
                    (sum, worst) = (sum + d, worst.max(d));
                    pixels += 1;
                }
            }
            let mean = sum / pixels as f64;
            eprintln!(
                "{pose:?}: mean |difference| {:.2} levels, worst {:.1}",
                mean * 255.0,
                worst * 255.0
            );
            assert!(
                mean * 255.0 < 2.0,
                "mean difference {} levels",
                mean * 255.0
            );
        }
    }

    /// The AVX2 build of a row (where the CPU has it) and the portable one give the same
    /// pixels, bit for bit, through the lens too (and beyond 64 samples a pixel).
    #[test]
    fn the_dispatched_rows_are_the_portable_rows() {
        let world = test_world();
        let lens_camera = crate::calibration::parse_str(
            "image_width: 640\nimage_height: 480\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [400, 0, 320, 0, 400, 240, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [-0.3, 0.1, 0.001, -0.001, 0.0]\n",
            "lens.yaml",
        )
        .expect("a valid calibration");
        let mut rng = Rng::new(13);
        for camera in [Camera::seed(), lens_camera] {
            for ss in [1, 2, 3, 9] {
                let pose = random_pose(&mut rng);
                let quads = project_quads(&world.quads, &pose, &camera);
                let frame = Frame {
                    quads: &quads,
                    background: world.background,
                    supersampling: ss,
                    lens: (!camera.distortion.is_none()).then_some(&camera),
                    map: None,
                    gathers: has_avx2(),
                };
                let w = camera.width as usize;
                let mut row = Row::new(w, ss * ss);
                for y in (0..camera.height as usize).step_by(11) {
                    let (mut a, mut b) = (vec![0.0; w], vec![0.0; w]);
                    rasterise(&mut row, &frame, y, &mut a);
                    let portable = Frame {
                        gathers: false,
                        ..frame
                    };
                    rasterise_impl(&mut row, &portable, y, &mut b);
                    let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&a), bits(&b), "row {y}, {ss} samples");
                }
            }
        }
    }

    /// The polynomial log₂ against the library's, over the range of footprints.
    #[test]
    fn log2_is_within_its_bound() {
        let mut rng = Rng::new(11);
        for _ in 0..100_000 {
            let x = 2f64.powf(rng.uniform_in(0.0, 120.0)) as f32;
            assert!((log2(x) - x.log2()).abs() < 3e-6 * x.log2().max(1.0), "{x}");
        }
        for x in [1.0, 2.0, std::f32::consts::SQRT_2, 3.0, f32::MAX] {
            assert!((log2(x) - x.log2()).abs() < 3e-6 * x.log2().max(1.0), "{x}");
        }
        assert_eq!(log2(f32::INFINITY), 128.0);
        assert_eq!(level_of_detail(f32::NAN), 0.0);
        assert_eq!(level_of_detail(0.5), 0.0);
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
