//! The node's logic, without the transport: what it does with each image, camera-info message
//! and timer tick, and what it publishes. The DDS side (`ros2::dds`, feature `ros2`) only
//! moves messages in and out, so every rule here is tested without a network.
//!
//! - The goal image is given, or the first usable frame becomes it (captured at the goal).
//! - The camera model comes from `camera_info` (or from the scenario's `[controller]` camera).
//! - Each image goes through the [`HomingRuntime`]; the image's stamp is the controller's clock
//!   (the node's receive time where a driver leaves it zero), so the trajectory's clock starts at
//!   the first good frame.
//! - Zero twist: no image for the timeout (wall clock), the estimate lost beyond the hold time
//!   (the runtime stops), at the end, on shutdown. Commands are held inside the scenario's
//!   |v| and |ω| limits and are never non-finite.
//! - The end: on arrival — the trajectory at the goal for good and every measurement within
//!   [`GoalTolerance`] of the goal's (h13 = 0, h33 = 1) for the scenario's `settle_time` — or
//!   when the trajectory's clock reaches the scenario's `duration` (arrived if the last
//!   measurement is within the tolerance). While the controller has not started (it cannot lay
//!   out a trajectory: at the goal itself, or without ψ) the duration counts from the first
//!   frame, so such a node ends too.

use std::collections::BTreeSet;

use serde::Serialize;

use crate::camera::Camera;
use crate::measurement::{Measurement, PlanarMotionCheck};
use crate::runtime::{within_limits, ControlLoop, HomingRuntime, Outcome, Target, VisualSensor};
use crate::scenario::Scenario;
use crate::vision::{FrontEndParams, GrayImage};

use super::convert::{camera_from_info, gray_from_image, twist};
use super::msg::{CameraInfo, Image, Twist};

/// How often the watchdog repeats its zero twist while no image comes, s.
pub const WATCHDOG_REPEAT: f64 = 0.1;

/// How close to the goal's homography the last measurement must be for the robot to count as
/// arrived. h33 − 1 is about −Δz nz/d: with the wall 10 m away, 0.02 is 20 cm of depth, the
/// resolution of one image at that distance; h13 is in pixels (about αx Δφ).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GoalTolerance {
    /// |h13| at most, px.
    pub h13_px: f64,
    /// |h33 − 1| at most.
    pub h33: f64,
}

impl Default for GoalTolerance {
    /// 5 px and 0.02.
    fn default() -> Self {
        GoalTolerance {
            h13_px: 5.0,
            h33: 0.02,
        }
    }
}

/// The node's settings beyond the scenario's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeSettings {
    /// Zero twist when no image has come for this long, s (wall clock).
    pub image_timeout: f64,
    /// Take the camera model from `camera_info` (otherwise the scenario's `[controller]` camera).
    pub use_camera_info: bool,
    /// The arrival check at the end.
    pub goal: GoalTolerance,
}

impl Default for NodeSettings {
    /// 0.5 s, camera_info, the default tolerance.
    fn default() -> Self {
        NodeSettings {
            image_timeout: 0.5,
            use_camera_info: true,
            goal: GoalTolerance::default(),
        }
    }
}

/// What the node is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// No camera model yet (waiting for `camera_info`).
    WaitingForCameraInfo,
    /// No goal image yet (it will be the next usable frame).
    WaitingForTarget,
    /// Driving home (or waiting for the first usable frame to start).
    Homing,
    /// The trajectory's time is over; the robot stands.
    Finished,
}

/// What the node publishes on its status topic (as one line of JSON), and prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Status {
    /// The phase.
    pub phase: Phase,
    /// Images received.
    pub frames: u64,
    /// The trajectory's clock, s (from the first good frame).
    pub t: Option<f64>,
    /// The law in force (`homography` or `epipole`).
    pub law: &'static str,
    /// The command sent: v, m/s.
    pub v: f64,
    /// The command sent: ω, rad/s (ROS's yaw rate, positive to the left).
    pub omega: f64,
    /// Whether the command was cut to the scenario's limits.
    pub saturated: bool,
    /// The measured h13 (px, centred, h22 = 1) of this frame.
    pub h13: Option<f64>,
    /// The measured h33.
    pub h33: Option<f64>,
    /// ψ, degrees, where the epipoles gave it.
    pub psi_deg: Option<f64>,
    /// Keypoints in this image.
    pub keypoints: usize,
    /// Matches against the target.
    pub matches: usize,
    /// Homography inliers.
    pub inliers: usize,
    /// The vision cycle, ms.
    pub cycle_ms: f64,
    /// Why this frame gave no new command (held or stopped), or what the node waits for.
    pub note: Option<String>,
    /// At the end: whether the last measurement is within the goal tolerance.
    pub arrived: Option<bool>,
}

impl Status {
    fn new(phase: Phase, frames: u64) -> Self {
        Status {
            phase,
            frames,
            t: None,
            law: "homography",
            v: 0.0,
            omega: 0.0,
            saturated: false,
            h13: None,
            h33: None,
            psi_deg: None,
            keypoints: 0,
            matches: 0,
            inliers: 0,
            cycle_ms: 0.0,
            note: None,
            arrived: None,
        }
    }
}

/// What to publish after an event.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    /// The velocity command, `None` for nothing to send.
    pub twist: Option<Twist>,
    /// The status.
    pub status: Status,
    /// A problem to report once on the console (a bad message, a changed camera_info, …).
    pub warning: Option<String>,
}

/// A configuration that cannot work, found while starting (the node exits with it).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NodeError {
    /// The goal image and the camera model have different sizes.
    #[error("the goal image is {image_w}×{image_h} pixels but the camera model is {camera_w}×{camera_h}")]
    TargetSize {
        /// Goal image width.
        image_w: usize,
        /// Goal image height.
        image_h: usize,
        /// Camera width.
        camera_w: u32,
        /// Camera height.
        camera_h: u32,
    },
}

/// The node's state: the runtime once it can be built, and the watchdog's clock.
pub struct HomingNode {
    settings: NodeSettings,
    params: FrontEndParams,
    check: PlanarMotionCheck,
    scenario: Scenario,
    target: Option<GrayImage>,
    camera: Option<Camera>,
    runtime: Option<HomingRuntime>,
    /// Wall time of the last image, s.
    last_image: Option<f64>,
    /// The last good measurement.
    last_good: Option<Measurement>,
    /// Image time of the first frame given to the runtime, s.
    first_frame: Option<f64>,
    frames: u64,
    finished: Option<Status>,
    /// Since when (image time) the reference has been done and the measurements at the goal.
    at_goal_since: Option<f64>,
    /// When the watchdog last sent a zero twist since the last image (wall clock, s).
    silent: Option<f64>,
    /// Warnings already given (each once).
    warned: BTreeSet<String>,
}

impl HomingNode {
    /// A node with the scenario's controller, front end and supervision settings, and the goal
    /// image (`None`: the first usable frame becomes the goal).
    pub fn new(scenario: Scenario, target: Option<GrayImage>, settings: NodeSettings) -> Self {
        let params = scenario.servo.front_end();
        let check = scenario.servo.planar_motion_check();
        let camera = (!settings.use_camera_info).then_some(scenario.controller.camera);
        HomingNode {
            settings,
            params,
            check,
            scenario,
            target,
            camera,
            runtime: None,
            last_image: None,
            last_good: None,
            first_frame: None,
            frames: 0,
            finished: None,
            at_goal_since: None,
            silent: None,
            warned: BTreeSet::new(),
        }
    }

    /// The goal image, once given or captured.
    pub fn target(&self) -> Option<&GrayImage> {
        self.target.as_ref()
    }

    /// The final status once the run is over.
    pub fn finished(&self) -> Option<&Status> {
        self.finished.as_ref()
    }

    /// A warning, the first time it is given.
    fn once(&mut self, text: String) -> Option<String> {
        self.warned.insert(text.clone()).then_some(text)
    }

    /// A camera-info message: the camera model (the first one is kept; a different one later
    /// is reported and ignored). A reply (with no command) when there is something to say.
    pub fn on_camera_info(&mut self, info: &CameraInfo) -> Option<Reply> {
        let warning = self.camera_info(info)?;
        let mut status = Status::new(self.phase(), self.frames);
        status.note = Some(warning.clone());
        Some(Reply {
            twist: None,
            status,
            warning: Some(warning),
        })
    }

    /// The camera model of a camera-info message, and a warning the first time one is due.
    fn camera_info(&mut self, info: &CameraInfo) -> Option<String> {
        if !self.settings.use_camera_info {
            return None;
        }
        let camera = match camera_from_info(info) {
            Ok(c) => c,
            Err(e) => return self.once(e.to_string()),
        };
        match self.camera {
            None => {
                self.camera = Some(camera);
                None
            }
            Some(c) if c != camera => self.once(format!(
                "camera_info changed ({camera:?}); the node keeps the first one ({c:?})"
            )),
            Some(_) => None,
        }
    }

    /// The runtime for the camera and goal image, built when both are known.
    fn runtime(&mut self, camera: Camera) -> Result<&mut HomingRuntime, NodeError> {
        if self.runtime.is_none() {
            let image = self.target.clone().expect("goal image present");
            if (image.width, image.height) != (camera.width as usize, camera.height as usize) {
                return Err(NodeError::TargetSize {
                    image_w: image.width,
                    image_h: image.height,
                    camera_w: camera.width,
                    camera_h: camera.height,
                });
            }
            let mut s = self.scenario.clone();
            s.controller.camera = camera;
            let target = Target::from_image(image, &self.params);
            let sensor = VisualSensor::new(target, camera, self.params, self.check);
            let control = ControlLoop::new(s.controller_config(), s.sim.hold_time);
            self.runtime = Some(HomingRuntime::from_parts(sensor, control));
        }
        Ok(self.runtime.as_mut().expect("runtime built"))
    }

    /// An image received at wall time `now` (s): the twist to send and the status.
    pub fn on_image(&mut self, now: f64, msg: &Image) -> Result<Reply, NodeError> {
        self.frames += 1;
        if let Some(done) = &self.finished {
            return Ok(Reply {
                twist: Some(Twist::default()),
                status: done.clone(),
                warning: None,
            });
        }
        let image = match gray_from_image(msg) {
            Ok(i) => i,
            Err(e) => {
                // A frame that cannot be read counts as no frame: the watchdog stops the robot.
                let mut status = Status::new(self.phase(), self.frames);
                status.note = Some(e.to_string());
                let warning = self.once(e.to_string());
                return Ok(Reply {
                    twist: None,
                    status,
                    warning,
                });
            }
        };
        let Some(camera) = self.camera else {
            return Ok(self.waiting(Phase::WaitingForCameraInfo, "waiting for camera_info"));
        };
        if (image.width, image.height) != (camera.width as usize, camera.height as usize) {
            let text = format!(
                "image of {}×{} pixels, camera model of {}×{}: frame skipped",
                image.width, image.height, camera.width, camera.height
            );
            let mut status = Status::new(self.phase(), self.frames);
            status.note = Some(text.clone());
            let warning = self.once(text);
            return Ok(Reply {
                twist: None,
                status,
                warning,
            });
        }
        self.last_image = Some(now);
        self.silent = None;
        if self.target.is_none() {
            self.target = Some(image);
            let mut reply = self.waiting(Phase::Homing, "goal image captured from this frame");
            reply.status.phase = Phase::Homing;
            return Ok(reply);
        }
        let t = msg.header.stamp.seconds().unwrap_or(now);
        let limits = self.scenario.limits;
        let duration = self.scenario.sim.duration;
        let tolerance = self.settings.goal;
        let step = self.runtime(camera)?.step_stamped(t, t, &image);
        if let Ok(m) = &step.frame.measurement {
            self.last_good = Some(m.clone());
        }
        let control = self.runtime.as_ref().expect("runtime").control();
        let clock = control.started_at().map(|t0| t - t0);
        let elapsed = clock.unwrap_or(t - *self.first_frame.get_or_insert(t));
        let (cmd, saturated) = within_limits(step.decision.cmd, &limits);
        let mut status = Status::new(Phase::Homing, self.frames);
        status.t = clock;
        status.law = step.decision.law.name();
        status.keypoints = step.frame.stats.keypoints;
        status.matches = step.frame.stats.matches;
        status.inliers = step.frame.stats.inliers;
        status.cycle_ms = step.frame.stats.cycle_ms;
        if let Ok(m) = &step.frame.measurement {
            status.h13 = Some(m.h[(0, 2)]);
            status.h33 = Some(m.h[(2, 2)]);
            status.psi_deg = m.psi.map(f64::to_degrees);
        }
        status.note = match &step.decision.outcome {
            Outcome::Fresh => None,
            Outcome::Held(why) => Some(format!("held: {why}")),
            Outcome::Stopped(why) => Some(format!("stopped: {why}")),
        };
        let at_goal_now = control.reference_done()
            && self
                .last_good
                .as_ref()
                .is_some_and(|m| at_goal(m, &tolerance));
        let settled = if at_goal_now {
            let since = *self.at_goal_since.get_or_insert(t);
            t - since >= self.scenario.sim.arrival.settle_s
        } else {
            self.at_goal_since = None;
            false
        };
        if settled || elapsed >= duration {
            status.phase = Phase::Finished;
            status.arrived = Some(
                settled
                    || self
                        .last_good
                        .as_ref()
                        .is_some_and(|m| at_goal(m, &tolerance)),
            );
            self.finished = Some(status.clone());
            return Ok(Reply {
                twist: Some(Twist::default()),
                status,
                warning: None,
            });
        }
        status.v = cmd.v;
        status.omega = cmd.omega;
        status.saturated = saturated;
        Ok(Reply {
            twist: Some(twist(cmd)),
            status,
            warning: None,
        })
    }

    /// A zero twist and a status saying what the node waits for.
    fn waiting(&mut self, phase: Phase, what: &str) -> Reply {
        let mut status = Status::new(phase, self.frames);
        status.note = Some(what.to_string());
        Reply {
            twist: Some(Twist::default()),
            status,
            warning: None,
        }
    }

    fn phase(&self) -> Phase {
        if self.finished.is_some() {
            Phase::Finished
        } else if self.camera.is_none() {
            Phase::WaitingForCameraInfo
        } else if self.target.is_none() {
            Phase::WaitingForTarget
        } else {
            Phase::Homing
        }
    }

    /// A timer tick at wall time `now` (s): the watchdog. Once images have come, no image for
    /// the timeout gives a zero twist, repeated every [`WATCHDOG_REPEAT`] until an image comes.
    pub fn on_tick(&mut self, now: f64) -> Option<Reply> {
        let last = self.last_image?;
        if self.finished.is_some() || now - last <= self.settings.image_timeout {
            return None;
        }
        if self.silent.is_some_and(|z| now - z < WATCHDOG_REPEAT) {
            return None;
        }
        let mut status = Status::new(self.phase(), self.frames);
        status.note = Some(format!(
            "no image for {:.2} s (timeout {} s): robot stopped",
            now - last,
            self.settings.image_timeout
        ));
        self.silent = Some(now);
        Some(Reply {
            twist: Some(Twist::default()),
            status,
            warning: None,
        })
    }

    /// Whether the watchdog holds the robot stopped.
    pub fn silent(&self) -> bool {
        self.silent.is_some()
    }
}

/// Whether a measurement is within the tolerance of the goal's (h13 = 0, h33 = 1).
fn at_goal(m: &Measurement, tol: &GoalTolerance) -> bool {
    m.h[(0, 2)].abs() <= tol.h13_px && (m.h[(2, 2)] - 1.0).abs() <= tol.h33
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose;
    use crate::render::{render, RenderOptions, World};
    use crate::ros2::msg::{Header, Time};

    fn scenario(duration: f64) -> Scenario {
        let mut s = Scenario::from_toml_str(crate::scenario::SERVO_SMOOTH, "servo-smooth").unwrap();
        s.sim.duration = duration;
        s
    }

    fn view(s: &Scenario, pose: &Pose) -> GrayImage {
        render(
            &World::default_world(),
            pose,
            &s.camera,
            &RenderOptions::default(),
            &[],
        )
    }

    fn message(img: &GrayImage, stamp: f64) -> Image {
        Image {
            header: Header {
                stamp: Time::from_seconds(stamp),
                frame_id: String::new(),
            },
            width: img.width as u32,
            height: img.height as u32,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: img.width as u32,
            data: img.data.iter().map(|v| (v * 255.0).round() as u8).collect(),
        }
    }

    fn info(s: &Scenario) -> CameraInfo {
        let c = s.controller.camera;
        CameraInfo {
            width: c.width,
            height: c.height,
            k: [c.alpha_x, 0.0, c.x0, 0.0, c.alpha_y, c.y0, 0.0, 0.0, 1.0],
            ..CameraInfo::default()
        }
    }

    #[test]
    fn waits_for_camera_info_then_drives_on_the_image_clock() {
        let s = scenario(100.0);
        let goal = view(&s, &s.target);
        let start = message(&view(&s, &s.start), 50.0);
        let mut node = HomingNode::new(s.clone(), Some(goal), NodeSettings::default());
        let r = node.on_image(0.0, &start).unwrap();
        assert_eq!(r.status.phase, Phase::WaitingForCameraInfo);
        assert_eq!(r.twist, Some(Twist::default()));
        assert!(node.on_camera_info(&info(&s)).is_none());
        let r = node.on_image(0.1, &start).unwrap();
        assert_eq!(r.status.phase, Phase::Homing);
        assert_eq!(
            r.status.t,
            Some(0.0),
            "the clock starts at the first good frame"
        );
        assert!(r.status.inliers > 20 && r.status.h13.is_some());
        // The next frame, 0.2 s later by its stamp (the node's receive time does not matter).
        let later = message(&view(&s, &s.start), 50.2);
        let r = node.on_image(7.0, &later).unwrap();
        assert!((r.status.t.unwrap() - 0.2).abs() < 1e-9, "{:?}", r.status.t);
        let tw = r.twist.unwrap();
        assert!(tw.linear.x.is_finite() && tw.angular.z.is_finite());
        assert_eq!((tw.linear.x, tw.angular.z), (r.status.v, r.status.omega));
        // The same stamp again (a frozen camera) is refused: the command is held.
        let r = node.on_image(7.2, &later).unwrap();
        assert!(
            r.status.note.as_deref().unwrap_or("").starts_with("held"),
            "{:?}",
            r.status.note
        );
    }

    #[test]
    fn watchdog_zeroes_the_command_after_the_timeout_and_repeats_it() {
        let s = scenario(100.0);
        let settings = NodeSettings {
            use_camera_info: false,
            ..NodeSettings::default()
        };
        let mut node = HomingNode::new(s.clone(), Some(view(&s, &s.target)), settings);
        assert!(node.on_tick(5.0).is_none(), "no image yet: nothing to stop");
        node.on_image(10.0, &message(&view(&s, &s.start), 1.0))
            .unwrap();
        assert!(node.on_tick(10.45).is_none());
        let r = node.on_tick(10.51).expect("zero after 0.5 s");
        assert_eq!(r.twist, Some(Twist::default()));
        assert!(node.silent());
        assert!(
            node.on_tick(10.55).is_none(),
            "repeated at 10 Hz, not every tick"
        );
        assert!(node.on_tick(10.62).is_some());
        node.on_image(10.7, &message(&view(&s, &s.start), 1.7))
            .unwrap();
        assert!(!node.silent());
    }

    #[test]
    fn first_frame_becomes_the_goal_when_capturing() {
        let s = scenario(100.0);
        let settings = NodeSettings {
            use_camera_info: false,
            ..NodeSettings::default()
        };
        let mut node = HomingNode::new(s.clone(), None, settings);
        let here = view(&s, &s.target);
        let r = node.on_image(0.0, &message(&here, 0.0)).unwrap();
        assert_eq!(r.twist, Some(Twist::default()));
        assert_eq!(node.target().map(|t| (t.width, t.height)), Some((640, 480)));
    }

    #[test]
    fn ends_at_the_duration_and_says_whether_it_arrived() {
        let s = scenario(0.3);
        let settings = NodeSettings {
            use_camera_info: false,
            ..NodeSettings::default()
        };
        for (pose, arrived) in [(s.target, true), (s.start, false)] {
            let mut node = HomingNode::new(s.clone(), Some(view(&s, &s.target)), settings);
            let img = view(&s, &pose);
            let mut last = None;
            for k in 0..3 {
                let r = node
                    .on_image(k as f64, &message(&img, 1.0 + 0.2 * k as f64))
                    .unwrap();
                last = Some(r);
            }
            let r = last.unwrap();
            assert_eq!(r.status.phase, Phase::Finished, "{pose:?}: {:?}", r.status);
            assert_eq!(r.status.arrived, Some(arrived), "{pose:?}: {:?}", r.status);
            assert_eq!(r.twist, Some(Twist::default()));
            assert!(node.finished().is_some());
        }
    }

    /// Driving the robot by its twists from near the goal, the node ends on arrival — its
    /// trajectory done and the measurements at the goal for the settling time — well before its
    /// duration, and the robot is there; watching the start without moving, it does not end.
    #[test]
    fn ends_on_arrival_before_the_duration() {
        let mut s = scenario(100.0);
        s.sim.arrival.settle_s = 1.0;
        let settings = NodeSettings {
            use_camera_info: false,
            ..NodeSettings::default()
        };
        let mut node = HomingNode::new(s.clone(), Some(view(&s, &s.target)), settings);
        let start = Pose::from_degrees(-0.1, -0.8, 4.0).compose_from(&s.target);
        let mut pose = start;
        let mut end = None;
        for k in 0..300 {
            let t = 1.0 + 0.2 * k as f64;
            let r = node.on_image(t, &message(&view(&s, &pose), t)).unwrap();
            if r.status.phase == Phase::Finished {
                end = Some((t, r));
                break;
            }
            let cmd = crate::robot::Command {
                v: r.status.v,
                omega: r.status.omega,
            };
            pose = crate::robot::step(&pose, &cmd, 0.2);
        }
        let (t, r) = end.expect("arrives within 60 s of images");
        assert_eq!(r.status.arrived, Some(true));
        assert_eq!(r.twist, Some(Twist::default()));
        assert!(node.runtime.as_ref().unwrap().control().reference_done());
        let e = pose.relative_to(&s.target);
        assert!(
            e.x.hypot(e.z) < 0.02 && e.phi.to_degrees().abs() < 0.5,
            "{e:?}"
        );
        // As many frames of the start, standing: still homing.
        let mut node = HomingNode::new(s.clone(), Some(view(&s, &s.target)), settings);
        let img = view(&s, &start);
        for k in 0..=((t - 1.0) / 0.2).round() as usize {
            let t = 1.0 + 0.2 * k as f64;
            let r = node.on_image(t, &message(&img, t)).unwrap();
            assert_eq!(r.status.phase, Phase::Homing, "{t}");
        }
    }

    #[test]
    fn a_bad_image_is_reported_once_and_sends_nothing() {
        let s = scenario(100.0);
        let mut node = HomingNode::new(
            s.clone(),
            Some(view(&s, &s.target)),
            NodeSettings::default(),
        );
        let mut bad = message(&view(&s, &s.start), 1.0);
        bad.encoding = "yuv422".into();
        let r = node.on_image(0.0, &bad).unwrap();
        assert!(r.warning.unwrap().contains("yuv422"));
        assert_eq!(r.twist, None);
        let r = node.on_image(0.1, &bad).unwrap();
        assert_eq!(r.warning, None, "reported once");
        assert!(r.status.note.unwrap().contains("yuv422"));
    }

    #[test]
    fn a_goal_image_of_another_size_is_an_error() {
        let s = scenario(100.0);
        let small = GrayImage::filled(320, 240, 0.5);
        let mut node = HomingNode::new(s.clone(), Some(small), NodeSettings::default());
        node.on_camera_info(&info(&s));
        let e = node
            .on_image(0.0, &message(&view(&s, &s.start), 1.0))
            .unwrap_err();
        assert!(e.to_string().contains("320×240"), "{e}");
    }
}
