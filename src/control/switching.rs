//! Switching between the homography law and an epipole-based law when the plane cannot serve
//! (the seed's future work, thesis §8 and method §12; in the manner of López-Nicolás,
//! Sagüés and Guerrero, "Switching visual control based on epipoles for mobile robots", 2008).
//!
//! **The rule** ([`SwitchRule`]). The homography law (method §8 with the smooth trajectory) runs
//! while the homography is usable: the controller's |nz/d| is at least
//! [`SwitchConfig::nz_over_d_min`] (at nz = 0 the decoupling matrix of method §7 is singular), the
//! law could be evaluated (h33 > 0, a non-degenerate measurement), and the plane patch's margin
//! in the image is at least [`SwitchConfig::margin_off`]. As soon as one of these fails, the
//! epipole law takes over. Control returns to the homography law only when the model allows it
//! and the margin has stayed at or above [`SwitchConfig::margin_on`] (> `margin_off`) for
//! [`SwitchConfig::dwell`] seconds: the margin band and the dwell time are the hysteresis, so a
//! margin that hovers near one threshold cannot make the laws chatter. On the return the smooth
//! trajectory is laid anew from the measurement at that instant (its T1, T2 counted from then).
//!
//! **The epipole law** ([`epipole_law`]). The current epipole e_c is the image of the target
//! camera's centre (method §6): its angle β = atan2(e_cx/αx, e_cz) = φ − ψ is the bearing of the
//! goal from the optical axis, and a turn changes it at the rate of the turn (for x = 0,
//! e_cx = αx tan φ); the target epipole gives ψ (6.1). The law steers β to a set value β*,
//! ω = −k (β − β*), and drives on once β is within [`BEARING_GO`] of it,
//! v = v_cruise (1 − |β − β*|/β_go)⁺. In turn, as in López-Nicolás' scheme:
//! 1. β* = 0, e_c to zero, turning in place: the robot faces the goal. That brings the plane
//!    behind the goal back towards the image centre, and where a trajectory from there keeps it
//!    in view, the homography law resumes. If the robot has faced the goal for twice the dwell
//!    and the homography law has not resumed, the second step begins.
//! 2. If the return is refused because no trajectory from there would keep the plane in view
//!    (far to the side), β* = arctan(γ_e ψ): the manifold of the smooth trajectory written in
//!    epipoles, with the larger γ_e, along which ψ — the target epipole — falls as (ρ/ρ0)^γ_e
//!    (see [`crate::control::smooth`]). The robot crosses towards the target's optical axis,
//!    and once |ψ| is small enough a trajectory keeping the view exists and the homography law
//!    resumes.
//!
//! The epipoles give no distance, so the epipole law does not stop at the goal by itself: the
//! homography law finishes.

use nalgebra::Vector3;
use serde::Serialize;

use crate::robot::Command;

/// Bearing beyond which the epipole law does not drive forward (it turns in place), rad (10°).
pub const BEARING_GO: f64 = 10.0 * std::f64::consts::PI / 180.0;

/// Parameters of the switching rule and of the epipole law.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SwitchConfig {
    /// Below this patch margin, px, the homography law hands over.
    pub margin_off: f64,
    /// At or above this margin, px, held for `dwell`, control returns to the homography law.
    pub margin_on: f64,
    /// Seconds the return condition must hold.
    pub dwell: f64,
    /// Smallest |nz/d| (1/m) at which the homography law is used.
    pub nz_over_d_min: f64,
    /// Forward speed of the epipole law when facing the goal, m/s.
    pub v_cruise: f64,
    /// Gain of the epipole law's turn, 1/s.
    pub k_epipole: f64,
    /// γ_e of the epipole law's second step (β* = arctan(γ_e ψ)).
    pub gamma_epipole: f64,
}

impl Default for SwitchConfig {
    /// Off below 0 px (part of the patch out of view), on from 20 px held for 1 s,
    /// |nz/d| ≥ 0.005 /m, 0.3 m/s, 0.5 /s, γ_e = 2.
    fn default() -> Self {
        SwitchConfig {
            margin_off: 0.0,
            margin_on: 20.0,
            dwell: 1.0,
            nz_over_d_min: 0.005,
            v_cruise: 0.3,
            k_epipole: 0.5,
            gamma_epipole: 2.0,
        }
    }
}

/// Which law produces the command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Law {
    /// The homography law (method §8) with its desired trajectory.
    Homography,
    /// The epipole law ([`epipole_law`]).
    Epipole,
    /// Image-based servoing on points ([`crate::control::ibvs`]).
    Ibvs,
    /// Position-based servoing from the homography ([`crate::control::pbvs`]).
    Pbvs,
}

impl Law {
    /// "homography", "epipole", "ibvs" or "pbvs".
    pub fn name(&self) -> &'static str {
        match self {
            Law::Homography => "homography",
            Law::Epipole => "epipole",
            Law::Ibvs => "ibvs",
            Law::Pbvs => "pbvs",
        }
    }
}

/// The switching rule with its hysteresis (see the module documentation).
#[derive(Debug, Clone)]
pub struct SwitchRule {
    config: SwitchConfig,
    law: Law,
    /// Since when the return condition has held, while on the epipole law.
    usable_since: Option<f64>,
    /// A return was refused for want of a trajectory keeping the view: the epipole law's
    /// second step (towards the target's axis) is in force until the next return.
    towards_axis: bool,
}

impl SwitchRule {
    /// The rule, starting on `law`.
    pub fn new(config: SwitchConfig, law: Law) -> Self {
        SwitchRule {
            config,
            law,
            usable_since: None,
            towards_axis: false,
        }
    }

    /// The law in force.
    pub fn law(&self) -> Law {
        self.law
    }

    /// Whether the homography may be used at all with this model (|nz/d| large enough).
    pub fn model_usable(&self, nz_over_d: f64) -> bool {
        nz_over_d.abs() >= self.config.nz_over_d_min
    }

    /// The law for the measurement at time `t` with the patch margin `margin` (px, `None`
    /// where the sensor does not know it: then only the model decides).
    pub fn next(&mut self, t: f64, margin: Option<f64>, nz_over_d: f64) -> Law {
        let model = self.model_usable(nz_over_d);
        match self.law {
            Law::Homography => {
                if !model || margin.is_some_and(|m| m < self.config.margin_off) {
                    self.hand_over();
                }
            }
            Law::Ibvs | Law::Pbvs => {}
            Law::Epipole => {
                if model && margin.is_none_or(|m| m >= self.config.margin_on) {
                    let since = *self.usable_since.get_or_insert(t);
                    if t - since >= self.config.dwell - 1e-9 {
                        self.law = Law::Homography;
                        self.usable_since = None;
                        self.towards_axis = false;
                    }
                } else {
                    self.usable_since = None;
                }
            }
        }
        self.law
    }

    /// The homography law failed (or cannot be laid out): hand over to the epipole law, and
    /// restart the return condition's dwell.
    pub fn hand_over(&mut self) {
        self.law = Law::Epipole;
        self.usable_since = None;
    }

    /// A return was refused because no trajectory from here keeps the plane in view: hand over,
    /// and let the epipole law head for the target's optical axis (its second step).
    pub fn refuse_return(&mut self) {
        self.hand_over();
        self.towards_axis = true;
    }

    /// Whether the epipole law is in its second step (towards the target's axis).
    pub fn towards_axis(&self) -> bool {
        self.towards_axis
    }
}

/// The goal's bearing β = atan2(e_cx/αx, e_cz) in the current image (e_c centred, homogeneous,
/// its sign as the sensor gives it: e_cz > 0 for a goal in front); `None` without an epipole.
pub fn goal_bearing(e_current: Option<&Vector3<f64>>, alpha_x: f64) -> Option<f64> {
    let e = e_current?;
    let beta = (e.x / alpha_x).atan2(e.z);
    beta.is_finite().then_some(beta)
}

/// The epipole law: ω = −k (β − β*) with β the goal's bearing ([`goal_bearing`]); the first
/// step (β* = 0) turns in place, the second (`towards_axis`, ψ known: β* = arctan(γ_e ψ)) drives
/// at v = v_cruise (1 − |β − β*|/[`BEARING_GO`])⁺ (the module documentation's two steps).
/// `None` without a current epipole.
pub fn epipole_law(
    e_current: Option<&Vector3<f64>>,
    psi: Option<f64>,
    towards_axis: bool,
    alpha_x: f64,
    c: &SwitchConfig,
) -> Option<Command> {
    let beta = goal_bearing(e_current, alpha_x)?;
    let (target, drive) = match psi {
        Some(p) if towards_axis => ((c.gamma_epipole * p).atan(), true),
        _ => (0.0, false),
    };
    let err = beta - target;
    Some(Command {
        v: if drive {
            c.v_cruise * (1.0 - err.abs() / BEARING_GO).max(0.0)
        } else {
            0.0
        },
        omega: -c.k_epipole * err,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::geometry::Plane;
    use crate::measurement::AnalyticSensor;
    use crate::pose::Pose;
    use crate::robot::step;

    #[test]
    fn hands_over_when_the_plane_leaves_and_returns_with_hysteresis() {
        let c = SwitchConfig::default();
        let mut r = SwitchRule::new(c, Law::Homography);
        let nd = -0.1;
        assert_eq!(r.next(0.0, Some(50.0), nd), Law::Homography);
        // The patch leaves the view: the epipole law at once.
        assert_eq!(r.next(0.1, Some(-1.0), nd), Law::Epipole);
        // Back in view but inside the band (0 ≤ m < 20): no return.
        for k in 0..50 {
            assert_eq!(r.next(0.2 + 0.1 * k as f64, Some(10.0), nd), Law::Epipole);
        }
        // Above the band, but a dip below it restarts the dwell.
        assert_eq!(r.next(6.0, Some(25.0), nd), Law::Epipole);
        assert_eq!(r.next(6.5, Some(25.0), nd), Law::Epipole);
        assert_eq!(r.next(6.8, Some(15.0), nd), Law::Epipole);
        assert_eq!(r.next(7.0, Some(25.0), nd), Law::Epipole);
        assert_eq!(r.next(7.9, Some(25.0), nd), Law::Epipole);
        assert_eq!(r.next(8.0, Some(25.0), nd), Law::Homography);
        // Once back, a margin inside the band keeps the homography law (no chattering).
        for k in 0..50 {
            assert_eq!(r.next(8.1 + 0.1 * k as f64, Some(0.5), nd), Law::Homography);
        }
    }

    #[test]
    fn a_plane_with_nz_near_zero_is_not_used() {
        let c = SwitchConfig::default();
        let mut r = SwitchRule::new(c, Law::Homography);
        // nz → 0: the decoupling matrix is singular (method §7); the patch in view does not help.
        assert_eq!(r.next(0.0, Some(100.0), -1e-4), Law::Epipole);
        for k in 1..30 {
            assert_eq!(r.next(0.1 * k as f64, Some(100.0), 1e-4), Law::Epipole);
        }
        // A usable model again: back after the dwell.
        assert_eq!(r.next(5.0, Some(100.0), -0.1), Law::Epipole);
        assert_eq!(r.next(6.0, Some(100.0), -0.1), Law::Homography);
        // Without a margin from the sensor only the model decides.
        let mut r = SwitchRule::new(c, Law::Homography);
        assert_eq!(r.next(0.0, None, -0.1), Law::Homography);
        assert_eq!(r.next(0.1, None, 0.0), Law::Epipole);
    }

    #[test]
    fn the_epipole_law_turns_to_face_the_goal() {
        // From the analytic epipole: the robot ends facing the goal, where it started.
        let cam = Camera::seed();
        let sensor = AnalyticSensor::new(cam, Plane::seed(), cam, None);
        let c = SwitchConfig::default();
        for start in [
            Pose::from_degrees(-5.0, -15.0, 30.0),
            Pose::from_degrees(6.0, -12.0, -40.0),
            Pose::from_degrees(-2.0, -20.0, -10.0),
        ] {
            let mut q = start;
            let d0 = q.x.hypot(q.z);
            for _ in 0..2000 {
                let m = sensor.exact(&q).unwrap();
                let u = epipole_law(m.e_current.as_ref(), m.psi, false, cam.alpha_x, &c).unwrap();
                q = step(&q, &u, 0.01);
            }
            // The goal's bearing in the camera frame: X = −R c (method §2), atan2(X, Z).
            let bearing = (-(q.x * q.phi.cos() + q.z * q.phi.sin()))
                .atan2(q.x * q.phi.sin() - q.z * q.phi.cos());
            assert!(bearing.abs() < 1e-3, "{start:?}: bearing {bearing}");
            assert!((q.x.hypot(q.z) - d0).abs() < 1e-12, "{start:?} → {q:?}");
        }
        assert!(epipole_law(None, Some(0.1), true, 800.0, &c).is_none());
    }

    #[test]
    fn the_second_step_brings_the_robot_to_the_target_axis() {
        // Far to the side (ψ = 34°): on β* = arctan(γ_e ψ) ψ falls while the robot closes in.
        let cam = Camera::seed();
        let sensor = AnalyticSensor::new(cam, Plane::seed(), cam, None);
        let c = SwitchConfig::default();
        let mut q = Pose::from_degrees(-8.0, -12.0, 0.0);
        let psi0 = crate::geometry::psi_from_pose(&q).abs();
        let mut last = psi0;
        for k in 0..3000 {
            let m = sensor.exact(&q).unwrap();
            let u = epipole_law(m.e_current.as_ref(), m.psi, true, cam.alpha_x, &c).unwrap();
            q = step(&q, &u, 0.01);
            let psi = crate::geometry::psi_from_pose(&q).abs();
            // Once on the manifold (after the first turn), ψ only falls.
            if k > 500 {
                assert!(psi <= last + 1e-9, "ψ rose at step {k}");
            }
            last = psi;
        }
        assert!(last < 0.5 * psi0, "ψ {last} from {psi0}");
        assert!(q.z < 0.0, "{q:?}");
    }
}
