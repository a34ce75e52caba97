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
    /// The image is larger than the front end accepts (its memory grows with the pixels).
    #[error("image '{path}': {width}×{height} pixels is too large (at most {max_side} pixels a side and {max_pixels} pixels in all)")]
    TooLarge {
        /// The file.
        path: String,
        /// Its width.
        width: u64,
        /// Its height.
        height: u64,
        /// The largest side accepted.
        max_side: u32,
        /// The most pixels accepted.
        max_pixels: u64,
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
/// Largest image file read, bytes.
pub const MAX_FILE_BYTES: u64 = 256 * 1024 * 1024;
/// Largest side accepted, pixels.
pub const MAX_SIDE: u32 = 8192;
/// Most pixels accepted (12 MP: a 4000 × 3000 camera; the scale space of such an image takes
/// about 1 GB).
pub const MAX_PIXELS: u64 = 12_000_000;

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
        let read_err = |cause: String| ImageError::Read {
            path: name.clone(),
            cause,
        };
        // Only a regular file of bounded size is read (not a device or a pipe that never ends).
        let meta = std::fs::metadata(path).map_err(|e| read_err(e.to_string()))?;
        if !meta.is_file() {
            return Err(read_err("not a regular file".into()));
        }
        if meta.len() > MAX_FILE_BYTES {
            return Err(read_err(format!(
                "{} bytes, more than the {MAX_FILE_BYTES} an image file may have",
                meta.len()
            )));
        }
        let bytes = std::fs::read(path).map_err(|e| read_err(e.to_string()))?;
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
        // The size from the header first, so that no decoder allocates for a huge image.
        let reader = || {
            image::ImageReader::new(std::io::Cursor::new(bytes))
                .with_guessed_format()
                .map_err(|e| dec(e.to_string()))
        };
        let (w, h) = reader()?
            .into_dimensions()
            .map_err(|e| dec(e.to_string()))?;
        let (w64, h64) = (u64::from(w), u64::from(h));
        if w > MAX_SIDE || h > MAX_SIDE || w64 * h64 > MAX_PIXELS {
            return Err(ImageError::TooLarge {
                path: name.to_string(),
                width: w64,
                height: h64,
                max_side: MAX_SIDE,
                max_pixels: MAX_PIXELS,
            });
        }
        let mut r = reader()?;
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(MAX_SIDE);
        limits.max_image_height = Some(MAX_SIDE);
        limits.max_alloc = Some(MAX_PIXELS * 16);
        r.limits(limits);
        let img = r.decode().map_err(|e| dec(e.to_string()))?;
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
    #[inline]
    pub fn bilinear(&self, x: f64, y: f64) -> f32 {
        let xm = (self.width - 1) as f64;
        let ym = (self.height - 1) as f64;
        let x = x.clamp(0.0, xm);
        let y = y.clamp(0.0, ym);
        // Non-negative after the clamp: the cast is the floor (`f64::floor` is a library call on
        // x86-64 without SSE4.1, and the renderer calls this twice a sample).
        let x0 = x as usize;
        let y0 = y as usize;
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
