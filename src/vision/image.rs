//! Grayscale f32 images: loading (PNG, JPEG, PGM), and the few operations the front end needs.

use std::path::Path;

/// A grayscale image with values in [0, 1], row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Row-major pixel values.
    pub data: Vec<f32>,
}

/// Why an image cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImageError {
    /// The file cannot be read.
    #[error("image '{path}': cannot read: {cause}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        cause: String,
    },
    /// The file is not a decodable PNG, JPEG or PGM/PPM image.
    #[error("image '{path}': not a readable PNG, JPEG or PNM image: {cause}")]
    Decode {
        /// The file.
        path: String,
        /// The decoder's message.
        cause: String,
    },
    /// The image is too small for the feature detector.
    #[error("image '{path}': {width}×{height} pixels is too small (at least {min}×{min} needed)")]
    TooSmall {
        /// The file.
        path: String,
        /// Its width.
        width: usize,
        /// Its height.
        height: usize,
        /// The minimum side.
        min: usize,
    },
}

/// Smallest side the detector accepts: one octave of 3 layers needs a border of 5 pixels and
/// some interior.
pub const MIN_SIDE: usize = 16;

impl GrayImage {
    /// An image from raw values (the caller guarantees `data.len() == width * height`).
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Self {
        assert_eq!(data.len(), width * height, "image data size");
        GrayImage {
            width,
            height,
            data,
        }
    }

    /// A constant image.
    pub fn filled(width: usize, height: usize, v: f32) -> Self {
        GrayImage::new(width, height, vec![v; width * height])
    }

    /// Loads PNG, JPEG or PGM (any bit depth or colour; converted to luma), checking the size.
    pub fn load(path: &Path) -> Result<GrayImage, ImageError> {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| ImageError::Read {
            path: name.clone(),
            cause: e.to_string(),
        })?;
        GrayImage::decode(&bytes, &name)
    }

    /// Decodes an image held in memory; `name` names it in errors.
    pub fn decode(bytes: &[u8], name: &str) -> Result<GrayImage, ImageError> {
        let dec = |cause: String| ImageError::Decode {
            path: name.to_string(),
            cause,
        };
        if bytes.is_empty() {
            return Err(dec("the file is empty".into()));
        }
        let img = image::load_from_memory(bytes).map_err(|e| dec(e.to_string()))?;
        let luma = img.to_luma32f();
        let (w, h) = (luma.width() as usize, luma.height() as usize);
        if w < MIN_SIDE || h < MIN_SIDE {
            return Err(ImageError::TooSmall {
                path: name.to_string(),
                width: w,
                height: h,
                min: MIN_SIDE,
            });
        }
        Ok(GrayImage::new(w, h, luma.into_raw()))
    }

    /// The value at (x, y).
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear sample at real coordinates (pixel centres at integers), clamped at the border.
    pub fn bilinear(&self, x: f64, y: f64) -> f32 {
        let xm = (self.width - 1) as f64;
        let ym = (self.height - 1) as f64;
        let x = x.clamp(0.0, xm);
        let y = y.clamp(0.0, ym);
        let x0 = x.floor() as usize;
        let y0 = y.floor() as usize;
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        let top = self.at(x0, y0) * (1.0 - fx) + self.at(x1, y0) * fx;
        let bot = self.at(x0, y1) * (1.0 - fx) + self.at(x1, y1) * fx;
        top * (1.0 - fy) + bot * fy
    }

    /// Saves as an 8-bit PNG.
    pub fn save_png(&self, path: &Path) -> anyhow::Result<()> {
        let buf: Vec<u8> = self
            .data
            .iter()
            .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect();
        image::GrayImage::from_raw(self.width as u32, self.height as u32, buf)
            .ok_or_else(|| anyhow::anyhow!("image buffer size"))?
            .save(path)
            .map_err(|e| anyhow::anyhow!("cannot write '{}': {e}", path.display()))
    }

    /// Standard deviation of the pixel values (a texture measure).
    pub fn std_dev(&self) -> f32 {
        let n = self.data.len() as f64;
        let mean = self.data.iter().map(|&v| v as f64).sum::<f64>() / n;
        let var = self
            .data
            .iter()
            .map(|&v| (v as f64 - mean).powi(2))
            .sum::<f64>()
            / n;
        var.sqrt() as f32
    }
}
