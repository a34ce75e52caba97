//! Measurements: what the controller is given each control period (method §4–§6), and the
//! sensors that produce them.
//!
//! A [`Sensor`] turns the robot's situation into a [`Measurement`]. The analytic sensor here
//! computes the pixel-space homography and epipoles from the true pose, the true camera and the
//! true plane, exactly as a perfect vision front end would measure them; the shared
//! [`Measurement::from_pixel`] step then interprets them with the *controller's* camera model
//! (centring on its assumed principal point, h22 = 1, ψ from its assumed αx), so calibration
//! errors act as they would on real images.

use nalgebra::{Matrix3, Vector3};

use crate::camera::Camera;
use crate::geometry::homography::euclidean_homography_sc;
use crate::geometry::{normalise_h22, psi_from_epipole, Plane, PlanePatch};
use crate::pose::Pose;
use crate::rng::Rng;
use crate::vision::{PairEstimate, VisionError};

/// One measurement for the controller: the homography in centred coordinates scaled so that
/// h22 = 1 (method §4–§5), the epipoles in homogeneous centred coordinates (method §6), and ψ.
#[derive(Debug, Clone, PartialEq)]
pub struct Measurement {
    /// H, target image → current image, centred coordinates, h22 = 1.
    pub h: Matrix3<f64>,
    /// Target epipole e_t (homogeneous, centred), `None` where undetermined.
    pub e_target: Option<Vector3<f64>>,
    /// Current epipole e_c (homogeneous, centred), `None` where undetermined.
    pub e_current: Option<Vector3<f64>>,
    /// ψ = −arctan(e_tx/αx) in radians (method §6, 6.1), `None` where the epipole is undetermined.
    pub psi: Option<f64>,
    /// Margin in px of the scene plane's patch to the image border in the current image
    /// (negative: part of it out of view), where the sensor knows it; the switching controller
    /// uses it to decide whether the homography can serve.
    pub plane_margin: Option<f64>,
}

/// Why a sensor produced no measurement.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeasureError {
    /// The camera has crossed the scene plane: it sees its back, or nothing of it.
    #[error("the camera is behind the scene plane (distance d + nᵀc = {distance:.3} m ≤ 0)")]
    PlaneBehind {
        /// Signed distance of the camera centre to the plane, m.
        distance: f64,
    },
    /// The front end gave no estimate (too few keypoints, matches or inliers).
    #[error("no usable estimate from the images: {0}")]
    Vision(#[from] VisionError),
    /// The homography flips the sign between h22 and h33: not the homography of a planar
    /// motion in front of the plane (method §4).
    #[error("no usable estimate from the images: h22 and h33 have opposite signs (h22 = {h22:.3e}, h33 = {h33:.3e}): not a planar-motion homography")]
    OppositeSigns {
        /// h22 in centred coordinates before scaling.
        h22: f64,
        /// h33 in centred coordinates before scaling.
        h33: f64,
    },
    /// The homography's second row is far from (0, 1, 0) (method §4).
    #[error("no usable estimate from the images: homography far from the planar-motion form: h21 = {h21:.3}, h23 = {h23:.1} px (limits {max_h21}, {max_h23_px} px)")]
    NotPlanarMotion {
        /// Measured h21 (centred, h22 = 1).
        h21: f64,
        /// Measured h23, px.
        h23: f64,
        /// Largest accepted |h21|.
        max_h21: f64,
        /// Largest accepted |h23|, px.
        max_h23_px: f64,
    },
    /// No image arrived in the control period (a dropped frame, a camera that went silent).
    #[error("no image arrived")]
    NoImage,
    /// The image is not newer than the last one: a frozen camera repeating its frame.
    #[error("the image is not newer than the last one (time stamp {stamp:.3} s, last {last:.3} s): a frozen camera?")]
    StaleImage {
        /// The image's time stamp, s.
        stamp: f64,
        /// The last image's, s.
        last: f64,
    },
    /// The homography has h22 = 0 or non-finite entries and cannot be scaled (method §4).
    #[error("homography cannot be normalised to h22 = 1 (h22 = {h22:.3e})")]
    Unnormalisable {
        /// The raw h22.
        h22: f64,
    },
}

/// Limits of the planar-motion form of a measured homography (method §4: second row
/// (0, 1, 0)), in centred coordinates after scaling to h22 = 1.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize, serde::Serialize)]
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

impl Measurement {
    /// h13, the first output (method §7).
    pub fn h13(&self) -> f64 {
        self.h[(0, 2)]
    }

    /// h33, the second output (method §7).
    pub fn h33(&self) -> f64 {
        self.h[(2, 2)]
    }

    /// x coordinate of the target epipole in centred pixels, e_tx, where finite.
    pub fn e_tx(&self) -> Option<f64> {
        self.e_target.and_then(inhomogeneous_x)
    }

    /// x coordinate of the current epipole in centred pixels, e_cx, where finite.
    pub fn e_cx(&self) -> Option<f64> {
        self.e_current.and_then(inhomogeneous_x)
    }

    /// Interprets pixel-space estimates with the controller's camera model: H_c = T H T⁻¹ with
    /// T the centring on the assumed principal point, scaled to h22 = 1; epipoles centred; ψ
    /// from the centred target epipole and the assumed αx (method §3–§6).
    pub fn from_pixel(
        h_pixel: &Matrix3<f64>,
        e_target_pixel: Option<Vector3<f64>>,
        e_current_pixel: Option<Vector3<f64>>,
        camera: &Camera,
    ) -> Result<Measurement, MeasureError> {
        Measurement::from_centred(
            &centred(h_pixel, camera),
            e_target_pixel,
            e_current_pixel,
            camera,
        )
    }

    /// The controller's measurement of a front-end estimate, with A the target image and B
    /// the current image: H in centred coordinates scaled to h22 = 1, ψ from the target
    /// epipole e_A (method §4–§6), interpreted with the controller's camera model; refused
    /// when the homography is far from the planar-motion form (`check`) or flips the sign of
    /// h22. The epipoles are F's null vectors with their signs (in front of the camera or
    /// behind) from the cheirality of F's inliers
    /// ([`crate::estimate::fundamental::oriented_epipoles`]) with that camera's K; where the
    /// inliers do not agree on a motion, they are F's null vectors with an arbitrary sign,
    /// which leaves ψ unchanged but not a bearing over the full circle.
    pub fn from_estimate(
        est: &PairEstimate,
        camera: &Camera,
        check: &PlanarMotionCheck,
    ) -> Result<Measurement, MeasureError> {
        let h_c = centred(&est.homography, camera);
        if h_c[(1, 1)] * h_c[(2, 2)] <= 0.0 {
            return Err(MeasureError::OppositeSigns {
                h22: h_c[(1, 1)],
                h33: h_c[(2, 2)],
            });
        }
        let oriented = est.fundamental.as_ref().and_then(|f| {
            crate::estimate::fundamental::oriented_epipoles(f, &camera.k(), &est.fundamental_points)
        });
        // F's null vectors, turned to the side the cheirality found.
        let signed = |e: Option<Vector3<f64>>, o: Option<Vector3<f64>>| match (e, o) {
            (Some(e), Some(o)) if e.dot(&o) < 0.0 => Some(-e),
            _ => e,
        };
        let e_a = signed(est.epipole_a, oriented.map(|o| o.0));
        let e_b = signed(est.epipole_b, oriented.map(|o| o.1));
        let m = Measurement::from_centred(&h_c, e_a, e_b, camera)?;
        let (h21, h23) = (m.h[(1, 0)], m.h[(1, 2)]);
        if h21.abs() > check.max_h21 || h23.abs() > check.max_h23_px {
            return Err(MeasureError::NotPlanarMotion {
                h21,
                h23,
                max_h21: check.max_h21,
                max_h23_px: check.max_h23_px,
            });
        }
        Ok(m)
    }

    /// [`Measurement::from_pixel`] with H already centred.
    fn from_centred(
        h_c: &Matrix3<f64>,
        e_target_pixel: Option<Vector3<f64>>,
        e_current_pixel: Option<Vector3<f64>>,
        camera: &Camera,
    ) -> Result<Measurement, MeasureError> {
        let t = camera.centring();
        let h = normalise_h22(h_c).ok_or(MeasureError::Unnormalisable { h22: h_c[(1, 1)] })?;
        let e_target = e_target_pixel.map(|e| t * e).filter(|e| e.norm() > 0.0);
        let e_current = e_current_pixel.map(|e| t * e).filter(|e| e.norm() > 0.0);
        let psi = e_target.and_then(|e| psi_from_epipole(&e, camera.alpha_x));
        Ok(Measurement {
            h,
            e_target,
            e_current,
            psi,
            plane_margin: None,
        })
    }
}

/// T H T⁻¹: a pixel-space homography in the coordinates centred on `camera`'s principal point
/// (method §3), the one place where the centring is applied to an estimate.
fn centred(h_pixel: &Matrix3<f64>, camera: &Camera) -> Matrix3<f64> {
    let t = camera.centring();
    let t_inv = Matrix3::new(1.0, 0.0, camera.x0, 0.0, 1.0, camera.y0, 0.0, 0.0, 1.0);
    t * h_pixel * t_inv
}

fn inhomogeneous_x(e: Vector3<f64>) -> Option<f64> {
    let x = e.x / e.z;
    x.is_finite().then_some(x)
}

/// A source of measurements for the closed loop. `pose` is the robot's true pose relative to
/// the target: the world that a sensor observes, never passed on to the controller.
pub trait Sensor {
    /// The measurement at time `t` with the robot at `pose`.
    fn measure(&mut self, t: f64, pose: &Pose) -> Result<Measurement, MeasureError>;

    /// [`Sensor::measure`] with sin φ and cos φ of `pose` already known (the simulator has them
    /// from its integrator); a sensor that can use them overrides this.
    fn measure_with_heading(
        &mut self,
        t: f64,
        pose: &Pose,
        _sin_phi: f64,
        _cos_phi: f64,
    ) -> Result<Measurement, MeasureError> {
        self.measure(t, pose)
    }
}

/// Per-frame figures of an image-based measurement.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize)]
pub struct FrameStats {
    /// Keypoints in the current image.
    pub keypoints: usize,
    /// Descriptor matches against the target.
    pub matches: usize,
    /// Homography inliers.
    pub inliers: usize,
    /// Whether F was determined (ψ available).
    pub fundamental_determined: bool,
    /// Rendering time, ms (the simulated camera; not part of the vision cycle).
    pub render_ms: f64,
    /// Features of the current image, ms.
    pub features_ms: f64,
    /// Matching, ms.
    pub matching_ms: f64,
    /// Homography, ms.
    pub homography_ms: f64,
    /// Fundamental matrix, ms.
    pub fundamental_ms: f64,
    /// The whole vision cycle (features, matching, H, F), ms.
    pub cycle_ms: f64,
    /// Why the frame gave no usable estimate, if it did not.
    pub rejected: Option<String>,
}

/// White Gaussian noise added to h13 and h33 after normalisation, as in the seed's study (method §10).
#[derive(Debug, Clone)]
pub struct OutputNoise {
    /// Standard deviation σ, the same on h13 and h33.
    pub sigma: f64,
    rng: Rng,
}

impl OutputNoise {
    /// Noise of standard deviation `sigma` from the generator seeded with `seed`.
    pub fn new(sigma: f64, seed: u64) -> Self {
        OutputNoise {
            sigma,
            rng: Rng::new(seed),
        }
    }
}

/// The analytic measurement: the homography and epipoles that the true camera would see of the
/// true plane from the true pose (method §4, §6), interpreted with the controller's camera model
/// and optionally corrupted by [`OutputNoise`].
///
/// With A = T_est K_true (the controller's centring after the true calibration), the centred
/// homography is A R (I + c nᵀ/d) A⁻¹ and the centred epipoles are A c and −A R c: the same
/// numbers as [`Measurement::from_pixel`] of the pixel-space quantities, with A precomputed.
#[derive(Debug, Clone)]
pub struct AnalyticSensor {
    plane: Plane,
    controller_camera: Camera,
    a: Matrix3<f64>,
    conjugation: Conjugation,
    noise: Option<OutputNoise>,
    /// The plane patch and the true camera, to report the patch's margin in the image.
    view: Option<(PlanePatch, Camera)>,
}

impl AnalyticSensor {
    /// A sensor for the true camera and plane, read through the controller's camera model.
    pub fn new(
        true_camera: Camera,
        plane: Plane,
        controller_camera: Camera,
        noise: Option<OutputNoise>,
    ) -> Self {
        let a = controller_camera.centring() * true_camera.k();
        AnalyticSensor {
            plane,
            controller_camera,
            a,
            conjugation: Conjugation::new(&a),
            noise: noise.filter(|n| n.sigma > 0.0),
            view: None,
        }
    }

    /// The same sensor, also reporting the margin of `patch` in the images of `true_camera`
    /// ([`Measurement::plane_margin`]).
    pub fn with_view(mut self, patch: PlanePatch, true_camera: Camera) -> Self {
        self.view = Some((patch, true_camera));
        self
    }

    /// The measurement without noise (used also for the "true" columns of image-based runs).
    pub fn exact(&self, pose: &Pose) -> Result<Measurement, MeasureError> {
        let (s, co) = pose.phi.sin_cos();
        self.exact_with_heading(pose, s, co)
    }

    /// [`AnalyticSensor::exact`] with `s` = sin φ and `co` = cos φ given.
    #[inline(always)]
    pub fn exact_with_heading(
        &self,
        pose: &Pose,
        s: f64,
        co: f64,
    ) -> Result<Measurement, MeasureError> {
        let distance = self.plane.d + self.plane.normal.dot(&pose.centre());
        if distance <= 0.0 {
            return Err(MeasureError::PlaneBehind { distance });
        }
        let m = euclidean_homography_sc(pose, &self.plane, s, co);
        let h_c = self.conjugation.apply(&m);
        let h = normalise_h22(&h_c).ok_or(MeasureError::Unnormalisable { h22: h_c[(1, 1)] })?;
        let c = pose.centre();
        let e_t = self.a * c;
        // The target centre in the current frame is −R c, with R c = (a, 0, b) (method §4).
        let rc = Vector3::new(pose.x * co + pose.z * s, 0.0, -pose.x * s + pose.z * co);
        let e_c = self.a * -rc;
        let nonzero = |e: Vector3<f64>| (e.norm_squared() > 0.0).then_some(e);
        let e_target = nonzero(e_t);
        Ok(Measurement {
            h,
            psi: e_target.and_then(|e| psi_from_epipole(&e, self.controller_camera.alpha_x)),
            e_target,
            e_current: nonzero(e_c),
            plane_margin: self
                .view
                .as_ref()
                .map(|(patch, cam)| patch.view_margin_with_heading(pose, s, co, cam)),
        })
    }
}

/// M ↦ A M A⁻¹ for A = [[α, 0, p], [0, β, q], [0, 0, 1]] (a zero-skew calibration followed by
/// a centring, method §3), written out with A's reciprocals worked out once: (A M) row by row,
/// then each row r times A⁻¹ is (r1/α, r2/β, r3 − r1 p/α − r2 q/β).
#[derive(Debug, Clone, Copy)]
struct Conjugation {
    alpha: f64,
    beta: f64,
    p: f64,
    q: f64,
    inv_alpha: f64,
    inv_beta: f64,
    p_over_alpha: f64,
    q_over_beta: f64,
}

impl Conjugation {
    fn new(a: &Matrix3<f64>) -> Self {
        let (alpha, beta, p, q) = (a[(0, 0)], a[(1, 1)], a[(0, 2)], a[(1, 2)]);
        let (inv_alpha, inv_beta) = (1.0 / alpha, 1.0 / beta);
        Conjugation {
            alpha,
            beta,
            p,
            q,
            inv_alpha,
            inv_beta,
            p_over_alpha: p * inv_alpha,
            q_over_beta: q * inv_beta,
        }
    }

    #[inline(always)]
    fn apply(&self, m: &Matrix3<f64>) -> Matrix3<f64> {
        let Conjugation {
            alpha, beta, p, q, ..
        } = *self;
        let am = Matrix3::new(
            alpha * m[(0, 0)] + p * m[(2, 0)],
            alpha * m[(0, 1)] + p * m[(2, 1)],
            alpha * m[(0, 2)] + p * m[(2, 2)],
            beta * m[(1, 0)] + q * m[(2, 0)],
            beta * m[(1, 1)] + q * m[(2, 1)],
            beta * m[(1, 2)] + q * m[(2, 2)],
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
        );
        Matrix3::from_fn(|r, c| match c {
            0 => am[(r, 0)] * self.inv_alpha,
            1 => am[(r, 1)] * self.inv_beta,
            _ => am[(r, 2)] - am[(r, 0)] * self.p_over_alpha - am[(r, 1)] * self.q_over_beta,
        })
    }
}

impl Sensor for AnalyticSensor {
    fn measure(&mut self, t: f64, pose: &Pose) -> Result<Measurement, MeasureError> {
        let (s, c) = pose.phi.sin_cos();
        self.measure_with_heading(t, pose, s, c)
    }

    #[inline(always)]
    fn measure_with_heading(
        &mut self,
        _t: f64,
        pose: &Pose,
        sin_phi: f64,
        cos_phi: f64,
    ) -> Result<Measurement, MeasureError> {
        let mut m = self.exact_with_heading(pose, sin_phi, cos_phi)?;
        if let Some(noise) = self.noise.as_mut() {
            m.h[(0, 2)] += noise.sigma * noise.rng.gaussian();
            m.h[(2, 2)] += noise.sigma * noise.rng.gaussian();
        }
        Ok(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{
        current_epipole, homography_entries, homography_pixel, psi_from_pose, target_epipole,
    };
    use approx::assert_relative_eq;

    #[test]
    fn exact_camera_model_gives_spec_entries() {
        let cam = Camera::seed();
        let s = AnalyticSensor::new(cam, Plane::seed(), cam, None);
        let q = Pose::from_degrees(-5.0, -15.0, 5.0);
        let m = s.exact(&q).unwrap();
        let h = homography_entries(&q, &Plane::seed(), 800.0, 800.0);
        assert_relative_eq!(m.h, h, epsilon = 1e-9);
        assert_relative_eq!(m.psi.unwrap(), psi_from_pose(&q), epsilon = 1e-12);
        let (s_, c_) = q.phi.sin_cos();
        let ecx = 800.0 * (q.x * c_ + q.z * s_) / (-q.x * s_ + q.z * c_);
        assert_relative_eq!(m.e_cx().unwrap(), ecx, epsilon = 1e-9);
        assert_relative_eq!(m.e_tx().unwrap(), 800.0 * q.x / q.z, epsilon = 1e-9);
    }

    #[test]
    fn precomputed_sensor_equals_from_pixel_of_pixel_quantities() {
        let cam = Camera {
            width: 640,
            height: 480,
            alpha_x: 790.0,
            alpha_y: 805.0,
            x0: 331.0,
            y0: 228.0,
            distortion: Default::default(),
        };
        let ctl = Camera {
            alpha_x: 700.0,
            x0: 300.0,
            y0: 250.0,
            ..cam
        };
        let plane = Plane {
            normal: Vector3::new(0.3, 0.1, -0.9).normalize(),
            d: 7.0,
        };
        let q = Pose::from_degrees(4.0, -12.0, -20.0);
        let fast = AnalyticSensor::new(cam, plane, ctl, None)
            .exact(&q)
            .unwrap();
        let slow = Measurement::from_pixel(
            &homography_pixel(&q, &plane, &cam),
            Some(target_epipole(&q, &cam)),
            Some(current_epipole(&q, &cam)),
            &ctl,
        )
        .unwrap();
        assert_relative_eq!(fast.h, slow.h, epsilon = 1e-9);
        assert_relative_eq!(fast.e_tx().unwrap(), slow.e_tx().unwrap(), epsilon = 1e-9);
        assert_relative_eq!(fast.e_cx().unwrap(), slow.e_cx().unwrap(), epsilon = 1e-9);
        assert_relative_eq!(fast.psi.unwrap(), slow.psi.unwrap(), epsilon = 1e-12);
    }

    #[test]
    fn conjugation_written_out_equals_the_matrix_product() {
        let a = Matrix3::new(790.0, 0.0, 31.0, 0.0, 805.0, -12.0, 0.0, 0.0, 1.0);
        let m = Matrix3::new(0.9, 0.1, 0.3, 0.2, 1.1, -0.4, -0.2, 0.05, 1.3);
        let expect = a * m * a.try_inverse().unwrap();
        assert_relative_eq!(Conjugation::new(&a).apply(&m), expect, epsilon = 1e-9);
    }

    #[test]
    fn wrong_principal_point_changes_the_measurement() {
        let cam = Camera::seed();
        let mut wrong = cam;
        wrong.x0 += 30.0;
        let q = Pose::from_degrees(-5.0, -15.0, 5.0);
        let a = AnalyticSensor::new(cam, Plane::seed(), cam, None)
            .exact(&q)
            .unwrap();
        let b = AnalyticSensor::new(cam, Plane::seed(), wrong, None)
            .exact(&q)
            .unwrap();
        assert!((a.h13() - b.h13()).abs() > 1.0);
        assert_relative_eq!(b.h[(1, 1)], 1.0);
    }

    #[test]
    fn no_measurement_from_behind_the_plane() {
        let cam = Camera::seed();
        let s = AnalyticSensor::new(cam, Plane::seed(), cam, None);
        assert!(matches!(
            s.exact(&Pose::from_degrees(0.0, 10.5, 0.0)),
            Err(MeasureError::PlaneBehind { .. })
        ));
        assert!(s.exact(&Pose::from_degrees(0.0, 9.5, 0.0)).is_ok());
    }

    #[test]
    fn noise_is_seeded() {
        let cam = Camera::seed();
        let q = Pose::from_degrees(-5.0, -15.0, 0.0);
        let mk =
            |seed| AnalyticSensor::new(cam, Plane::seed(), cam, Some(OutputNoise::new(0.3, seed)));
        let (mut a, mut b, mut c) = (mk(1), mk(1), mk(2));
        let ma = a.measure(0.0, &q).unwrap();
        assert_eq!(ma, b.measure(0.0, &q).unwrap());
        assert_ne!(ma, c.measure(0.0, &q).unwrap());
        assert_relative_eq!(ma.h[(0, 0)], a.exact(&q).unwrap().h[(0, 0)]);
    }
}
