//! The closed-loop simulator: a [`Pilot`] (a sensor and the control loop) → unicycle, with a
//! control period that may be slower than the integration step (method §2, §7–§9). What the
//! run leaves behind is an [`Observer`]'s business: [`RunRecorder`] keeps the summary, the view
//! figures and, if asked, the samples with the frames' figures.

use nalgebra::Matrix3;
use serde::Serialize;

use crate::camera::Camera;
use crate::control::{Case, Desired, Law, Stage};
use crate::geometry::PlanePatch;
use crate::measurement::{FrameStats, Measurement, Sensor};
use crate::pose::{Pose, TargetFrame};
use crate::robot::{step_with_heading, Command, HEADING_RESYNC_STEPS};
use crate::runtime::{ControlLoop, Outcome, StopReason};

/// When a run has arrived: for `settle_s` seconds its desired trajectory has been at the goal
/// for good ([`ControlLoop::reference_done`]) and the robot within `position_m` and
/// `heading_rad` of the target. A run ends there; its `duration` is a cap.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Arrival {
    /// Distance to the target, m.
    pub position_m: f64,
    /// Heading error, rad.
    pub heading_rad: f64,
    /// Time the robot has to stay within both, s.
    pub settle_s: f64,
}

impl Default for Arrival {
    /// 1 cm, 0.1°, 3 s.
    fn default() -> Self {
        Arrival {
            position_m: 0.01,
            heading_rad: 0.1f64.to_radians(),
            settle_s: 3.0,
        }
    }
}

impl Arrival {
    /// Whether the pose error `rel` is within the tolerance.
    #[inline(always)]
    pub fn within(&self, rel: &Pose) -> bool {
        rel.x * rel.x + rel.z * rel.z <= self.position_m * self.position_m
            && rel.phi.abs() <= self.heading_rad
    }
}

/// Farthest the robot may get from the world origin, m, before the run is stopped as diverged
/// (no start of a homing run is within orders of magnitude of it).
pub const MAX_EXCURSION_M: f64 = 1e4;

/// Timing of a run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SimParams {
    /// Longest simulated time in seconds: a run that has not arrived by then ends
    /// [`Status::NotArrived`].
    pub duration: f64,
    /// Integration step in seconds.
    pub dt: f64,
    /// Control period in seconds (a measurement and a new command every period; the command is
    /// held in between). A whole multiple of `dt`.
    pub control_period: f64,
    /// Longest time in seconds the last good command is held through unusable frames (no
    /// measurement, or one the law rejects) before the robot is stopped.
    pub hold_time: f64,
    /// Whether the run ends when the robot is stopped for want of usable frames (`true`, the
    /// studies' behaviour), or the robot stands and resumes with the next usable frame, as on
    /// a robot.
    pub end_on_stop: bool,
    /// When the run has arrived (and ends).
    pub arrival: Arrival,
    /// The vision latency in seconds, a whole multiple of the control period: each control
    /// update measures the pose of `latency` seconds before (the robot stood at the start
    /// before t = 0).
    pub latency: f64,
}

impl SimParams {
    /// The seed's timing (method §9): a 10 ms step, a command every step; capped at 200 s (the
    /// seed's runs lasted 100 s and arrive by about 85 s; the cap leaves room for a smooth
    /// trajectory re-timed inside a robot's limits), arrival by [`Arrival::default`].
    pub fn seed() -> Self {
        SimParams {
            duration: 200.0,
            dt: 0.01,
            control_period: 0.01,
            hold_time: 1.0,
            end_on_stop: true,
            arrival: Arrival::default(),
            latency: 0.0,
        }
    }

    /// Number of integration steps, round(duration / dt).
    pub fn steps(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }

    /// Control periods of latency, round(latency / control_period).
    pub fn latency_periods(&self) -> usize {
        (self.latency / self.control_period).round() as usize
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
    /// The stage of the desired trajectory then (`None` before the start and on the epipole
    /// law): where it changes are T1 and T2.
    pub stage: Option<Stage>,
}

/// How a run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Arrived ([`Arrival`]): the run ended there.
    Ok,
    /// Ran to the end of its duration without arriving.
    NotArrived {
        /// The duration, s.
        t: f64,
        /// Distance left to the target, m.
        distance_m: f64,
        /// Heading error left, rad.
        heading_rad: f64,
    },
    /// Stopped early at time `t` for `reason`.
    Stopped {
        /// Time of the stop in s.
        t: f64,
        /// Why.
        reason: String,
    },
    /// Interrupted at time `t` by the user (SIGINT or SIGTERM); what it did up to then is kept.
    Interrupted {
        /// Time of the interruption in s.
        t: f64,
    },
}

impl Status {
    /// `"ok"`, `"not arrived: …"` or `"stopped at t = … s: <reason>"`.
    pub fn describe(&self) -> String {
        match self {
            Status::Ok => "ok".to_string(),
            Status::NotArrived {
                t,
                distance_m,
                heading_rad,
            } => format!(
                "not arrived: {distance_m:.4} m and {:.3}° from the goal at the end of the run (t = {t:.2} s)",
                heading_rad.to_degrees()
            ),
            Status::Stopped { t, reason } => format!("stopped at t = {t:.2} s: {reason}"),
            Status::Interrupted { t } => {
                format!("interrupted at t = {t:.2} s: the run so far is kept")
            }
        }
    }

    /// Whether the robot arrived.
    pub fn is_ok(&self) -> bool {
        matches!(self, Status::Ok)
    }

    /// Whether the run went on to its arrival or to its cap (was neither stopped nor
    /// interrupted): its final error is the controller's result.
    pub fn ran_to_end(&self) -> bool {
        matches!(self, Status::Ok | Status::NotArrived { .. })
    }
}

/// Figures of one run, as reported in `summary.json`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSummary {
    /// Final pose relative to the target.
    pub final_error: Pose,
    /// Case of method §9, `None` if the controller could not start.
    pub case: Option<Case>,
    /// h13 at t = 0 as measured.
    pub h13_0: f64,
    /// h33 at t = 0 as measured.
    pub h33_0: f64,
    /// ψ at t = 0 as measured, radians.
    pub psi_0: Option<f64>,
    /// ψ at the last measurement at or before T2, radians (method §12: ≠ 0 means a jump at T2).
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
    /// Time from which the pose error stayed within the [`Arrival`] tolerance to the end of
    /// the run, if it did.
    pub arrival_time: Option<f64>,
    /// Control updates at which the measurement was unusable and the last command was held.
    pub rejected_frames: usize,
    /// The last such frame and why, if any.
    pub last_rejection: Option<String>,
    /// Control updates at which the robot stood stopped for want of usable frames (past the
    /// hold time).
    pub safety_stops: usize,
    /// What the filter's innovation gate did (`[filter] gate`).
    pub gate: crate::control::GateTally,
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

/// What decides the command in a simulated run: it observes the robot's true pose (relative to
/// the target) through its sensor and answers with the control loop's decision.
pub trait Pilot {
    /// What the pilot reports of each frame: [`FrameStats`] for image sensors, `()` for the
    /// analytic one.
    type Frame: FrameReport;

    /// The decision at control time `t` from what the robot saw at `stamp` ≤ `t` (the vision
    /// latency before): the pose `rel` then (the rest of the decision is the control loop's,
    /// [`ControlLoop::decision`]); `heading` is (sin φ, cos φ) of `rel` where the integrator
    /// has them.
    fn decide(
        &mut self,
        t: f64,
        stamp: f64,
        rel: &Pose,
        heading: Option<(f64, f64)>,
    ) -> Decided<Self::Frame>;

    /// The control loop (for the controller's figures).
    fn control(&self) -> &ControlLoop;
}

/// What a [`Pilot`] answers at a control update.
pub struct Decided<F> {
    /// The command to apply until the next update.
    pub cmd: Command,
    /// The frame's figures.
    pub frame: F,
    /// The measurement the sensor gave, usable by the controller or not (`None`: it gave none).
    pub measurement: Option<Measurement>,
}

/// What a pilot reports of a frame, as the run's log keeps it.
pub trait FrameReport {
    /// The frame's figures, if it has any.
    fn into_stats(self) -> Option<FrameStats>;
}

impl FrameReport for () {
    #[inline(always)]
    fn into_stats(self) -> Option<FrameStats> {
        None
    }
}

impl FrameReport for FrameStats {
    fn into_stats(self) -> Option<FrameStats> {
        Some(self)
    }
}

/// A [`Sensor`] given the pose (the analytic measurement, say) with the control loop.
pub struct SensorPilot<S: Sensor> {
    sensor: S,
    control: ControlLoop,
}

impl<S: Sensor> SensorPilot<S> {
    /// The pilot of `sensor` and `control`.
    pub fn new(sensor: S, control: ControlLoop) -> Self {
        SensorPilot { sensor, control }
    }
}

impl<S: Sensor> Pilot for SensorPilot<S> {
    type Frame = ();

    #[inline(always)]
    fn decide(
        &mut self,
        t: f64,
        stamp: f64,
        rel: &Pose,
        heading: Option<(f64, f64)>,
    ) -> Decided<()> {
        let reading = match heading {
            Some((s, c)) => self.sensor.measure_with_heading(stamp, rel, s, c),
            None => self.sensor.measure(stamp, rel),
        };
        Decided {
            cmd: self.control.update_stamped(t, stamp, reading.as_ref()),
            frame: (),
            measurement: reading.ok(),
        }
    }

    fn control(&self) -> &ControlLoop {
        &self.control
    }
}

/// One control update as an [`Observer`] sees it.
pub struct ControlEvent<'a> {
    /// Time, s.
    pub t: f64,
    /// The robot's true pose relative to the target.
    pub rel: &'a Pose,
    /// sin φ and cos φ of `rel`.
    pub sin_cos: (f64, f64),
    /// The figures of the frame, for image sensors.
    pub frame: Option<FrameStats>,
    /// The control loop after the update: its command, desired values, law and outcome
    /// ([`ControlLoop::decision`]).
    pub control: &'a ControlLoop,
    /// The measurement the sensor gave at this update, if any.
    pub measurement: Option<&'a Measurement>,
}

/// Watches a run: every control update, every integration instant and step, and the end.
pub trait Observer {
    /// At every integration instant, before its control update (if any): the true pose and
    /// the pose relative to the target.
    fn instant(&mut self, t: f64, pose: &Pose, rel: &Pose);
    /// At a control update.
    fn control(&mut self, e: ControlEvent<'_>);
    /// After the instant's control update, if the run goes on from it.
    fn sample(&mut self, t: f64, pose: &Pose, rel: &Pose);
    /// The robot moved under `cmd` for `dt` seconds.
    fn moved(&mut self, cmd: &Command, dt: f64);
    /// The run ended at time `t` with `status`.
    fn end(&mut self, t: f64, status: &Status, control: &ControlLoop);

    /// Whether the run may go on (asked before every control update); `false` interrupts it.
    fn keep_going(&self) -> bool {
        true
    }
}

/// Where a run starts and ends, and its timing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Course {
    /// Start pose, world frame.
    pub start: Pose,
    /// Target pose, world frame.
    pub target: Pose,
    /// Timing.
    pub params: SimParams,
}

/// A pose seen by the camera and not yet measured: its time, the pose relative to the target
/// and (sin φ, cos φ) where the integrator had them.
type Seen = (f64, Pose, Option<(f64, f64)>);

/// Runs the closed loop on `course`: every control period the pilot observes the true relative
/// pose and decides (v, ω) from its measurement alone, and the unicycle moves under the held
/// command by the exact arc of [`step`](crate::robot::step), until the robot has arrived
/// ([`Arrival`]) or the duration is over. Returns how the run ended, with the pilot and the
/// observer (what the run did is the observer's).
pub fn run_closed_loop<P: Pilot, O: Observer>(
    course: &Course,
    mut pilot: P,
    mut observer: O,
) -> (Status, P, O) {
    let params = &course.params;
    let mut q = course.start;
    // sin φ, cos φ of the robot and of the target, for the relative heading's (angle difference).
    let (mut sin_q, mut cos_q) = q.phi.sin_cos();
    let (sin_t, cos_t) = course.target.phi.sin_cos();
    let frame = TargetFrame::new(course.target);
    let steps = params.steps();
    let period = params.period_steps();
    let mut until_update = 0usize;
    let mut cmd = Command::STOP;
    let mut status = Status::Ok;
    let mut never_started = None;
    let mut standing = None;
    // Since when the robot has been within the arrival tolerance with the reference done.
    let mut inside_since: Option<f64> = None;
    let arrival = params.arrival;
    // The poses seen but not yet measured (the vision latency), oldest first.
    let delay = params.latency_periods();
    let mut seen: std::collections::VecDeque<Seen> =
        std::collections::VecDeque::with_capacity(delay + 1);
    let mut t = 0.0;
    for k in 0..=steps {
        t = k as f64 * params.dt;
        let rel = frame.relative(&q);
        let sin_cos = (sin_q * cos_t - cos_q * sin_t, cos_q * cos_t + sin_q * sin_t);
        observer.instant(t, &q, &rel);
        if until_update == 0 {
            if !observer.keep_going() {
                status = Status::Interrupted { t };
                break;
            }
            until_update = period;
            // The first measurement is taken of the pose itself (sin φ, cos φ from φ).
            let heading = (k > 0).then_some(sin_cos);
            let decided = if delay == 0 {
                pilot.decide(t, t, &rel, heading)
            } else {
                // What the camera saw `delay` control periods ago; before t = 0 the robot stood
                // at the start.
                if seen.is_empty() {
                    for j in (1..=delay).rev() {
                        seen.push_back((t - j as f64 * params.control_period, rel, None));
                    }
                }
                seen.push_back((t, rel, heading));
                let (stamp, then, heading) = seen.pop_front().expect("the delay line is full");
                pilot.decide(t, stamp, &then, heading)
            };
            cmd = decided.cmd;
            let stop = match pilot.control().outcome() {
                Outcome::Stopped(r) => Some(r.clone()),
                _ => None,
            };
            observer.control(ControlEvent {
                t,
                rel: &rel,
                sin_cos,
                frame: decided.frame.into_stats(),
                control: pilot.control(),
                measurement: decided.measurement.as_ref(),
            });
            if let Some(reason) = stop {
                if params.end_on_stop {
                    status = Status::Stopped {
                        t,
                        reason: reason.to_string(),
                    };
                    break;
                }
                // The robot stands; it resumes (or starts) with the next usable frame.
                if !pilot.control().started() {
                    never_started = Some(reason.clone());
                }
                standing = Some(reason);
            } else {
                standing = None;
            }
        }
        observer.sample(t, &q, &rel);
        // Settled: within the tolerance, with the reference at the goal, for the settling time.
        if arrival.within(&rel) && pilot.control().reference_done() {
            let since = *inside_since.get_or_insert(t);
            if t - since >= arrival.settle_s - 0.5 * params.dt {
                break;
            }
        } else {
            inside_since = None;
        }
        if k == steps {
            status = Status::NotArrived {
                t,
                distance_m: rel.x.hypot(rel.z),
                heading_rad: rel.phi,
            };
            break;
        }
        until_update -= 1;
        let (next, mut sin_n, mut cos_n) = step_with_heading(&q, sin_q, cos_q, &cmd, params.dt);
        if (k + 1) % HEADING_RESYNC_STEPS == 0 {
            (sin_n, cos_n) = next.phi.sin_cos();
        }
        if !next.is_finite() {
            status = Status::Stopped {
                t,
                reason: "the robot state became non-finite".to_string(),
            };
            break;
        }
        if next.x.abs().max(next.z.abs()) > MAX_EXCURSION_M {
            status = Status::Stopped {
                t,
                reason: format!(
                    "diverged: the robot is more than {MAX_EXCURSION_M} m from the world origin (commanded v = {:.3e} m/s, ω = {:.3e} rad/s)",
                    cmd.v, cmd.omega
                ),
            };
            break;
        }
        observer.moved(&cmd, params.dt);
        (q, sin_q, cos_q) = (next, sin_n, cos_n);
    }
    if let (Some(reason), false) = (never_started, pilot.control().started()) {
        status = Status::Stopped {
            t,
            reason: format!("the controller never started: {reason}"),
        };
    } else if let (Some(reason), Status::NotArrived { .. }) = (standing, &status) {
        // A robot that stands stopped at the end has not finished its run.
        status = Status::Stopped {
            t,
            reason: format!("the robot stood stopped at the end of the run: {reason}"),
        };
    }
    observer.end(t, &status, pilot.control());
    (status, pilot, observer)
}

/// The standard observer: the run's summary, its view figures and (if asked) one sample per
/// integration step.
pub struct RunRecorder {
    summary: RunSummary,
    view: Option<ViewCheck>,
    view_seen: bool,
    control_period: f64,
    duration: f64,
    arrival: Arrival,
    t2: f64,
    samples: Option<Vec<Sample>>,
    /// What the samples carry between control updates.
    held: Held,
    prev_omega: Option<f64>,
    cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    progress: Option<ProgressReport>,
}

/// What a recorder calls with the run's progress.
type ProgressReport = Box<dyn FnMut(&Progress)>;

/// Where a run is, for a progress display: reported at every control update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// Time, s.
    pub t: f64,
    /// The run's cap on its duration, s (it ends earlier on arrival).
    pub duration: f64,
    /// Distance to the goal, m.
    pub distance: f64,
    /// Heading error, rad.
    pub heading: f64,
    /// The law in force.
    pub law: Law,
}

/// The state of the loop that the samples log between control updates.
struct Held {
    cmd: Command,
    h: Matrix3<f64>,
    desired: Desired,
    psi: Option<f64>,
    law: Law,
    frame: Option<FrameStats>,
    stage: Option<Stage>,
}

impl RunRecorder {
    /// A recorder for a run on `course` whose controller has T2 = `t2`, checking the view
    /// with `view` if given, keeping every sample if `record`.
    pub fn new(course: &Course, t2: f64, view: Option<ViewCheck>, record: bool) -> Self {
        RunRecorder {
            summary: RunSummary::at_start(course.start.relative_to(&course.target)),
            view,
            view_seen: false,
            control_period: course.params.control_period,
            duration: course.params.duration,
            arrival: course.params.arrival,
            t2,
            samples: record.then(|| Vec::with_capacity(course.params.steps() + 1)),
            held: Held {
                cmd: Command::STOP,
                h: Matrix3::identity(),
                desired: Desired::GOAL,
                psi: None,
                law: Law::Homography,
                frame: None,
                stage: None,
            },
            prev_omega: None,
            cancel: None,
            progress: None,
        }
    }

    /// The same recorder, calling `report` at every control update (a progress bar, say).
    pub fn reporting(mut self, report: impl FnMut(&Progress) + 'static) -> Self {
        self.progress = Some(Box::new(report));
        self
    }

    /// The same recorder, interrupting the run once `flag` is set (by a signal handler, say).
    pub fn cancelled_by(mut self, flag: std::sync::Arc<std::sync::atomic::AtomicBool>) -> Self {
        self.cancel = Some(flag);
        self
    }

    /// The finished run.
    pub fn into_run(self) -> Run {
        Run {
            samples: self.samples.unwrap_or_default(),
            summary: self.summary,
        }
    }

    /// The visibility bookkeeping of one measurement: the patch's margin, whether it was in
    /// view at the start, the time out of view, the smallest margin from the first frame wholly
    /// in view on, and when it left the view. Kept out of the loop's body, whose serial chain
    /// (pose → measurement → command → pose) it would otherwise crowd.
    #[inline(always)]
    fn record_view(&mut self, rel: &Pose, sin_cos: (f64, f64), t: f64) {
        if self.view.is_some() {
            self.record_view_of(rel, sin_cos, t);
        }
    }

    #[inline(never)]
    fn record_view_of(&mut self, rel: &Pose, (sin_rel, cos_rel): (f64, f64), t: f64) {
        let Some(v) = &self.view else { return };
        let summary = &mut self.summary;
        let margin = v
            .patch
            .view_margin_with_heading(rel, sin_rel, cos_rel, &v.camera);
        summary.in_view_at_start.get_or_insert(margin >= 0.0);
        if margin < 0.0 {
            summary.out_of_view_time += self.control_period;
        }
        if margin >= 0.0 && !self.view_seen {
            // From the first frame with the whole patch in view on, the margin counts.
            self.view_seen = true;
            summary.min_view_margin = None;
        }
        summary.min_view_margin = Some(summary.min_view_margin.map_or(margin, |m| m.min(margin)));
        if self.view_seen && margin < 0.0 && summary.left_view_at.is_none() {
            summary.left_view_at = Some(t);
        }
    }
}

impl Observer for RunRecorder {
    #[inline(always)]
    fn instant(&mut self, t: f64, _pose: &Pose, rel: &Pose) {
        let summary = &mut self.summary;
        summary.simulated = t;
        summary.final_error = *rel;
        if self.arrival.within(rel) {
            summary.arrival_time.get_or_insert(t);
        } else {
            summary.arrival_time = None;
        }
    }

    #[inline(always)]
    fn control(&mut self, e: ControlEvent<'_>) {
        let c = e.control;
        if let Outcome::Stopped(r) = c.outcome() {
            if matches!(
                **r,
                StopReason::NoStartMeasurement(_) | StopReason::CannotStart(_)
            ) {
                // The run never started.
                self.summary.arrival_time = None;
                return;
            }
        }
        let t = e.t;
        if self.summary.case.is_none() {
            if let (Some(case), Some(m0)) = (e.control.case(), e.measurement) {
                self.summary.case = Some(case);
                self.summary.h13_0 = m0.h13();
                self.summary.h33_0 = m0.h33();
                self.summary.psi_0 = m0.psi;
            }
        }
        if let Some(m) = e.measurement {
            self.held.psi = m.psi;
            if self.samples.is_some() {
                self.held.h = m.h;
            }
        }
        self.summary.gate = c.gate_tally();
        if self.samples.is_some() {
            self.held.cmd = c.command();
            self.held.desired = c.desired();
            self.held.law = c.law();
            self.held.frame = e.frame;
            self.held.stage = e.control.controller().and_then(|c| c.stage());
        }
        match c.outcome() {
            Outcome::Fresh => {}
            Outcome::Held(why) => {
                self.summary.rejected_frames += 1;
                self.summary.last_rejection = Some(format!("t = {t:.2} s: {why}"));
            }
            Outcome::Stopped(why) => {
                self.summary.rejected_frames += 1;
                self.summary.safety_stops += 1;
                self.summary.last_rejection = Some(format!("t = {t:.2} s: robot stopped: {why}"));
                self.record_view(e.rel, e.sin_cos, t);
                return;
            }
        }
        if t <= self.t2 {
            self.summary.psi_t2 = self.held.psi;
        }
        let cmd = c.command();
        let summary = &mut self.summary;
        summary.max_abs_v = summary.max_abs_v.max(cmd.v.abs());
        summary.max_abs_omega = summary.max_abs_omega.max(cmd.omega.abs());
        if let Some(p) = self.prev_omega {
            let jump = (cmd.omega - p).abs();
            if jump > summary.max_omega_step {
                summary.max_omega_step = jump;
                summary.max_omega_step_t = t;
            }
        }
        self.prev_omega = Some(cmd.omega);
        self.record_view(e.rel, e.sin_cos, t);
        if let Some(report) = self.progress.as_mut() {
            report(&Progress {
                t,
                duration: self.duration,
                distance: e.rel.x.hypot(e.rel.z),
                heading: e.rel.phi,
                law: c.law(),
            });
        }
    }

    #[inline(always)]
    fn sample(&mut self, t: f64, pose: &Pose, rel: &Pose) {
        if let Some(samples) = self.samples.as_mut() {
            samples.push(Sample {
                t,
                pose: *pose,
                error: *rel,
                cmd: self.held.cmd,
                h: self.held.h,
                desired: self.held.desired,
                psi: self.held.psi,
                frame: self.held.frame.take(),
                law: self.held.law,
                stage: self.held.stage,
            });
        }
    }

    #[inline(always)]
    fn moved(&mut self, cmd: &Command, dt: f64) {
        // The step is an arc travelled at the constant speed v: its length is |v| dt exactly.
        self.summary.path_length += cmd.v.abs() * dt;
    }

    #[inline(always)]
    fn keep_going(&self) -> bool {
        self.cancel
            .as_ref()
            .is_none_or(|f| !f.load(std::sync::atomic::Ordering::Relaxed))
    }

    fn end(&mut self, _t: f64, status: &Status, control: &ControlLoop) {
        let summary = &mut self.summary;
        summary.status = status.clone();
        let Some(ctl) = control.controller() else {
            return;
        };
        // γ and its predicted margin of the last trajectory laid (switching lays one on each
        // return).
        if let Some((g, m)) = ctl.gamma() {
            summary.gamma = Some(g);
            summary.predicted_margin = m;
        }
        summary.clipped_commands = ctl.clipped();
        summary.switches = ctl.switches();
        summary.epipole_time = ctl.epipole_time();
        summary.min_rate = ctl.min_rate();
    }
}

impl RunSummary {
    /// The summary of a run that has not started, from the pose error at the start.
    fn at_start(error: Pose) -> RunSummary {
        RunSummary {
            final_error: error,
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
            safety_stops: 0,
            gate: crate::control::GateTally::default(),
            status: Status::Ok,
        }
    }
}

/// Runs `pilot` on `course` with `recorder`: the run with its summary (and samples if the
/// recorder keeps them), and the pilot.
pub fn simulate<P: Pilot>(course: &Course, pilot: P, recorder: RunRecorder) -> (Run, P) {
    let (_, pilot, recorder) = run_closed_loop(course, pilot, recorder);
    (recorder.into_run(), pilot)
}
