//! Monte Carlo convergence maps: many start poses drawn in a region, the closed loop run from
//! each, and where in the workspace the method converges.

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::pose::Pose;
use crate::pose::PoseReport;
use crate::rng::run_seed;
use crate::rng::Rng;
use crate::scenario::Scenario;

/// A box of start poses in the target frame: x, z in metres, φ in degrees.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Region {
    /// x range, m.
    pub x: (f64, f64),
    /// z range, m (z < 0: behind the target).
    pub z: (f64, f64),
    /// φ range, degrees.
    pub phi_deg: (f64, f64),
}

impl Default for Region {
    /// x ∈ [−10, 10] m, z ∈ [−30, −5] m, φ ∈ [−30°, 30°]: the span of the seed's configurations.
    fn default() -> Self {
        Region {
            x: (-10.0, 10.0),
            z: (-30.0, -5.0),
            phi_deg: (-30.0, 30.0),
        }
    }
}

impl Region {
    /// x ∈ [−2, 2] m, z ∈ [−8, −3] m, φ ∈ [−15°, 15°]: around the embedded servo scenarios'
    /// start, where the embedded world's wall is in view (the default of a study on images).
    pub fn images_default() -> Self {
        Region {
            x: (-2.0, 2.0),
            z: (-8.0, -3.0),
            phi_deg: (-15.0, 15.0),
        }
    }
}

/// A bad `--region`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("--region '{text}': {cause}")]
pub struct RegionError {
    /// The argument as given.
    pub text: String,
    /// Why it is refused.
    pub cause: String,
}

impl Region {
    /// Parses `xmin,xmax,zmin,zmax,phimin,phimax` and checks it.
    pub fn parse(text: &str) -> Result<Region, RegionError> {
        let err = |cause: String| RegionError {
            text: text.to_string(),
            cause,
        };
        let v: Vec<f64> = text
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| err(format!("six comma-separated numbers expected: {e}")))?;
        if v.len() != 6 {
            return Err(err(format!("six numbers expected, got {}", v.len())));
        }
        let r = Region {
            x: (v[0], v[1]),
            z: (v[2], v[3]),
            phi_deg: (v[4], v[5]),
        };
        r.validate().map_err(err)?;
        Ok(r)
    }

    /// Finite, min ≤ max on each axis, zmax < 0 (starts behind the target), |φ| < 90°.
    pub fn validate(&self) -> Result<(), String> {
        for (name, (lo, hi)) in [("x", self.x), ("z", self.z), ("phi", self.phi_deg)] {
            if !lo.is_finite() || !hi.is_finite() {
                return Err(format!("{name} range must be finite"));
            }
            if lo > hi {
                return Err(format!("{name}min = {lo} exceeds {name}max = {hi}"));
            }
        }
        if self.z.1 >= 0.0 {
            return Err(format!(
                "zmax = {} must be < 0: start poses are behind the target (method §2)",
                self.z.1
            ));
        }
        if self.phi_deg.0 <= -90.0 || self.phi_deg.1 >= 90.0 {
            return Err("phi must stay inside (−90°, 90°)".into());
        }
        Ok(())
    }

    /// A start pose drawn uniformly in the region (target frame).
    pub fn sample(&self, rng: &mut Rng) -> Pose {
        Pose::from_degrees(
            rng.uniform_in(self.x.0, self.x.1),
            rng.uniform_in(self.z.0, self.z.1),
            rng.uniform_in(self.phi_deg.0, self.phi_deg.1),
        )
    }
}

/// What measures the runs of a study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorKind {
    /// The analytic measurement from the true pose (method §4–§6).
    Analytic,
    /// The vision front end on rendered images of the scenario's world (method §11); each run
    /// is also run on the analytic measurement from the same start ([`McRun::analytic`]).
    Images,
}

impl SensorKind {
    /// The names `--sensor` takes.
    pub const NAMES: [&'static str; 2] = ["analytic", "images"];

    /// The kind of a name, `None` for an unknown one.
    pub fn parse(name: &str) -> Option<SensorKind> {
        match name {
            "analytic" => Some(SensorKind::Analytic),
            "images" => Some(SensorKind::Images),
            _ => None,
        }
    }

    /// Its name.
    pub fn name(&self) -> &'static str {
        match self {
            SensorKind::Analytic => "analytic",
            SensorKind::Images => "images",
        }
    }
}

/// The end of the analytic run from an image run's start.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AnalyticTwin {
    /// Whether it arrived.
    pub arrived: bool,
    /// Final pose error, where the run went on to its arrival or its cap.
    pub final_error: Option<PoseReport>,
    /// Final distance, m, likewise.
    pub final_distance_m: Option<f64>,
}

impl AnalyticTwin {
    /// Whether it ended within the thresholds.
    pub fn converged(&self, position_m: f64, heading_deg: f64) -> bool {
        within(
            self.final_error,
            self.final_distance_m,
            position_m,
            heading_deg,
        )
    }
}

/// Whether a run's end is within the thresholds.
fn within(e: Option<PoseReport>, d: Option<f64>, position_m: f64, heading_deg: f64) -> bool {
    match (e, d) {
        (Some(e), Some(d)) => d <= position_m && e.phi_deg.abs() <= heading_deg,
        _ => false,
    }
}

/// One Monte Carlo run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct McRun {
    /// Run index.
    pub index: usize,
    /// Start pose relative to the target.
    pub start: PoseReport,
    /// `"ok"` (arrived), `"not arrived: …"`, or why the run could not start or stopped early.
    pub status: String,
    /// Whether the robot arrived.
    pub arrived: bool,
    /// Final pose error where the run went on to its arrival or its cap.
    pub final_error: Option<PoseReport>,
    /// Final distance to the target, m, where the run went on to its arrival or its cap.
    pub final_distance_m: Option<f64>,
    /// Time from which the robot stayed within the arrival tolerance, s, if it did.
    pub arrival_time_s: Option<f64>,
    /// The lower bound on that time inside the limits ([`Scenario::time_lower_bound`]), s.
    pub time_lower_bound_s: f64,
    /// `"two-step"`, `"three-step"` or `"smooth"`.
    pub case: Option<String>,
    /// Largest |v|, m/s.
    pub max_abs_v_mps: f64,
    /// Largest |ω|, deg/s.
    pub max_abs_omega_dps: f64,
    /// Whether the whole plane patch was in view at the start.
    pub visible_at_start: bool,
    /// Whether part of the plane patch left the field of view at any measurement.
    pub plane_left_view: bool,
    /// Length of the path driven, m (0 for a run that could not start).
    pub path_length_m: f64,
    /// What the filter's innovation gate refused (nothing without `[filter]`). A shard written
    /// before it was counted has none, and is refused by the merge rather than read as zeros.
    pub gate: crate::control::GateTally,
    /// For a study on images: the analytic run from the same start.
    pub analytic: Option<AnalyticTwin>,
}

impl McRun {
    /// Whether the run reached its end within the thresholds.
    pub fn converged(&self, position_m: f64, heading_deg: f64) -> bool {
        within(
            self.final_error,
            self.final_distance_m,
            position_m,
            heading_deg,
        )
    }
}

/// Runs `n` starts drawn in `region` (relative to the scenario's target) from `seed`, in
/// parallel. Run i draws its start and its noise seed from generators seeded by (seed, i), so
/// the results are the same for any thread count. `progress` is called once per finished run.
pub fn montecarlo(
    base: &Scenario,
    n: usize,
    seed: u64,
    region: &Region,
    progress: &(dyn Fn() + Sync),
) -> Vec<McRun> {
    montecarlo_runs(base, 0..n, seed, region, SensorKind::Analytic, progress)
}

/// The run of `s` measured by `sensor`, without its log; `Err` if its world cannot be built.
fn run_with(
    s: &Scenario,
    sensor: SensorKind,
) -> Result<crate::sim::Run, crate::render::WorldError> {
    match sensor {
        SensorKind::Analytic => Ok(s.run(false)),
        SensorKind::Images => crate::servo::run_on_images(s, s.recorder(false)),
    }
}

/// The end of a run as a twin.
fn twin(r: &crate::sim::RunSummary) -> AnalyticTwin {
    let ran = r.status.ran_to_end();
    AnalyticTwin {
        arrived: r.status.is_ok(),
        final_error: ran.then(|| r.final_error.into()),
        final_distance_m: ran.then(|| r.final_error.x.hypot(r.final_error.z)),
    }
}

/// The runs `indices` of [`montecarlo`]'s draw (each run depends on (seed, its index) alone, so
/// any slice gives the same runs as the whole).
pub fn montecarlo_runs(
    base: &Scenario,
    indices: std::ops::Range<usize>,
    seed: u64,
    region: &Region,
    sensor: SensorKind,
    progress: &(dyn Fn() + Sync),
) -> Vec<McRun> {
    let view = base.view_check();
    indices
        .into_par_iter()
        .map(|i| {
            let mut rng = Rng::new(run_seed(seed, 0, i));
            let rel = region.sample(&mut rng);
            let mut s = base.clone();
            s.start = rel.compose_from(&base.target);
            s.noise.seed = run_seed(seed, 1, i);
            let visible_at_start = view.patch.view_margin(&rel, &view.camera) >= 0.0;
            let mut out = McRun {
                index: i,
                start: rel.into(),
                status: String::new(),
                arrived: false,
                final_error: None,
                final_distance_m: None,
                arrival_time_s: None,
                time_lower_bound_s: s.time_lower_bound(),
                case: None,
                max_abs_v_mps: 0.0,
                max_abs_omega_dps: 0.0,
                visible_at_start,
                plane_left_view: !visible_at_start,
                path_length_m: 0.0,
                gate: crate::control::GateTally::default(),
                analytic: None,
            };
            match s.validate() {
                Err(e) => out.status = format!("cannot start: {e}"),
                Ok(()) => {
                    if sensor == SensorKind::Images {
                        out.analytic = Some(twin(&s.run(false).summary));
                    }
                    let r = match run_with(&s, sensor) {
                        Ok(run) => run.summary,
                        Err(e) => {
                            out.status = format!("cannot start: {e}");
                            progress();
                            return out;
                        }
                    };
                    out.status = r.status.describe();
                    out.arrived = r.status.is_ok();
                    out.arrival_time_s = r.status.is_ok().then_some(r.arrival_time).flatten();
                    out.case = r.case.map(|c| c.name().to_string());
                    out.max_abs_v_mps = r.max_abs_v;
                    out.max_abs_omega_dps = r.max_abs_omega.to_degrees();
                    out.plane_left_view = r.left_view_at.is_some();
                    out.path_length_m = r.path_length;
                    out.gate = r.gate;
                    if r.status.ran_to_end() {
                        out.final_error = Some(r.final_error.into());
                        out.final_distance_m = Some(r.final_error.x.hypot(r.final_error.z));
                    }
                }
            }
            progress();
            out
        })
        .collect()
}

/// A convergence threshold and the rate of runs within it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Convergence {
    /// Final distance threshold, m.
    pub position_m: f64,
    /// Final heading threshold, degrees.
    pub heading_deg: f64,
    /// Runs within both thresholds.
    pub converged: usize,
    /// converged / all runs.
    pub rate: f64,
    /// Among the runs whose plane patch was in view at the start: converged / those runs.
    pub rate_visible_at_start: Option<f64>,
}

/// The thresholds reported by default: (1 cm, 0.1°), (5 cm, 1°), (10 cm, 2°).
pub const THRESHOLDS: [(f64, f64); 3] = [(0.01, 0.1), (0.05, 1.0), (0.10, 2.0)];

/// The summary of a Monte Carlo study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct McSummary {
    /// Scenario name.
    pub scenario: String,
    /// Number of runs.
    pub runs: usize,
    /// What measured the runs: `"analytic"` or `"images"`.
    pub sensor: SensorKind,
    /// Seed of the start poses.
    pub seed: u64,
    /// Region of the starts, target frame.
    pub region: Region,
    /// Convergence rates for the thresholds.
    pub convergence: Vec<Convergence>,
    /// Runs that could not start (the plane behind the camera, h33 ≤ 0, ψ(0) = 0, …).
    pub cannot_start: usize,
    /// Runs in which the robot arrived.
    pub arrived: usize,
    /// Runs that went on to the end of their duration without arriving.
    pub not_arrived: usize,
    /// Runs that started but stopped before their end.
    pub stopped_early: usize,
    /// Median (the upper one of an even count) over the arrived runs of the arrival time / its
    /// lower bound inside the limits.
    pub median_time_ratio: Option<f64>,
    /// Runs whose plane patch was in view at the start.
    pub visible_at_start: usize,
    /// Runs in which part of the plane patch left the field of view at some time.
    pub plane_left_view: usize,
    /// Runs in the three-step case.
    pub three_step: usize,
    /// Largest |v| over all runs, m/s.
    pub max_abs_v_mps: f64,
    /// Largest |ω| over all runs, deg/s.
    pub max_abs_omega_dps: f64,
    /// Median (the upper one) of the final distance over the runs that went to their end, m.
    pub median_final_distance_m: Option<f64>,
    /// Median (the upper one) of the path length over the arrived runs, m.
    pub median_path_length_m: Option<f64>,
    /// For a study on images: the convergence rates of the analytic runs from the same starts.
    pub analytic_convergence: Option<Vec<Convergence>>,
    /// For a study on images: the analytic runs that arrived.
    pub analytic_arrived: Option<usize>,
}

/// The convergence rates for [`THRESHOLDS`] of the runs whose end `converged` judges.
fn convergence_of(
    runs: &[McRun],
    converged: impl Fn(&McRun, f64, f64) -> bool,
) -> Vec<Convergence> {
    let n = runs.len();
    let visible: Vec<&McRun> = runs.iter().filter(|r| r.visible_at_start).collect();
    THRESHOLDS
        .iter()
        .map(|&(p, h)| {
            let c = runs.iter().filter(|r| converged(r, p, h)).count();
            let cv = visible.iter().filter(|r| converged(r, p, h)).count();
            Convergence {
                position_m: p,
                heading_deg: h,
                converged: c,
                rate: c as f64 / n.max(1) as f64,
                rate_visible_at_start: (!visible.is_empty())
                    .then(|| cv as f64 / visible.len() as f64),
            }
        })
        .collect()
}

/// The upper median of `values` (`None` if empty).
fn upper_median(mut values: Vec<f64>) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    values.get(values.len() / 2).copied()
}

/// Summarises the runs of the study of scenario `name`.
pub fn summarise(
    name: &str,
    seed: u64,
    region: Region,
    sensor: SensorKind,
    runs: &[McRun],
) -> McSummary {
    let n = runs.len();
    let visible = runs.iter().filter(|r| r.visible_at_start).count();
    let convergence = convergence_of(runs, |r, p, h| r.converged(p, h));
    let images = sensor == SensorKind::Images;
    // The case is set exactly when the controller started.
    let cannot_start = runs.iter().filter(|r| r.case.is_none()).count();
    let arrived = runs.iter().filter(|r| r.arrived).count();
    let not_arrived = runs
        .iter()
        .filter(|r| !r.arrived && r.final_error.is_some())
        .count();
    let ratios: Vec<f64> = runs
        .iter()
        .filter_map(|r| Some(r.arrival_time_s? / r.time_lower_bound_s))
        .filter(|q| q.is_finite())
        .collect();
    McSummary {
        scenario: name.to_string(),
        runs: n,
        sensor,
        seed,
        region,
        convergence,
        cannot_start,
        arrived,
        not_arrived,
        stopped_early: n - arrived - not_arrived - cannot_start,
        median_time_ratio: upper_median(ratios),
        visible_at_start: visible,
        plane_left_view: runs.iter().filter(|r| r.plane_left_view).count(),
        three_step: runs
            .iter()
            .filter(|r| r.case.as_deref() == Some("three-step"))
            .count(),
        max_abs_v_mps: runs.iter().map(|r| r.max_abs_v_mps).fold(0.0, f64::max),
        max_abs_omega_dps: runs.iter().map(|r| r.max_abs_omega_dps).fold(0.0, f64::max),
        median_final_distance_m: upper_median(
            runs.iter().filter_map(|r| r.final_distance_m).collect(),
        ),
        median_path_length_m: upper_median(
            runs.iter()
                .filter(|r| r.arrived)
                .map(|r| r.path_length_m)
                .collect(),
        ),
        analytic_convergence: images.then(|| {
            convergence_of(runs, |r, p, h| {
                r.analytic.is_some_and(|a| a.converged(p, h))
            })
        }),
        analytic_arrived: images.then(|| {
            runs.iter()
                .filter(|r| r.analytic.is_some_and(|a| a.arrived))
                .count()
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn region_parsing_and_checks() {
        let r = Region::parse("-5,5,-20,-2,-10,10").unwrap();
        assert_eq!(r.x, (-5.0, 5.0));
        assert_eq!(r.phi_deg, (-10.0, 10.0));
        for bad in [
            "-5,5,-20,0,-10,10",
            "5,-5,-20,-2,-10,10",
            "1,2,3",
            "a,b,c,d,e,f",
            "-5,5,-20,-2,-95,10",
            "-5,5,-20,-2,nan,10",
        ] {
            assert!(Region::parse(bad).is_err(), "{bad}");
        }
        let e = Region::parse("-5,5,-20,1,-10,10").unwrap_err().to_string();
        assert!(e.contains("zmax"), "{e}");
    }

    #[test]
    fn samples_stay_in_the_region() {
        let r = Region::default();
        let mut rng = Rng::new(3);
        for _ in 0..1000 {
            let p = r.sample(&mut rng);
            assert!(p.x >= -10.0 && p.x < 10.0 && p.z >= -30.0 && p.z < -5.0);
            assert!(p.phi.to_degrees().abs() <= 30.0);
        }
    }
}
