//! The closed loop on pixels (method §11): the renderer is the camera, given the robot's pose;
//! the [`HomingRuntime`] turns each of its images into the command, as on a robot.

use std::time::Instant;

use crate::camera::Camera;
use crate::measurement::FrameStats;
use crate::pose::Pose;
use crate::render::{render_through, LensMap, Quad, RenderOptions, World};
use crate::runtime::{ControlLoop, HomingRuntime, Target, VisualSensor};
use crate::scenario::sections::FaultSettings;
use crate::sim::{Course, Decided, Pilot, Run};
use crate::vision::GrayImage;

/// An occluding quad shown in the current images from `from` to `to` seconds.
#[derive(Debug, Clone, PartialEq)]
pub struct Occluder {
    /// The quad.
    pub quad: Quad,
    /// First time, s.
    pub from: f64,
    /// Last time, s.
    pub to: f64,
}

/// A camera that is given its pose: the simulated camera of an image-based run.
pub trait PoseCamera {
    /// The frame at time `t` with the camera at `world_pose` (world frame): its time stamp and
    /// image, or `None` when no frame arrives.
    fn capture(&mut self, t: f64, world_pose: &Pose) -> Option<(f64, GrayImage)>;
}

/// The renderer as a camera: the world seen from the pose, with the photometric changes, the
/// noise of each frame (seeded by its number) and the occluder when active.
pub struct RenderedCamera {
    world: World,
    camera: Camera,
    options: RenderOptions,
    occluder: Option<Occluder>,
    frame: u64,
    /// The lens's sample positions, computed once (a lens camera only).
    lens: Option<LensMap>,
}

impl RenderedCamera {
    /// A camera of `world` with the true `camera` model; `options` apply to every frame.
    pub fn new(
        world: World,
        camera: Camera,
        options: RenderOptions,
        occluder: Option<Occluder>,
    ) -> Self {
        let lens = LensMap::new(&camera, options.supersampling);
        RenderedCamera {
            world,
            camera,
            options,
            occluder,
            frame: 0,
            lens,
        }
    }

    /// The image at `world_pose` without photometric changes or noise (the target image).
    pub fn clean_image(&self, world_pose: &Pose) -> GrayImage {
        let clean = RenderOptions {
            supersampling: self.options.supersampling,
            ..RenderOptions::default()
        };
        render_through(
            &self.world,
            world_pose,
            &self.camera,
            &clean,
            &[],
            self.lens.as_ref(),
        )
    }

    /// The image of frame number `frame` at world pose `world_pose` and time `t`.
    pub fn image(&self, world_pose: &Pose, t: f64, frame: u64) -> GrayImage {
        let mut opts = self.options;
        opts.noise_seed = self
            .options
            .noise_seed
            .wrapping_add(frame.wrapping_mul(0x9E37_79B9));
        let extra: Vec<Quad> = self
            .occluder
            .iter()
            .filter(|o| t >= o.from && t <= o.to)
            .map(|o| o.quad.clone())
            .collect();
        render_through(
            &self.world,
            world_pose,
            &self.camera,
            &opts,
            &extra,
            self.lens.as_ref(),
        )
    }
}

impl PoseCamera for RenderedCamera {
    fn capture(&mut self, t: f64, world_pose: &Pose) -> Option<(f64, GrayImage)> {
        let img = self.image(world_pose, t, self.frame);
        self.frame += 1;
        Some((t, img))
    }
}

/// A camera with the faults a real one has ([`FaultSettings`]): frames that do not arrive,
/// frames that arrive late, a frozen camera repeating one frame, corrupted frames, and a
/// sudden change of exposure.
pub struct FaultyCamera<C: PoseCamera> {
    camera: C,
    faults: FaultSettings,
    /// Frames taken, oldest first, for the late ones.
    queue: std::collections::VecDeque<(f64, GrayImage)>,
    /// The frame a frozen camera repeats.
    frozen: Option<(f64, GrayImage)>,
    frame: u64,
}

impl<C: PoseCamera> FaultyCamera<C> {
    /// `camera` with `faults`.
    pub fn new(camera: C, faults: FaultSettings) -> Self {
        FaultyCamera {
            camera,
            faults,
            queue: std::collections::VecDeque::new(),
            frozen: None,
            frame: 0,
        }
    }
}

fn within(window: Option<[f64; 2]>, t: f64) -> bool {
    window.is_some_and(|[a, b]| t >= a && t <= b)
}

impl<C: PoseCamera> PoseCamera for FaultyCamera<C> {
    fn capture(&mut self, t: f64, world_pose: &Pose) -> Option<(f64, GrayImage)> {
        let f = self.faults;
        self.frame += 1;
        let (stamp, mut img) = self.camera.capture(t, world_pose)?;
        if let Some(e) = f.exposure {
            if t >= e.at {
                for v in &mut img.data {
                    // An 8-bit camera: the gain, clipped and quantised.
                    *v = ((*v * e.gain).clamp(0.0, 1.0) * 255.0).round() / 255.0;
                }
            }
        }
        if within(f.corrupted, t) {
            let mut rng = crate::rng::Rng::new(f.seed.wrapping_add(self.frame));
            for v in &mut img.data {
                *v = rng.uniform_in(0.0, 1.0) as f32;
            }
        }
        if within(f.frozen, t) {
            let held = self.frozen.get_or_insert((stamp, img));
            return Some((held.0, held.1.clone()));
        }
        self.frozen = None;
        if within(f.dropped, t) {
            return None;
        }
        self.queue.push_back((stamp, img));
        if self.queue.len() > f.late_frames {
            self.queue.pop_front()
        } else {
            None
        }
    }
}

/// A frame kept for a picture: the current image, its features and the matches H was
/// estimated from.
#[derive(Debug, Clone)]
pub struct FramePicture {
    /// Time, s.
    pub t: f64,
    /// The current image.
    pub image: GrayImage,
    /// Its features.
    pub features: crate::vision::Features,
    /// The matches the homography was estimated from (empty without an estimate).
    pub support: Vec<crate::vision::matching::Match>,
    /// Their inlier flags.
    pub inliers: Vec<bool>,
}

/// The most frames an animation of a run keeps (the frames are taken at an even stride).
pub const MAX_ANIMATION_FRAMES: u64 = 40;
/// The largest an animation shows the current view, px: larger images are shrunk by a whole
/// factor to fit (a 640 × 480 camera by 2).
pub(crate) const ANIMATION_VIEW_WIDTH: usize = 320;
/// See [`ANIMATION_VIEW_WIDTH`].
pub(crate) const ANIMATION_VIEW_HEIGHT: usize = 240;

/// One frame of a run's animation: where the robot was, what it saw (at half resolution) and
/// the inlier matches its homography came from.
#[derive(Debug, Clone)]
pub struct AnimationFrame {
    /// Time, s.
    pub t: f64,
    /// The robot's world pose.
    pub pose: Pose,
    /// The current image shrunk by `shrink` (each `shrink` × `shrink` block averaged), 8 bits:
    /// width, height, pixels.
    pub image: (usize, usize, Vec<u8>),
    /// The whole factor the image was shrunk by.
    pub shrink: usize,
    /// The inlier matches: the target keypoint's index and the current keypoint's position in
    /// full-resolution pixels.
    pub inliers: Vec<(usize, f32, f32)>,
}

/// The frames at the start, the middle of the planned run and the end, and the frames of the
/// run's animation.
#[derive(Debug, Clone, Default)]
pub struct FramePictures {
    /// The first frame.
    pub start: Option<FramePicture>,
    /// The frame at the middle of the planned number of frames.
    pub middle: Option<FramePicture>,
    /// The last frame.
    pub end: Option<FramePicture>,
    /// Every `stride`-th frame and the last, for the animation.
    pub animation: Vec<AnimationFrame>,
    middle_index: u64,
    stride: u64,
    tail_off_stride: bool,
    count: u64,
}

impl FramePictures {
    /// Keeps the frames of a run planned for `frames` frames.
    pub fn new(frames: u64) -> Self {
        FramePictures {
            middle_index: frames / 2,
            stride: frames.div_ceil(MAX_ANIMATION_FRAMES).max(1),
            ..FramePictures::default()
        }
    }

    fn keep(&mut self, p: FramePicture, pose: Pose) {
        let shrink = p
            .image
            .width
            .div_ceil(ANIMATION_VIEW_WIDTH)
            .max(p.image.height.div_ceil(ANIMATION_VIEW_HEIGHT))
            .max(1);
        let frame = AnimationFrame {
            t: p.t,
            pose,
            image: shrunk(&p.image, shrink),
            shrink,
            inliers: p
                .support
                .iter()
                .zip(&p.inliers)
                .filter(|(_, &inl)| inl)
                .map(|(m, _)| {
                    let b = &p.features.keypoints[m.b];
                    (m.a, b.x, b.y)
                })
                .collect(),
        };
        // The latest frame always ends the animation; the one before it goes if off the stride.
        if self.tail_off_stride {
            self.animation.pop();
        }
        self.animation.push(frame);
        self.tail_off_stride = self.count % self.stride.max(1) != 0;
        if self.count == 0 {
            self.start = Some(p.clone());
        }
        if self.count == self.middle_index {
            self.middle = Some(p.clone());
        }
        self.end = Some(p);
        self.count += 1;
    }
}

/// `img` shrunk by a whole `factor` (each factor × factor block averaged; a partial block at the
/// right or bottom edge dropped), 8 bits: width, height, pixels.
pub(crate) fn shrunk(img: &GrayImage, factor: usize) -> (usize, usize, Vec<u8>) {
    let f = factor.max(1);
    let (w, h) = (img.width / f, img.height / f);
    let mut out = Vec::with_capacity(w * h);
    let norm = 1.0 / (f * f) as f32;
    for y in 0..h {
        for x in 0..w {
            let mut sum = 0.0;
            for dy in 0..f {
                for dx in 0..f {
                    sum += img.at(f * x + dx, f * y + dy);
                }
            }
            out.push(((sum * norm).clamp(0.0, 1.0) * 255.0).round() as u8);
        }
    }
    (w, h, out)
}

/// The pilot of an image-based run: a camera given the pose, and the runtime.
pub struct CameraPilot<C: PoseCamera> {
    camera: C,
    target_pose: Pose,
    runtime: HomingRuntime,
    pictures: Option<FramePictures>,
}

impl<C: PoseCamera> CameraPilot<C> {
    /// A pilot whose camera looks from the robot's pose (relative to `target_pose`, the world
    /// pose of the goal) and whose runtime decides.
    pub fn new(camera: C, target_pose: Pose, runtime: HomingRuntime) -> Self {
        CameraPilot {
            camera,
            target_pose,
            runtime,
            pictures: None,
        }
    }

    /// The same pilot, keeping the pictures of the start, middle and end frames.
    pub fn keeping_pictures(mut self, pictures: FramePictures) -> Self {
        self.pictures = Some(pictures);
        self
    }

    /// The runtime.
    pub fn runtime(&self) -> &HomingRuntime {
        &self.runtime
    }

    /// The pictures kept.
    pub fn pictures(&self) -> Option<&FramePictures> {
        self.pictures.as_ref()
    }
}

impl<C: PoseCamera> Pilot for CameraPilot<C> {
    type Frame = FrameStats;

    fn decide(
        &mut self,
        t: f64,
        seen_at: f64,
        rel: &Pose,
        _heading: Option<(f64, f64)>,
    ) -> Decided<FrameStats> {
        let t0 = Instant::now();
        let Some((stamp, img)) = self
            .camera
            .capture(seen_at, &rel.compose_from(&self.target_pose))
        else {
            let cmd = self.runtime.missed(t);
            let stats = FrameStats {
                rejected: Some(crate::measurement::MeasureError::NoImage.to_string()),
                ..FrameStats::default()
            };
            return Decided {
                cmd,
                frame: stats,
                measurement: None,
            };
        };
        let render_ms = t0.elapsed().as_secs_f64() * 1e3;
        let step = self.runtime.step_stamped(t, stamp, &img);
        let mut stats = step.frame.stats;
        stats.render_ms = render_ms;
        if let Some(p) = self.pictures.as_mut() {
            let (support, inliers) = step
                .frame
                .estimate
                .as_ref()
                .map(|e| {
                    let (s, i) = e.homography_support();
                    (s.to_vec(), i.to_vec())
                })
                .unwrap_or_default();
            p.keep(
                FramePicture {
                    t,
                    image: img,
                    features: step.frame.features,
                    support,
                    inliers,
                },
                rel.compose_from(&self.target_pose),
            );
        }
        Decided {
            cmd: step.decision.cmd,
            frame: stats,
            measurement: step.frame.measurement.ok(),
        }
    }

    fn control(&self) -> &ControlLoop {
        self.runtime.control()
    }
}

/// The world a scenario's images are rendered from: `[servo] world`, or the embedded default.
pub(crate) fn world_of(s: &crate::scenario::Scenario) -> Result<World, crate::render::WorldError> {
    match &s.servo.world {
        Some(p) => World::load(p),
        None => Ok(World::default_world()),
    }
}

/// The corners of every quad a scenario's images show: its world's and the occluder's.
pub fn scene_quads(
    s: &crate::scenario::Scenario,
) -> Result<Vec<[nalgebra::Vector3<f64>; 4]>, crate::render::WorldError> {
    let mut quads: Vec<_> = world_of(s)?.quads.iter().map(|q| q.corners).collect();
    if let Some(o) = &s.servo.occluder {
        quads.push(o.corners.map(|c| nalgebra::Vector3::new(c[0], c[1], c[2])));
    }
    Ok(quads)
}

/// The rendered camera and the visual sensor of a scenario's `[servo]` settings (the world is
/// read here; the target image is rendered at the goal).
pub fn image_sensor(
    s: &crate::scenario::Scenario,
) -> Result<(RenderedCamera, VisualSensor), crate::render::WorldError> {
    let v = &s.servo;
    let world = world_of(s)?;
    let occluder = match v.occluder {
        Some(o) => {
            let quad = Quad::new("occluder", o.corners, GrayImage::filled(16, 16, o.gray))
                .map_err(|cause| crate::render::WorldError::BadQuad {
                    source_name: s.source_name.clone(),
                    index: 0,
                    name: "servo.occluder".into(),
                    cause,
                })?;
            Some(Occluder {
                quad,
                from: o.from,
                to: o.to,
            })
        }
        None => None,
    };
    let params = v.front_end();
    let render_options = RenderOptions {
        supersampling: v.supersampling,
        gain: v.gain,
        offset: v.offset,
        noise_sigma: v.noise_sigma,
        noise_seed: v.seed,
    };
    let camera = RenderedCamera::new(world, s.camera, render_options, occluder);
    let mut target = Target::from_image(camera.clean_image(&s.target), &params);
    // The switching rule needs to know whether the plane is in view: the patch's corners as the
    // target image shows them, carried into each current image by the measured homography.
    let patch = s.view_check().patch;
    let corners = patch.corners();
    let patch_px = [0, 1, 2, 3].map(|i| s.camera.project(&corners[i]));
    if let (true, [Some(a), Some(b), Some(c), Some(d)]) = (s.switching.is_some(), patch_px) {
        target = target.with_patch([a, b, c, d]);
    }
    let sensor = VisualSensor::new(target, s.controller.camera, params, v.planar_motion_check());
    Ok((camera, sensor))
}

/// A camera that shows each frame it delivers to an observer (its time stamp, the world pose
/// it was taken at, the image) before handing it on.
pub struct ObservedCamera<C: PoseCamera, F: FnMut(f64, &Pose, &GrayImage)> {
    camera: C,
    observer: F,
}

impl<C: PoseCamera, F: FnMut(f64, &Pose, &GrayImage)> ObservedCamera<C, F> {
    /// `camera`, observed by `observer`.
    pub fn new(camera: C, observer: F) -> Self {
        ObservedCamera { camera, observer }
    }
}

impl<C: PoseCamera, F: FnMut(f64, &Pose, &GrayImage)> PoseCamera for ObservedCamera<C, F> {
    fn capture(&mut self, t: f64, world_pose: &Pose) -> Option<(f64, GrayImage)> {
        let frame = self.camera.capture(t, world_pose)?;
        (self.observer)(frame.0, world_pose, &frame.1);
        Some(frame)
    }
}

/// Runs the scenario on rendered images: the run (with its log) and the pictures of its start,
/// middle and end frames. `recorder` keeps the run ([`Scenario::recorder`], perhaps cancelled
/// by a signal).
///
/// [`Scenario::recorder`]: crate::scenario::Scenario::recorder
pub fn run_servo(
    s: &crate::scenario::Scenario,
    recorder: crate::sim::RunRecorder,
) -> Result<(Run, FramePictures, Target), crate::render::WorldError> {
    run_servo_observed(s, recorder, |_, _, _| {})
}

/// [`run_servo`] with each frame the runtime is given (faults applied) shown to `observer`:
/// its time stamp, the world pose it was taken at and the image.
pub fn run_servo_observed(
    s: &crate::scenario::Scenario,
    recorder: crate::sim::RunRecorder,
    observer: impl FnMut(f64, &Pose, &GrayImage),
) -> Result<(Run, FramePictures, Target), crate::render::WorldError> {
    let (camera, sensor) = image_sensor(s)?;
    let target = sensor.target().clone();
    let control = ControlLoop::new(s.controller_config(), s.sim.hold_time);
    let course = Course {
        start: s.start,
        target: s.target,
        params: s.sim,
    };
    let frames = (s.sim.steps() / s.sim.period_steps()) as u64 + 1;
    let camera = ObservedCamera::new(FaultyCamera::new(camera, s.servo.faults), observer);
    let pilot = CameraPilot::new(camera, s.target, HomingRuntime::from_parts(sensor, control))
        .keeping_pictures(FramePictures::new(frames));
    let (run, mut pilot) = crate::sim::simulate(&course, pilot, recorder);
    let pictures = pilot.pictures.take().unwrap_or_default();
    Ok((run, pictures, target))
}

/// The scenario's run on rendered images, nothing kept but what `recorder` keeps (no pictures,
/// no observer): what a Monte Carlo study on images runs.
pub fn run_on_images(
    s: &crate::scenario::Scenario,
    recorder: crate::sim::RunRecorder,
) -> Result<Run, crate::render::WorldError> {
    let (camera, sensor) = image_sensor(s)?;
    let control = ControlLoop::new(s.controller_config(), s.sim.hold_time);
    let course = Course {
        start: s.start,
        target: s.target,
        params: s.sim,
    };
    let camera = FaultyCamera::new(camera, s.servo.faults);
    let pilot = CameraPilot::new(camera, s.target, HomingRuntime::from_parts(sensor, control));
    Ok(crate::sim::simulate(&course, pilot, recorder).0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each factor × factor block becomes its mean; a partial block at the edge is dropped.
    #[test]
    fn shrinking_averages_whole_blocks() {
        let mut img = GrayImage::filled(5, 3, 0.0);
        for y in 0..3 {
            for x in 0..5 {
                img.data[y * 5 + x] = (x + 5 * y) as f32 / 20.0;
            }
        }
        let (w, h, px) = shrunk(&img, 2);
        assert_eq!((w, h), (2, 1));
        // Block (0, 0): values 0, 1, 5, 6 → mean 3/20; block (1, 0): 2, 3, 7, 8 → 5/20.
        assert_eq!(
            px,
            vec![
                (0.15f32 * 255.0).round() as u8,
                (0.25f32 * 255.0).round() as u8
            ]
        );
        assert_eq!(shrunk(&img, 1).2.len(), 15);
        assert_eq!(shrunk(&img, 9).2.len(), 0);
    }
}
