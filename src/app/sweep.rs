//! The seed's robustness study (method §10; thesis figures 6.23–6.30): one scenario parameter is
//! varied over a range, the whole closed loop runs at each value, and the final pose error is
//! reported against the value.

use rayon::prelude::*;
use serde::Serialize;

use crate::pose::PoseReport;
use crate::rng::run_seed;
use crate::scenario::Scenario;

/// What a sweep varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepParam {
    /// The controller's estimate of d, m (true plane fixed). Seed: 0–30 m.
    D,
    /// The controller's estimate of nz (true plane fixed). Seed: −5 to 0.
    Nz,
    /// The focal length the controller assumes, mm, against the true camera. Seed: 0–15 mm.
    Focal,
    /// A principal-point offset of the true camera in u, px, that the controller ignores.
    X0,
    /// A principal-point offset of the true camera in v, px, that the controller ignores.
    Y0,
    /// σ of white noise on h13 and h33. Seed: 0–2.
    Noise,
    /// αx of the true camera, px, known exactly to the controller: no effect in theory (method §8).
    AlphaX,
}

impl SweepParam {
    /// All parameters.
    pub const ALL: [SweepParam; 7] = [
        SweepParam::D,
        SweepParam::Nz,
        SweepParam::Focal,
        SweepParam::X0,
        SweepParam::Y0,
        SweepParam::Noise,
        SweepParam::AlphaX,
    ];

    /// The name on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            SweepParam::D => "d",
            SweepParam::Nz => "nz",
            SweepParam::Focal => "focal",
            SweepParam::X0 => "x0",
            SweepParam::Y0 => "y0",
            SweepParam::Noise => "noise",
            SweepParam::AlphaX => "alpha-x",
        }
    }

    /// The parameter of a command-line name.
    pub fn from_name(name: &str) -> Option<SweepParam> {
        SweepParam::ALL.into_iter().find(|p| p.name() == name)
    }

    /// Axis label with unit.
    pub fn label(&self) -> &'static str {
        match self {
            SweepParam::D => "controller's d [m]",
            SweepParam::Nz => "controller's nz",
            SweepParam::Focal => "controller's focal length [mm]",
            SweepParam::X0 => "principal point offset x0 [px]",
            SweepParam::Y0 => "principal point offset y0 [px]",
            SweepParam::Noise => "noise σ on h13, h33",
            SweepParam::AlphaX => "αx of camera and controller [px]",
        }
    }

    /// The seed's range (from, to, steps).
    pub fn default_range(&self) -> (f64, f64, usize) {
        match self {
            SweepParam::D => (0.0, 30.0, 31),
            SweepParam::Nz => (-5.0, 0.0, 26),
            SweepParam::Focal => (0.0, 15.0, 31),
            SweepParam::X0 | SweepParam::Y0 => (-50.0, 50.0, 21),
            SweepParam::Noise => (0.0, 2.0, 21),
            SweepParam::AlphaX => (400.0, 1600.0, 13),
        }
    }

    /// Default runs per value: several for noise, one for the deterministic parameters.
    pub fn default_runs(&self) -> usize {
        match self {
            SweepParam::Noise => 10,
            _ => 1,
        }
    }

    /// The scenario with this parameter set to `value` (not yet validated).
    pub fn apply(&self, base: &Scenario, value: f64) -> Scenario {
        let mut s = base.clone();
        match self {
            SweepParam::D => s.controller.d = value,
            SweepParam::Nz => s.controller.nz = value,
            SweepParam::Focal => {
                s.controller.camera.alpha_x =
                    crate::camera::Camera::alpha_from_focal(value, s.pixel_pitch_um)
            }
            SweepParam::X0 => s.camera.x0 = base.camera.x0 + value,
            SweepParam::Y0 => s.camera.y0 = base.camera.y0 + value,
            SweepParam::Noise => s.noise.sigma = value,
            SweepParam::AlphaX => {
                s.camera.alpha_x = value;
                s.camera.alpha_y = value * base.camera.alpha_y / base.camera.alpha_x;
                s.controller.camera.alpha_x = value;
                s.controller.camera.alpha_y = s.camera.alpha_y;
            }
        }
        s
    }
}

/// Most runs a sweep makes (values × runs per value).
pub const MAX_SWEEP_RUNS: usize = 1_000_000;

/// A sweep's range and repetition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepSpec {
    /// The parameter.
    pub param: SweepParam,
    /// First value.
    pub from: f64,
    /// Last value.
    pub to: f64,
    /// Number of values, evenly spaced from `from` to `to`.
    pub steps: usize,
    /// Runs per value (different noise seeds).
    pub runs: usize,
}

/// Why a sweep specification is refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SweepError {
    /// An argument out of its domain.
    #[error("{arg}: {cause}")]
    BadArgument {
        /// The argument, as on the command line.
        arg: &'static str,
        /// Why.
        cause: String,
    },
}

impl SweepSpec {
    /// Checks the range: finite, from ≤ to, at least one step and one run (and from = to when
    /// there is a single step).
    pub fn validate(&self) -> Result<(), SweepError> {
        let bad = |arg, cause: String| Err(SweepError::BadArgument { arg, cause });
        if !self.from.is_finite() || !self.to.is_finite() {
            return bad(
                "--from/--to",
                format!("must be finite (got {} and {})", self.from, self.to),
            );
        }
        if self.from > self.to {
            return bad(
                "--from",
                format!("must not exceed --to (got {} > {})", self.from, self.to),
            );
        }
        if self.steps == 0 {
            return bad("--steps", "must be at least 1".into());
        }
        if self.runs == 0 {
            return bad("--runs", "must be at least 1".into());
        }
        if self.steps > 100_000 || self.runs > 100_000 {
            return bad("--steps/--runs", "at most 100000 each".into());
        }
        if self.steps * self.runs > MAX_SWEEP_RUNS {
            return bad(
                "--steps/--runs",
                format!(
                    "{} × {} = {} runs, more than {MAX_SWEEP_RUNS} (their results are held in memory)",
                    self.steps,
                    self.runs,
                    self.steps * self.runs
                ),
            );
        }
        Ok(())
    }

    /// The values, evenly spaced.
    pub fn values(&self) -> Vec<f64> {
        if self.steps == 1 {
            return vec![self.from];
        }
        let last = (self.steps - 1) as f64;
        (0..self.steps)
            .map(|i| self.from + (self.to - self.from) * i as f64 / last)
            .collect()
    }
}

/// The outcome of one closed-loop run of a study.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunOutcome {
    /// `"ok"` (arrived), `"not arrived: …"`, or why the run could not start (invalid
    /// scenario) or stopped early.
    pub status: String,
    /// Whether the robot arrived.
    pub arrived: bool,
    /// Final pose error; `None` where the run could not start or stopped early.
    pub final_error: Option<PoseReport>,
}

impl RunOutcome {
    /// Runs `scenario` (validated first) and keeps the final error only if it went on to its
    /// arrival or its cap.
    pub fn of(scenario: &Scenario) -> RunOutcome {
        if let Err(e) = scenario.validate() {
            return RunOutcome {
                status: format!("cannot start: {e}"),
                arrived: false,
                final_error: None,
            };
        }
        let run = scenario.run(false);
        let status = &run.summary.status;
        RunOutcome {
            status: status.describe(),
            arrived: status.is_ok(),
            final_error: status.ran_to_end().then(|| run.summary.final_error.into()),
        }
    }
}

/// Mean and standard deviation of a quantity over the runs that reached their end.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

fn stat(xs: &[f64]) -> Option<Stat> {
    if xs.is_empty() {
        return None;
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    Some(Stat {
        mean,
        std: var.sqrt(),
    })
}

/// All runs at one value and their statistics.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SweepPoint {
    /// The parameter value.
    pub value: f64,
    /// Each run, in run order.
    pub runs: Vec<RunOutcome>,
    /// How many went on to their arrival or their cap (neither failed to start nor stopped).
    pub ended_runs: usize,
    /// How many arrived.
    pub arrived_runs: usize,
    /// Final x error over the runs that went on to their arrival or cap, m.
    pub x_m: Option<Stat>,
    /// Final z error, m.
    pub z_m: Option<Stat>,
    /// Final φ error, degrees.
    pub phi_deg: Option<Stat>,
}

/// Runs the sweep in parallel (rayon); the results are in value order and do not depend on the
/// thread count. `progress` is called once per finished run.
pub fn sweep(base: &Scenario, spec: &SweepSpec, progress: &(dyn Fn() + Sync)) -> Vec<SweepPoint> {
    let values = spec.values();
    let jobs: Vec<(usize, usize)> = (0..values.len())
        .flat_map(|i| (0..spec.runs).map(move |r| (i, r)))
        .collect();
    let outcomes: Vec<RunOutcome> = jobs
        .par_iter()
        .map(|&(i, r)| {
            let mut s = spec.param.apply(base, values[i]);
            if spec.runs > 1 || spec.param == SweepParam::Noise {
                s.noise.seed = run_seed(base.noise.seed, i, r);
            }
            let o = RunOutcome::of(&s);
            progress();
            o
        })
        .collect();
    values
        .iter()
        .enumerate()
        .map(|(i, &value)| {
            let runs: Vec<RunOutcome> = outcomes[i * spec.runs..(i + 1) * spec.runs].to_vec();
            let ok: Vec<&PoseReport> = runs.iter().filter_map(|r| r.final_error.as_ref()).collect();
            let col =
                |f: fn(&PoseReport) -> f64| stat(&ok.iter().map(|p| f(p)).collect::<Vec<_>>());
            SweepPoint {
                value,
                ended_runs: ok.len(),
                arrived_runs: runs.iter().filter(|r| r.arrived).count(),
                x_m: col(|p| p.x_m),
                z_m: col(|p| p.z_m),
                phi_deg: col(|p| p.phi_deg),
                runs,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn values_are_even_and_end_exactly() {
        let s = SweepSpec {
            param: SweepParam::D,
            from: 0.0,
            to: 30.0,
            steps: 31,
            runs: 1,
        };
        let v = s.values();
        assert_eq!(v.len(), 31);
        assert_eq!(v[0], 0.0);
        assert_eq!(v[30], 30.0);
        assert!((v[7] - 7.0).abs() < 1e-12);
        assert!(SweepSpec {
            from: 2.0,
            to: 1.0,
            ..s
        }
        .validate()
        .is_err());
        assert!(SweepSpec { steps: 0, ..s }.validate().is_err());
        assert!(SweepSpec { runs: 0, ..s }.validate().is_err());
        for p in SweepParam::ALL {
            assert_eq!(SweepParam::from_name(p.name()), Some(p));
        }
    }

    #[test]
    fn apply_changes_only_what_it_names() {
        let base = Scenario::preset("thesis-i").unwrap();
        let s = SweepParam::X0.apply(&base, 20.0);
        assert_eq!(s.camera.x0, base.camera.x0 + 20.0);
        assert_eq!(s.controller.camera.x0, base.controller.camera.x0);
        let f = SweepParam::Focal.apply(&base, 3.0);
        assert_eq!(f.controller.camera.alpha_x, 400.0);
        assert_eq!(f.camera.alpha_x, 800.0);
        let d = SweepParam::D.apply(&base, 0.0);
        let o = RunOutcome::of(&d);
        assert!(
            o.final_error.is_none() && o.status.contains("controller.d"),
            "{o:?}"
        );
    }
}
