//! The animation of an image-based run (`animation.png`, an animated PNG): per kept frame, the
//! target image and the current view with the inlier matches of its homography, beside a top
//! view of the world with the path so far, the robot and the goal.
//!
//! Frames are drawn with plotters into an RGB buffer, mapped to a fixed palette (64 grays for
//! the images, a few colours for the drawing) and written as an 8-bit indexed APNG, which keeps
//! the file a few hundred kilobytes to a few megabytes.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{anyhow, Context};
use plotters::prelude::*;

use crate::app::figures::{top_outline, Scene};
use crate::app::plot::colors;
use crate::runtime::Target;
use crate::servo::AnimationFrame;
use crate::sim::Sample;

/// Width and height of a frame, px.
const SIZE: (u32, u32) = (760, 400);
/// The left column's width: the current view, shrunk to fit.
const LEFT: u32 = crate::servo::ANIMATION_VIEW_WIDTH as u32;
/// Seconds each frame is shown.
const FRAME_DELAY: (u16, u16) = (1, 8);
/// The most match lines drawn per frame (every inlier is dotted).
const MAX_LINES: usize = 40;
/// Gray levels of the palette.
const GRAYS: usize = 64;

/// Writes the animation of a run's `frames` to `path` (an APNG that loops).
pub fn write_animation(
    path: &Path,
    frames: &[AnimationFrame],
    target: &Target,
    samples: &[Sample],
    scene: &Scene,
    goal: (f64, f64),
) -> anyhow::Result<()> {
    if frames.is_empty() {
        return Err(anyhow!("no frames to animate"));
    }
    crate::app::plot::register_font();
    // The target at half the current view's size.
    let thumb_shrink = 2 * frames[0].shrink;
    let thumb = crate::servo::shrunk(target.image(), thumb_shrink);
    let bounds = top_view_bounds(samples, scene, goal);
    let palette = Palette::new();
    let file = std::fs::File::create(path)
        .with_context(|| format!("cannot create '{}'", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), SIZE.0, SIZE.1);
    enc.set_color(png::ColorType::Indexed);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_palette(palette.rgb.clone());
    enc.set_animated(frames.len() as u32, 0)?;
    enc.set_frame_delay(FRAME_DELAY.0, FRAME_DELAY.1)?;
    let mut writer = enc.write_header()?;
    let mut rgb = vec![0u8; (SIZE.0 * SIZE.1 * 3) as usize];
    let mut indexed = vec![0u8; (SIZE.0 * SIZE.1) as usize];
    for f in frames {
        draw_frame(
            &mut rgb,
            f,
            (&thumb, thumb_shrink),
            target,
            samples,
            scene,
            goal,
            bounds,
        )
        .map_err(|e| anyhow!("cannot draw the animation: {e}"))?;
        palette.map(&rgb, &mut indexed);
        writer.write_image_data(&indexed)?;
    }
    writer
        .finish()
        .with_context(|| format!("cannot write '{}'", path.display()))
}

/// The top view's x and z range: the whole path, the scene and the goal, with a margin, as a
/// square (equal scale on both axes).
fn top_view_bounds(samples: &[Sample], scene: &Scene, goal: (f64, f64)) -> (f64, f64, f64, f64) {
    let points = samples
        .iter()
        .map(|s| (s.pose.x, s.pose.z))
        .chain(scene.patch.iter().map(|p| (p.x, p.z)))
        .chain(scene.quads.iter().flatten().map(|p| (p.x, p.z)))
        .chain(std::iter::once(goal))
        .filter(|p| p.0.is_finite() && p.1.is_finite());
    let (mut x0, mut x1, mut z0, mut z1) = (goal.0, goal.0, goal.1, goal.1);
    for (x, z) in points {
        x0 = x0.min(x);
        x1 = x1.max(x);
        z0 = z0.min(z);
        z1 = z1.max(z);
    }
    let half = 0.55 * (x1 - x0).max(z1 - z0).max(1.0);
    let (cx, cz) = (0.5 * (x0 + x1), 0.5 * (z0 + z1));
    (cx - half, cx + half, cz - half, cz + half)
}

/// Copies an 8-bit gray image into the RGB buffer at (x0, y0).
fn blit(rgb: &mut [u8], (w, h, px): &(usize, usize, Vec<u8>), x0: usize, y0: usize) {
    let width = SIZE.0 as usize;
    for y in 0..*h {
        for x in 0..*w {
            let (cx, cy) = (x0 + x, y0 + y);
            if cx < width && cy < SIZE.1 as usize {
                let v = px[y * w + x];
                let i = (cy * width + cx) * 3;
                rgb[i..i + 3].copy_from_slice(&[v, v, v]);
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn draw_frame(
    rgb: &mut [u8],
    f: &AnimationFrame,
    (thumb, thumb_shrink): (&(usize, usize, Vec<u8>), usize),
    target: &Target,
    samples: &[Sample],
    scene: &Scene,
    goal: (f64, f64),
    (x0, x1, z0, z1): (f64, f64, f64, f64),
) -> Result<(), Box<dyn std::error::Error>> {
    rgb.fill(255);
    let current_top = thumb.1 + 30;
    blit(rgb, thumb, 0, 0);
    blit(rgb, &f.image, 0, current_top);
    let root = BitMapBackend::with_buffer(rgb, SIZE).into_drawing_area();
    let font = |size: u32| ("sans-serif", size).into_font();
    // The matches: every inlier dotted in the current view, some joined to the target.
    let tk = &target.features().keypoints;
    let step = f.inliers.len().div_ceil(MAX_LINES).max(1);
    for (i, &(a, x, y)) in f.inliers.iter().enumerate() {
        let s = f.shrink as f32;
        let cur = ((x / s) as i32, current_top as i32 + (y / s) as i32);
        if i % step == 0 {
            if let Some(k) = tk.get(a) {
                let ts = thumb_shrink as f32;
                let tgt = ((k.x / ts) as i32, (k.y / ts) as i32);
                root.draw(&PathElement::new(
                    vec![tgt, cur],
                    colors::GREEN.mix(0.8).stroke_width(1),
                ))?;
            }
        }
        root.draw(&Circle::new(cur, 2, colors::GREEN.filled()))?;
    }
    let label = |text: String, at: (i32, i32)| Text::new(text, at, font(15).color(&BLACK));
    root.draw(&label("target".into(), (thumb.0 as i32 + 8, 4)))?;
    root.draw(&label(
        format!("t = {:.1} s", f.t),
        (thumb.0 as i32 + 8, 26),
    ))?;
    root.draw(&label(
        format!("{} inliers", f.inliers.len()),
        (thumb.0 as i32 + 8, 48),
    ))?;
    root.draw(&label("current view".into(), (4, current_top as i32 - 20)))?;
    let d = (f.pose.x - goal.0).hypot(f.pose.z - goal.1);
    root.draw(&label(
        format!("{d:.3} m from the goal"),
        (thumb.0 as i32 + 8, 70),
    ))?;
    // The top view.
    let (_, right) = root.split_horizontally(LEFT + 10);
    let mut chart = ChartBuilder::on(&right)
        .margin(8)
        .caption("top view (x, z) [m]", font(15))
        .x_label_area_size(24)
        .y_label_area_size(36)
        .build_cartesian_2d(x0..x1, z0..z1)?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(235, 235, 235))
        .label_style(font(11))
        .draw()?;
    for q in &scene.quads {
        chart.draw_series(LineSeries::new(
            top_outline(q),
            colors::GREY.stroke_width(2),
        ))?;
    }
    if !scene.patch.is_empty() {
        chart.draw_series(LineSeries::new(
            top_outline(&scene.patch),
            BLACK.stroke_width(3),
        ))?;
    }
    let so_far: Vec<(f64, f64)> = samples
        .iter()
        .take_while(|s| s.t <= f.t)
        .map(|s| (s.pose.x, s.pose.z))
        .collect();
    chart.draw_series(LineSeries::new(so_far, colors::BLUE.stroke_width(2)))?;
    // The robot: a triangle along its heading (forward is (−sin φ, cos φ), method §2).
    let (s, c) = f.pose.phi.sin_cos();
    let len = 0.022 * (x1 - x0);
    let (fx, fz) = (-s, c);
    let (px, pz) = (f.pose.x, f.pose.z);
    chart.draw_series(std::iter::once(Polygon::new(
        vec![
            (px + 1.5 * len * fx, pz + 1.5 * len * fz),
            (px - len * fx + 0.7 * len * c, pz - len * fz + 0.7 * len * s),
            (px - len * fx - 0.7 * len * c, pz - len * fz - 0.7 * len * s),
        ],
        colors::ORANGE.filled(),
    )))?;
    chart.draw_series(std::iter::once(Cross::new(
        goal,
        7,
        colors::RED.stroke_width(3),
    )))?;
    root.present()?;
    Ok(())
}

/// A fixed palette: [`GRAYS`] gray levels, then the drawing's colours; RGB pixels are mapped to
/// their nearest entry (grays directly).
struct Palette {
    rgb: Vec<u8>,
    colours: Vec<[u8; 3]>,
}

impl Palette {
    fn new() -> Palette {
        let mut colours: Vec<[u8; 3]> = (0..GRAYS)
            .map(|i| {
                let v = (i * 255 / (GRAYS - 1)) as u8;
                [v, v, v]
            })
            .collect();
        for c in [
            colors::BLUE,
            colors::RED,
            colors::GREEN,
            colors::ORANGE,
            colors::GREY,
            RGBColor(235, 235, 235),
            RGBColor(170, 220, 175),
            RGBColor(160, 195, 225),
            RGBColor(240, 170, 165),
            RGBColor(250, 205, 160),
        ] {
            colours.push([c.0, c.1, c.2]);
        }
        Palette {
            rgb: colours.iter().flatten().copied().collect(),
            colours,
        }
    }

    fn nearest(&self, p: [u8; 3]) -> u8 {
        let d = |c: &[u8; 3]| -> i32 {
            (0..3)
                .map(|k| (i32::from(c[k]) - i32::from(p[k])).pow(2))
                .sum()
        };
        let mut best = 0;
        for (i, c) in self.colours.iter().enumerate() {
            if d(c) < d(&self.colours[best]) {
                best = i;
            }
        }
        best as u8
    }

    /// `rgb` as palette indices into `out`.
    fn map(&self, rgb: &[u8], out: &mut [u8]) {
        let mut cache: HashMap<[u8; 3], u8> = HashMap::new();
        for (px, o) in rgb.chunks_exact(3).zip(out.iter_mut()) {
            let p = [px[0], px[1], px[2]];
            *o = if p[0] == p[1] && p[1] == p[2] {
                ((usize::from(p[0]) * (GRAYS - 1) + 127) / 255) as u8
            } else {
                *cache.entry(p).or_insert_with(|| self.nearest(p))
            };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Grays map to the nearest of the 64 levels, the drawing's colours to themselves.
    #[test]
    fn the_palette_keeps_grays_and_colours() {
        let p = Palette::new();
        let mut out = [0u8; 4];
        p.map(
            &[0, 0, 0, 255, 255, 255, 31, 119, 180, 128, 128, 128],
            &mut out,
        );
        assert_eq!(out[0], 0);
        assert_eq!(out[1] as usize, GRAYS - 1);
        assert_eq!(p.colours[out[2] as usize], [31, 119, 180]);
        let g = p.colours[out[3] as usize][0];
        assert!((i32::from(g) - 128).abs() <= 2, "{g}");
        assert_eq!(p.rgb.len(), 3 * p.colours.len());
        assert!(p.colours.len() <= 256);
    }
}
