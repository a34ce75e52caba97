//! The closed loop on pixels (SPEC §11, thesis chapter 7): the target image is rendered once at
//! the goal and its features cached; every control period the current view is rendered, matched
//! against them, and the homography (centred, h22 = 1) and ψ from the target epipole go to the
//! controller.

use std::time::Instant;

use crate::camera::Camera;
use crate::geometry::transferred_margin;
use crate::measurement::{FrameStats, MeasureError, Measurement, Sensor};
use crate::pose::Pose;
use crate::render::{render, Quad, RenderOptions, World};
use crate::vision::pipeline::{estimate_pair, FrontEndParams, FundamentalState};
use crate::vision::{Detector, Features, GrayImage};

/// Limits of the planar-motion form of a measured homography (SPEC §4: second row (0, 1, 0)),
/// in centred coordinates after scaling to h22 = 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarMotionCheck {
    /// Largest accepted |h21|.
    pub max_h21: f64,
    /// Largest accepted |h23| in pixels.
    pub max_h23_px: f64,
}

impl Default for PlanarMotionCheck {
    fn default() -> Self {
        PlanarMotionCheck {
            max_h21: 0.05,
            max_h23_px: 25.0,
        }
    }
}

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

/// The image-based sensor: renders the current view and measures it against the cached target.
pub struct ImageSensor {
    world: World,
    camera: Camera,
    controller_camera: Camera,
    target: Pose,
    render_options: RenderOptions,
    params: FrontEndParams,
    check: PlanarMotionCheck,
    occluder: Option<Occluder>,
    detector: Detector,
    target_image: GrayImage,
    target_features: Features,
    frame: u64,
    stats: Option<FrameStats>,
    patch_px: Option<[nalgebra::Vector2<f64>; 4]>,
}

impl ImageSensor {
    /// Renders the target image at `target` (world pose) without photometric changes or noise
    /// and caches its features. `render_options` apply to the current images.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        world: World,
        camera: Camera,
        controller_camera: Camera,
        target: Pose,
        render_options: RenderOptions,
        params: FrontEndParams,
        check: PlanarMotionCheck,
        occluder: Option<Occluder>,
    ) -> Self {
        let clean = RenderOptions {
            supersampling: render_options.supersampling,
            ..RenderOptions::default()
        };
        let target_image = render(&world, &target, &camera, &clean, &[]);
        let detector = Detector::new(params.sift);
        let target_features = detector.detect(&target_image);
        ImageSensor {
            world,
            camera,
            controller_camera,
            target,
            render_options,
            params,
            check,
            occluder,
            detector,
            target_image,
            target_features,
            frame: 0,
            stats: None,
            patch_px: None,
        }
    }

    /// The same sensor, also reporting the margin of the plane patch in the current image
    /// ([`Measurement::plane_margin`]), from the measured homography and the patch's corners as
    /// the target image shows them (`patch_px`, pixels; [`transferred_margin`]).
    pub fn with_view(mut self, patch_px: [nalgebra::Vector2<f64>; 4]) -> Self {
        self.patch_px = Some(patch_px);
        self
    }

    /// The cached target image.
    pub fn target_image(&self) -> &GrayImage {
        &self.target_image
    }

    /// The cached target features.
    pub fn target_features(&self) -> &Features {
        &self.target_features
    }

    /// The front end's parameters (from the scenario's `[servo]` keys).
    pub fn params(&self) -> &FrontEndParams {
        &self.params
    }

    /// The current image at world pose `world_pose` and time `t` (with the photometric changes,
    /// the noise of frame `frame` and the occluder when active).
    pub fn current_image(&self, world_pose: &Pose, t: f64, frame: u64) -> GrayImage {
        let mut opts = self.render_options;
        opts.noise_seed = self
            .render_options
            .noise_seed
            .wrapping_add(frame.wrapping_mul(0x9E37_79B9));
        let extra: Vec<Quad> = self
            .occluder
            .iter()
            .filter(|o| t >= o.from && t <= o.to)
            .map(|o| o.quad.clone())
            .collect();
        render(&self.world, world_pose, &self.camera, &opts, &extra)
    }
}

impl Sensor for ImageSensor {
    fn measure(&mut self, t: f64, pose: &Pose) -> Result<Measurement, MeasureError> {
        let world_pose = pose.compose_from(&self.target);
        let t0 = Instant::now();
        let img = self.current_image(&world_pose, t, self.frame);
        self.frame += 1;
        let render_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t1 = Instant::now();
        let fb = self.detector.detect(&img);
        let features_ms = t1.elapsed().as_secs_f64() * 1e3;
        let mut stats = FrameStats {
            keypoints: fb.len(),
            render_ms,
            features_ms,
            ..FrameStats::default()
        };
        let result = estimate_pair(&self.target_features, &fb, &self.params);
        let out = match result {
            Err(e) => Err(MeasureError::Vision(e.to_string())),
            Ok(est) => {
                stats.matches = est.matches.len();
                stats.inliers = est.n_homography_inliers();
                stats.fundamental_determined =
                    matches!(est.fundamental_state, FundamentalState::Determined { .. });
                stats.matching_ms = est.timing.matching;
                stats.homography_ms = est.timing.homography;
                stats.fundamental_ms = est.timing.fundamental;
                planar_motion_measurement(&est, &self.controller_camera, &self.check).map(
                    |mut m| {
                        m.plane_margin = self
                            .patch_px
                            .map(|c| transferred_margin(&est.homography, &c, &self.camera));
                        m
                    },
                )
            }
        };
        stats.cycle_ms = t1.elapsed().as_secs_f64() * 1e3;
        stats.rejected = out.as_ref().err().map(|e| e.to_string());
        self.stats = Some(stats);
        out
    }

    fn take_frame_stats(&mut self) -> Option<FrameStats> {
        self.stats.take()
    }
}

/// The measurement of an estimate, refused when the homography is far from the planar-motion
/// form (SPEC §4) or flips the sign of h22.
fn planar_motion_measurement(
    est: &crate::vision::PairEstimate,
    camera: &Camera,
    check: &PlanarMotionCheck,
) -> Result<Measurement, MeasureError> {
    let t = camera.centring();
    let t_inv = t.try_inverse().unwrap_or_else(nalgebra::Matrix3::identity);
    let raw = t * est.homography * t_inv;
    if raw[(1, 1)] * raw[(2, 2)] <= 0.0 {
        return Err(MeasureError::Vision(format!(
            "h22 and h33 have opposite signs (h22 = {:.3e}, h33 = {:.3e}): not a planar-motion homography",
            raw[(1, 1)],
            raw[(2, 2)]
        )));
    }
    let m = est.measurement(camera)?;
    let (h21, h23) = (m.h[(1, 0)], m.h[(1, 2)]);
    if h21.abs() > check.max_h21 || h23.abs() > check.max_h23_px {
        return Err(MeasureError::Vision(format!(
            "homography far from the planar-motion form: h21 = {h21:.3}, h23 = {h23:.1} px (limits {}, {} px)",
            check.max_h21, check.max_h23_px
        )));
    }
    Ok(m)
}

/// The image sensor of a scenario's `[servo]` settings (the world is read here).
pub fn image_sensor(
    s: &crate::scenario::Scenario,
) -> Result<ImageSensor, crate::render::WorldError> {
    let v = &s.servo;
    let world = match &v.world {
        Some(p) => World::load(p)?,
        None => World::default_world(),
    };
    let occluder = match v.occluder {
        Some((corners, gray, from, to)) => {
            let quad = Quad::new("occluder", corners, GrayImage::filled(16, 16, gray)).map_err(
                |cause| crate::render::WorldError::BadQuad {
                    source_name: s.source_name.clone(),
                    index: 0,
                    name: "servo.occluder".into(),
                    cause,
                },
            )?;
            Some(Occluder { quad, from, to })
        }
        None => None,
    };
    let mut params = FrontEndParams::default().with_seed(v.seed);
    params.matching.ratio = v.ratio;
    params.homography.threshold_px = v.threshold_px;
    let render_options = RenderOptions {
        supersampling: v.supersampling,
        gain: v.gain,
        offset: v.offset,
        noise_sigma: v.noise_sigma,
        noise_seed: v.seed,
    };
    let sensor = ImageSensor::new(
        world,
        s.camera,
        s.controller_camera,
        s.target,
        render_options,
        params,
        PlanarMotionCheck {
            max_h21: v.max_h21,
            max_h23_px: v.max_h23_px,
        },
        occluder,
    );
    // The switching rule needs to know whether the plane is in view: the patch's corners as the
    // target image shows them, carried into each current image by the measured homography.
    let patch = s.view_check().patch;
    let corners = patch.corners();
    let patch_px = [0, 1, 2, 3].map(|i| s.camera.project(&corners[i]));
    Ok(match (s.switching.is_some(), patch_px) {
        (true, [Some(a), Some(b), Some(c), Some(d)]) => sensor.with_view([a, b, c, d]),
        _ => sensor,
    })
}

/// Runs the scenario on rendered images: returns the run (with its log) and the sensor.
pub fn run_servo(
    s: &crate::scenario::Scenario,
) -> Result<(crate::sim::Run, ImageSensor), crate::render::WorldError> {
    let mut sensor = image_sensor(s)?;
    let run = crate::sim::run_closed_loop(
        s.start,
        s.target,
        &s.sim,
        s.controller_config(),
        &mut sensor,
        Some(&s.view_check()),
        true,
    );
    Ok((run, sensor))
}
