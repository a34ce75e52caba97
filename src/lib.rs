#![warn(missing_docs)]
//! # homing — homography-based visual homing of a unicycle robot with one camera
//!
//! The method of `SPEC.md` (Tepe 2010, after Sagüés, López-Nicolás and Guerrero): the
//! homography between the target image and the current image is measured, its entries h13 and
//! h33 are driven along desired trajectories by an exactly input–output-linearised controller,
//! and the angle ψ to the goal comes from the target epipole.
//!
//! Modules follow the data flow:
//! [`camera`] and [`pose`] (SPEC §2–§3) → [`geometry`] (homography and epipoles, SPEC §4–§6) →
//! [`measurement`] (what the controller is given) → [`control`] (SPEC §7–§9) →
//! [`robot`] (unicycle kinematics) → [`sim`] (the closed loop). [`scenario`] reads run
//! descriptions, [`report`] writes summaries and logs, [`plot`] draws figures.

pub mod app;
pub mod camera;
pub mod control;
pub mod geometry;
pub mod measurement;
pub mod pose;
pub mod render;
pub mod rng;
pub mod robot;
pub mod runtime;
pub mod scenario;
pub mod servo;
pub mod sim;

pub use camera::Camera;
pub use pose::Pose;
pub use scenario::Scenario;
pub mod estimate;
pub mod vision;
