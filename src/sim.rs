//! The closed-loop simulator: sensor → controller → unicycle, with a control period that may be
//! slower than the integration step (SPEC §2, §7–§9; thesis chapter 6).

use nalgebra::Matrix3;
use serde::Serialize;

use crate::camera::Camera;
use crate::control::{Case, Controller, ControllerConfig, Desired, Law};
use crate::geometry::PlanePatch;
use crate::measurement::{FrameStats, Measurement, Sensor};
use crate::pose::{Pose, TargetFrame};
use crate::robot::{step_with_heading, Command, HEADING_RESYNC_STEPS};

/// Distance to the target within which a run counts as arrived, m (with the heading bound).
pub const ARRIVAL_POSITION_M: f64 = 0.01;
/// Heading error within which a run counts as arrived, rad (0.1°).
pub const ARRIVAL_HEADING_RAD: f64 = 0.1 * std::f64::consts::PI / 180.0;

/// Timing of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimParams {
    /// Simulated time in seconds.
    pub duration: f64,
    /// Integration step in seconds.
    pub dt: f64,
    /// Control period in seconds (a measurement and a new command every period; the command is
    /// held in between). A whole multiple of `dt`.
    pub control_period: f64,
    /// Longest time in seconds the last good command is held through unusable frames (no
    /// measurement, or one the law rejects) before the robot is stopped.
    pub hold_time: f64,
}

impl SimParams {
    /// The seed's timing (SPEC §9): 100 s at a 10 ms step, a command every step.
    pub fn seed() -> Self {
        SimParams {
            duration: 100.0,
            dt: 0.01,
            control_period: 0.01,
            hold_time: 1.0,
        }
    }

    /// Number of integration steps, round(duration / dt).
    pub fn steps(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }

    /// Integration steps per control period, round(control_period / dt), at least 1.
    pub fn period_steps(&self) -> usize {
        ((self.control_period / self.dt).round() as usize).max(1)
    }
}

/// What the visibility check of a run looks at: the plane patch and the true camera. Checked at
/// every measurement; the seed's analytic simulation ignores visibility, so this only reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewCheck {
    /// The part of the plane that has to stay in view.
    pub patch: PlanePatch,
    /// The true camera.
    pub camera: Camera,
}

/// One logged instant of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Time in s.
    pub t: f64,
    /// True world pose.
    pub pose: Pose,
    /// True pose relative to the target (the pose error).
    pub error: Pose,
    /// Command applied from `t` on.
    pub cmd: Command,
    /// The latest measured homography (centred, h22 = 1).
    pub h: Matrix3<f64>,
    /// The desired values tracked by the latest command.
    pub desired: Desired,
    /// The latest measured ψ in radians.
    pub psi: Option<f64>,
    /// Figures of the image taken at this sample, for image-based sensors (control updates only).
    pub frame: Option<FrameStats>,
    /// The law that produced the command.
    pub law: Law,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Ran to the end of its duration.
    Ok,
    /// Stopped early at time `t` for `reason`.
    Stopped {
        /// Time of the stop in s.
        t: f64,
        /// Why.
        reason: String,
    },
}

impl Status {
    /// `"ok"` or `"stopped at t = … s: <reason>"`.
    pub fn describe(&self) -> String {
        match self {
            Status::Ok => "ok".to_string(),
            Status::Stopped { t, reason } => format!("stopped at t = {t:.2} s: {reason}"),
        }
    }

    /// Whether the run reached its end.
    pub fn is_ok(&self) -> bool {
        matches!(self, Status::Ok)
    }
}

/// Figures of one run, as reported in `summary.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Final pose relative to the target.
    pub final_error: Pose,
    /// Case of SPEC §9, `None` if the controller could not start.
    pub case: Option<Case>,
    /// h13 at t = 0 as measured.
    pub h13_0: f64,
    /// h33 at t = 0 as measured.
    pub h33_0: f64,
    /// ψ at t = 0 as measured, radians.
    pub psi_0: Option<f64>,
    /// ψ at the last measurement at or before T2, radians (SPEC §12: ≠ 0 means a jump at T2).
    pub psi_t2: Option<f64>,
    /// Largest |v| commanded, m/s.
    pub max_abs_v: f64,
    /// Largest |ω| commanded, rad/s.
    pub max_abs_omega: f64,
    /// Largest change of ω between two consecutive commands, rad/s (a jump shows here).
    pub max_omega_step: f64,
    /// Time of that largest change, s.
    pub max_omega_step_t: f64,
    /// Time simulated before the end or the stop, s.
    pub simulated: f64,
    /// Smallest margin in pixels of the plane patch to the image border (negative: part of it
    /// was out of view), if a [`ViewCheck`] was given: over the measurements from the first one
    /// at which the whole patch was in view, or over all of them if it never was.
    pub min_view_margin: Option<f64>,
    /// Whether the whole patch was in view at the start, if a [`ViewCheck`] was given.
    pub in_view_at_start: Option<bool>,
    /// First time at which part of the plane patch was out of view after the whole patch had
    /// been in view, if ever.
    pub left_view_at: Option<f64>,
    /// Time during which part of the patch was out of view (measurements × control period), s.
    pub out_of_view_time: f64,
    /// Changes of law (with switching).
    pub switches: usize,
    /// Seconds on the epipole law (with switching).
    pub epipole_time: f64,
    /// γ of the smooth trajectory (chosen for the view when it keeps one; the last one laid).
    pub gamma: Option<f64>,
    /// The patch margin the smooth trajectory predicted for its path, px.
    pub predicted_margin: Option<f64>,
    /// Length of the path driven, m.
    pub path_length: f64,
    /// Commands the limit guard changed (0 without limits).
    pub clipped_commands: usize,
    /// The slowest the trajectory's clock ran under re-timing (1: never re-timed).
    pub min_rate: f64,
    /// Time from which the pose error stayed within [`ARRIVAL_POSITION_M`] and
    /// [`ARRIVAL_HEADING_RAD`] to the end of the run, if it did.
    pub arrival_time: Option<f64>,
    /// Control updates at which the measurement was unusable and the last command was held.
    pub rejected_frames: usize,
    /// The last such frame and why, if any.
    pub last_rejection: Option<String>,
    /// How the run ended.
    pub status: Status,
}

/// A finished run: the log (empty unless recording was asked for) and its summary.
#[derive(Debug, Clone)]
pub struct Run {
    /// One sample per integration step, if recorded.
    pub samples: Vec<Sample>,
    /// The summary figures.
    pub summary: RunSummary,
}

/// The visibility bookkeeping of one measurement: the patch's margin, whether it was in view at
/// the start, the time out of view, the smallest margin from the first frame wholly in view on,
/// and when it left the view. Kept out of the loop's body, whose serial chain (pose → measurement
/// → command → pose) it would otherwise crowd.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
fn record_view(
    summary: &mut RunSummary,
    seen: &mut bool,
    v: &ViewCheck,
    rel: &Pose,
    sin_rel: f64,
    cos_rel: f64,
    t: f64,
    params: &SimParams,
) {
    let margin = v
        .patch
        .view_margin_with_heading(rel, sin_rel, cos_rel, &v.camera);
    summary.in_view_at_start.get_or_insert(margin >= 0.0);
    if margin < 0.0 {
        summary.out_of_view_time += params.control_period;
    }
    if margin >= 0.0 && !*seen {
        // From the first frame with the whole patch in view on, the margin counts.
        *seen = true;
        summary.min_view_margin = None;
    }
    summary.min_view_margin = Some(summary.min_view_margin.map_or(margin, |m| m.min(margin)));
    if *seen && margin < 0.0 && summary.left_view_at.is_none() {
        summary.left_view_at = Some(t);
    }
}

/// Runs the closed loop from `start` to `target` (world poses): every control period the sensor
/// measures the true relative pose, the controller computes (v, ω) from that measurement alone,
/// and the unicycle moves under the held command by the exact arc of [`step`](crate::robot::step).
pub fn run_closed_loop<S: Sensor>(
    start: Pose,
    target: Pose,
    params: &SimParams,
    controller: ControllerConfig,
    sensor: &mut S,
    view: Option<&ViewCheck>,
    record: bool,
) -> Run {
    let mut q = start;
    // sin φ, cos φ of the robot and of the target, for the relative heading's (angle difference).
    let (mut sin_q, mut cos_q) = start.phi.sin_cos();
    let (sin_t, cos_t) = target.phi.sin_cos();
    let frame = TargetFrame::new(target);
    let steps = params.steps();
    let period = params.period_steps();
    let mut samples = if record {
        Vec::with_capacity(steps + 1)
    } else {
        Vec::new()
    };
    let mut summary = RunSummary {
        final_error: start.relative_to(&target),
        case: None,
        h13_0: f64::NAN,
        h33_0: f64::NAN,
        psi_0: None,
        psi_t2: None,
        max_abs_v: 0.0,
        max_abs_omega: 0.0,
        max_omega_step: 0.0,
        max_omega_step_t: 0.0,
        simulated: 0.0,
        min_view_margin: None,
        in_view_at_start: None,
        left_view_at: None,
        out_of_view_time: 0.0,
        switches: 0,
        epipole_time: 0.0,
        gamma: None,
        predicted_margin: None,
        path_length: 0.0,
        clipped_commands: 0,
        min_rate: 1.0,
        arrival_time: None,
        rejected_frames: 0,
        last_rejection: None,
        status: Status::Ok,
    };
    let stop = |t: f64, reason: String| Status::Stopped { t, reason };

    let m0 = match sensor.measure(0.0, &start.relative_to(&target)) {
        Ok(m) => m,
        Err(e) => {
            summary.status = stop(0.0, format!("no measurement at the start: {e}"));
            return Run { samples, summary };
        }
    };
    summary.h13_0 = m0.h13();
    summary.h33_0 = m0.h33();
    summary.psi_0 = m0.psi;
    let mut ctl = match Controller::new(controller, &m0) {
        Ok(c) => c,
        Err(e) => {
            summary.status = stop(0.0, format!("controller cannot start: {e}"));
            return Run { samples, summary };
        }
    };
    summary.case = Some(ctl.case());
    let mut seen = false;
    let t2 = controller.t2;

    let mut m: Measurement = m0;
    let mut cmd = Command::STOP;
    let mut desired = Desired::GOAL;
    let mut prev_omega: Option<f64> = None;
    let mut until_update = 0usize;
    let mut fresh;
    let mut last_good = 0.0;
    let mut rejection: Option<String> = None;
    let mut pending_frame: Option<FrameStats> = None;
    for k in 0..=steps {
        let t = k as f64 * params.dt;
        let rel = frame.relative(&q);
        let (sin_rel, cos_rel) = (sin_q * cos_t - cos_q * sin_t, cos_q * cos_t + sin_q * sin_t);
        summary.simulated = t;
        summary.final_error = rel;
        if rel.x * rel.x + rel.z * rel.z <= ARRIVAL_POSITION_M * ARRIVAL_POSITION_M
            && rel.phi.abs() <= ARRIVAL_HEADING_RAD
        {
            summary.arrival_time.get_or_insert(t);
        } else {
            summary.arrival_time = None;
        }
        if until_update == 0 {
            until_update = period;
            fresh = k == 0;
            if k > 0 {
                match sensor.measure_with_heading(t, &rel, sin_rel, cos_rel) {
                    Ok(mm) => {
                        m = mm;
                        fresh = true;
                    }
                    Err(e) => {
                        fresh = false;
                        rejection = Some(format!("no measurement: {e}"));
                    }
                }
            }
            // The figures of this measurement's image (image-based sensors), for the log.
            pending_frame = sensor.take_frame_stats();
            if fresh {
                match ctl.update(t, &m) {
                    Ok((c, d)) => {
                        cmd = c;
                        desired = d;
                        last_good = t;
                    }
                    Err(e) => {
                        fresh = false;
                        rejection = Some(e.to_string());
                    }
                }
            }
            if !fresh {
                // An unusable frame: the last command (from the last good measurement) is held
                // for at most `hold_time`, then the robot is stopped.
                summary.rejected_frames += 1;
                let reason = rejection.take().unwrap_or_default();
                if t - last_good > params.hold_time + 1e-9 || k == 0 {
                    summary.status = stop(
                        t,
                        format!(
                            "no usable measurement for {:.2} s (hold limit {} s), robot stopped: {reason}",
                            t - last_good,
                            params.hold_time
                        ),
                    );
                    if let Some(v) = view {
                        record_view(
                            &mut summary,
                            &mut seen,
                            v,
                            &rel,
                            sin_rel,
                            cos_rel,
                            t,
                            params,
                        );
                    }
                    break;
                }
                summary.last_rejection = Some(format!("t = {t:.2} s: {reason}"));
            }
            if t <= t2 {
                summary.psi_t2 = m.psi;
            }
            summary.max_abs_v = summary.max_abs_v.max(cmd.v.abs());
            summary.max_abs_omega = summary.max_abs_omega.max(cmd.omega.abs());
            if let Some(p) = prev_omega {
                let jump = (cmd.omega - p).abs();
                if jump > summary.max_omega_step {
                    summary.max_omega_step = jump;
                    summary.max_omega_step_t = t;
                }
            }
            prev_omega = Some(cmd.omega);
            if let Some(v) = view {
                record_view(
                    &mut summary,
                    &mut seen,
                    v,
                    &rel,
                    sin_rel,
                    cos_rel,
                    t,
                    params,
                );
            }
        }
        if record {
            samples.push(Sample {
                t,
                pose: q,
                error: rel,
                cmd,
                h: m.h,
                desired,
                psi: m.psi,
                frame: pending_frame.take(),
                law: ctl.law(),
            });
        }
        if k == steps {
            break;
        }
        until_update -= 1;
        let (next, mut sin_n, mut cos_n) = step_with_heading(&q, sin_q, cos_q, &cmd, params.dt);
        if (k + 1) % HEADING_RESYNC_STEPS == 0 {
            (sin_n, cos_n) = next.phi.sin_cos();
        }
        if !next.is_finite() {
            summary.status = stop(t, "the robot state became non-finite".to_string());
            break;
        }
        // The step is an arc travelled at the constant speed v: its length is |v| dt exactly.
        summary.path_length += cmd.v.abs() * params.dt;
        (q, sin_q, cos_q) = (next, sin_n, cos_n);
    }
    // γ and its predicted margin of the last trajectory laid (switching lays one on each return).
    if let Some((g, m)) = ctl.gamma() {
        summary.gamma = Some(g);
        summary.predicted_margin = m;
    }
    summary.clipped_commands = ctl.clipped();
    summary.switches = ctl.switches();
    summary.epipole_time = ctl.epipole_time();
    summary.min_rate = ctl.min_rate();
    Run { samples, summary }
}
