//! Run outputs: `summary.json` and `trajectory.csv`.

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::pose::PoseReport;
use crate::scenario::Scenario;
use crate::sim::{Run, Sample};

/// The contents of `summary.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// `"ok"` (arrived), `"not arrived: …"` with the distance left, or why the run stopped early.
    pub status: String,
    /// Whether the robot arrived (the run then ended there).
    pub arrived: bool,
    /// The control law: `"homography"`, `"ibvs"` or `"pbvs"` (`[controller] law`).
    pub law: &'static str,
    /// `"two-step"` or `"three-step"` (method §9), `"smooth"`, `"none"` (a law without a desired
    /// trajectory), null if the controller could not start.
    pub case: Option<&'static str>,
    /// Final pose relative to the target.
    pub final_error: PoseReport,
    /// Final distance to the target, m.
    pub final_distance_m: f64,
    /// h13 at t = 0.
    pub h13_0: f64,
    /// h33 at t = 0.
    pub h33_0: f64,
    /// ψ at t = 0, degrees.
    pub psi_0_deg: Option<f64>,
    /// ψ at T2, degrees: where it is not 0 the seed's h13ᵈ jumps at T2 (method §12).
    pub psi_t2_deg: Option<f64>,
    /// Largest |v|, m/s.
    pub max_abs_v_mps: f64,
    /// Largest |ω|, deg/s.
    pub max_abs_omega_dps: f64,
    /// Largest change of ω from one command to the next, deg/s.
    pub max_omega_step_dps: f64,
    /// When that change happened, s.
    pub max_omega_step_t_s: f64,
    /// Configured duration: the cap of the run, s.
    pub duration_s: f64,
    /// Integration step, s.
    pub dt_s: f64,
    /// Control period, s.
    pub control_period_s: f64,
    /// Time actually simulated, s.
    pub simulated_s: f64,
    /// Whether the whole plane patch (`plane.extent`) was in the field of view at the start.
    pub plane_in_view_at_start: Option<bool>,
    /// Whether part of the plane patch left the camera's field of view after the whole patch
    /// had been in view (the seed's trajectories ignore the view; the smooth ones keep it).
    pub plane_left_view: bool,
    /// First time it did, s.
    pub plane_left_view_t_s: Option<f64>,
    /// Smallest margin of the patch to the image border, px (negative: partly out of view),
    /// from the first frame with the whole patch in view (over all frames if there was none);
    /// −1e9 when part of the patch was behind the camera (JSON has no −∞).
    pub min_view_margin_px: Option<f64>,
    /// Time during which part of the patch was out of view, s.
    pub plane_out_of_view_s: f64,
    /// Changes between the homography and the epipole law (`[switching]`).
    pub law_switches: usize,
    /// Seconds on the epipole law.
    pub epipole_law_s: f64,
    /// γ of the smooth trajectory (chosen to keep the patch in view).
    pub gamma: Option<f64>,
    /// The smallest patch margin the smooth trajectory predicted for its path, px.
    pub predicted_view_margin_px: Option<f64>,
    /// Control updates with an unusable measurement, through which the last command was held.
    pub rejected_frames: usize,
    /// The last of them and why.
    pub last_rejection: Option<String>,
    /// Control updates at which the robot stood stopped for want of usable frames.
    pub safety_stops: usize,
    /// Measurements of (h13, h33) the filter's innovation gate refused.
    pub gate_refused: usize,
    /// Measurements of ψ it refused.
    pub gate_refused_psi: usize,
    /// Times the filter started again from a measurement after refusing for the reset time.
    pub gate_restarts: usize,
    /// Length of the path driven, m.
    pub path_length_m: f64,
    /// Commands the limit guard changed (0 without `[limits]`).
    pub limits_clipped: usize,
    /// Slowest rate of the trajectory's clock under re-timing (1: never slowed).
    pub min_trajectory_rate: f64,
    /// Time from which the robot stayed within the arrival tolerance of the target to the end,
    /// s (null: never).
    pub arrival_time_s: Option<f64>,
    /// A lower bound on the arrival time inside the robot's limits (the scenario's, else a
    /// Pioneer's): straight distance / v_max + the turn onto the line of sight / ω_max, s.
    pub time_lower_bound_s: f64,
    /// Start pose (world).
    pub start: PoseReport,
    /// Target pose (world).
    pub target: PoseReport,
}

impl Summary {
    /// The summary of `run` of `scenario`.
    pub fn new(scenario: &Scenario, run: &Run) -> Summary {
        let s = &run.summary;
        Summary {
            scenario: scenario.name.clone(),
            status: s.status.describe(),
            arrived: s.status.is_ok(),
            law: scenario.controller.law.name(),
            case: s.case.map(|c| c.name()),
            final_error: s.final_error.into(),
            final_distance_m: s.final_error.x.hypot(s.final_error.z),
            h13_0: s.h13_0,
            h33_0: s.h33_0,
            psi_0_deg: s.psi_0.map(f64::to_degrees),
            psi_t2_deg: s.psi_t2.map(f64::to_degrees),
            max_abs_v_mps: s.max_abs_v,
            max_abs_omega_dps: s.max_abs_omega.to_degrees(),
            max_omega_step_dps: s.max_omega_step.to_degrees(),
            max_omega_step_t_s: s.max_omega_step_t,
            duration_s: scenario.sim.duration,
            dt_s: scenario.sim.dt,
            control_period_s: scenario.sim.control_period,
            simulated_s: s.simulated,
            plane_in_view_at_start: s.in_view_at_start,
            plane_left_view: s.left_view_at.is_some(),
            plane_left_view_t_s: s.left_view_at,
            min_view_margin_px: s.min_view_margin.map(|m| m.max(-1e9)),
            plane_out_of_view_s: s.out_of_view_time,
            law_switches: s.switches,
            epipole_law_s: s.epipole_time,
            gamma: s.gamma,
            predicted_view_margin_px: s.predicted_margin.map(|m| m.max(-1e9)),
            rejected_frames: s.rejected_frames,
            last_rejection: s.last_rejection.clone(),
            safety_stops: s.safety_stops,
            gate_refused: s.gate.refused,
            gate_refused_psi: s.gate.refused_psi,
            gate_restarts: s.gate.restarts,
            path_length_m: s.path_length,
            limits_clipped: s.clipped_commands,
            min_trajectory_rate: s.min_rate,
            arrival_time_s: s.arrival_time,
            time_lower_bound_s: scenario.time_lower_bound(),
            start: scenario.start.into(),
            target: scenario.target.into(),
        }
    }

    /// A few lines for a person.
    pub fn human(&self) -> String {
        let mut o = String::new();
        let e = &self.final_error;
        let _ = writeln!(o, "scenario      {}", self.scenario);
        let _ = writeln!(o, "status        {}", self.status);
        let _ = writeln!(
            o,
            "law, case     {}, {}",
            self.law,
            self.case.unwrap_or("-")
        );
        let _ = writeln!(
            o,
            "final error   x = {:+.4} m, z = {:+.4} m, φ = {:+.3}°  (distance {:.4} m)",
            e.x_m, e.z_m, e.phi_deg, self.final_distance_m
        );
        let _ = writeln!(
            o,
            "start         h13 = {:.2}, h33 = {:.4}, ψ = {}",
            self.h13_0,
            self.h33_0,
            fmt_deg(self.psi_0_deg)
        );
        let _ = writeln!(
            o,
            "peaks         |v| = {:.3} m/s, |ω| = {:.2}°/s, largest ω step {:.2}°/s at t = {:.2} s",
            self.max_abs_v_mps,
            self.max_abs_omega_dps,
            self.max_omega_step_dps,
            self.max_omega_step_t_s
        );
        let _ = writeln!(o, "ψ(T2)         {}", fmt_deg(self.psi_t2_deg));
        let _ = writeln!(
            o,
            "path          {:.2} m; {}; lower bound on the time {:.1} s",
            self.path_length_m,
            self.arrival_time_s
                .map(|t| format!("within the arrival tolerance from t = {t:.2} s"))
                .unwrap_or_else(|| "never within the arrival tolerance".into()),
            self.time_lower_bound_s
        );
        let _ = writeln!(
            o,
            "view          {}",
            match (self.plane_left_view_t_s, self.min_view_margin_px) {
                (Some(t), _) => format!(
                    "plane patch left the field of view at t = {t:.2} s (out of view {:.1} s in all)",
                    self.plane_out_of_view_s
                ),
                (None, Some(m)) if m <= -1e9 => {
                    "plane patch never wholly in view (part of it behind the camera)".to_string()
                }
                (None, Some(m)) if m < 0.0 => format!(
                    "plane patch never wholly in view (smallest margin {m:.1} px)"
                ),
                (None, Some(m)) if self.plane_in_view_at_start == Some(false) => format!(
                    "plane patch out of view at the start, in view after {:.1} s and from then on \
                     (smallest margin {m:.1} px)",
                    self.plane_out_of_view_s
                ),
                (None, Some(m)) => {
                    format!("plane patch stayed in view (smallest margin {m:.1} px)")
                }
                (None, None) => "not checked (no measurement)".to_string(),
            }
        );
        if self.law_switches > 0 || self.epipole_law_s > 0.0 {
            let _ = writeln!(
                o,
                "switching     {} changes of law, {:.1} s on the epipole law",
                self.law_switches, self.epipole_law_s
            );
        }
        if let Some(g) = self.gamma {
            let _ = writeln!(
                o,
                "gamma         {g:.3}{}",
                match self.predicted_view_margin_px {
                    Some(m) => format!(" (predicted smallest view margin {m:.1} px)"),
                    None => String::new(),
                }
            );
        }
        if self.rejected_frames > 0 {
            let _ = writeln!(
                o,
                "rejected      {} frames held through (last: {})",
                self.rejected_frames,
                self.last_rejection.as_deref().unwrap_or("-")
            );
        }
        if self.gate_refused + self.gate_refused_psi > 0 {
            let _ = writeln!(
                o,
                "filter gate   {} measurements of (h13, h33) and {} of ψ refused as too far from the prediction, {} restarts from the measurement",
                self.gate_refused, self.gate_refused_psi, self.gate_restarts
            );
        }
        if self.safety_stops > 0 {
            let _ = writeln!(
                o,
                "safety stops {} control updates with the robot stopped for want of usable frames",
                self.safety_stops
            );
        }
        let _ = write!(
            o,
            "time          {:.2} s of {:.2} s, dt = {} s, control period = {} s",
            self.simulated_s, self.duration_s, self.dt_s, self.control_period_s
        );
        o
    }
}

fn fmt_deg(v: Option<f64>) -> String {
    v.map(|d| format!("{d:+.3}°"))
        .unwrap_or_else(|| "undetermined".into())
}

/// The header of `trajectory.csv`.
pub const CSV_HEADER: &str = "t_s,x_m,z_m,phi_deg,v_mps,omega_dps,h11,h12,h13,h21,h22,h23,h31,h32,h33,h13d,h33d,psi_deg,err_x_m,err_z_m,err_phi_deg,law";

/// `trajectory.csv`: one row per sample (world pose, command, the nine measured entries, the
/// desired h13 and h33, ψ, the pose error relative to the target, and the law in force:
/// "homography" or "epipole").
pub fn trajectory_csv(samples: &[Sample]) -> String {
    let mut o = String::with_capacity(samples.len() * 220 + 200);
    o.push_str(CSV_HEADER);
    o.push('\n');
    for s in samples {
        let _ = write!(
            o,
            "{:.4},{:.6},{:.6},{:.6},{:.6},{:.6}",
            s.t,
            s.pose.x,
            s.pose.z,
            s.pose.phi.to_degrees(),
            s.cmd.v,
            s.cmd.omega.to_degrees()
        );
        for r in 0..3 {
            for c in 0..3 {
                let _ = write!(o, ",{:.9e}", s.h[(r, c)]);
            }
        }
        let psi = s
            .psi
            .map(|p| format!("{:.6}", p.to_degrees()))
            .unwrap_or_default();
        let _ = writeln!(
            o,
            ",{:.9e},{:.9e},{},{:.6},{:.6},{:.6},{}",
            s.desired.h13,
            s.desired.h33,
            psi,
            s.error.x,
            s.error.z,
            s.error.phi.to_degrees(),
            s.law.name()
        );
    }
    o
}

/// Writes `contents` to `dir/name`, creating `dir`; the error names the file.
pub fn write_file(dir: &Path, name: &str, contents: &str) -> anyhow::Result<()> {
    use anyhow::Context;
    std::fs::create_dir_all(dir)
        .with_context(|| format!("cannot create output folder '{}'", dir.display()))?;
    let path = dir.join(name);
    std::fs::write(&path, contents).with_context(|| format!("cannot write '{}'", path.display()))
}

/// The figures of a run, `state`, `homography` and `error` (seed figures 6.2–6.4), as PNG and SVG.
pub fn write_run_figures(
    dir: &Path,
    scenario: &Scenario,
    samples: &[Sample],
    scene: &crate::app::figures::Scene,
) -> anyhow::Result<()> {
    use crate::app::figures::{error_figure, homography_figure, state_figure};
    crate::app::plot::save(&state_figure(scenario, samples, scene), dir, "state")?;
    crate::app::plot::save(&homography_figure(scenario, samples), dir, "homography")?;
    crate::app::plot::save(&error_figure(scenario, samples), dir, "error")
}

/// Writes everything `homing simulate` produces into `dir`: `summary.json`, `trajectory.csv`
/// and the figures `state`, `homography` and `error` as PNG and SVG. Returns the summary.
pub fn write_run_outputs(dir: &Path, scenario: &Scenario, run: &Run) -> anyhow::Result<Summary> {
    let summary = Summary::new(scenario, run);
    let json = serde_json::to_string_pretty(&summary)?;
    write_file(dir, "summary.json", &(json + "\n"))?;
    write_file(dir, "trajectory.csv", &trajectory_csv(&run.samples))?;
    let scene = crate::app::figures::Scene::of_plane(scenario);
    write_run_figures(dir, scenario, &run.samples, &scene)?;
    Ok(summary)
}

/// The contents of a sweep's `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SweepSummary<'a> {
    /// Scenario name.
    pub scenario: &'a str,
    /// The sweep's parameter, range and runs.
    pub sweep: &'a crate::app::sweep::SweepSpec,
    /// Per value: the statistics and each run's status and final error.
    pub points: &'a [crate::app::sweep::SweepPoint],
    /// Values at which at least one run could not start or stopped early.
    pub failed_values: Vec<f64>,
}

/// Writes a sweep's `sweep.csv` (one row per run), `summary.json` and `sweep.{png,svg}`.
pub fn write_sweep_outputs(
    dir: &Path,
    scenario: &Scenario,
    spec: &crate::app::sweep::SweepSpec,
    points: &[crate::app::sweep::SweepPoint],
) -> anyhow::Result<String> {
    let mut csv = String::from("value,run,status,x_m,z_m,phi_deg\n");
    for p in points {
        for (r, o) in p.runs.iter().enumerate() {
            let (x, z, phi) = o
                .final_error
                .map(|e| (e.x_m.to_string(), e.z_m.to_string(), e.phi_deg.to_string()))
                .unwrap_or_default();
            let _ = writeln!(
                csv,
                "{},{r},{},{x},{z},{phi}",
                p.value,
                csv_field(&o.status)
            );
        }
    }
    write_file(dir, "sweep.csv", &csv)?;
    let summary = SweepSummary {
        scenario: &scenario.name,
        sweep: spec,
        points,
        failed_values: points
            .iter()
            .filter(|p| p.ended_runs < p.runs.len())
            .map(|p| p.value)
            .collect(),
    };
    let json = serde_json::to_string_pretty(&summary)?;
    write_file(dir, "summary.json", &format!("{json}\n"))?;
    crate::app::plot::save(
        &crate::app::figures::sweep_figure(scenario, spec.param, points),
        dir,
        "sweep",
    )?;
    Ok(json)
}

/// Writes a Monte Carlo study's `runs.csv`, `summary.json` and `map.{png,svg}` (from the runs
/// and their summary alone, so that merged shards write what one run writes).
pub fn write_montecarlo_outputs(
    dir: &Path,
    summary: &crate::app::montecarlo::McSummary,
    runs: &[crate::app::montecarlo::McRun],
) -> anyhow::Result<String> {
    let images = summary.sensor == crate::app::montecarlo::SensorKind::Images;
    let mut csv = String::from(
        "run,x0_m,z0_m,phi0_deg,status,case,x_m,z_m,phi_deg,distance_m,arrival_time_s,time_lower_bound_s,max_abs_v_mps,max_abs_omega_dps,visible_at_start,plane_left_view,path_length_m,gate_refused,gate_refused_psi,gate_restarts",
    );
    // A study on images also gives the analytic run from each start.
    csv.push_str(if images {
        ",analytic_arrived,analytic_distance_m,analytic_phi_deg\n"
    } else {
        "\n"
    });
    for r in runs {
        let (x, z, phi) = r
            .final_error
            .map(|e| (e.x_m.to_string(), e.z_m.to_string(), e.phi_deg.to_string()))
            .unwrap_or_default();
        let _ = write!(
            csv,
            "{},{},{},{},{},{},{x},{z},{phi},{},{},{},{},{},{},{},{},{},{},{}",
            r.index,
            r.start.x_m,
            r.start.z_m,
            r.start.phi_deg,
            csv_field(&r.status),
            r.case.as_deref().unwrap_or(""),
            r.final_distance_m
                .map(|d| d.to_string())
                .unwrap_or_default(),
            r.arrival_time_s.map(|d| d.to_string()).unwrap_or_default(),
            r.time_lower_bound_s,
            r.max_abs_v_mps,
            r.max_abs_omega_dps,
            r.visible_at_start,
            r.plane_left_view,
            r.path_length_m,
            r.gate.refused,
            r.gate.refused_psi,
            r.gate.restarts
        );
        if images {
            let a = r.analytic;
            let _ = write!(
                csv,
                ",{},{},{}",
                a.is_some_and(|a| a.arrived),
                a.and_then(|a| a.final_distance_m)
                    .map(|d| d.to_string())
                    .unwrap_or_default(),
                a.and_then(|a| a.final_error)
                    .map(|e| e.phi_deg.to_string())
                    .unwrap_or_default()
            );
        }
        csv.push('\n');
    }
    write_file(dir, "runs.csv", &csv)?;
    let json = serde_json::to_string_pretty(summary)?;
    write_file(dir, "summary.json", &format!("{json}\n"))?;
    crate::app::plot::save(
        &crate::app::figures::montecarlo_figure(&summary.scenario, runs),
        dir,
        "map",
    )?;
    Ok(json)
}

/// Quotes a CSV field if it holds a comma or a quote.
pub(crate) fn csv_field(s: &str) -> String {
    if s.contains(',') || s.contains('"') {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Vision figures of an image-based run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VisionSummary {
    /// Frames taken.
    pub frames: usize,
    /// Frames whose estimate was refused by the front end (too few inliers, not planar motion).
    pub frames_without_estimate: usize,
    /// Frames in which F was not determined (no ψ).
    pub frames_without_fundamental: usize,
    /// Mean time of the vision cycle (features, matching, H, F), ms.
    pub mean_cycle_ms: f64,
    /// Worst time of the vision cycle, ms.
    pub worst_cycle_ms: f64,
    /// Mean rendering time (the simulated camera), ms.
    pub mean_render_ms: f64,
    /// RMS of measured − true h13 over frames with an estimate, px.
    pub rms_h13: f64,
    /// RMS of measured − true h33.
    pub rms_h33: f64,
    /// RMS of measured − true ψ over frames with ψ, degrees.
    pub rms_psi_deg: f64,
}

/// `summary.json` of `homing servo`: the simulate summary, the vision figures, and the final
/// error of the same start run with the analytic measurement.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ServoSummary {
    /// As for `homing simulate`.
    #[serde(flatten)]
    pub run: Summary,
    /// Vision figures.
    pub vision: VisionSummary,
    /// Final error of the analytic-measurement run from the same start.
    pub analytic_final_error: PoseReport,
}

/// The true (analytic) measurement at each sample of an image-based run.
fn truths(scenario: &Scenario, samples: &[Sample]) -> Vec<Option<crate::measurement::Measurement>> {
    let exact = crate::measurement::AnalyticSensor::new(
        scenario.camera,
        scenario.plane.plane(),
        scenario.controller.camera,
        None,
    );
    samples.iter().map(|s| exact.exact(&s.error).ok()).collect()
}

fn vision_summary(
    samples: &[Sample],
    truth: &[Option<crate::measurement::Measurement>],
) -> VisionSummary {
    let frames: Vec<(&Sample, &Option<crate::measurement::Measurement>)> = samples
        .iter()
        .zip(truth)
        .filter(|(s, _)| s.frame.is_some())
        .collect();
    let n = frames.len().max(1) as f64;
    // (With no frame every mean below is 0.)
    let stats = |f: fn(&crate::measurement::FrameStats) -> f64| {
        frames
            .iter()
            .map(|(s, _)| f(s.frame.as_ref().expect("filtered")))
            .collect::<Vec<f64>>()
    };
    let cycle = stats(|f| f.cycle_ms);
    let render = stats(|f| f.render_ms);
    let good: Vec<_> = frames
        .iter()
        .filter(|(s, t)| s.frame.as_ref().is_some_and(|f| f.rejected.is_none()) && t.is_some())
        .collect();
    let rms = |f: &dyn Fn(&Sample, &crate::measurement::Measurement) -> Option<f64>| {
        let v: Vec<f64> = good
            .iter()
            .filter_map(|(s, t)| f(s, t.as_ref().expect("filtered")))
            .collect();
        if v.is_empty() {
            f64::NAN
        } else {
            (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64).sqrt()
        }
    };
    VisionSummary {
        frames: frames.len(),
        frames_without_estimate: frames
            .iter()
            .filter(|(s, _)| s.frame.as_ref().is_some_and(|f| f.rejected.is_some()))
            .count(),
        frames_without_fundamental: frames
            .iter()
            .filter(|(s, _)| s.frame.as_ref().is_some_and(|f| !f.fundamental_determined))
            .count(),
        mean_cycle_ms: cycle.iter().sum::<f64>() / n,
        worst_cycle_ms: cycle.iter().cloned().fold(0.0, f64::max),
        mean_render_ms: render.iter().sum::<f64>() / n,
        rms_h13: rms(&|s, t| Some(s.h[(0, 2)] - t.h13())),
        rms_h33: rms(&|s, t| Some(s.h[(2, 2)] - t.h33())),
        rms_psi_deg: rms(&|s, t| Some((s.psi? - t.psi?).to_degrees())),
    }
}

/// Writes what `homing servo` produces: the outputs of `simulate` (with vision columns and the
/// true h13, h33, ψ in the CSV), the figure of measured against true values, the paths of the
/// image-based and the analytic run overlaid, and camera frames with their inlier matches.
pub fn write_servo_outputs(
    dir: &Path,
    scenario: &Scenario,
    run: &Run,
    analytic: &Run,
    pictures: &crate::servo::FramePictures,
    target: &crate::runtime::Target,
    scene: &crate::app::figures::Scene,
) -> anyhow::Result<ServoSummary> {
    let truth = truths(scenario, &run.samples);
    let summary = ServoSummary {
        run: Summary::new(scenario, run),
        vision: vision_summary(&run.samples, &truth),
        analytic_final_error: analytic.summary.final_error.into(),
    };
    write_file(
        dir,
        "summary.json",
        &(serde_json::to_string_pretty(&summary)? + "\n"),
    )?;
    let base = trajectory_csv(&run.samples);
    let mut csv = String::with_capacity(base.len() * 2);
    for (i, line) in base.lines().enumerate() {
        csv.push_str(line);
        if i == 0 {
            csv.push_str(",h13_true,h33_true,psi_true_deg,keypoints,matches,inliers,f_determined,render_ms,cycle_ms,frame_rejected\n");
            continue;
        }
        let s = &run.samples[i - 1];
        let t = &truth[i - 1];
        let _ = write!(
            csv,
            ",{},{},{}",
            t.as_ref()
                .map(|m| format!("{:.9e}", m.h13()))
                .unwrap_or_default(),
            t.as_ref()
                .map(|m| format!("{:.9e}", m.h33()))
                .unwrap_or_default(),
            t.as_ref()
                .and_then(|m| m.psi)
                .map(|p| format!("{:.6}", p.to_degrees()))
                .unwrap_or_default()
        );
        match &s.frame {
            Some(f) => {
                let _ = writeln!(
                    csv,
                    ",{},{},{},{},{:.2},{:.2},{}",
                    f.keypoints,
                    f.matches,
                    f.inliers,
                    f.fundamental_determined,
                    f.render_ms,
                    f.cycle_ms,
                    csv_field(f.rejected.as_deref().unwrap_or(""))
                );
            }
            None => csv.push_str(",,,,,,,\n"),
        }
    }
    write_file(dir, "trajectory.csv", &csv)?;
    write_run_figures(dir, scenario, &run.samples, scene)?;
    crate::app::plot::save(
        &crate::app::figures::measured_vs_true_figure(scenario, &run.samples, &truth),
        dir,
        "measured_vs_true",
    )?;
    crate::app::plot::save(
        &crate::app::figures::paths_figure(
            scenario,
            &[
                ("images (servo)", &run.samples),
                ("analytic (simulate)", &analytic.samples),
            ],
            scene,
        ),
        dir,
        "paths",
    )?;
    if !pictures.animation.is_empty() {
        crate::app::animation::write_animation(
            &dir.join("animation.png"),
            &pictures.animation,
            target,
            &run.samples,
            scene,
            (scenario.target.x, scenario.target.z),
        )?;
    }
    // Camera frames at the start, the middle and the end, with the matches H used.
    for (name, p) in [
        ("start", &pictures.start),
        ("middle", &pictures.middle),
        ("end", &pictures.end),
    ] {
        if let Some(p) = p {
            let mut canvas = crate::vision::draw::matches_picture(
                target.image(),
                &p.image,
                target.features(),
                &p.features,
                &p.support,
                &p.inliers,
            );
            let current = format!("current, t = {:.1} s", p.t);
            crate::app::plot::label_picture(
                &mut canvas,
                &[
                    (8, 8, "target"),
                    (target.image().width as i32 + 8, 8, &current),
                ],
            );
            canvas.save(&dir.join(format!("frame-{name}.png")))?;
        }
    }
    Ok(summary)
}
