//! The controller: outputs and decoupling matrix (method §7), the input–output-linearising law
//! (method §8) and the desired trajectories (method §9); the baselines it is compared with,
//! IBVS ([`ibvs`]) and PBVS ([`pbvs`]), selectable in its configuration ([`LawKind`], method
//! §21).
//!
//! The controller consumes [`Measurement`](crate::measurement::Measurement)s only — h13, h33,
//! ψ and the epipoles — never the robot's true pose.

pub mod controller;
pub mod estimator;
pub mod ibvs;
pub mod law;
pub mod pbvs;
pub mod smooth;
pub mod switching;
pub mod trajectory;

pub use controller::{
    ControlError, Controller, ControllerConfig, LawKind, Limits, Timing, TrajectoryKind,
};
pub use estimator::{Estimator, EstimatorConfig, FilterNoise, GateTally};
pub use ibvs::{IbvsConfig, IbvsParams, Interaction};
pub use law::{control_law, decoupling_matrix, Gains, LawError, LawModel};
pub use pbvs::{PbvsConfig, PbvsGains};
pub use smooth::{Pace, SmoothParams, SmoothTrajectory, ViewKeep};
pub use switching::{epipole_law, Law, SwitchConfig, SwitchRule};
pub use trajectory::{
    Case, Desired, DesiredTrajectory, PsiTracker, SeedTrajectory, Stage, TrajectoryError,
};
