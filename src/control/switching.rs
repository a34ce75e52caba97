//! Switching between the homography law and an epipole-based law when the plane cannot serve
//! (issue 6; the seed's future work, thesis §8 and SPEC §12; in the manner of López-Nicolás,
//! Sagüés and Guerrero, "Switching visual control based on epipoles for mobile robots", 2008).
//!
//! **The rule** ([`SwitchRule`]). The homography law (SPEC §8 with the smooth trajectory) runs
//! while the homography is usable: the controller's |nz/d| is at least
//! [`SwitchConfig::nz_over_d_min`] (at nz = 0 the decoupling matrix of SPEC §7 is singular), the
//! law could be evaluated (h33 > 0, a non-degenerate measurement), and the plane patch's margin
//! in the image is at least [`SwitchConfig::margin_off`]. As soon as one of these fails, the
//! epipole law takes over. Control returns to the homography law only when the model allows it
//! and the margin has stayed at or above [`SwitchConfig::margin_on`] (> `margin_off`) for
//! [`SwitchConfig::dwell`] seconds: the margin band and the dwell time are the hysteresis, so a
//! margin that hovers near one threshold cannot make the laws chatter. On the return the smooth
//! trajectory is laid anew from the measurement at that instant (its T1, T2 counted from then).
//!
//! **The epipole law** ([`epipole_law`]). The current epipole e_c is the image of the target
//! camera's centre (SPEC §6): its angle β = atan2(e_cx/αx, e_cz) is the bearing of the goal
//! from the optical axis, and a turn in place changes it at the rate of the turn (for x = 0,
//! e_cx = αx tan φ). The law drives e_c to zero — the robot turns to face the goal, ω = −k β —
//! and, once facing it, drives towards it, v = v_cruise (1 − |β|/β_go)⁺. Facing the goal brings
//! the plane behind it back towards the image centre, so that the homography law can resume; it
//! is the first step of López-Nicolás' scheme (e_c → 0, then e_t → 0), whose second step is
//! here the homography law's manifold, which drives ψ (the target epipole) to zero with h13, h33.
//! The epipoles give no distance, so the epipole law alone does not stop at the goal.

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
}

impl Default for SwitchConfig {
    /// Off below 0 px (part of the patch out of view), on from 20 px held for 1 s,
    /// |nz/d| ≥ 0.005 /m, 0.3 m/s, 0.5 /s.
    fn default() -> Self {
        SwitchConfig {
            margin_off: 0.0,
            margin_on: 20.0,
            dwell: 1.0,
            nz_over_d_min: 0.005,
            v_cruise: 0.3,
            k_epipole: 0.5,
        }
    }
}

/// Which law produces the command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Law {
    /// The homography law (SPEC §8) with its desired trajectory.
    Homography,
    /// The epipole law ([`epipole_law`]).
    Epipole,
}

impl Law {
    /// "homography" or "epipole".
    pub fn name(&self) -> &'static str {
        match self {
            Law::Homography => "homography",
            Law::Epipole => "epipole",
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
}

impl SwitchRule {
    /// The rule, starting on `law`.
    pub fn new(config: SwitchConfig, law: Law) -> Self {
        SwitchRule {
            config,
            law,
            usable_since: None,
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
            Law::Epipole => {
                if model && margin.is_none_or(|m| m >= self.config.margin_on) {
                    let since = *self.usable_since.get_or_insert(t);
                    if t - since >= self.config.dwell - 1e-9 {
                        self.law = Law::Homography;
                        self.usable_since = None;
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
}

/// The epipole law: ω = −k β with β = atan2(e_cx/αx, e_cz) the goal's bearing in the current
/// image (e_c centred, homogeneous, its sign as the sensor gives it: e_cz > 0 for a goal in
/// front), and v = v_cruise (1 − |β|/[`BEARING_GO`])⁺. `None` without a current epipole.
pub fn epipole_law(
    e_current: Option<&Vector3<f64>>,
    alpha_x: f64,
    c: &SwitchConfig,
) -> Option<Command> {
    let e = e_current?;
    let beta = (e.x / alpha_x).atan2(e.z);
    if !beta.is_finite() {
        return None;
    }
    Some(Command {
        v: c.v_cruise * (1.0 - beta.abs() / BEARING_GO).max(0.0),
        omega: -c.k_epipole * beta,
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
        // nz → 0: the decoupling matrix is singular (SPEC §7); the patch in view does not help.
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
    fn the_epipole_law_turns_to_face_the_goal_then_drives_to_it() {
        // From the analytic epipole: the robot ends facing the goal and closer to it.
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
                let u = epipole_law(m.e_current.as_ref(), cam.alpha_x, &c).unwrap();
                q = step(&q, &u, 0.01);
            }
            // The goal's bearing in the camera frame: X = −R c (SPEC §2), atan2(X, Z).
            let bearing = (-(q.x * q.phi.cos() + q.z * q.phi.sin()))
                .atan2(q.x * q.phi.sin() - q.z * q.phi.cos());
            assert!(bearing.abs() < 1e-3, "{start:?}: bearing {bearing}");
            assert!(q.x.hypot(q.z) < d0 - 4.0, "{start:?} → {q:?}");
        }
        assert!(epipole_law(None, 800.0, &c).is_none());
    }
}
