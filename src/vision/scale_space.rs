//! Gaussian scale space by octaves and its difference of Gaussians (Lowe 2004, §3; method §5.1).

use rayon::prelude::*;

use super::image::GrayImage;
use super::simd;

/// One octave: `layers + 3` Gaussian images and `layers + 2` differences, all `width × height`.
#[derive(Debug, Clone)]
pub struct Octave {
    /// Octave index (0 = input resolution, or −1 for the doubled image).
    pub index: i32,
    /// Width of this octave's images.
    pub width: usize,
    /// Height of this octave's images.
    pub height: usize,
    /// Gaussian images, σ = σ0 · 2^(i/layers) in this octave's pixels.
    pub gauss: Vec<Vec<f32>>,
    /// Differences `gauss[i+1] − gauss[i]`.
    pub dog: Vec<Vec<f32>>,
}

impl Octave {
    /// Scale from this octave's pixels to input-image pixels, 2^index.
    pub fn scale(&self) -> f32 {
        2f32.powi(self.index)
    }
}

/// Recycled image buffers: a frame's pyramid and gradient images go back here and serve the
/// next frame, which spares the allocator's fresh (page-faulting) memory in a control loop.
#[derive(Debug, Default)]
pub struct BufferPool {
    free: std::sync::Mutex<Vec<Vec<f32>>>,
}

impl BufferPool {
    /// A buffer of `n` values, recycled when one is free, for a caller that writes every value
    /// before reading it: a recycled buffer keeps an earlier frame's values (no clearing pass
    /// over the memory), a fresh one is zeroed.
    pub fn take(&self, n: usize) -> Vec<f32> {
        // The closest fit: a frame asks for the sizes the last one gave back, so each request
        // finds a buffer already of its length (nothing to fill).
        let recycled = self.free.lock().ok().and_then(|mut f| {
            let (i, _) = f
                .iter()
                .enumerate()
                .filter(|(_, v)| v.capacity() >= n)
                .min_by_key(|(_, v)| v.capacity())?;
            Some(f.swap_remove(i))
        });
        match recycled {
            Some(mut v) => {
                v.truncate(n);
                v.resize(n, 0.0);
                v
            }
            None => vec![0.0; n],
        }
    }

    /// Returns a buffer for reuse.
    pub fn give(&self, v: Vec<f32>) {
        if let Ok(mut f) = self.free.lock() {
            f.push(v);
        }
    }
}

/// How many further blurs of one image [`BaseImage`] keeps (the most recently used).
const KEPT_BLURS: usize = 4;

/// An image at the scale space's base blur (σ0 in input pixels; [`Features::base`]), with the
/// copies of it blurred further that were asked for ([`BaseImage::blurred`]). The last few are
/// kept, so that a target whose features are cached is blurred once for each blur asked of it,
/// not once a frame.
///
/// [`Features::base`]: super::Features::base
#[derive(Debug)]
pub struct BaseImage {
    image: GrayImage,
    /// (the further σ's bits, the image blurred by it), the most recently used last.
    blurred: std::sync::Mutex<Vec<(u32, std::sync::Arc<GrayImage>)>>,
}

impl BaseImage {
    /// `image`, taken to be at the base blur.
    pub fn new(image: GrayImage) -> Self {
        BaseImage {
            image,
            blurred: std::sync::Mutex::new(Vec::new()),
        }
    }

    /// The image.
    pub fn image(&self) -> &GrayImage {
        &self.image
    }

    /// The image blurred by a further Gaussian of `sigma` px (> 0; [`blur`]): from the kept
    /// copies when it was asked for lately, else computed and kept.
    pub fn blurred(&self, sigma: f32) -> std::sync::Arc<GrayImage> {
        let key = sigma.to_bits();
        if let Ok(mut kept) = self.blurred.lock() {
            if let Some(i) = kept.iter().position(|(k, _)| *k == key) {
                let entry = kept.remove(i);
                let image = entry.1.clone();
                kept.push(entry);
                return image;
            }
        }
        let (w, h) = (self.image.width, self.image.height);
        let data = blur(&self.image.data, w, h, sigma, &BufferPool::default());
        let image = std::sync::Arc::new(GrayImage::new(w, h, data));
        if let Ok(mut kept) = self.blurred.lock() {
            if kept.len() >= KEPT_BLURS {
                kept.remove(0);
            }
            kept.push((key, image.clone()));
        }
        image
    }
}

/// Equal when the images are: the kept blurs follow from the image.
impl PartialEq for BaseImage {
    fn eq(&self, other: &Self) -> bool {
        self.image == other.image
    }
}

/// A normalised 1-D Gaussian kernel of radius ⌈4σ⌉.
pub fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let r = (4.0 * sigma).ceil().max(1.0) as i32;
    let mut k: Vec<f32> = (-r..=r)
        .map(|i| (-(i * i) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    k.iter_mut().for_each(|v| *v /= s);
    k
}

/// Index reflected into [0, n) without repeating the edge (… 2 1 | 0 1 2 … n−1 | n−2 …).
#[inline]
fn reflect101(mut i: isize, n: usize) -> usize {
    let n = n as isize;
    if n == 1 {
        return 0;
    }
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * (n - 1) - i;
        } else {
            return i as usize;
        }
    }
}

/// Separable Gaussian blur with reflected borders. Rows are processed in parallel; the inner
/// loops are `simd::conv_row` and `simd::conv_column` (the kernel is symmetric).
pub fn blur(src: &[f32], w: usize, h: usize, sigma: f32, pool: &BufferPool) -> Vec<f32> {
    let k = gaussian_kernel(sigma);
    let r = k.len() / 2;
    // Horizontal pass into `tmp`.
    let mut tmp = pool.take(w * h);
    tmp.par_chunks_mut(w).enumerate().for_each_init(
        || vec![0.0f32; w + 2 * r],
        |padded, (y, out)| {
            let row = &src[y * w..(y + 1) * w];
            padded[r..r + w].copy_from_slice(row);
            for i in 0..r {
                padded[i] = row[reflect101(i as isize - r as isize, w)];
                padded[r + w + i] = row[reflect101((w + i) as isize, w)];
            }
            simd::conv_row(out, padded, &k);
        },
    );
    // Vertical pass: output row y from rows y − r ..= y + r of `tmp`.
    let mut dst = pool.take(w * h);
    dst.par_chunks_mut(w).enumerate().for_each_init(
        || Vec::with_capacity(k.len()),
        |rows, (y, out)| {
            rows.clear();
            rows.extend((-(r as isize)..=r as isize).map(|t| {
                let i = reflect101(y as isize + t, h);
                &tmp[i * w..(i + 1) * w]
            }));
            simd::conv_column(out, rows, &k);
        },
    );
    pool.give(tmp);
    dst
}

/// Every second pixel (the next octave's base, Lowe §3).
fn downsample(src: &[f32], w: usize, h: usize, pool: &BufferPool) -> (Vec<f32>, usize, usize) {
    let (nw, nh) = (w / 2, h / 2);
    let mut out = pool.take(nw * nh);
    for (y, o) in out.chunks_mut(nw.max(1)).enumerate().take(nh) {
        let row = &src[2 * y * w..];
        for (x, v) in o.iter_mut().enumerate() {
            *v = row[2 * x];
        }
    }
    (out, nw, nh)
}

/// Bilinear doubling of the image (Lowe's first octave at −1): output pixel (x, y) samples the
/// input at (x/2, y/2).
fn upsample(img: &GrayImage, pool: &BufferPool) -> GrayImage {
    let (sw, sh) = (img.width, img.height);
    let (w, h) = (sw * 2, sh * 2);
    let mut data = pool.take(w * h);
    data.par_chunks_mut(w).enumerate().for_each(|(y, out)| {
        let y0 = (y / 2).min(sh - 1);
        let y1 = if y % 2 == 1 { (y0 + 1).min(sh - 1) } else { y0 };
        let (r0, r1) = (
            &img.data[y0 * sw..(y0 + 1) * sw],
            &img.data[y1 * sw..(y1 + 1) * sw],
        );
        for (x, o) in out.iter_mut().enumerate() {
            let x0 = (x / 2).min(sw - 1);
            let x1 = if x % 2 == 1 { (x0 + 1).min(sw - 1) } else { x0 };
            *o = 0.25 * (r0[x0] + r0[x1] + r1[x0] + r1[x1]);
        }
    });
    GrayImage::new(w, h, data)
}

/// Parameters of the scale space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleSpaceParams {
    /// Layers per octave in which extrema are sought (Lowe: s = 3).
    pub layers: usize,
    /// σ0 of each octave's first image (Lowe: 1.6).
    pub sigma: f32,
    /// Blur already in the input image (Lowe: 0.5).
    pub initial_sigma: f32,
    /// Start from the doubled image (octave −1), as Lowe and OpenCV do: more keypoints, ~4× slower.
    pub upsample: bool,
}

/// The Gaussian and DoG pyramid of `img`: octaves until the smaller side falls below 16 px
/// (OpenCV: round(log2(min side)) − 2 octaves).
pub fn build(img: &GrayImage, p: &ScaleSpaceParams, pool: &BufferPool) -> Vec<Octave> {
    let up = p.upsample.then(|| upsample(img, pool));
    let (base_img, first) = match &up {
        Some(u) => (u, -1),
        None => (img, 0),
    };
    let init = if p.upsample {
        2.0 * p.initial_sigma
    } else {
        p.initial_sigma
    };
    let base_sigma = (p.sigma * p.sigma - init * init).max(0.01).sqrt();
    let mut base = blur(
        &base_img.data,
        base_img.width,
        base_img.height,
        base_sigma,
        pool,
    );
    let (mut w, mut h) = (base_img.width, base_img.height);
    if let Some(u) = up {
        pool.give(u.data);
    }
    let min_side = w.min(h) as f32;
    let n_octaves = ((min_side.log2().round() as i32) - 2).max(1) as usize;
    let k = 2f32.powf(1.0 / p.layers as f32);
    // Incremental blurs σ_i² − σ_{i−1}² in octave pixels.
    let inc: Vec<f32> = (1..p.layers + 3)
        .map(|i| {
            let prev = p.sigma * k.powi(i as i32 - 1);
            let cur = prev * k;
            (cur * cur - prev * prev).sqrt()
        })
        .collect();
    let mut octaves = Vec::with_capacity(n_octaves);
    for o in 0..n_octaves {
        if w < 8 || h < 8 {
            break;
        }
        let mut gauss = Vec::with_capacity(p.layers + 3);
        gauss.push(base);
        for s in &inc {
            let next = blur(gauss.last().expect("non-empty"), w, h, *s, pool);
            gauss.push(next);
        }
        let dog: Vec<Vec<f32>> = gauss
            .windows(2)
            .map(|g| {
                let mut d = pool.take(w * h);
                for ((o, a), b) in d.iter_mut().zip(&g[1]).zip(&g[0]) {
                    *o = a - b;
                }
                d
            })
            .collect();
        let (next, nw, nh) = downsample(&gauss[p.layers], w, h, pool);
        octaves.push(Octave {
            index: first + o as i32,
            width: w,
            height: h,
            gauss,
            dog,
        });
        base = next;
        w = nw;
        h = nh;
    }
    pool.give(base);
    octaves
}

/// Returns all of a pyramid's images to the pool.
pub fn recycle(octaves: Vec<Octave>, pool: &BufferPool) {
    for o in octaves {
        o.gauss.into_iter().chain(o.dog).for_each(|v| pool.give(v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_base_image_blurs_as_blur_does_and_keeps_its_last_blurs() {
        let (w, h) = (41, 29);
        let data: Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919) % 97) as f32 / 96.0)
            .collect();
        let base = BaseImage::new(GrayImage::new(w, h, data.clone()));
        let pool = BufferPool::default();
        let first = base.blurred(1.3);
        assert_eq!(first.data, blur(&data, w, h, 1.3, &pool));
        assert!(std::sync::Arc::ptr_eq(&first, &base.blurred(1.3)), "kept");
        // Up to what is kept, other blurs leave it, and are what `blur` gives.
        for s in 1..KEPT_BLURS {
            let sigma = 1.0 + s as f32;
            assert_eq!(base.blurred(sigma).data, blur(&data, w, h, sigma, &pool));
        }
        assert!(
            std::sync::Arc::ptr_eq(&first, &base.blurred(1.3)),
            "still kept"
        );
        // Then as many again: the least recently used goes, and is computed again.
        for s in 1..=KEPT_BLURS {
            base.blurred(10.0 + s as f32);
        }
        let recomputed = base.blurred(1.3);
        assert!(!std::sync::Arc::ptr_eq(&first, &recomputed), "dropped");
        assert_eq!(recomputed.data, first.data);
        // Equality is the image's.
        assert_eq!(base, BaseImage::new(GrayImage::new(w, h, data)));
    }

    #[test]
    fn kernel_is_normalised_and_blur_keeps_the_mean() {
        let k = gaussian_kernel(1.6);
        assert!((k.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert_eq!(k.len(), 2 * 7 + 1);
        let (w, h) = (37, 23);
        let src: Vec<f32> = (0..w * h)
            .map(|i| ((i * 7919) % 101) as f32 / 100.0)
            .collect();
        let b = blur(&src, w, h, 2.0, &BufferPool::default());
        let m0: f32 = src.iter().sum::<f32>() / src.len() as f32;
        let m1: f32 = b.iter().sum::<f32>() / b.len() as f32;
        assert!((m0 - m1).abs() < 0.02, "{m0} {m1}");
        // A constant image stays constant.
        let c = blur(&vec![0.3; w * h], w, h, 3.0, &BufferPool::default());
        assert!(c.iter().all(|v| (v - 0.3).abs() < 1e-5));
    }

    /// The blur written plainly: each pass pixel by pixel over a reflected copy, the centre tap
    /// first and then the pairs k_t (a + b), t = 1, 2, … — the order the fast passes promise.
    fn blur_reference(src: &[f32], w: usize, h: usize, sigma: f32) -> Vec<f32> {
        let k = gaussian_kernel(sigma);
        let r = k.len() / 2;
        let pass = |img: &[f32], at: &dyn Fn(&[f32], usize, isize) -> f32| -> Vec<f32> {
            (0..w * h)
                .map(|i| {
                    let mut v = k[r] * at(img, i, 0);
                    for t in 1..=r {
                        v += k[r + t] * (at(img, i, -(t as isize)) + at(img, i, t as isize));
                    }
                    v
                })
                .collect()
        };
        let along_row = |img: &[f32], i: usize, d: isize| {
            let (x, y) = (i % w, i / w);
            img[y * w + reflect101(x as isize + d, w)]
        };
        let along_column = |img: &[f32], i: usize, d: isize| {
            let (x, y) = (i % w, i / w);
            img[reflect101(y as isize + d, h) * w + x]
        };
        pass(&pass(src, &along_row), &along_column)
    }

    #[test]
    fn blur_gives_the_plain_convolutions_bits() {
        // Rows narrower and wider than the kernel, whole blocks and remainders, and an image
        // smaller than the kernel.
        for (w, h, sigma) in [(37, 23, 2.0), (37, 23, 3.0), (300, 150, 3.09), (5, 3, 1.6)] {
            let src: Vec<f32> = (0..w * h)
                .map(|i| ((i * 7919) % 101) as f32 / 100.0)
                .collect();
            let pool = BufferPool::default();
            assert_eq!(
                blur(&src, w, h, sigma, &pool),
                blur_reference(&src, w, h, sigma),
                "{w} × {h}, σ {sigma}"
            );
        }
    }

    #[test]
    fn reflect_indices() {
        assert_eq!(reflect101(-1, 5), 1);
        assert_eq!(reflect101(-2, 5), 2);
        assert_eq!(reflect101(5, 5), 3);
        assert_eq!(reflect101(12, 5), 4);
        assert_eq!(reflect101(3, 5), 3);
    }

    #[test]
    fn blur_of_an_impulse_is_the_kernel() {
        let (w, h) = (41, 41);
        let mut src = vec![0.0; w * h];
        src[20 * w + 20] = 1.0;
        let b = blur(&src, w, h, 2.0, &BufferPool::default());
        let k = gaussian_kernel(2.0);
        let r = k.len() / 2;
        for dy in 0..k.len() {
            for dx in 0..k.len() {
                let v = b[(20 + dy - r) * w + (20 + dx - r)];
                assert!((v - k[dy] * k[dx]).abs() < 1e-6);
            }
        }
    }
}
