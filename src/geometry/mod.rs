//! Two-view geometry of planar motion: the scene plane, the homography from a pose (method §4)
//! and its decomposition (method §20), the epipoles and the angle ψ (method §6).

pub mod decompose;
pub mod epipole;
pub mod homography;
pub mod plane;
pub(crate) mod trig;
pub mod visibility;

pub use epipole::{
    current_epipole, psi_from_epipole, psi_from_homography, psi_from_pose, target_epipole,
};
pub use homography::{homography_centred, homography_entries, homography_pixel, normalise_h22};
pub use plane::Plane;
pub use visibility::{transferred_margin, PlanePatch};
