//! The generalisation set of the vision front end: image pairs with a known
//! homography, made here from textures, with each condition a robot's camera meets, alone and
//! combined, at graded strength.
//!
//! A pair is two views of a textured plane. The target view A looks at the texture's centre
//! head-on; the current view B sees it through a homography H (A → B) made of the plane seen
//! from an orbit angle τ about the texture's centre (the perspective), an in-plane rotation θ
//! and a zoom s about the image centre. Every pair has a mild base motion (τ = 10°, θ = 5°,
//! s = 1.1) so that none is the identity; the geometric conditions replace one of its parts.
//! The photometric conditions act on B only (A is the goal image, taken in good light), in a
//! fixed order: the optics (defocus, motion blur, vignetting), the exposure and gamma, the
//! scene (occlusion, clutter: patches of another texture that do not follow H), the sensor's
//! noise (Gaussian, Poisson), the JPEG coding. Values are in [0, 1] throughout.
//!
//! Everything is deterministic in the textures and the seed.

use nalgebra::{Matrix3, Vector2};

use crate::estimate::apply;
use crate::rng::Rng;
use crate::vision::GrayImage;

/// The size of both views, px (the seed's camera).
pub const SIZE: (usize, usize) = (640, 480);
/// The focal length of the orbit's perspective, px (the seed's camera).
const FOCAL_PX: f64 = 800.0;

/// One condition of a robot's camera, and its graded strengths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Condition {
    /// Only the base motion.
    Base,
    /// Additive Gaussian noise, σ as a fraction of the full range.
    GaussianNoise,
    /// Photon noise: Poisson with this many photons at full range.
    PoissonNoise,
    /// Horizontal motion blur, length in px.
    MotionBlur,
    /// Defocus: a disk of this radius in px.
    Defocus,
    /// Exposure: a gain, clipped at full range.
    Exposure,
    /// A gamma on the values.
    Gamma,
    /// Vignetting: the fraction of light lost at the corners.
    Vignetting,
    /// JPEG coding at this quality.
    Jpeg,
    /// Zoom of B against A.
    Scale,
    /// In-plane rotation, degrees.
    Rotation,
    /// Perspective: the orbit angle, degrees.
    Perspective,
    /// A flat occluder over this fraction of B.
    Occlusion,
    /// Clutter off the plane: patches of another texture over this fraction of B.
    Clutter,
    /// Dusk: exposure 0.3, gamma 1.5, Poisson noise of the given photons, JPEG 75.
    Dusk,
    /// A shaking robot: motion blur of this length and Gaussian noise σ = 0.02.
    Shake,
}

impl Condition {
    /// Every condition, in the tables' order.
    pub const ALL: [Condition; 16] = [
        Condition::Base,
        Condition::GaussianNoise,
        Condition::PoissonNoise,
        Condition::MotionBlur,
        Condition::Defocus,
        Condition::Exposure,
        Condition::Gamma,
        Condition::Vignetting,
        Condition::Jpeg,
        Condition::Scale,
        Condition::Rotation,
        Condition::Perspective,
        Condition::Occlusion,
        Condition::Clutter,
        Condition::Dusk,
        Condition::Shake,
    ];

    /// Its name in the tables.
    pub fn name(&self) -> &'static str {
        match self {
            Condition::Base => "base",
            Condition::GaussianNoise => "gaussian noise σ",
            Condition::PoissonNoise => "poisson noise, photons",
            Condition::MotionBlur => "motion blur, px",
            Condition::Defocus => "defocus radius, px",
            Condition::Exposure => "exposure gain",
            Condition::Gamma => "gamma",
            Condition::Vignetting => "vignetting",
            Condition::Jpeg => "jpeg quality",
            Condition::Scale => "scale",
            Condition::Rotation => "rotation, °",
            Condition::Perspective => "perspective, °",
            Condition::Occlusion => "occlusion, area",
            Condition::Clutter => "clutter, area",
            Condition::Dusk => "dusk, photons",
            Condition::Shake => "shake, blur px",
        }
    }

    /// The graded strengths, mildest first.
    pub fn strengths(&self) -> &'static [f64] {
        match self {
            Condition::Base => &[0.0],
            Condition::GaussianNoise => &[0.02, 0.05, 0.1],
            Condition::PoissonNoise => &[300.0, 100.0, 30.0],
            Condition::MotionBlur => &[3.0, 7.0, 15.0],
            Condition::Defocus => &[1.5, 3.0, 5.0],
            Condition::Exposure => &[0.5, 0.25, 2.5],
            Condition::Gamma => &[0.6, 1.6, 2.2],
            Condition::Vignetting => &[0.3, 0.6, 0.85],
            Condition::Jpeg => &[50.0, 20.0, 8.0],
            Condition::Scale => &[1.5, 2.0, 3.0],
            Condition::Rotation => &[30.0, 90.0, 180.0],
            Condition::Perspective => &[30.0, 45.0, 60.0],
            Condition::Occlusion => &[0.2, 0.4, 0.6],
            Condition::Clutter => &[0.1, 0.25, 0.4],
            Condition::Dusk => &[300.0, 100.0, 30.0],
            Condition::Shake => &[3.0, 7.0, 15.0],
        }
    }
}

/// One pair of the set.
#[derive(Debug, Clone)]
pub struct Pair {
    /// `<texture>-<condition>-<strength>`, a file-name-safe label.
    pub name: String,
    /// The texture's name.
    pub texture: String,
    /// The condition.
    pub condition: Condition,
    /// Its strength.
    pub strength: f64,
    /// The target view.
    pub a: GrayImage,
    /// The current view.
    pub b: GrayImage,
    /// The true homography A → B, pixels.
    pub h: Matrix3<f64>,
}

/// The views' geometry: orbit angle τ and rotation θ in degrees, zoom s.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Motion {
    tau_deg: f64,
    theta_deg: f64,
    zoom: f64,
}

/// The base motion every pair has.
const BASE: Motion = Motion {
    tau_deg: 10.0,
    theta_deg: 5.0,
    zoom: 1.1,
};

/// H (A → B) of `m`: the plane (A's image plane at unit depth) seen from the orbit angle τ about
/// its centre, then rotated by θ and zoomed by s about the image centre.
fn homography_of(m: &Motion) -> Matrix3<f64> {
    let (w, h) = (SIZE.0 as f64, SIZE.1 as f64);
    let t = Matrix3::new(1.0, 0.0, -w / 2.0, 0.0, 1.0, -h / 2.0, 0.0, 0.0, 1.0);
    let t_inv = Matrix3::new(1.0, 0.0, w / 2.0, 0.0, 1.0, h / 2.0, 0.0, 0.0, 1.0);
    // The plane z = 1 (centred coordinates over the focal length), seen from a camera on the
    // orbit about (0, 0, 1) by τ: K R (I + c nᵀ/d) K⁻¹ with n = (0, 0, −1), d = 1 (method §4).
    let tau = m.tau_deg.to_radians();
    let pose = crate::pose::Pose {
        x: tau.sin(),
        z: 1.0 - tau.cos(),
        phi: tau,
    };
    let plane = crate::geometry::Plane {
        normal: nalgebra::Vector3::new(0.0, 0.0, -1.0),
        d: 1.0,
    };
    let orbit = crate::geometry::homography_centred(&pose, &plane, FOCAL_PX, FOCAL_PX);
    let (s, c) = m.theta_deg.to_radians().sin_cos();
    let similarity = Matrix3::new(
        m.zoom * c,
        -m.zoom * s,
        0.0,
        m.zoom * s,
        m.zoom * c,
        0.0,
        0.0,
        0.0,
        1.0,
    );
    let hm = t_inv * similarity * orbit * t;
    hm / hm[(2, 2)]
}

/// The view of `texture` through `g` (image point → texture point); outside the texture, gray.
fn view(texture: &GrayImage, g: &Matrix3<f64>) -> GrayImage {
    let (w, h) = SIZE;
    let mut data = Vec::with_capacity(w * h);
    let (tw, th) = ((texture.width - 1) as f64, (texture.height - 1) as f64);
    for y in 0..h {
        for x in 0..w {
            let p = apply(g, &Vector2::new(x as f64, y as f64));
            let inside = p.x >= 0.0 && p.y >= 0.0 && p.x <= tw && p.y <= th;
            data.push(if inside {
                texture.bilinear(p.x, p.y)
            } else {
                0.5
            });
        }
    }
    GrayImage::new(w, h, data)
}

/// G_A: A's pixels onto the texture, A's centre on the texture's centre, scaled so that A spans
/// the texture's width (or height) — the goal view fills its frame.
fn target_map(texture: &GrayImage) -> Matrix3<f64> {
    let (w, h) = (SIZE.0 as f64, SIZE.1 as f64);
    let k = (texture.width as f64 / w).min(texture.height as f64 / h);
    let (cx, cy) = (texture.width as f64 / 2.0, texture.height as f64 / 2.0);
    Matrix3::new(
        k,
        0.0,
        cx - k * w / 2.0,
        0.0,
        k,
        cy - k * h / 2.0,
        0.0,
        0.0,
        1.0,
    )
}

/// The pair of `texture` under `condition` at `strength`; `other` is the clutter's texture.
pub fn make_pair(
    texture_name: &str,
    texture: &GrayImage,
    other: &GrayImage,
    condition: Condition,
    strength: f64,
    seed: u64,
) -> Pair {
    let mut motion = BASE;
    match condition {
        Condition::Scale => motion.zoom = strength,
        Condition::Rotation => motion.theta_deg = strength,
        Condition::Perspective => motion.tau_deg = strength,
        _ => {}
    }
    let h = homography_of(&motion);
    let g_a = target_map(texture);
    let h_inv = h
        .try_inverse()
        .expect("a homography of a proper motion is invertible");
    let a = view(texture, &g_a);
    let b = view(texture, &(g_a * h_inv));
    let mut rng = Rng::new(seed);
    let b = degrade(b, other, condition, strength, &mut rng);
    Pair {
        name: format!(
            "{texture_name}-{}-{strength}",
            format!("{condition:?}").to_lowercase()
        ),
        texture: texture_name.to_string(),
        condition,
        strength,
        a,
        b,
        h,
    }
}

/// B under the photometric part of `condition` (the module documentation's order).
fn degrade(
    mut b: GrayImage,
    other: &GrayImage,
    condition: Condition,
    strength: f64,
    rng: &mut Rng,
) -> GrayImage {
    match condition {
        Condition::Defocus => b = defocus(&b, strength),
        Condition::MotionBlur => b = motion_blur(&b, strength as usize),
        Condition::Vignetting => vignette(&mut b, strength),
        Condition::Exposure => map_values(&mut b, |v| (v * strength as f32).min(1.0)),
        Condition::Gamma => map_values(&mut b, |v| v.powf(strength as f32)),
        Condition::Occlusion => occlude(&mut b, strength, rng),
        Condition::Clutter => clutter(&mut b, other, strength, rng),
        Condition::GaussianNoise => gaussian_noise(&mut b, strength, rng),
        Condition::PoissonNoise => poisson_noise(&mut b, strength, rng),
        Condition::Jpeg => b = jpeg(&b, strength as u8),
        Condition::Dusk => {
            map_values(&mut b, |v| (v * 0.3).powf(1.5));
            poisson_noise(&mut b, strength, rng);
            b = jpeg(&b, 75);
        }
        Condition::Shake => {
            b = motion_blur(&b, strength as usize);
            gaussian_noise(&mut b, 0.02, rng);
        }
        Condition::Base | Condition::Scale | Condition::Rotation | Condition::Perspective => {}
    }
    b
}

fn map_values(b: &mut GrayImage, f: impl Fn(f32) -> f32) {
    for v in &mut b.data {
        *v = f(*v).clamp(0.0, 1.0);
    }
}

/// The image convolved with `kernel` ((dx, dy, weight), weights summing to 1), edges clamped.
fn convolve(b: &GrayImage, kernel: &[(i64, i64, f32)]) -> GrayImage {
    let (w, h) = (b.width as i64, b.height as i64);
    let mut data = Vec::with_capacity(b.data.len());
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0f32;
            for &(dx, dy, k) in kernel {
                let (xx, yy) = ((x + dx).clamp(0, w - 1), (y + dy).clamp(0, h - 1));
                s += k * b.data[(yy * w + xx) as usize];
            }
            // The weights' sum in f32 is 1 to a rounding.
            data.push(s.clamp(0.0, 1.0));
        }
    }
    GrayImage::new(b.width, b.height, data)
}

/// A disk of radius `r` px.
fn defocus(b: &GrayImage, r: f64) -> GrayImage {
    let n = r.ceil() as i64;
    let taps: Vec<(i64, i64)> = (-n..=n)
        .flat_map(|dy| (-n..=n).map(move |dx| (dx, dy)))
        .filter(|&(dx, dy)| ((dx * dx + dy * dy) as f64) <= r * r)
        .collect();
    let k = 1.0 / taps.len() as f32;
    let kernel: Vec<(i64, i64, f32)> = taps.into_iter().map(|(dx, dy)| (dx, dy, k)).collect();
    convolve(b, &kernel)
}

/// A horizontal box of `len` px.
fn motion_blur(b: &GrayImage, len: usize) -> GrayImage {
    let len = len.max(1) as i64;
    let k = 1.0 / len as f32;
    let kernel: Vec<(i64, i64, f32)> = (0..len).map(|i| (i - len / 2, 0, k)).collect();
    convolve(b, &kernel)
}

/// Light falling off as 1 − k (r / r_corner)².
fn vignette(b: &mut GrayImage, k: f64) {
    let (cx, cy) = (b.width as f64 / 2.0, b.height as f64 / 2.0);
    let r2 = cx * cx + cy * cy;
    for y in 0..b.height {
        for x in 0..b.width {
            let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
            b.data[y * b.width + x] *= (1.0 - k * (dx * dx + dy * dy) / r2) as f32;
        }
    }
}

/// A flat gray rectangle of `fraction` of the area, of the image's aspect, placed at random.
fn occlude(b: &mut GrayImage, fraction: f64, rng: &mut Rng) {
    let (w, h) = (b.width as f64, b.height as f64);
    let (rw, rh) = (w * fraction.sqrt(), h * fraction.sqrt());
    let (x0, y0) = (rng.uniform_in(0.0, w - rw), rng.uniform_in(0.0, h - rh));
    let gray = rng.uniform_in(0.2, 0.8) as f32;
    for y in y0 as usize..(y0 + rh) as usize {
        for x in x0 as usize..(x0 + rw) as usize {
            b.data[y * b.width + x] = gray;
        }
    }
}

/// Square patches of `other` (at its own scale, anywhere in it) pasted over `fraction` of the
/// area in all: objects in front of the plane.
fn clutter(b: &mut GrayImage, other: &GrayImage, fraction: f64, rng: &mut Rng) {
    let side = 96usize.min(other.width).min(other.height);
    let patches = (fraction * (b.width * b.height) as f64 / (side * side) as f64).round() as usize;
    for _ in 0..patches {
        let x0 = rng.uniform_in(0.0, (b.width - side) as f64) as usize;
        let y0 = rng.uniform_in(0.0, (b.height - side) as f64) as usize;
        let sx = rng.uniform_in(0.0, (other.width - side) as f64) as usize;
        let sy = rng.uniform_in(0.0, (other.height - side) as f64) as usize;
        for y in 0..side {
            for x in 0..side {
                b.data[(y0 + y) * b.width + x0 + x] = other.data[(sy + y) * other.width + sx + x];
            }
        }
    }
}

fn gaussian_noise(b: &mut GrayImage, sigma: f64, rng: &mut Rng) {
    for v in &mut b.data {
        *v = (*v + (sigma * rng.gaussian()) as f32).clamp(0.0, 1.0);
    }
}

/// Poisson counts of `photons` × value, over `photons` (by the normal approximation above 30
/// expected photons, exactly by inversion below).
fn poisson_noise(b: &mut GrayImage, photons: f64, rng: &mut Rng) {
    for v in &mut b.data {
        let lambda = photons * f64::from(*v);
        let n = if lambda > 30.0 {
            (lambda + lambda.sqrt() * rng.gaussian()).round().max(0.0)
        } else {
            // Knuth's product of uniforms.
            let limit = (-lambda).exp();
            let (mut k, mut p) = (0.0, rng.uniform());
            while p > limit {
                k += 1.0;
                p *= rng.uniform();
            }
            k
        };
        *v = ((n / photons) as f32).clamp(0.0, 1.0);
    }
}

/// The image through a JPEG encoder at `quality` (1–100) and back (the `image` crate's coder).
fn jpeg(b: &GrayImage, quality: u8) -> GrayImage {
    let bytes: Vec<u8> = b
        .data
        .iter()
        .map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
        .collect();
    let mut out = Vec::new();
    let mut enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality.max(1));
    if enc
        .encode(
            &bytes,
            b.width as u32,
            b.height as u32,
            image::ExtendedColorType::L8,
        )
        .is_err()
    {
        return b.clone();
    }
    GrayImage::decode(&out, "jpeg").unwrap_or_else(|_| b.clone())
}

/// The mean distance, px, between where `h` and the truth `truth` carry the corners of a
/// `width` × `height` image: the accuracy measure of the Oxford benchmark.
pub fn corner_error(h: &Matrix3<f64>, truth: &Matrix3<f64>, width: f64, height: f64) -> f64 {
    [
        (0.0, 0.0),
        (width - 1.0, 0.0),
        (width - 1.0, height - 1.0),
        (0.0, height - 1.0),
    ]
    .iter()
    .map(|&(x, y)| {
        let p = Vector2::new(x, y);
        (apply(h, &p) - apply(truth, &p)).norm()
    })
    .sum::<f64>()
        / 4.0
}

/// The image with its values rounded to 8 bits, as a camera delivers them.
pub fn quantised(img: &GrayImage) -> GrayImage {
    let data = img
        .data
        .iter()
        .map(|v| (v * 255.0).round().clamp(0.0, 255.0) / 255.0)
        .collect();
    GrayImage::new(img.width, img.height, data)
}

/// The set: every condition at every strength on every texture; pair i's noise seeded by
/// (`seed`, i). Each texture's clutter comes from the next texture.
pub fn generalisation_set(textures: &[(String, GrayImage)], seed: u64) -> Vec<Pair> {
    let mut out = Vec::new();
    for (ti, (name, tex)) in textures.iter().enumerate() {
        let other = &textures[(ti + 1) % textures.len()].1;
        for c in Condition::ALL {
            for &s in c.strengths() {
                let i = out.len();
                out.push(make_pair(
                    name,
                    tex,
                    other,
                    c,
                    s,
                    crate::rng::index_seed(seed, 0, i),
                ));
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The true H carries A's texture points onto B's: away from the border, B(H x) = A(x) to
    /// the interpolation's error, for the geometric conditions at their strongest.
    #[test]
    fn b_is_a_seen_through_h() {
        let tex = crate::vision::synthetic::texture(900, 700, 3);
        for (c, s) in [
            (Condition::Base, 0.0),
            (Condition::Scale, 3.0),
            (Condition::Rotation, 180.0),
            (Condition::Perspective, 60.0),
        ] {
            let p = make_pair("t", &tex, &tex, c, s, 1);
            let (mut err, mut n) = (0.0f64, 0);
            for y in (40..440).step_by(7) {
                for x in (40..600).step_by(7) {
                    let q = apply(&p.h, &Vector2::new(x as f64, y as f64));
                    if q.x < 2.0 || q.y < 2.0 || q.x > 637.0 || q.y > 477.0 {
                        continue;
                    }
                    err += f64::from((p.b.bilinear(q.x, q.y) - p.a.at(x, y)).abs());
                    n += 1;
                }
            }
            assert!(n > 200, "{c:?}: {n} points in view");
            // Bilinear twice over a smooth texture: a few hundredths of the range on average;
            // a wrong H would give the texture's own contrast (about 0.1).
            assert!(
                err / (n as f64) < 0.02,
                "{c:?} {s}: mean |B(Hx) − A(x)| = {}",
                err / n as f64
            );
        }
    }

    /// The homography of a motion is the one asked for: at τ = 0, θ = 90°, s = 2 it is the
    /// similarity about the image centre; the orbit's perspective foreshortens the side that
    /// turns away.
    #[test]
    fn the_homography_is_the_motion() {
        let h = homography_of(&Motion {
            tau_deg: 0.0,
            theta_deg: 90.0,
            zoom: 2.0,
        });
        let q = apply(&h, &Vector2::new(420.0, 240.0));
        assert!((q - Vector2::new(320.0, 440.0)).norm() < 1e-9, "{q}");
        let h = homography_of(&Motion {
            tau_deg: 40.0,
            theta_deg: 0.0,
            zoom: 1.0,
        });
        let width = |y: f64, x0: f64, x1: f64| {
            (apply(&h, &Vector2::new(x1, y)) - apply(&h, &Vector2::new(x0, y))).norm()
        };
        // The centre stays; a horizontal segment is shortened (the plane is seen obliquely).
        assert!(
            (apply(&h, &Vector2::new(320.0, 240.0)) - Vector2::new(320.0, 240.0)).norm() < 1e-9
        );
        assert!(width(240.0, 220.0, 420.0) < 200.0 * 0.9);
    }

    /// Each condition changes B and only B; noise is the asked-for σ; the set is deterministic.
    #[test]
    fn conditions_act_as_named() {
        let tex = crate::vision::synthetic::texture(900, 700, 4);
        let other = crate::vision::synthetic::texture(600, 500, 5);
        let base = make_pair("t", &tex, &other, Condition::Base, 0.0, 9);
        let noisy = make_pair("t", &tex, &other, Condition::GaussianNoise, 0.05, 9);
        assert_eq!(base.a.data, noisy.a.data);
        let d: Vec<f64> = base
            .b
            .data
            .iter()
            .zip(&noisy.b.data)
            .map(|(x, y)| f64::from(y - x))
            .collect();
        let sd = (d.iter().map(|v| v * v).sum::<f64>() / d.len() as f64).sqrt();
        assert!((sd - 0.05).abs() < 0.005, "σ = {sd}");
        for c in Condition::ALL {
            for &s in c.strengths() {
                let p = make_pair("t", &tex, &other, c, s, 9);
                assert!(
                    p.b.data.iter().all(|v| (0.0..=1.0).contains(v)),
                    "{c:?} {s}"
                );
                if c != Condition::Base {
                    assert_ne!(p.b.data, base.b.data, "{c:?} {s} changed nothing");
                }
                let again = make_pair("t", &tex, &other, c, s, 9);
                assert_eq!(p.b.data, again.b.data, "{c:?} {s} not deterministic");
            }
        }
    }
}
