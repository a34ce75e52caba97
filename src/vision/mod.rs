//! The vision front end (method §5–§6, §11): SIFT features, matching, robust homography and
//! fundamental matrix, epipoles, and the measurement the controller needs.

mod alignment;
pub mod image;
pub mod matching;
pub mod scale_space;
pub mod sift;
pub(crate) mod simd;

pub use image::{GrayImage, ImageError};
pub use sift::{detect_and_describe, Detector, Features, Keypoint, SiftParams};
pub mod draw;
pub mod pipeline;
pub mod refine;
pub mod synthetic;
pub mod undistort;

pub use pipeline::{estimate_pair, FrontEndParams, FundamentalState, PairEstimate, VisionError};
