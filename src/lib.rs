#![warn(missing_docs)]
//! # homing — visual homing of a unicycle robot with one camera
//!
//! A robot with one fixed forward camera is given the image taken at its goal pose and drives
//! back to that pose from its live images alone: the homography between the target image and
//! the current image is measured, its entries h13 and h33 are driven along desired trajectories
//! by an exactly input–output-linearised controller, and the angle ψ to the goal comes from the
//! epipoles. The method, with every equation and convention, is `docs/method.md` of the
//! repository (cited as "method §n"; after Tepe 2010, and Sagüés, López-Nicolás and Guerrero).
//!
//! ## Use it on your own images
//!
//! The [`runtime`] is what a robot runs: built from the target image, the controller's camera
//! model and its configuration, it takes a timestamped image each control period and returns
//! the command (v, ω), knowing nothing of poses. Here the images come from a camera of the
//! user's own — this one renders the embedded world from a pose it keeps, and moves by the
//! commands it is sent, standing in for a robot:
//!
//! ```
//! use homing::render::{render, RenderOptions, World};
//! use homing::robot::{step, Command};
//! use homing::runtime::{HomingRuntime, Outcome, Target};
//! use homing::vision::{FrontEndParams, GrayImage};
//! use homing::{Camera, Pose, Scenario};
//!
//! /// A camera on a robot: any source of images will do.
//! struct MyRobot { world: World, camera: Camera, pose: Pose }
//! impl MyRobot {
//!     fn image(&self) -> GrayImage {
//!         render(&self.world, &self.pose, &self.camera, &RenderOptions::default(), &[])
//!     }
//!     fn drive(&mut self, cmd: &Command, dt: f64) {
//!         self.pose = step(&self.pose, cmd, dt);
//!     }
//! }
//!
//! // The controller's settings from a scenario (here the embedded default of `homing servo`).
//! let s = Scenario::from_toml_str(homing::scenario::SERVO_DEFAULT, "servo-default").unwrap();
//! let mut robot = MyRobot { world: World::default_world(), camera: s.camera, pose: Pose::ORIGIN };
//! // At the goal: take the target image.
//! let params = FrontEndParams::default();
//! let target = Target::from_image(robot.image(), &params);
//! // Then somewhere else, the loop: image in, command out.
//! robot.pose = Pose::from_degrees(-0.2, -1.0, -3.0);
//! let mut runtime = HomingRuntime::new(
//!     target, s.controller.camera, s.controller_config(), params, Default::default(), 1.0,
//! );
//! for k in 0..3 {
//!     let t = 0.2 * k as f64;
//!     let step = runtime.step(t, &robot.image());
//!     assert_eq!(step.decision.outcome, Outcome::Fresh);
//!     robot.drive(&step.decision.cmd, 0.2);
//! }
//! ```
//!
//! ## Modules, in the order of the data flow
//!
//! - [`camera`], [`pose`]: the camera and its lens [`distortion`], planar poses and frames
//!   (method §2–§3.1); [`calibration`]: calibration files (ROS, OpenCV, Kalibr YAML).
//! - [`vision`]: images, SIFT features, matching, guided matching, the front end's pair
//!   estimate (method §5).
//! - [`estimate`]: robust DLT homography and 8-point fundamental matrix, epipoles signed by
//!   cheirality (method §5–§6).
//! - [`geometry`]: the homography and epipoles of a pose, the scene plane, visibility
//!   (method §4, §6).
//! - [`measurement`]: what the controller is given ([`measurement::Measurement`]), made from a
//!   front-end estimate or analytically from a pose.
//! - [`control`]: decoupling matrix, law, desired trajectories (paced by the limits), limits,
//!   switching, the estimator that predicts the measurement over the latency and filters it,
//!   and the baselines IBVS and PBVS on the same loop (method §7–§9, §14–§19, §21).
//! - [`runtime`]: image in, command out — the visual sensor and the supervised control loop
//!   (method §11).
//! - [`robot`]: unicycle kinematics, exact-arc integration.
//! - [`sim`]: the simulated closed loop: a pilot (sensor and control loop), the robot, an
//!   observer that records the run; runs end on arrival (method §18).
//! - [`render`]: camera images of worlds of textured quads; [`servo`]: the renderer as the
//!   camera of the image-based loop.
//! - [`replay`]: recorded frames (folders, ROS 2 bags in MCAP) through the runtime, open loop;
//!   [`run_bag`]: a run written as a ROS 2 bag for Foxglove.
//! - [`ros2`]: the ROS 2 node's messages, conversions and logic (the DDS transport with the
//!   cargo feature `ros2`).
//! - [`scenario`]: run descriptions (TOML), section by section; presets.
//! - [`rng`]: the deterministic random numbers of the studies.
//! - [`app`]: the command-line tool's application code: studies, reports, figures, the
//!   animation of a servo run.

pub mod app;
pub mod calibration;
pub mod camera;
pub mod control;
pub mod distortion;
pub mod geometry;
pub mod measurement;
pub mod pose;
pub mod render;
pub mod replay;
pub mod rng;
pub mod robot;
pub mod ros2;
pub mod run_bag;
pub mod runtime;
pub mod scenario;
pub mod servo;
pub mod sim;

pub use camera::Camera;
pub use pose::Pose;
pub use scenario::Scenario;
pub mod estimate;
pub mod vision;
