//! Pictures for people: keypoints on an image, and the inlier matches of two images side by
//! side like the seed's figure 5.9.

use std::path::Path;

use super::image::GrayImage;
use super::matching::Match;
use super::sift::Features;

/// An RGB raster.
pub struct Canvas {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

impl Canvas {
    /// A canvas showing `img` in gray at horizontal offset `dx` (the canvas is `width` wide).
    fn with_images(images: &[(&GrayImage, usize)], width: usize, height: usize) -> Canvas {
        let mut c = Canvas {
            width,
            height,
            rgb: vec![0; width * height * 3],
        };
        for (img, dx) in images {
            for y in 0..img.height.min(height) {
                for x in 0..img.width {
                    let v = (img.at(x, y).clamp(0.0, 1.0) * 255.0) as u8;
                    c.put(x + dx, y, [v, v, v]);
                }
            }
        }
        c
    }

    fn put(&mut self, x: usize, y: usize, col: [u8; 3]) {
        if x < self.width && y < self.height {
            let i = (y * self.width + x) * 3;
            self.rgb[i..i + 3].copy_from_slice(&col);
        }
    }

    /// A line by Bresenham's algorithm.
    fn line(&mut self, x0: f32, y0: f32, x1: f32, y1: f32, col: [u8; 3]) {
        let (mut x, mut y) = (x0.round() as i64, y0.round() as i64);
        let (xe, ye) = (x1.round() as i64, y1.round() as i64);
        let dx = (xe - x).abs();
        let dy = -(ye - y).abs();
        let sx = if x < xe { 1 } else { -1 };
        let sy = if y < ye { 1 } else { -1 };
        let mut err = dx + dy;
        loop {
            if x >= 0 && y >= 0 {
                self.put(x as usize, y as usize, col);
            }
            if x == xe && y == ye {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }

    /// A circle outline.
    fn circle(&mut self, cx: f32, cy: f32, r: f32, col: [u8; 3]) {
        let n = ((r * 6.0) as usize).max(12);
        for k in 0..n {
            let a = k as f32 / n as f32 * std::f32::consts::TAU;
            let x = cx + r * a.cos();
            let y = cy + r * a.sin();
            if x >= 0.0 && y >= 0.0 {
                self.put(x.round() as usize, y.round() as usize, col);
            }
        }
    }

    /// Width and height in pixels.
    pub(crate) fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// The pixels, RGB row by row (to draw text or more onto them).
    pub(crate) fn rgb_mut(&mut self) -> &mut [u8] {
        &mut self.rgb
    }

    /// Writes a PNG.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        image::RgbImage::from_raw(self.width as u32, self.height as u32, self.rgb.clone())
            .ok_or_else(|| anyhow::anyhow!("canvas size"))?
            .save(path)
            .map_err(|e| anyhow::anyhow!("cannot write '{}': {e}", path.display()))
    }
}

const GREEN: [u8; 3] = [40, 220, 60];
const RED: [u8; 3] = [230, 50, 40];
const YELLOW: [u8; 3] = [250, 220, 40];

/// Keypoints as circles of radius 2σ with a tick along their orientation.
pub fn keypoints_picture(img: &GrayImage, f: &Features) -> Canvas {
    let mut c = Canvas::with_images(&[(img, 0)], img.width, img.height);
    for k in &f.keypoints {
        let r = (2.0 * k.sigma).max(2.0);
        c.circle(k.x, k.y, r, YELLOW);
        c.line(
            k.x,
            k.y,
            k.x + r * k.angle.cos(),
            k.y + r * k.angle.sin(),
            YELLOW,
        );
    }
    c
}

/// A and B side by side, inlier matches as green lines, outliers as short red marks.
pub fn matches_picture(
    a: &GrayImage,
    b: &GrayImage,
    fa: &Features,
    fb: &Features,
    matches: &[Match],
    inliers: &[bool],
) -> Canvas {
    let w = a.width + b.width;
    let h = a.height.max(b.height);
    let mut c = Canvas::with_images(&[(a, 0), (b, a.width)], w, h);
    let dx = a.width as f32;
    for (m, &inl) in matches.iter().zip(inliers) {
        let ka = &fa.keypoints[m.a];
        let kb = &fb.keypoints[m.b];
        if inl {
            c.line(ka.x, ka.y, kb.x + dx, kb.y, GREEN);
        } else {
            c.circle(ka.x, ka.y, 2.0, RED);
            c.circle(kb.x + dx, kb.y, 2.0, RED);
        }
    }
    c
}
