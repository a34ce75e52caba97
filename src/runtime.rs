//! The homing runtime: from a timestamped camera image to the command (v, ω), knowing nothing of
//! poses. It is what a robot runs, and what every image-based loop of this crate drives: the
//! rendered camera of `homing servo`, the replay of recorded frames, a robot's live camera.
//!
//! It is made of two parts that follow the data flow (method §5–§9):
//! - [`VisualSensor`]: the target's cached features, the vision front end and the conversion of
//!   its estimate into the controller's [`Measurement`] ([`Measurement::from_estimate`]: centring,
//!   h22 = 1, the planar-motion check), with the figures of the frame;
//! - [`ControlLoop`]: the controller, started by the first usable measurement (its trajectory's
//!   clock starts there), and the supervision every loop needs: the last good command is held
//!   through unusable frames for at most the hold time, after which the robot is stopped.
//!
//! [`HomingRuntime`] joins them. The analytic simulator uses [`ControlLoop`] with the analytic
//! sensor, so the supervision is the same for every sensor.

use std::time::Instant;

use nalgebra::Vector2;

use crate::camera::Camera;
use crate::control::{
    Case, ControlError, Controller, ControllerConfig, Desired, Estimator, Law, Limits,
};
use crate::geometry::transferred_margin;
use crate::measurement::{FrameStats, MeasureError, Measurement, PlanarMotionCheck};
use crate::robot::Command;
use crate::vision::pipeline::{
    correspondences, estimate_pair, estimate_pair_off_plane, lies_off_plane, FrontEndParams,
    FundamentalState, VisionError,
};
use crate::vision::undistort::undistort_features;
use crate::vision::{Detector, Features, GrayImage, PairEstimate};

/// The goal as the camera saw it: the target image, its features, and optionally the corners
/// of the scene-plane patch in it (pixels), whose margin in each current image the switching
/// rule watches.
#[derive(Debug, Clone)]
pub struct Target {
    image: GrayImage,
    features: Features,
    patch_px: Option<[Vector2<f64>; 4]>,
}

impl Target {
    /// The target of `image`, its features detected with `params`.
    pub fn from_image(image: GrayImage, params: &FrontEndParams) -> Target {
        let features = Detector::new(params.sift).detect(&image);
        Target {
            image,
            features,
            patch_px: None,
        }
    }

    /// The same target with the patch's corners in the target image (pixels).
    pub fn with_patch(mut self, corners_px: [Vector2<f64>; 4]) -> Target {
        self.patch_px = Some(corners_px);
        self
    }

    /// The target image.
    pub fn image(&self) -> &GrayImage {
        &self.image
    }

    /// The target's features.
    pub fn features(&self) -> &Features {
        &self.features
    }
}

/// What one image gave: the measurement (or why there is none), the frame's figures, the
/// current image's features and the front end's estimate (for pictures of the matches).
#[derive(Debug, Clone)]
pub struct Frame {
    /// The controller's measurement, or why the frame is unusable.
    pub measurement: Result<Measurement, MeasureError>,
    /// Keypoints, matches, inliers and stage times.
    pub stats: FrameStats,
    /// Features of the current image, where they were detected (the estimate's indices are
    /// into these; its homography and F relate the ideal pinhole images).
    pub features: Features,
    /// The front end's estimate, where it made one.
    pub estimate: Option<PairEstimate>,
}

/// The pose-free image sensor: measures a current image against the cached target. Keypoints
/// of both images are undistorted with the camera model's lens distortion before estimation
/// (method §3.1), so the estimates relate ideal pinhole images.
pub struct VisualSensor {
    target: Target,
    /// The target's features in the ideal pinhole image.
    ideal_target: Features,
    camera: Camera,
    detector: Detector,
    params: FrontEndParams,
    check: PlanarMotionCheck,
    /// What earlier frames showed of the target keypoints ([`FrontEndParams::plane_memory`]).
    memory: std::sync::Mutex<PlaneMemory>,
}

/// The plane's memory ([`FrontEndParams::plane_memory`]): the target keypoints that frames
/// showed off the plane, and the plane those frames' homographies were of.
#[derive(Debug)]
struct PlaneMemory {
    /// Per target keypoint: seen off the plane.
    off_plane: Vec<bool>,
    /// The target keypoints among the homography's inliers in the last frame the memory learnt
    /// from (sorted; empty before the first).
    on_plane: Vec<usize>,
}

impl PlaneMemory {
    fn new(keypoints: usize) -> Self {
        PlaneMemory {
            off_plane: vec![false; keypoints],
            on_plane: Vec::new(),
        }
    }

    /// Learns from a frame whose homography has the target keypoints `inliers` (sorted,
    /// distinct) and shows `off` off its plane (`None`: F not determined, nothing to flag).
    /// A frame whose homography shares fewer than half of its inliers with the last frame the
    /// memory learnt from is of another plane (a board in front of the wall that took over
    /// the consensus), and is not learnt from. Nor is one that would flag more keypoints than
    /// its homography has inliers (an H gone astray, not points off its plane).
    fn learn(&mut self, inliers: Vec<usize>, off: Option<Vec<usize>>) {
        if !self.is_of_its_plane(&inliers) {
            return;
        }
        if let Some(off) = off.filter(|off| off.len() <= inliers.len()) {
            for a in off {
                if let Some(f) = self.off_plane.get_mut(a) {
                    *f = true;
                }
            }
        }
        self.on_plane = inliers;
    }

    /// Whether a homography with the target keypoints `inliers` (sorted, distinct) as its
    /// inliers is of the plane the memory knows: it shares at least half of its inliers with
    /// the last frame learnt from (or there was none).
    fn is_of_its_plane(&self, inliers: &[usize]) -> bool {
        let shared = inliers
            .iter()
            .filter(|k| self.on_plane.binary_search(k).is_ok())
            .count();
        self.on_plane.is_empty() || 2 * shared >= inliers.len().min(self.on_plane.len())
    }
}

/// The target keypoints among the homography's inliers of `est` (sorted, distinct).
fn inlier_keypoints(est: &PairEstimate) -> Vec<usize> {
    let (support, flags) = est.homography_support();
    let mut inliers: Vec<usize> = support
        .iter()
        .zip(flags)
        .filter(|(_, &inlier)| inlier)
        .map(|(m, _)| m.a)
        .collect();
    inliers.sort_unstable();
    inliers.dedup();
    inliers
}

impl VisualSensor {
    /// A sensor for `target`, with the controller's camera model `camera` (it interprets the
    /// estimates, method §3), the front end's parameters and the planar-motion check.
    pub fn new(
        target: Target,
        camera: Camera,
        params: FrontEndParams,
        check: PlanarMotionCheck,
    ) -> Self {
        let (_, ideal_target) = undistort_features(target.features.clone(), &camera);
        VisualSensor {
            memory: std::sync::Mutex::new(PlaneMemory::new(ideal_target.len())),
            target,
            ideal_target,
            camera,
            detector: Detector::new(params.sift),
            params,
            check,
        }
    }

    /// The target.
    pub fn target(&self) -> &Target {
        &self.target
    }

    /// The front end's parameters.
    pub fn params(&self) -> &FrontEndParams {
        &self.params
    }

    /// What the plane's memory learns from `est`, of the frame whose ideal features are
    /// `current` ([`PlaneMemory::learn`]): the target keypoints among H's inliers, and those
    /// whose match is an inlier of a determined F and lies more than `off_plane_px` off H.
    fn remember(&self, est: &PairEstimate, current: &Features, memory: &mut PlaneMemory) {
        let inliers = inlier_keypoints(est);
        let determined = est.fundamental.is_some()
            && matches!(est.fundamental_state, FundamentalState::Determined { .. });
        let off = determined.then(|| {
            let (c, _) = correspondences(&self.ideal_target, current, &est.matches);
            est.matches
                .iter()
                .zip(&c)
                .zip(&est.fundamental_inliers)
                .filter(|&((_, c), &inlier)| {
                    inlier && lies_off_plane(&est.homography, c, &self.params)
                })
                .map(|((m, _), _)| m.a)
                .collect()
        });
        memory.learn(inliers, off);
    }

    /// The estimate of the frame whose ideal features are `current` with the plane's memory
    /// ([`FrontEndParams::plane_memory`]): its flagged keypoints left out of H. When the
    /// consensus is of another plane than the memory's (a board in front of the wall), the
    /// estimate is made again with that consensus's keypoints left out too, and taken if it is
    /// of the memory's plane; otherwise the first one stands. The memory learns from the
    /// estimate taken.
    fn estimate_with_memory(&self, current: &Features) -> Result<PairEstimate, VisionError> {
        let (target, p) = (&self.ideal_target, &self.params);
        let Ok(mut memory) = self.memory.lock() else {
            return estimate_pair(target, current, p);
        };
        let est = estimate_pair_off_plane(target, current, p, &memory.off_plane)?;
        let inliers = inlier_keypoints(&est);
        let est = if memory.is_of_its_plane(&inliers) {
            est
        } else {
            let mut left_out = memory.off_plane.clone();
            for &k in &inliers {
                if let Some(f) = left_out.get_mut(k) {
                    *f = true;
                }
            }
            match estimate_pair_off_plane(target, current, p, &left_out) {
                Ok(e) if memory.is_of_its_plane(&inlier_keypoints(&e)) => e,
                _ => est,
            }
        };
        self.remember(&est, current, &mut memory);
        Ok(est)
    }

    /// The target keypoints flagged off the plane so far ([`FrontEndParams::plane_memory`]).
    pub fn off_plane_keypoints(&self) -> usize {
        self.memory
            .lock()
            .map_or(0, |m| m.off_plane.iter().filter(|&&o| o).count())
    }

    /// Measures `image`: features, matching against the target, homography (with the guided
    /// rounds), F, and the controller's measurement with the patch's margin. With
    /// [`FrontEndParams::plane_memory`], the target keypoints earlier frames showed off the
    /// plane are left out of H, and this frame's are added to them.
    pub fn measure(&self, image: &GrayImage) -> Frame {
        let t1 = Instant::now();
        let detected = self.detector.detect(image);
        let (features, undistorted) = if self.camera.distortion.is_none() {
            (detected, None)
        } else {
            let (kept, ideal) = undistort_features(detected, &self.camera);
            (kept, Some(ideal))
        };
        let ideal = undistorted.as_ref().unwrap_or(&features);
        let mut stats = FrameStats {
            keypoints: features.len(),
            features_ms: t1.elapsed().as_secs_f64() * 1e3,
            ..FrameStats::default()
        };
        let estimate = if self.params.plane_memory {
            self.estimate_with_memory(ideal)
        } else {
            estimate_pair(&self.ideal_target, ideal, &self.params)
        };
        let (measurement, estimate) = match estimate {
            Err(e) => (Err(MeasureError::Vision(e)), None),
            Ok(est) => {
                stats.matches = est.matches.len();
                stats.inliers = est.n_homography_inliers();
                stats.fundamental_determined =
                    matches!(est.fundamental_state, FundamentalState::Determined { .. });
                stats.matching_ms = est.timing.matching;
                stats.homography_ms = est.timing.homography;
                stats.fundamental_ms = est.timing.fundamental;
                let m = Measurement::from_estimate(&est, &self.camera, &self.check).map(|mut m| {
                    m.plane_margin = self
                        .target
                        .patch_px
                        .map(|c| transferred_margin(&est.homography, &c, &self.camera));
                    m
                });
                (m, Some(est))
            }
        };
        stats.cycle_ms = t1.elapsed().as_secs_f64() * 1e3;
        stats.rejected = measurement.as_ref().err().map(|e| e.to_string());
        Frame {
            measurement,
            stats,
            features,
            estimate,
        }
    }
}

/// Why a control update gave no new command.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// The sensor gave no measurement.
    #[error("no measurement: {0}")]
    Measurement(#[from] MeasureError),
    /// The controller refused the measurement.
    #[error(transparent)]
    Control(#[from] ControlError),
}

/// Why the loop stopped the robot for good.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum StopReason {
    /// The first measurement (which would start the controller) was unusable.
    #[error("no measurement at the start: {0}")]
    NoStartMeasurement(MeasureError),
    /// The controller could not be started from the first measurement.
    #[error("controller cannot start: {0}")]
    CannotStart(ControlError),
    /// No usable update for longer than the hold time.
    #[error(
        "no usable measurement for {since:.2} s (hold limit {hold_time} s), robot stopped: {last}"
    )]
    HoldExpired {
        /// Seconds since the last good command.
        since: f64,
        /// The hold limit, s.
        hold_time: f64,
        /// The last rejection.
        last: Rejection,
    },
}

/// What a control update did.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// A new command from this measurement.
    Fresh,
    /// The update was unusable; the last good command is held.
    Held(Box<Rejection>),
    /// The robot is stopped (the command is zero); before the controller has started, see
    /// [`ControlLoop::started`].
    Stopped(Box<StopReason>),
}

/// The result of one control update.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    /// The command to apply until the next update.
    pub cmd: Command,
    /// The desired values it tracks.
    pub desired: Desired,
    /// The law in force.
    pub law: Law,
    /// What happened.
    pub outcome: Outcome,
}

/// The controller with its supervision: started by the first usable measurement, the last good
/// command held through unusable updates for at most `hold_time` seconds, then the robot stopped.
pub struct ControlLoop {
    config: ControllerConfig,
    hold_time: f64,
    /// What the controller is given: the measurement predicted over the latency, filtered.
    estimator: Estimator,
    controller: Option<Controller>,
    /// Time of the first measurement (the controller's clock starts there).
    t0: f64,
    last_good: f64,
    /// The command in force and the desired values it tracks (the last good ones while held).
    good: (Command, Desired),
    /// What the last update did, when it was not a fresh command (the common case, which the
    /// loop's hot path then only has to record in `good`).
    exception: Option<(Command, Law, Outcome)>,
}

impl ControlLoop {
    /// A loop for `config` that holds the last good command for at most `hold_time` seconds.
    pub fn new(config: ControllerConfig, hold_time: f64) -> Self {
        ControlLoop {
            config,
            hold_time,
            estimator: Estimator::new(config.estimator, config.model),
            controller: None,
            t0: 0.0,
            last_good: 0.0,
            good: (Command::STOP, Desired::GOAL),
            exception: None,
        }
    }

    /// The controller, once started.
    pub fn controller(&self) -> Option<&Controller> {
        self.controller.as_ref()
    }

    /// What the filter's innovation gate has done so far (nothing without a filter).
    pub fn gate_tally(&self) -> crate::control::GateTally {
        self.estimator.gate_tally()
    }

    /// Whether the controller has started.
    pub fn started(&self) -> bool {
        self.controller.is_some()
    }

    /// Whether the controller's desired values have reached the goal for good
    /// ([`Controller::reference_done`]).
    pub fn reference_done(&self) -> bool {
        self.controller
            .as_ref()
            .is_some_and(Controller::reference_done)
    }

    /// The time (on the updates' clock) of the measurement that started the controller: the
    /// origin of the trajectory's clock.
    pub fn started_at(&self) -> Option<f64> {
        self.controller.is_some().then_some(self.t0)
    }

    /// What the last update did: the command in force, the desired values, the law and the
    /// outcome.
    pub fn decision(&self) -> Decision {
        Decision {
            cmd: self.command(),
            desired: self.desired(),
            law: self.law(),
            outcome: self.outcome().clone(),
        }
    }

    /// What the last update did ([`Outcome::Fresh`] before the first).
    #[inline(always)]
    pub fn outcome(&self) -> &Outcome {
        static FRESH: Outcome = Outcome::Fresh;
        self.exception.as_ref().map_or(&FRESH, |e| &e.2)
    }

    /// The desired values the command in force tracks (the last good ones while held).
    #[inline(always)]
    pub fn desired(&self) -> Desired {
        self.good.1
    }

    /// The command in force: the last good one, or zero before the start and once stopped.
    #[inline(always)]
    pub fn command(&self) -> Command {
        self.exception.as_ref().map_or(self.good.0, |e| e.0)
    }

    /// The case of the controller (method §9), once started.
    pub fn case(&self) -> Option<Case> {
        self.controller.as_ref().map(Controller::case)
    }

    /// The update at time `t` (seconds, any origin: the controller's clock starts at the first
    /// measurement) with the sensor's reading: the command to apply until the next update, with
    /// the rest of the decision in [`ControlLoop::decision`]. (The command comes back by value,
    /// in registers, so that a tight loop does not wait on it through memory.)
    #[inline(always)]
    pub fn update(&mut self, t: f64, reading: Result<&Measurement, &MeasureError>) -> Command {
        self.update_stamped(t, t, reading)
    }

    /// The update at time `now` with the reading of an image taken at `stamp` (s, the same
    /// clock): the estimator ([`Estimator`], method §19) predicts it to `now` with the commands
    /// sent since, and filters it if configured, before the controller sees it.
    #[inline(always)]
    pub fn update_stamped(
        &mut self,
        now: f64,
        stamp: f64,
        reading: Result<&Measurement, &MeasureError>,
    ) -> Command {
        let cmd = match reading {
            Ok(m) if self.estimator.acts(now, stamp) => {
                let estimated = self.estimator.estimate(now, stamp, m);
                self.update_now(now, Ok(&estimated))
            }
            _ => self.update_now(now, reading),
        };
        self.estimator.commanded(now, cmd);
        cmd
    }

    #[inline(always)]
    fn update_now(&mut self, t: f64, reading: Result<&Measurement, &MeasureError>) -> Command {
        let Some(ctl) = self.controller.as_mut() else {
            return self.start(t, reading);
        };
        let m = match reading {
            Ok(m) => m,
            Err(e) => return self.reject(t, Rejection::Measurement(e.clone()), false),
        };
        match ctl.update(t - self.t0, m) {
            Ok((c, d)) => {
                self.last_good = t;
                self.fresh(c, d);
                c
            }
            Err(e) => self.reject(t, Rejection::Control(e), false),
        }
    }

    /// Records a good command.
    #[inline(always)]
    fn fresh(&mut self, cmd: Command, desired: Desired) {
        self.good = (cmd, desired);
        if self.exception.is_some() {
            self.exception = None;
        }
    }

    /// The first update: the controller is started from the measurement (or the robot stays
    /// stopped), and its first command computed.
    #[cold]
    #[inline(never)]
    fn start(&mut self, t: f64, reading: Result<&Measurement, &MeasureError>) -> Command {
        let m0 = match reading {
            Ok(m) => m,
            Err(e) => {
                return self.stop(Outcome::Stopped(Box::new(StopReason::NoStartMeasurement(
                    e.clone(),
                ))))
            }
        };
        let mut ctl = match Controller::new(self.config, m0) {
            Ok(c) => c,
            Err(e) => return self.stop(Outcome::Stopped(Box::new(StopReason::CannotStart(e)))),
        };
        self.t0 = t;
        self.last_good = t;
        let result = ctl.update(0.0, m0);
        self.controller = Some(ctl);
        match result {
            Ok((c, d)) => {
                self.fresh(c, d);
                c
            }
            Err(e) => self.reject(t, Rejection::Control(e), true),
        }
    }

    /// An unusable update: the last command held, or the robot stopped past the hold time (or
    /// at once if the controller has never given a command).
    #[cold]
    #[inline(never)]
    fn reject(&mut self, t: f64, why: Rejection, first: bool) -> Command {
        let since = t - self.last_good;
        if since > self.hold_time + 1e-9 || first {
            // Stopped until a usable measurement comes (a runtime resumes then; the simulator
            // ends the run).
            return self.stop(Outcome::Stopped(Box::new(StopReason::HoldExpired {
                since,
                hold_time: self.hold_time,
                last: why,
            })));
        }
        let cmd = self.good.0;
        self.exception = Some((cmd, self.controller_law(), Outcome::Held(Box::new(why))));
        cmd
    }

    /// The law in force (the homography law before the controller has started).
    #[inline(always)]
    pub fn law(&self) -> Law {
        self.exception
            .as_ref()
            .map_or_else(|| self.controller_law(), |e| e.1)
    }

    fn controller_law(&self) -> Law {
        self.controller
            .as_ref()
            .map_or(Law::Homography, Controller::law)
    }

    /// The robot stopped: a zero command.
    fn stop(&mut self, outcome: Outcome) -> Command {
        self.good.0 = Command::STOP;
        self.exception = Some((Command::STOP, self.controller_law(), outcome));
        Command::STOP
    }
}

/// One control period of the runtime: the decision and what the image gave.
#[derive(Debug, Clone)]
pub struct Step {
    /// The command and what the update did.
    pub decision: Decision,
    /// The frame's measurement, figures and features.
    pub frame: Frame,
}

/// The runtime a robot runs: a timestamped image in, the command (v, ω) out.
///
/// ```
/// use homing::runtime::{HomingRuntime, Target};
/// use homing::vision::FrontEndParams;
/// # let (target_image, camera, config) = homing::runtime::doc_example();
/// // The image taken at the goal, the controller's camera model and configuration:
/// let params = FrontEndParams::default();
/// let target = Target::from_image(target_image.clone(), &params);
/// let mut runtime = HomingRuntime::new(target, camera, config, params, Default::default(), 1.0);
/// // Every control period: the current image and its time stamp in seconds.
/// let step = runtime.step(0.0, &target_image);
/// let (v, omega) = (step.decision.cmd.v, step.decision.cmd.omega);
/// assert!(v.is_finite() && omega.is_finite());
/// ```
pub struct HomingRuntime {
    sensor: VisualSensor,
    control: ControlLoop,
    /// Time stamp of the last image measured.
    last_stamp: Option<f64>,
}

impl HomingRuntime {
    /// A runtime for `target`, the controller's camera model, its configuration, the front end's
    /// parameters, the planar-motion check and the hold time in seconds.
    pub fn new(
        target: Target,
        camera: Camera,
        config: ControllerConfig,
        params: FrontEndParams,
        check: PlanarMotionCheck,
        hold_time: f64,
    ) -> Self {
        HomingRuntime {
            sensor: VisualSensor::new(target, camera, params, check),
            control: ControlLoop::new(config, hold_time),
            last_stamp: None,
        }
    }

    /// The runtime of a sensor and a control loop built elsewhere.
    pub fn from_parts(sensor: VisualSensor, control: ControlLoop) -> Self {
        HomingRuntime {
            sensor,
            control,
            last_stamp: None,
        }
    }

    /// One control period: measures `image`, taken at time `t` (s), and decides the command.
    pub fn step(&mut self, t: f64, image: &GrayImage) -> Step {
        self.step_stamped(t, t, image)
    }

    /// One control period at time `now` (s) with an image taken at `stamp` (s, on the same
    /// clock): the controller's clock and the hold time run on `now`, and an image not newer
    /// than the last one (a frozen camera repeating its frame) is refused without being
    /// measured, so the last command is held and, past the hold time, the robot stopped.
    pub fn step_stamped(&mut self, now: f64, stamp: f64, image: &GrayImage) -> Step {
        let frame = match self.last_stamp {
            Some(last) if stamp <= last => Frame {
                measurement: Err(MeasureError::StaleImage { stamp, last }),
                stats: FrameStats {
                    rejected: Some(MeasureError::StaleImage { stamp, last }.to_string()),
                    ..FrameStats::default()
                },
                features: Features::default(),
                estimate: None,
            },
            _ => {
                self.last_stamp = Some(stamp);
                self.sensor.measure(image)
            }
        };
        self.control
            .update_stamped(now, stamp, frame.measurement.as_ref());
        Step {
            decision: self.control.decision(),
            frame,
        }
    }

    /// A control period at time `now` in which no image arrived: the last command is held, and
    /// past the hold time the robot stopped. Returns the command in force.
    pub fn missed(&mut self, now: f64) -> Command {
        self.control.update(now, Err(&MeasureError::NoImage))
    }

    /// The image sensor.
    pub fn sensor(&self) -> &VisualSensor {
        &self.sensor
    }

    /// The control loop.
    pub fn control(&self) -> &ControlLoop {
        &self.control
    }
}

/// The command a robot is sent: held inside |v| ≤ v_max and |ω| ≤ ω_max where the scenario
/// has limits (a non-finite command: stop), and whether it was cut.
pub fn within_limits(cmd: Command, limits: &Option<Limits>) -> (Command, bool) {
    if !cmd.is_finite() {
        return (Command::STOP, true);
    }
    let Some(limits) = limits else {
        return (cmd, false);
    };
    let v = cmd.v.clamp(-limits.v_max, limits.v_max);
    let omega = cmd.omega.clamp(-limits.omega_max, limits.omega_max);
    (Command { v, omega }, v != cmd.v || omega != cmd.omega)
}

/// A small target image, camera and configuration for the documentation's example.
#[doc(hidden)]
pub fn doc_example() -> (GrayImage, Camera, ControllerConfig) {
    let s = crate::scenario::Scenario::from_toml_str(crate::scenario::SERVO_DEFAULT, "doc")
        .expect("embedded scenario");
    let world = crate::render::World::default_world();
    let img = crate::render::render(
        &world,
        &s.target,
        &s.camera,
        &crate::render::RenderOptions::default(),
        &[],
    );
    (img, s.controller.camera, s.controller_config())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;
    use crate::scenario::Scenario;

    /// One update and what it did.
    fn upd(l: &mut ControlLoop, t: f64, r: Result<&Measurement, &MeasureError>) -> Decision {
        let cmd = l.update(t, r);
        assert_eq!(cmd, l.decision().cmd);
        l.decision()
    }

    fn setup() -> (Scenario, crate::measurement::AnalyticSensor) {
        let s = Scenario::preset("thesis-i").unwrap();
        let sensor = s.analytic_sensor();
        (s, sensor)
    }

    #[test]
    fn the_clock_starts_at_the_first_measurement() {
        let (s, sensor) = setup();
        let q = s.start.relative_to(&s.target);
        let m = sensor.exact(&q).unwrap();
        let mut a = ControlLoop::new(s.controller_config(), 1.0);
        let mut b = ControlLoop::new(s.controller_config(), 1.0);
        // b sees two unusable frames first: it waits, then starts at t = 1000.5.
        let none = || Err::<Measurement, _>(MeasureError::PlaneBehind { distance: -1.0 });
        assert!(matches!(
            upd(&mut b, 1000.0, none().as_ref()).outcome,
            Outcome::Stopped(ref r) if matches!(**r, StopReason::NoStartMeasurement(_))
        ));
        assert!(!b.started());
        for k in 0..50 {
            let t = 0.5 * k as f64;
            let da = upd(&mut a, t, Ok(&m));
            let db = upd(&mut b, 1000.5 + t, Ok(&m));
            assert_eq!(da.cmd, db.cmd, "at t = {t}");
            assert_eq!(da.outcome, Outcome::Fresh);
        }
    }

    #[test]
    fn unusable_frames_hold_the_command_then_stop_and_a_good_one_resumes() {
        let (s, sensor) = setup();
        let q = s.start.relative_to(&s.target);
        let m = sensor.exact(&q).unwrap();
        let mut l = ControlLoop::new(s.controller_config(), 1.0);
        let mut good = upd(&mut l, 0.0, Ok(&m));
        for k in 1..=20 {
            good = upd(&mut l, 0.5 * k as f64, Ok(&m));
        }
        assert_eq!(good.outcome, Outcome::Fresh);
        assert!(good.cmd.v.abs() > 1e-3, "{:?}", good.cmd);
        let bad = || Err::<Measurement, _>(MeasureError::PlaneBehind { distance: -1.0 });
        for t in [10.2, 10.6, 11.0] {
            let d = upd(&mut l, t, bad().as_ref());
            assert!(matches!(
                d.outcome,
                Outcome::Held(ref r) if matches!(**r, Rejection::Measurement(_))
            ));
            assert_eq!(d.cmd, good.cmd);
            assert_eq!(l.command(), good.cmd);
        }
        let d = upd(&mut l, 11.2, bad().as_ref());
        assert!(
            matches!(d.outcome, Outcome::Stopped(ref r) if matches!(**r, StopReason::HoldExpired { .. })),
            "{:?}",
            d.outcome
        );
        assert_eq!((d.cmd, l.command()), (Command::STOP, Command::STOP));
        let d = upd(&mut l, 11.4, Ok(&m));
        assert_eq!(d.outcome, Outcome::Fresh);
        assert!(d.cmd.is_finite() && d.cmd != Command::STOP);
    }

    #[test]
    fn the_runtime_on_the_target_image_itself_is_at_the_goal() {
        let (img, camera, mut config) = doc_example();
        // At the goal the seed's trajectory is refused (no epipoles without a baseline); the
        // smooth one holds the goal.
        config.trajectory = crate::control::TrajectoryKind::Smooth { gamma: 1.0 };
        config.switching = None;
        config.view = None;
        let params = FrontEndParams::default();
        let target = Target::from_image(img.clone(), &params);
        let mut rt = HomingRuntime::new(
            target,
            camera,
            config,
            params,
            PlanarMotionCheck::default(),
            1.0,
        );
        let step = rt.step(0.0, &img);
        let m = step.frame.measurement.as_ref().expect("a measurement");
        assert!(
            m.h13().abs() < 0.05 && (m.h33() - 1.0).abs() < 1e-4,
            "{}",
            m.h
        );
        assert!(step.frame.stats.inliers > 100, "{:?}", step.frame.stats);
        let _ = Pose::ORIGIN;
    }

    #[test]
    fn commands_are_held_inside_the_limits_and_finite() {
        let limits = Some(crate::control::Limits::default());
        let (c, cut) = within_limits(
            Command {
                v: 2.0,
                omega: -3.0,
            },
            &limits,
        );
        assert!(cut);
        assert_eq!((c.v, c.omega), (0.5, -30f64.to_radians()));
        let (c, cut) = within_limits(Command { v: 0.1, omega: 0.1 }, &limits);
        assert!(!cut && c == Command { v: 0.1, omega: 0.1 });
        let (c, cut) = within_limits(
            Command {
                v: f64::INFINITY,
                omega: 0.0,
            },
            &None,
        );
        assert!(cut && c == Command::STOP);
    }

    #[test]
    fn the_plane_memory_learns_only_from_frames_of_its_plane() {
        let flagged = |m: &PlaneMemory| -> Vec<usize> {
            (0..m.off_plane.len()).filter(|&i| m.off_plane[i]).collect()
        };
        let mut m = PlaneMemory::new(20);
        // The first frame is learnt from: its inliers are the plane, its off-plane points flagged.
        m.learn((0..8).collect(), Some(vec![10, 11]));
        assert_eq!(
            (flagged(&m), m.on_plane.clone()),
            (vec![10, 11], (0..8).collect())
        );
        // A frame of another plane (3 of its 8 inliers shared, fewer than half): nothing learnt.
        m.learn(vec![5, 6, 7, 12, 13, 14, 15, 16], Some(vec![0, 1, 2]));
        assert_eq!(
            (flagged(&m), m.on_plane.clone()),
            (vec![10, 11], (0..8).collect())
        );
        // Half shared: the same plane, seen from further on.
        m.learn(vec![4, 5, 6, 7, 12, 13, 14, 15], Some(vec![18]));
        assert_eq!(flagged(&m), vec![10, 11, 18]);
        assert_eq!(m.on_plane, vec![4, 5, 6, 7, 12, 13, 14, 15]);
        // F not determined: the plane followed, nothing flagged; more off the plane than H's
        // inliers: the same.
        m.learn(vec![4, 5, 6, 7], None);
        m.learn(vec![4, 5, 6], Some(vec![0, 1, 2, 3]));
        assert_eq!(
            (flagged(&m), m.on_plane.clone()),
            (vec![10, 11, 18], vec![4, 5, 6])
        );
        // An index past the target's keypoints is ignored.
        m.learn(vec![4, 5, 6], Some(vec![25]));
        assert_eq!(flagged(&m), vec![10, 11, 18]);
    }
}
