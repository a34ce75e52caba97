//! The homography-based controller: desired trajectory + input–output-linearising law
//! (method §7–§9). It sees [`Measurement`]s only.

use serde::Serialize;

use super::ibvs::{ibvs_law, IbvsConfig, IbvsError};
use super::law::{control_law, Gains, LawError, LawModel};
use super::pbvs::{NoPose, Pbvs, PbvsConfig};
use super::smooth::{Pace, SmoothParams, SmoothTrajectory, ViewKeep};
use super::switching::{epipole_law, goal_bearing, Law, SwitchConfig, SwitchRule, BEARING_GO};
use super::trajectory::{
    Case, Desired, DesiredTrajectory, PsiTracker, SeedTrajectory, TrajectoryError,
};
use crate::measurement::Measurement;
use crate::robot::Command;

/// Everything the controller is configured with: gains, its estimates of αx and nz/d, and the
/// times of the seed's desired trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ControllerConfig {
    /// Gains k13, k33.
    pub gains: Gains,
    /// The controller's estimates of αx and nz/d.
    pub model: LawModel,
    /// T1 in seconds (end of the first step in case 2).
    pub t1: f64,
    /// T2 in seconds (when h13ᵈ = 0 and h33ᵈ = 1 are reached).
    pub t2: f64,
    /// Take ψ from the homography (with the controller's nz/d, assuming a frontal plane) when
    /// the measurement has no epipole and no ψ from the epipoles is within `psi_hold_time`,
    /// instead of rejecting the frame.
    pub psi_from_homography: bool,
    /// Window in seconds of the least-squares slope that estimates ψ̇ (0: the seed's backward
    /// difference of the last two measurements).
    pub psi_rate_window: f64,
    /// Seconds for which a measurement without ψ may use the last measured ψ (0: none).
    pub psi_hold_time: f64,
    /// Which desired trajectory.
    pub trajectory: TrajectoryKind,
    /// How the smooth trajectory's phase times are chosen.
    pub timing: Timing,
    /// The robot's limits, if they are enforced.
    pub limits: Option<Limits>,
    /// The plane patch to keep in view (used by the smooth trajectory), if any.
    pub view: Option<ViewKeep>,
    /// Switch to the epipole law when the homography cannot serve (smooth trajectory only).
    pub switching: Option<SwitchConfig>,
    /// What the controller is given: the measurement predicted over the latency, filtered.
    pub estimator: super::estimator::EstimatorConfig,
    /// The control law: the homography law (the rest of this configuration) or a baseline.
    pub law: LawKind,
}

/// Which control law drives the robot (`[controller] law`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum LawKind {
    /// The homography law on its desired trajectory (method §8), switching to the epipole law
    /// where configured.
    Homography,
    /// Image-based servoing on the plane patch's corners (method §21).
    Ibvs(IbvsConfig),
    /// Position-based servoing from the homography's decomposition (method §21).
    Pbvs(PbvsConfig),
}

/// A baseline law's state.
#[derive(Debug, Clone)]
enum Baseline {
    Ibvs(IbvsConfig),
    Pbvs(Pbvs),
}

impl Baseline {
    /// The law's command for the centred homography `h` (h22 = 1).
    fn command(
        &mut self,
        h: &nalgebra::Matrix3<f64>,
        model: &LawModel,
    ) -> Result<Command, ControlError> {
        let cmd = match self {
            Baseline::Ibvs(c) => ibvs_law(h, model.alpha_x, model.nz_over_d, c)?,
            Baseline::Pbvs(p) => p.command(h, model.alpha_x, model.nz_over_d)?,
        };
        if cmd.is_finite() {
            Ok(cmd)
        } else {
            Err(LawError::NonFinite {
                what: "the baseline's command",
            }
            .into())
        }
    }
}

/// Speed and acceleration limits of the robot (defaults: a Pioneer-class robot).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Limits {
    /// |v| ≤ v_max, m/s.
    pub v_max: f64,
    /// |ω| ≤ ω_max, rad/s.
    pub omega_max: f64,
    /// |v̇| ≤ a_max, m/s².
    pub a_max: f64,
    /// |ω̇| ≤ α_max, rad/s².
    pub alpha_max: f64,
}

impl Default for Limits {
    /// 0.5 m/s, 30°/s, 0.5 m/s², 60°/s².
    fn default() -> Self {
        Limits {
            v_max: 0.5,
            omega_max: 30f64.to_radians(),
            a_max: 0.5,
            alpha_max: 60f64.to_radians(),
        }
    }
}

impl Limits {
    /// A lower bound on the time to reach the target from `start` (the pose relative to the
    /// target) inside these limits: the straight distance at v_max plus the turn onto the line
    /// of sight at ω_max (the accelerations and the final turn left out). On the line of sight
    /// the robot faces ψ = atan2(x, −z) (its forward direction is (−sin φ, cos φ)).
    pub fn time_lower_bound(&self, start: &crate::pose::Pose) -> f64 {
        let distance = start.x.hypot(start.z);
        let turn = if distance > 0.0 {
            crate::pose::wrap_angle(start.x.atan2(-start.z) - start.phi).abs()
        } else {
            0.0
        };
        distance / self.v_max + turn / self.omega_max
    }
}

/// Re-timing: when the command comes within this fraction of a speed limit the trajectory's
/// clock is slowed in proportion; below [`RATE_RECOVER_BELOW`] it speeds up again.
const RATE_SLOW_ABOVE: f64 = 0.9;
/// See [`RATE_SLOW_ABOVE`].
const RATE_RECOVER_BELOW: f64 = 0.7;
/// Largest increase of the clock rate per second.
const RATE_RECOVERY_PER_S: f64 = 0.1;
/// Time constant of the low-pass filter on the command that the re-timing watches, s.
const RATE_FILTER_S: f64 = 0.5;

/// How the smooth trajectory's phase times are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Timing {
    /// T1 and T2 as configured.
    Fixed,
    /// From the start measurement and the limits: the turn at the turn-rate limit, the
    /// approach at the speed limit ([`Pace`]); needs the limits (without them, as `Fixed`).
    Limits,
}

/// The family of desired trajectories.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub enum TrajectoryKind {
    /// The seed's (method §9), with T1 and T2.
    Seed,
    /// The smooth one ([`SmoothTrajectory`]): h13ᵈ reaches the manifold at T1, h33ᵈ reaches 1
    /// at T2, ψ decays as (ρ/ρ0)^γ.
    Smooth {
        /// γ.
        gamma: f64,
    },
}

impl ControllerConfig {
    /// The measurement taken at `t` with ψ filled in from the homography where it has none,
    /// the configuration allows it, and no ψ from the epipoles is recent enough to be held:
    /// `last_psi` is when the epipoles last gave one. A held ψ comes first because ψ from H is
    /// ill-conditioned near the goal (the position it divides by is small), where the epipoles
    /// drop out for a frame or two: filled from H, one such frame turned ψ by 3.5° and the
    /// command to 91 °/s in `servo-default`.
    fn complete<'a>(
        &self,
        t: f64,
        last_psi: Option<f64>,
        m: &'a Measurement,
    ) -> std::borrow::Cow<'a, Measurement> {
        let held = last_psi.is_some_and(|tl| t - tl <= self.psi_hold_time + 1e-9);
        if m.psi.is_none() && self.psi_from_homography && !held {
            let mut m = m.clone();
            m.psi = crate::geometry::psi_from_homography(
                &m.h,
                self.model.alpha_x,
                self.model.nz_over_d,
            );
            std::borrow::Cow::Owned(m)
        } else {
            std::borrow::Cow::Borrowed(m)
        }
    }
}

/// Why the controller cannot produce a command.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// The desired trajectory could not be evaluated.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// The control law could not be evaluated.
    #[error(transparent)]
    Law(#[from] LawError),
    /// The epipole law has no current epipole to work with.
    #[error("the epipole law needs the current epipole, and the measurement has none")]
    NoEpipole,
    /// IBVS cannot be evaluated.
    #[error("IBVS: {0}")]
    Ibvs(#[from] IbvsError),
    /// PBVS has no pose.
    #[error("PBVS: {0}")]
    Pbvs(#[from] NoPose),
}

/// The closed-loop controller of method §8 with the seed's trajectories of method §9 or the smooth
/// ones of [`SmoothTrajectory`].
pub struct Controller {
    config: ControllerConfig,
    /// The desired trajectory (laid anew on each return from the epipole law); `None` while
    /// it could not be laid out.
    trajectory: Option<Box<dyn DesiredTrajectory>>,
    case: Case,
    /// Time from which the trajectory's own time counts.
    t_origin: f64,
    rule: Option<SwitchRule>,
    /// Since when the epipole law's first step has had the robot facing the goal.
    facing_since: Option<f64>,
    switches: usize,
    epipole_time: f64,
    rate: f64,
    last: Option<(f64, Command)>,
    clipped: usize,
    min_rate: f64,
    filtered: Command,
    /// The baseline law in force instead of the homography law, if configured.
    baseline: Option<Baseline>,
    /// When the epipoles last gave ψ.
    last_psi: Option<f64>,
}

/// Whether a trajectory is predicted to keep the plane patch at least `margin_off` px inside the
/// image (true for trajectories that make no prediction).
fn keeps_view(t: &dyn DesiredTrajectory, margin_off: f64) -> bool {
    t.gamma()
        .and_then(|(_, predicted)| predicted)
        .is_none_or(|p| p >= margin_off)
}

/// The desired trajectory of `config` laid out from the measurement `m`.
fn build_trajectory(
    config: &ControllerConfig,
    m: &Measurement,
) -> Result<Box<dyn DesiredTrajectory>, ControlError> {
    let tracker = PsiTracker::new(config.psi_rate_window, config.psi_hold_time);
    Ok(match config.trajectory {
        TrajectoryKind::Seed => {
            let mut t = SeedTrajectory::new(config.t1, config.t2, m)?;
            t.set_psi_tracker(tracker);
            Box::new(t)
        }
        TrajectoryKind::Smooth { gamma } => Box::new(SmoothTrajectory::new(
            SmoothParams {
                t_blend: config.t1,
                t_end: config.t2,
                gamma,
                alpha_x: config.model.alpha_x,
                view: config.view,
                pace: match (config.timing, config.limits) {
                    (Timing::Limits, Some(limits)) => Some(Pace {
                        limits,
                        plane_distance: 1.0 / config.model.nz_over_d.abs(),
                        settle: super::smooth::SETTLE_TIME_CONSTANTS
                            / config.gains.k13.min(config.gains.k33),
                    }),
                    _ => None,
                },
            },
            m,
            tracker,
        )?),
    })
}

impl Controller {
    /// A controller initialised from the first measurement (the case test and h13(0), h33(0),
    /// ψ(0) of method §9 are taken from it). With switching it starts on the epipole law if the
    /// homography cannot serve yet, or its trajectory cannot be laid out yet.
    pub fn new(config: ControllerConfig, m0: &Measurement) -> Result<Self, ControlError> {
        let baseline = match config.law {
            LawKind::Homography => None,
            LawKind::Ibvs(c) => Some(Baseline::Ibvs(c)),
            LawKind::Pbvs(c) => Some(Baseline::Pbvs(Pbvs::new(c))),
        };
        if baseline.is_some() {
            return Ok(Controller::starting(
                config,
                None,
                Case::NoTrajectory,
                None,
                baseline,
            ));
        }
        let m0 = config.complete(0.0, None, m0);
        let built = build_trajectory(&config, &m0);
        let (trajectory, rule) = match config.switching {
            None => (Some(built?), None),
            Some(sc) => {
                let mut rule = SwitchRule::new(sc, Law::Homography);
                rule.next(0.0, m0.plane_margin, config.model.nz_over_d);
                match built {
                    Ok(t) => {
                        // A first trajectory predicted to lose the view is not started: the
                        // epipole law heads for the target's axis first.
                        if !keeps_view(t.as_ref(), sc.margin_off) {
                            rule.refuse_return();
                        }
                        (Some(t), Some(rule))
                    }
                    Err(_) => {
                        rule.hand_over();
                        (None, Some(rule))
                    }
                }
            }
        };
        let case = trajectory.as_ref().map_or(Case::Smooth, |t| t.case());
        Ok(Controller::starting(config, trajectory, case, rule, None))
    }

    /// A controller at its start: no command yet, the clock at rate 1.
    fn starting(
        config: ControllerConfig,
        trajectory: Option<Box<dyn DesiredTrajectory>>,
        case: Case,
        rule: Option<SwitchRule>,
        baseline: Option<Baseline>,
    ) -> Self {
        Controller {
            config,
            trajectory,
            case,
            t_origin: 0.0,
            rule,
            facing_since: None,
            switches: 0,
            epipole_time: 0.0,
            rate: 1.0,
            last: None,
            clipped: 0,
            min_rate: 1.0,
            filtered: Command::STOP,
            baseline,
            last_psi: None,
        }
    }

    /// The command for the measurement taken at time `t`, with the desired values it tracked.
    pub fn update(&mut self, t: f64, m: &Measurement) -> Result<(Command, Desired), ControlError> {
        if let Some(b) = self.baseline.as_mut() {
            let cmd = b.command(&m.h, &self.config.model)?;
            return Ok(self.baseline_command(t, cmd));
        }
        if m.psi.is_some() {
            self.last_psi = Some(t);
        }
        let m = self.config.complete(t, self.last_psi, m);
        let m: &Measurement = &m;
        let Some(rule) = self.rule.as_mut() else {
            return self.homography_command(t, m);
        };
        let before = rule.law();
        if let Some((tl, _)) = self.last {
            if before == Law::Epipole {
                self.epipole_time += (t - tl).max(0.0);
            }
        }
        let mut law = rule.next(t, m.plane_margin, self.config.model.nz_over_d);
        if law == Law::Homography && (before == Law::Epipole || self.trajectory.is_none()) {
            // Back on the homography law: the trajectory is laid anew from here.
            // A plan predicted to lose the view again is not taken (it would hand back at
            // once: a limit cycle); the return condition is tried again after the dwell.
            let margin_off = self
                .config
                .switching
                .map_or(f64::NEG_INFINITY, |c| c.margin_off);
            match build_trajectory(&self.config, m) {
                Ok(tr) if keeps_view(tr.as_ref(), margin_off) => {
                    self.trajectory = Some(tr);
                    self.t_origin = t;
                    self.rate = 1.0;
                }
                Ok(_) => {
                    // No trajectory from here keeps the view: the epipole law heads for the
                    // target's axis first.
                    rule.refuse_return();
                    law = Law::Epipole;
                }
                Err(_) => {
                    rule.hand_over();
                    law = Law::Epipole;
                }
            }
        }
        let out = if law == Law::Homography {
            match self.homography_command(t, m) {
                Ok(c) => Ok(c),
                Err(_) => {
                    if let Some(r) = self.rule.as_mut() {
                        r.hand_over();
                    }
                    law = Law::Epipole;
                    self.epipole_command(t, m)
                }
            }
        } else {
            self.epipole_command(t, m)
        };
        if law != before {
            self.switches += 1;
        }
        out
    }

    /// The homography law (method §8) on the desired trajectory, under the limits.
    fn homography_command(
        &mut self,
        t: f64,
        m: &Measurement,
    ) -> Result<(Command, Desired), ControlError> {
        let t_rel = t - self.t_origin;
        let trajectory = self
            .trajectory
            .as_mut()
            .ok_or(ControlError::Trajectory(TrajectoryError::NoManifold))?;
        let desired = trajectory.evaluate(t_rel, m)?;
        let mut cmd = control_law(
            m.h13(),
            m.h33(),
            &desired,
            &self.config.gains,
            &self.config.model,
        )?;
        if let Some(l) = self.config.limits {
            // The re-timing looks at the feed-forward part of the command only (the desired
            // rates through L⁻¹, method §8), so that measurement noise in the feedback part does
            // not stall the clock; the guard bounds the whole command.
            let ff = control_law(
                m.h13(),
                m.h33(),
                &Desired {
                    h13: m.h13(),
                    h33: m.h33(),
                    ..desired
                },
                &self.config.gains,
                &self.config.model,
            )?;
            cmd = self.limit(t, cmd, ff, &l);
        }
        self.last = Some((t, cmd));
        Ok((cmd, desired))
    }

    /// The epipole law ([`epipole_law`]) under the limits; the desired values logged are the
    /// measured ones (nothing is tracked).
    fn epipole_command(
        &mut self,
        t: f64,
        m: &Measurement,
    ) -> Result<(Command, Desired), ControlError> {
        let sc = self.config.switching.unwrap_or_default();
        // Facing the goal for twice the dwell without a return: the second step.
        let facing = goal_bearing(m.e_current.as_ref(), self.config.model.alpha_x)
            .is_some_and(|b| b.abs() < 0.25 * BEARING_GO);
        self.facing_since = if facing {
            Some(self.facing_since.unwrap_or(t))
        } else {
            None
        };
        if let (Some(r), Some(since)) = (self.rule.as_mut(), self.facing_since) {
            if !r.towards_axis() && t - since >= 2.0 * sc.dwell {
                r.refuse_return();
            }
        }
        let towards_axis = self.rule.as_ref().is_some_and(|r| r.towards_axis());
        let mut cmd = epipole_law(
            m.e_current.as_ref(),
            m.psi,
            towards_axis,
            self.config.model.alpha_x,
            &sc,
        )
        .ok_or(ControlError::NoEpipole)?;
        if let Some(l) = self.config.limits {
            cmd = self.limit(t, cmd, cmd, &l);
        }
        self.last = Some((t, cmd));
        Ok((
            cmd,
            Desired {
                h13: m.h13(),
                h13_dot: 0.0,
                h33: m.h33(),
                h33_dot: 0.0,
            },
        ))
    }

    /// A baseline law's command `cmd` under the limits; the desired values logged are the goal's
    /// (h13 = 0, h33 = 1: what both baselines drive to).
    fn baseline_command(&mut self, t: f64, mut cmd: Command) -> (Command, Desired) {
        if let Some(l) = self.config.limits {
            cmd = self.limit(t, cmd, cmd, &l);
        }
        self.last = Some((t, cmd));
        (
            cmd,
            Desired {
                h13: 0.0,
                h13_dot: 0.0,
                h33: 1.0,
                h33_dot: 0.0,
            },
        )
    }

    /// Re-times the trajectory so that the commands stay inside the limits (its clock slows as
    /// a command nears a speed limit and recovers when it is well inside), then clips as the
    /// last guard: speeds saturated, changes bounded by the accelerations.
    fn limit(&mut self, t: f64, cmd: Command, ff: Command, l: &Limits) -> Command {
        let dt = self.last.map_or(0.0, |(tl, _)| (t - tl).max(0.0));
        // The whole command, low-passed (signed, so that zero-mean noise averages out).
        let a = if dt > 0.0 {
            dt / (RATE_FILTER_S + dt)
        } else {
            1.0
        };
        self.filtered = Command {
            v: self.filtered.v + a * (cmd.v - self.filtered.v),
            omega: self.filtered.omega + a * (cmd.omega - self.filtered.omega),
        };
        let ratio_of = |c: &Command| (c.v.abs() / l.v_max).max(c.omega.abs() / l.omega_max);
        let ratio = ratio_of(&ff).max(ratio_of(&self.filtered));
        if ratio > RATE_SLOW_ABOVE {
            self.rate = (self.rate * RATE_SLOW_ABOVE / ratio).max(0.01);
        } else if ratio < RATE_RECOVER_BELOW {
            self.rate = (self.rate + RATE_RECOVERY_PER_S * dt).min(1.0);
        }
        self.min_rate = self.min_rate.min(self.rate);
        if let Some(tr) = self.trajectory.as_mut() {
            tr.set_rate(self.rate);
        }
        let prev = self.last.map_or(Command::STOP, |(_, c)| c);
        let step = |x: f64, p: f64, max: f64, acc: f64| {
            let x = x.clamp(-max, max);
            if dt > 0.0 {
                x.clamp(p - acc * dt, p + acc * dt)
            } else {
                x
            }
        };
        let out = Command {
            v: step(cmd.v, prev.v, l.v_max, l.a_max),
            omega: step(cmd.omega, prev.omega, l.omega_max, l.alpha_max),
        };
        if out != cmd {
            self.clipped += 1;
        }
        out
    }

    /// Commands the limit guard changed so far.
    pub fn clipped(&self) -> usize {
        self.clipped
    }

    /// The slowest the trajectory's clock ran (1: never re-timed).
    pub fn min_rate(&self) -> f64 {
        self.min_rate
    }

    /// The case of method §9 the start fell into.
    pub fn case(&self) -> Case {
        self.case
    }

    /// γ of the smooth trajectory and the patch margin predicted for its path, px.
    pub fn gamma(&self) -> Option<(f64, Option<f64>)> {
        self.trajectory.as_ref().and_then(|t| t.gamma())
    }

    /// Whether the desired values have reached the goal for good (on the homography law): from
    /// then on a robot within the arrival tolerance has arrived.
    pub fn reference_done(&self) -> bool {
        if self.baseline.is_some() {
            // A baseline's reference is the goal itself, from the start.
            return true;
        }
        self.law() == Law::Homography && self.trajectory.as_ref().is_some_and(|t| t.finished())
    }

    /// The stage of the desired trajectory in force (`None` on the epipole law, which has
    /// none).
    pub fn stage(&self) -> Option<crate::control::trajectory::Stage> {
        if self.law() != Law::Homography {
            return None;
        }
        self.trajectory.as_ref().map(|t| t.stage())
    }

    /// The law in force (the homography law without switching).
    pub fn law(&self) -> Law {
        match self.baseline {
            Some(Baseline::Ibvs(_)) => return Law::Ibvs,
            Some(Baseline::Pbvs(_)) => return Law::Pbvs,
            None => {}
        }
        self.rule.as_ref().map_or(Law::Homography, |r| r.law())
    }

    /// Changes of law so far.
    pub fn switches(&self) -> usize {
        self.switches
    }

    /// Seconds spent on the epipole law so far.
    pub fn epipole_time(&self) -> f64 {
        self.epipole_time
    }

    /// The configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The lower bound: the straight distance at v_max plus the turn onto the line of sight at
    /// ω_max, against a hand computation.
    #[test]
    fn time_lower_bound_by_hand() {
        let l = Limits::default();
        // 3-4-5: 5 m at 0.5 m/s; the line of sight from (−3, −4) is at ψ = atan2(−3, 4)
        // = −36.87°, the robot heads +10°: a 46.87° turn at 30°/s.
        let start = crate::pose::Pose::from_degrees(-3.0, -4.0, 10.0);
        let expected = 10.0 + 46.869_897_645_844_02 / 30.0;
        assert!((l.time_lower_bound(&start) - expected).abs() < 1e-9);
        assert_eq!(l.time_lower_bound(&crate::pose::Pose::ORIGIN), 0.0);
    }

    /// With `psi_from_homography`, a frame without epipoles within the hold time keeps the held
    /// ψ from the epipoles (the same command as without the key, though H is perturbed to give
    /// another ψ); only past the hold time is ψ taken from H (without the key: no command).
    #[test]
    fn a_held_psi_comes_before_psi_from_the_homography() {
        let s = crate::scenario::Scenario::from_toml_str(
            crate::scenario::SERVO_DEFAULT,
            "servo-default",
        )
        .unwrap();
        let truth = s.analytic_sensor();
        let from_h = ControllerConfig {
            psi_from_homography: true,
            ..s.controller_config()
        };
        let plain = ControllerConfig {
            psi_from_homography: false,
            ..from_h
        };
        assert!(plain.psi_hold_time == 10.0 && plain.t2 > 37.0);
        let at = |t: f64| {
            let f = t / 40.0;
            let q =
                crate::pose::Pose::from_degrees(-0.6 * (1.0 - f), -5.5 + 4.5 * f, -9.0 * (1.0 - f));
            let mut m = truth.exact(&q).unwrap();
            // Without epipoles from 24 s to 37 s; H then gives a ψ 3° off the truth's.
            if (24.0..37.0).contains(&t) {
                m.e_target = None;
                m.e_current = None;
                m.psi = None;
                m.h[(0, 2)] += 3f64.to_radians() * s.controller_config().model.alpha_x;
            }
            m
        };
        let m0 = at(0.0);
        let mut a = Controller::new(from_h, &m0).unwrap();
        let mut b = Controller::new(plain, &m0).unwrap();
        let (mut held, mut past) = (0, 0);
        for k in 0..=185 {
            let t = 0.2 * f64::from(k);
            let m = at(t);
            let (ca, cb) = (a.update(t, &m), b.update(t, &m));
            if t < 24.0 + 10.0 - 0.2 {
                assert_eq!(ca.unwrap(), cb.unwrap(), "t = {t}");
                held += usize::from(m.psi.is_none());
            } else if t > 34.0 + 1e-6 && t < 37.0 - 1e-6 {
                assert!(ca.is_ok() && cb.is_err(), "t = {t}: {ca:?} / {cb:?}");
                past += 1;
            }
        }
        assert!(
            held >= 45 && past >= 10,
            "{held} held, {past} past the hold"
        );
    }
}
