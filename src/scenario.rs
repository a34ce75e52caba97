//! Scenario files (TOML): everything one closed-loop run needs, with the defaults of SPEC §3–§4
//! and §9, and the seven configurations of the seed's study (SPEC §10) as presets.
//!
//! Every section but `[start]` is optional; every key in a section is optional except the three
//! of a pose. Unknown keys are errors. See `scenarios/thesis-i.toml` for a file with every key.

use std::path::Path;

use nalgebra::Vector3;
use serde::Deserialize;

use crate::camera::Camera;
use crate::control::{ControllerConfig, Gains, LawModel, ViewKeep};
use crate::geometry::{homography_centred, Plane, PlanePatch};
use crate::measurement::{AnalyticSensor, OutputNoise};
use crate::pose::Pose;
use crate::runtime::ControlLoop;
use crate::sim::{simulate, Course, Run, SensorPilot, SimParams, ViewCheck};

/// The presets built into the binary: (name, TOML text). The same files are in `scenarios/`.
pub const PRESETS: &[(&str, &str)] = &[
    ("thesis-i", include_str!("../scenarios/thesis-i.toml")),
    ("thesis-ii", include_str!("../scenarios/thesis-ii.toml")),
    ("thesis-iii", include_str!("../scenarios/thesis-iii.toml")),
    ("thesis-iv", include_str!("../scenarios/thesis-iv.toml")),
    ("thesis-v", include_str!("../scenarios/thesis-v.toml")),
    ("thesis-vi", include_str!("../scenarios/thesis-vi.toml")),
    ("thesis-vii", include_str!("../scenarios/thesis-vii.toml")),
];

/// The embedded default scenario of `homing servo` (`scenarios/servo-default.toml`).
pub const SERVO_DEFAULT: &str = include_str!("../scenarios/servo-default.toml");

/// Most integration steps a run may have (guards memory and time against a mistyped step).
pub const MAX_STEPS: f64 = 1e7;

/// A bad scenario: where it came from, which key, and why.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("scenario '{source_name}': cannot read: {cause}")]
    Read {
        /// Path or preset name.
        source_name: String,
        /// The I/O error.
        cause: String,
    },
    /// The text is not valid TOML or does not fit the schema (unknown or missing keys, wrong types).
    #[error("scenario '{source_name}': {cause}")]
    Parse {
        /// Path or preset name.
        source_name: String,
        /// The parser's message, which names the key and the line.
        cause: String,
    },
    /// A value is out of its domain.
    #[error("scenario '{source_name}': key `{key}`: {cause}")]
    Invalid {
        /// Path or preset name.
        source_name: String,
        /// The TOML key, dotted (`plane.d`).
        key: String,
        /// What is wrong.
        cause: String,
    },
    /// No preset of that name.
    #[error("no preset named '{0}' (see `homing presets`)")]
    UnknownPreset(String),
}

/// A validated scenario: start and target, the true camera and plane, the controller's
/// configuration and estimates, the timing and the output noise.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name, used for the default output folder.
    pub name: String,
    /// One line of description.
    pub description: String,
    /// Start pose in the world frame.
    pub start: Pose,
    /// Target pose in the world frame (SPEC §2).
    pub target: Pose,
    /// The true camera that makes the measurements.
    pub camera: Camera,
    /// Pixel pitch in µm of the true camera (converts focal lengths in mm to αx).
    pub pixel_pitch_um: f64,
    /// The true scene plane in the target frame.
    pub plane: Plane,
    /// Width and height in m of the patch of the plane that must stay in view, centred where
    /// the target camera's optical axis meets the plane.
    pub plane_extent: [f64; 2],
    /// Margin in px that the smooth trajectory keeps between the patch and the image border.
    pub view_margin_px: f64,
    /// The camera the controller assumes (αx and principal point are its estimates).
    pub controller_camera: Camera,
    /// The controller's estimate of nz.
    pub nz_estimate: f64,
    /// The controller's estimate of d, m.
    pub d_estimate: f64,
    /// Gains.
    pub gains: Gains,
    /// T1, s.
    pub t1: f64,
    /// T2, s.
    pub t2: f64,
    /// Which desired trajectory (`trajectory.kind`: "seed" or "smooth", with `trajectory.gamma`).
    pub trajectory: crate::control::TrajectoryKind,
    /// Whether the smooth trajectory chooses γ to keep the plane patch in view
    /// (`trajectory.keep_view`, default true).
    pub keep_view: bool,
    /// Robot limits (`[limits]`), enforced when `Some`: by default with the smooth trajectory
    /// only, so that the seed's study stays the seed's.
    pub limits: Option<crate::control::Limits>,
    /// Switching to the epipole law when the homography cannot serve (`[switching]`, off by
    /// default; smooth trajectory only).
    pub switching: Option<crate::control::SwitchConfig>,
    /// ψ from the homography where the epipoles are undetermined (`controller.psi_from_homography`).
    pub psi_from_homography: bool,
    /// Window of the ψ̇ estimate, s (`controller.psi_rate_window`; 0: the seed's difference).
    pub psi_rate_window: f64,
    /// How long the last ψ stands in for a missing one, s (`controller.psi_hold_time`).
    pub psi_hold_time: f64,
    /// Timing.
    pub sim: SimParams,
    /// σ of the noise on h13 and h33 (0: none).
    pub noise_sigma: f64,
    /// Seed of the noise generator.
    pub noise_seed: u64,
    /// Where the scenario came from (path or preset name), for error messages.
    pub source_name: String,
    /// Settings of the image-based loop.
    pub servo: ServoSettings,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: Option<String>,
    description: Option<String>,
    start: PoseFile,
    target: Option<PoseFile>,
    #[serde(default)]
    camera: CameraFile,
    #[serde(default)]
    plane: PlaneFile,
    #[serde(default)]
    controller: ControllerFile,
    #[serde(default)]
    gains: GainsFile,
    #[serde(default)]
    trajectory: TrajectoryFile,
    #[serde(default)]
    simulation: SimulationFile,
    #[serde(default)]
    noise: NoiseFile,
    #[serde(default)]
    servo: ServoFile,
    #[serde(default)]
    limits: LimitsFile,
    #[serde(default)]
    switching: SwitchingFile,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SwitchingFile {
    enabled: Option<bool>,
    margin_off_px: Option<f64>,
    margin_on_px: Option<f64>,
    dwell_s: Option<f64>,
    nz_over_d_min: Option<f64>,
    v_cruise: Option<f64>,
    k_epipole: Option<f64>,
    gamma_epipole: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct LimitsFile {
    enabled: Option<bool>,
    v_max: Option<f64>,
    omega_max_dps: Option<f64>,
    a_max: Option<f64>,
    alpha_max_dps2: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ServoFile {
    world: Option<String>,
    supersampling: Option<usize>,
    noise_sigma: Option<f32>,
    gain: Option<f32>,
    offset: Option<f32>,
    ratio: Option<f32>,
    threshold_px: Option<f64>,
    seed: Option<u64>,
    max_h21: Option<f64>,
    max_h23_px: Option<f64>,
    occluder: Option<OccluderFile>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct OccluderFile {
    corners: [[f64; 3]; 4],
    gray: Option<f32>,
    from: f64,
    to: f64,
}

/// Settings of `homing servo`: the world, the rendering of the current images, the front end
/// and the planar-motion check (the `[servo]` section).
#[derive(Debug, Clone, PartialEq)]
pub struct ServoSettings {
    /// World file; `None`: the embedded default world.
    pub world: Option<std::path::PathBuf>,
    /// Supersampling per axis.
    pub supersampling: usize,
    /// σ of the sensor noise in the current images.
    pub noise_sigma: f32,
    /// Photometric gain of the current images against the target image.
    pub gain: f32,
    /// Photometric offset.
    pub offset: f32,
    /// Lowe's ratio.
    pub ratio: f32,
    /// Homography inlier threshold, px (1.5: rendered images locate keypoints well, and a
    /// looser threshold lets points of the boards in front of the wall into the wall's
    /// homography — BENCHMARKS.md; `homing match` keeps OpenCV's 3 px for photographs).
    pub threshold_px: f64,
    /// Seed of the robust estimators and of the image noise.
    pub seed: u64,
    /// Largest |h21| accepted.
    pub max_h21: f64,
    /// Largest |h23| accepted, px.
    pub max_h23_px: f64,
    /// An occluder: corners (world), gray level, and the time window in s.
    pub occluder: Option<([[f64; 3]; 4], f32, f64, f64)>,
}

impl Default for ServoSettings {
    fn default() -> Self {
        ServoSettings {
            world: None,
            supersampling: 2,
            noise_sigma: 0.0,
            gain: 1.0,
            offset: 0.0,
            ratio: 0.8,
            threshold_px: 1.5,
            seed: 1,
            max_h21: 0.05,
            max_h23_px: 25.0,
            occluder: None,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct PoseFile {
    x: f64,
    z: f64,
    phi_deg: f64,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct CameraFile {
    width: Option<u32>,
    height: Option<u32>,
    focal_mm: Option<f64>,
    pixel_pitch_um: Option<f64>,
    alpha_x: Option<f64>,
    alpha_y: Option<f64>,
    x0: Option<f64>,
    y0: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct PlaneFile {
    normal: Option<[f64; 3]>,
    d: Option<f64>,
    extent: Option<[f64; 2]>,
    view_margin_px: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct ControllerFile {
    psi_from_homography: Option<bool>,
    psi_rate_window: Option<f64>,
    psi_hold_time: Option<f64>,
    nz: Option<f64>,
    d: Option<f64>,
    focal_mm: Option<f64>,
    alpha_x: Option<f64>,
    x0: Option<f64>,
    y0: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct GainsFile {
    k13: Option<f64>,
    k33: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrajectoryFile {
    kind: Option<String>,
    gamma: Option<f64>,
    keep_view: Option<bool>,
    t1: Option<f64>,
    t2: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct SimulationFile {
    duration: Option<f64>,
    dt: Option<f64>,
    control_period: Option<f64>,
    hold_time: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseFile {
    sigma: Option<f64>,
    seed: Option<u64>,
}

/// Default pixel pitch, µm: with f = 6 mm it gives αx = 800 px (SPEC §3).
pub const DEFAULT_PIXEL_PITCH_UM: f64 = 7.5;
/// Default extent of the plane patch that must stay in view, m: 4 m × 3 m, which spans half of the
/// target image of the seed camera at 10 m (a 160 px × 120 px margin).
pub const DEFAULT_PLANE_EXTENT: [f64; 2] = [4.0, 3.0];
/// Default margin, px, that the smooth trajectory keeps between the patch and the image border.
pub const DEFAULT_VIEW_MARGIN_PX: f64 = 20.0;
/// Default focal length, mm (SPEC §3).
pub const DEFAULT_FOCAL_MM: f64 = 6.0;

impl Scenario {
    /// Parses and validates a scenario from TOML text; `source_name` names it in errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Scenario, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            source_name: source_name.to_string(),
            cause: e.to_string().trim_end().to_string(),
        })?;
        let s = resolve(file, source_name)?;
        s.validate()?;
        Ok(s)
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Read {
            source_name: name.clone(),
            cause: e.to_string(),
        })?;
        Scenario::from_toml_str(&text, &name)
    }

    /// A built-in preset by name (`thesis-i` … `thesis-vii`).
    pub fn preset(name: &str) -> Result<Scenario, ScenarioError> {
        let (_, text) = PRESETS
            .iter()
            .find(|(n, _)| *n == name)
            .ok_or_else(|| ScenarioError::UnknownPreset(name.to_string()))?;
        Scenario::from_toml_str(text, name)
    }

    fn invalid(&self, key: &str, cause: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            source_name: self.source_name.clone(),
            key: key.to_string(),
            cause: cause.into(),
        }
    }

    /// Checks every value against its domain; the error names the key and the cause. Call it
    /// again after changing fields in code (sweeps do).
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let finite: [(&str, f64); 30] = [
            ("start.x", self.start.x),
            ("start.z", self.start.z),
            ("start.phi_deg", self.start.phi),
            ("target.x", self.target.x),
            ("target.z", self.target.z),
            ("target.phi_deg", self.target.phi),
            ("camera.alpha_x", self.camera.alpha_x),
            ("camera.alpha_y", self.camera.alpha_y),
            ("camera.x0", self.camera.x0),
            ("camera.y0", self.camera.y0),
            ("camera.pixel_pitch_um", self.pixel_pitch_um),
            ("plane.normal", self.plane.normal.x),
            ("plane.normal", self.plane.normal.y),
            ("plane.normal", self.plane.normal.z),
            ("plane.d", self.plane.d),
            ("plane.extent", self.plane_extent[0]),
            ("plane.extent", self.plane_extent[1]),
            ("plane.view_margin_px", self.view_margin_px),
            ("controller.alpha_x", self.controller_camera.alpha_x),
            ("controller.x0", self.controller_camera.x0),
            ("controller.y0", self.controller_camera.y0),
            ("controller.nz", self.nz_estimate),
            ("controller.d", self.d_estimate),
            ("gains.k13", self.gains.k13),
            ("gains.k33", self.gains.k33),
            ("trajectory.t1", self.t1),
            ("trajectory.t2", self.t2),
            ("simulation.duration", self.sim.duration),
            ("simulation.dt", self.sim.dt),
            ("simulation.control_period", self.sim.control_period),
        ];
        for (key, v) in finite {
            if !v.is_finite() {
                return Err(self.invalid(key, format!("must be a finite number, got {v}")));
            }
        }
        if !self.sim.hold_time.is_finite() || self.sim.hold_time < 0.0 {
            return Err(self.invalid(
                "simulation.hold_time",
                format!("must be a finite number ≥ 0, got {}", self.sim.hold_time),
            ));
        }
        if !self.psi_hold_time.is_finite() || self.psi_hold_time < 0.0 {
            return Err(self.invalid(
                "controller.psi_hold_time",
                format!("must be a finite number ≥ 0, got {}", self.psi_hold_time),
            ));
        }
        if !self.psi_rate_window.is_finite() || self.psi_rate_window < 0.0 {
            return Err(self.invalid(
                "controller.psi_rate_window",
                format!("must be a finite number ≥ 0, got {}", self.psi_rate_window),
            ));
        }
        if !self.noise_sigma.is_finite() || self.noise_sigma < 0.0 {
            return Err(self.invalid(
                "noise.sigma",
                format!("must be a finite number ≥ 0, got {}", self.noise_sigma),
            ));
        }
        positive(self, "camera.width", f64::from(self.camera.width))?;
        positive(self, "camera.height", f64::from(self.camera.height))?;
        positive(self, "camera.alpha_x", self.camera.alpha_x)?;
        positive(self, "camera.alpha_y", self.camera.alpha_y)?;
        positive(self, "camera.pixel_pitch_um", self.pixel_pitch_um)?;
        let n = self.plane.normal;
        if (n.norm() - 1.0).abs() > 1e-6 {
            return Err(self.invalid(
                "plane.normal",
                format!("must be a unit vector, got |n| = {:.6}", n.norm()),
            ));
        }
        if n.z >= 0.0 {
            return Err(self.invalid(
                "plane.normal",
                format!(
                    "nz must be < 0 (a plane ahead of the target camera, facing it), got nz = {}",
                    n.z
                ),
            ));
        }
        positive(self, "plane.d", self.plane.d)?;
        positive(
            self,
            "plane.extent",
            self.plane_extent[0].min(self.plane_extent[1]),
        )?;
        if self.view_margin_px < 0.0 {
            return Err(self.invalid(
                "plane.view_margin_px",
                format!("must be ≥ 0, got {}", self.view_margin_px),
            ));
        }
        positive(self, "controller.alpha_x", self.controller_camera.alpha_x)?;
        positive(self, "controller.d", self.d_estimate)?;
        if self.nz_estimate == 0.0 {
            return Err(self.invalid(
                "controller.nz",
                "must not be 0: the decoupling matrix is singular (det L = −αx h33 nz/d, SPEC §7)",
            ));
        }
        positive(self, "gains.k13", self.gains.k13)?;
        positive(self, "gains.k33", self.gains.k33)?;
        positive(self, "trajectory.t1", self.t1)?;
        if let Some(l) = &self.limits {
            for (key, v) in [
                ("limits.v_max", l.v_max),
                ("limits.omega_max_dps", l.omega_max),
                ("limits.a_max", l.a_max),
                ("limits.alpha_max_dps2", l.alpha_max),
            ] {
                if !(v > 0.0 && v.is_finite()) {
                    return Err(self.invalid(key, format!("must be a finite number > 0, got {v}")));
                }
            }
        }
        if let Some(w) = &self.switching {
            if !matches!(
                self.trajectory,
                crate::control::TrajectoryKind::Smooth { .. }
            ) {
                return Err(self.invalid(
                    "switching.enabled",
                    "needs trajectory.kind = \"smooth\" (the seed's trajectories are tied to t = 0 and cannot be laid anew on a return)",
                ));
            }
            for (key, v) in [
                ("switching.margin_off_px", w.margin_off),
                ("switching.margin_on_px", w.margin_on),
                ("switching.dwell_s", w.dwell),
                ("switching.nz_over_d_min", w.nz_over_d_min),
                ("switching.v_cruise", w.v_cruise),
            ] {
                if !(v >= 0.0 && v.is_finite()) {
                    return Err(self.invalid(key, format!("must be a finite number ≥ 0, got {v}")));
                }
            }
            positive(self, "switching.k_epipole", w.k_epipole)?;
            positive(self, "switching.gamma_epipole", w.gamma_epipole)?;
            if w.margin_on < w.margin_off {
                return Err(self.invalid(
                    "switching.margin_on_px",
                    format!(
                        "must be at least switching.margin_off_px (the hysteresis band), got {} < {}",
                        w.margin_on, w.margin_off
                    ),
                ));
            }
        }
        if let crate::control::TrajectoryKind::Smooth { gamma } = self.trajectory {
            if !(gamma > 0.0 && gamma.is_finite()) {
                return Err(self.invalid(
                    "trajectory.gamma",
                    format!("must be a finite number > 0, got {gamma}"),
                ));
            }
        }
        if self.t1 >= self.t2 {
            return Err(self.invalid(
                "trajectory.t1",
                format!(
                    "must be less than trajectory.t2 (got T1 = {} s, T2 = {} s)",
                    self.t1, self.t2
                ),
            ));
        }
        positive(self, "simulation.duration", self.sim.duration)?;
        positive(self, "simulation.dt", self.sim.dt)?;
        positive(self, "simulation.control_period", self.sim.control_period)?;
        if self.sim.dt > self.sim.duration {
            return Err(self.invalid(
                "simulation.dt",
                format!(
                    "must not exceed simulation.duration ({} s)",
                    self.sim.duration
                ),
            ));
        }
        if self.sim.duration / self.sim.dt > MAX_STEPS {
            return Err(self.invalid(
                "simulation.dt",
                format!(
                    "gives {:.0} steps over simulation.duration, more than the limit of {MAX_STEPS:.0}",
                    self.sim.duration / self.sim.dt
                ),
            ));
        }
        let ratio = self.sim.control_period / self.sim.dt;
        if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 * ratio {
            return Err(self.invalid(
                "simulation.control_period",
                format!(
                    "must be a whole multiple of simulation.dt = {} s, got {} s",
                    self.sim.dt, self.sim.control_period
                ),
            ));
        }
        self.check_servo()?;
        self.check_start()
    }

    fn check_servo(&self) -> Result<(), ScenarioError> {
        let v = &self.servo;
        if v.supersampling == 0 || v.supersampling > 8 {
            return Err(self.invalid(
                "servo.supersampling",
                format!("must be 1 to 8, got {}", v.supersampling),
            ));
        }
        for (key, x) in [
            ("servo.noise_sigma", v.noise_sigma),
            ("servo.gain", v.gain),
            ("servo.offset", v.offset),
        ] {
            if !x.is_finite() {
                return Err(self.invalid(key, format!("must be a finite number, got {x}")));
            }
        }
        if v.noise_sigma < 0.0 {
            return Err(self.invalid(
                "servo.noise_sigma",
                format!("must be ≥ 0, got {}", v.noise_sigma),
            ));
        }
        if v.gain <= 0.0 {
            return Err(self.invalid("servo.gain", format!("must be > 0, got {}", v.gain)));
        }
        if !(v.ratio > 0.0 && v.ratio <= 1.0) {
            return Err(self.invalid("servo.ratio", format!("must be in (0, 1], got {}", v.ratio)));
        }
        positive(self, "servo.threshold_px", v.threshold_px)?;
        positive(self, "servo.max_h21", v.max_h21)?;
        positive(self, "servo.max_h23_px", v.max_h23_px)?;
        if let Some((c, g, from, to)) = &v.occluder {
            if c.iter().flatten().any(|x| !x.is_finite()) || !from.is_finite() || !to.is_finite() {
                return Err(
                    self.invalid("servo.occluder", "corners and times must be finite numbers")
                );
            }
            if from > to {
                return Err(self.invalid(
                    "servo.occluder.from",
                    format!("must not exceed servo.occluder.to ({from} > {to})"),
                ));
            }
            if !(0.0..=1.0).contains(g) {
                return Err(
                    self.invalid("servo.occluder.gray", format!("must be in [0, 1], got {g}"))
                );
            }
        }
        Ok(())
    }

    /// The start must see the front of the plane ahead of it, with h33 > 0 (SPEC §8).
    fn check_start(&self) -> Result<(), ScenarioError> {
        let rel = self.start.relative_to(&self.target);
        if !self.plane.is_ahead_of(&rel) {
            return Err(self.invalid(
                "start",
                format!(
                    "the scene plane is behind the camera at the start pose (relative to the target: x = {:.3} m, z = {:.3} m, φ = {:.2}°)",
                    rel.x, rel.z, rel.phi.to_degrees()
                ),
            ));
        }
        let h = homography_centred(&rel, &self.plane, self.camera.alpha_x, self.camera.alpha_y);
        if h[(2, 2)] <= 0.0 {
            return Err(self.invalid(
                "start",
                format!(
                    "h33 = {:.4} ≤ 0 at the start pose: the control law is singular there (SPEC §8)",
                    h[(2, 2)]
                ),
            ));
        }
        Ok(())
    }

    /// The controller's configuration: gains, T1, T2 and its estimates αx and nz/d.
    pub fn controller_config(&self) -> ControllerConfig {
        ControllerConfig {
            gains: self.gains,
            model: LawModel {
                alpha_x: self.controller_camera.alpha_x,
                nz_over_d: self.nz_estimate / self.d_estimate,
            },
            t1: self.t1,
            t2: self.t2,
            psi_from_homography: self.psi_from_homography,
            psi_rate_window: self.psi_rate_window,
            psi_hold_time: self.psi_hold_time,
            trajectory: self.trajectory,
            limits: self.limits,
            view: if self.keep_view {
                self.view_keep()
            } else {
                None
            },
            switching: self.switching,
        }
    }

    /// Switches to the seed's trajectories (SPEC §9): switching, which needs a trajectory that
    /// can be laid anew, is turned off; the limits stay as they are.
    pub fn use_seed_trajectory(&mut self) {
        self.trajectory = crate::control::TrajectoryKind::Seed;
        self.switching = None;
    }

    /// Switches to the smooth trajectory (γ = 1 unless it already is smooth) with what comes
    /// with it in a file (`kind = "smooth"`): the robot's limits and the switching to the
    /// epipole law, each with its defaults where the scenario has none.
    pub fn use_smooth_trajectory(&mut self) {
        if !matches!(
            self.trajectory,
            crate::control::TrajectoryKind::Smooth { .. }
        ) {
            self.trajectory = crate::control::TrajectoryKind::Smooth { gamma: 1.0 };
        }
        self.limits
            .get_or_insert_with(crate::control::Limits::default);
        self.switching
            .get_or_insert_with(crate::control::SwitchConfig::default);
    }

    /// What the controller is told to keep in view: the patch's horizontal extent in the target
    /// image (projected by the true camera, as the target image shows it), centred with the
    /// controller's principal point, and `plane.view_margin_px`.
    pub fn view_keep(&self) -> Option<ViewKeep> {
        let patch = self.view_check().patch;
        let mut u = [f64::INFINITY, f64::NEG_INFINITY];
        for x in patch.corners() {
            let p = self.camera.project(x)?;
            u = [u[0].min(p.x), u[1].max(p.x)];
        }
        let x0 = self.controller_camera.x0;
        Some(ViewKeep {
            patch_u: [u[0] - x0, u[1] - x0],
            image_u: [-x0, f64::from(self.camera.width) - x0],
            margin: self.view_margin_px,
        })
    }

    /// The analytic sensor of this scenario (true camera and plane, controller's camera model,
    /// output noise).
    pub fn analytic_sensor(&self) -> AnalyticSensor {
        let noise =
            (self.noise_sigma > 0.0).then(|| OutputNoise::new(self.noise_sigma, self.noise_seed));
        let sensor = AnalyticSensor::new(self.camera, self.plane, self.controller_camera, noise);
        if self.switching.is_some() {
            // The switching rule needs to know whether the plane is in view.
            sensor.with_view(self.view_check().patch, self.camera)
        } else {
            sensor
        }
    }

    /// Runs the scenario with the analytic measurement; `record` keeps every sample.
    pub fn run(&self, record: bool) -> Run {
        let mut pilot = SensorPilot {
            sensor: self.analytic_sensor(),
            control: ControlLoop::new(self.controller_config(), self.sim.hold_time),
        };
        simulate(
            &self.course(),
            &mut pilot,
            self.t2,
            Some(self.view_check()),
            record,
        )
    }

    /// Start, target and timing.
    pub fn course(&self) -> Course {
        Course {
            start: self.start,
            target: self.target,
            params: self.sim,
        }
    }

    /// The visibility check of this scenario: the plane patch of `plane.extent`, true camera.
    pub fn view_check(&self) -> ViewCheck {
        ViewCheck {
            patch: PlanePatch::centred_on_axis(
                &self.plane,
                self.plane_extent[0],
                self.plane_extent[1],
            ),
            camera: self.camera,
        }
    }
}

fn positive(s: &Scenario, key: &str, v: f64) -> Result<(), ScenarioError> {
    if v > 0.0 {
        Ok(())
    } else {
        Err(s.invalid(key, format!("must be > 0, got {v}")))
    }
}

fn resolve(f: ScenarioFile, source_name: &str) -> Result<Scenario, ScenarioError> {
    let err = |key: &str, cause: &str| ScenarioError::Invalid {
        source_name: source_name.to_string(),
        key: key.to_string(),
        cause: cause.to_string(),
    };
    let c = &f.camera;
    let pitch = c.pixel_pitch_um.unwrap_or(DEFAULT_PIXEL_PITCH_UM);
    if c.alpha_x.is_some() && c.focal_mm.is_some() {
        return Err(err(
            "camera.alpha_x",
            "give either camera.focal_mm (with camera.pixel_pitch_um) or camera.alpha_x, not both",
        ));
    }
    let alpha_x = c
        .alpha_x
        .unwrap_or_else(|| Camera::alpha_from_focal(c.focal_mm.unwrap_or(DEFAULT_FOCAL_MM), pitch));
    let alpha_y = c.alpha_y.unwrap_or(alpha_x);
    let width = c.width.unwrap_or(640);
    let height = c.height.unwrap_or(480);
    let camera = Camera {
        width,
        height,
        alpha_x,
        alpha_y,
        x0: c.x0.unwrap_or(f64::from(width) / 2.0),
        y0: c.y0.unwrap_or(f64::from(height) / 2.0),
    };
    let seed_plane = Plane::seed();
    let plane = Plane {
        normal: f
            .plane
            .normal
            .map(Vector3::from)
            .unwrap_or(seed_plane.normal),
        d: f.plane.d.unwrap_or(seed_plane.d),
    };
    let k = &f.controller;
    if k.alpha_x.is_some() && k.focal_mm.is_some() {
        return Err(err(
            "controller.alpha_x",
            "give either controller.focal_mm or controller.alpha_x, not both",
        ));
    }
    let controller_camera = Camera {
        alpha_x: match (k.alpha_x, k.focal_mm) {
            (Some(a), _) => a,
            (None, Some(fmm)) => Camera::alpha_from_focal(fmm, pitch),
            (None, None) => camera.alpha_x,
        },
        x0: k.x0.unwrap_or(camera.x0),
        y0: k.y0.unwrap_or(camera.y0),
        ..camera
    };
    let pose = |p: &PoseFile| Pose::from_degrees(p.x, p.z, p.phi_deg);
    let sim = SimParams::seed();
    Ok(Scenario {
        name: f.name.unwrap_or_else(|| default_name(source_name)),
        description: f.description.unwrap_or_default(),
        start: pose(&f.start),
        target: f.target.as_ref().map(pose).unwrap_or(Pose::ORIGIN),
        camera,
        pixel_pitch_um: pitch,
        plane,
        plane_extent: f.plane.extent.unwrap_or(DEFAULT_PLANE_EXTENT),
        view_margin_px: f.plane.view_margin_px.unwrap_or(DEFAULT_VIEW_MARGIN_PX),
        controller_camera,
        nz_estimate: k.nz.unwrap_or(plane.normal.z),
        d_estimate: k.d.unwrap_or(plane.d),
        gains: Gains {
            k13: f.gains.k13.unwrap_or(1.0),
            k33: f.gains.k33.unwrap_or(1.0),
        },
        psi_from_homography: k.psi_from_homography.unwrap_or(false),
        psi_rate_window: k.psi_rate_window.unwrap_or(0.0),
        psi_hold_time: k.psi_hold_time.unwrap_or(0.0),
        trajectory: match (f.trajectory.kind.as_deref(), f.trajectory.gamma) {
            (None | Some("seed"), None) => crate::control::TrajectoryKind::Seed,
            (None | Some("seed"), Some(_)) => {
                return Err(err("trajectory.gamma", "applies to kind = \"smooth\" only"))
            }
            (Some("smooth"), g) => crate::control::TrajectoryKind::Smooth {
                gamma: g.unwrap_or(1.0),
            },
            (Some(other), _) => {
                return Err(err(
                    "trajectory.kind",
                    &format!("unknown trajectory '{other}' (\"seed\" or \"smooth\")"),
                ))
            }
        },
        keep_view: f.trajectory.keep_view.unwrap_or(true),
        switching: {
            let w = &f.switching;
            let d = crate::control::SwitchConfig::default();
            let any_key = [
                w.margin_off_px,
                w.margin_on_px,
                w.dwell_s,
                w.nz_over_d_min,
                w.v_cruise,
                w.k_epipole,
                w.gamma_epipole,
            ]
            .iter()
            .any(Option::is_some);
            // On by default with the smooth trajectory, as the limits are.
            let smooth = f.trajectory.kind.as_deref() == Some("smooth");
            let enabled = w.enabled.unwrap_or(smooth);
            if any_key && !enabled {
                return Err(err(
                    "switching.enabled",
                    "the [switching] keys apply only with switching on (enabled = true, the default with kind = \"smooth\")",
                ));
            }
            enabled.then(|| crate::control::SwitchConfig {
                margin_off: w.margin_off_px.unwrap_or(d.margin_off),
                margin_on: w.margin_on_px.unwrap_or(d.margin_on),
                dwell: w.dwell_s.unwrap_or(d.dwell),
                nz_over_d_min: w.nz_over_d_min.unwrap_or(d.nz_over_d_min),
                v_cruise: w.v_cruise.unwrap_or(d.v_cruise),
                k_epipole: w.k_epipole.unwrap_or(d.k_epipole),
                gamma_epipole: w.gamma_epipole.unwrap_or(d.gamma_epipole),
            })
        },
        limits: {
            let l = &f.limits;
            let smooth = f.trajectory.kind.as_deref() == Some("smooth");
            let d = crate::control::Limits::default();
            l.enabled.unwrap_or(smooth).then(|| crate::control::Limits {
                v_max: l.v_max.unwrap_or(d.v_max),
                omega_max: l.omega_max_dps.map_or(d.omega_max, f64::to_radians),
                a_max: l.a_max.unwrap_or(d.a_max),
                alpha_max: l.alpha_max_dps2.map_or(d.alpha_max, f64::to_radians),
            })
        },
        t1: f.trajectory.t1.unwrap_or(40.0),
        t2: f.trajectory.t2.unwrap_or(80.0),
        sim: SimParams {
            duration: f.simulation.duration.unwrap_or(sim.duration),
            dt: f.simulation.dt.unwrap_or(sim.dt),
            control_period: f
                .simulation
                .control_period
                .or(f.simulation.dt)
                .unwrap_or(sim.control_period),
            hold_time: f.simulation.hold_time.unwrap_or(sim.hold_time),
        },
        noise_sigma: f.noise.sigma.unwrap_or(0.0),
        noise_seed: f.noise.seed.unwrap_or(1),
        source_name: source_name.to_string(),
        servo: {
            let d = ServoSettings::default();
            let v = f.servo;
            let base = Path::new(source_name)
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_default();
            ServoSettings {
                world: v.world.filter(|w| w != "default").map(|w| base.join(w)),
                supersampling: v.supersampling.unwrap_or(d.supersampling),
                noise_sigma: v.noise_sigma.unwrap_or(d.noise_sigma),
                gain: v.gain.unwrap_or(d.gain),
                offset: v.offset.unwrap_or(d.offset),
                ratio: v.ratio.unwrap_or(d.ratio),
                threshold_px: v.threshold_px.unwrap_or(d.threshold_px),
                seed: v.seed.unwrap_or(d.seed),
                max_h21: v.max_h21.unwrap_or(d.max_h21),
                max_h23_px: v.max_h23_px.unwrap_or(d.max_h23_px),
                occluder: v
                    .occluder
                    .map(|o| (o.corners, o.gray.unwrap_or(0.2), o.from, o.to)),
            }
        },
    })
}

/// The file stem of a path, or the text itself for a preset name.
fn default_name(source_name: &str) -> String {
    Path::new(source_name)
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scenario".to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn err_of(text: &str) -> String {
        Scenario::from_toml_str(text, "test.toml")
            .unwrap_err()
            .to_string()
    }

    const START: &str = "[start]\nx = -5.0\nz = -15.0\nphi_deg = 5.0\n";

    #[test]
    fn all_presets_parse_and_match_spec() {
        let expected = [
            (-5.0, -15.0, 5.0),
            (-8.0, -20.0, -45.0),
            (10.0, -35.0, -25.0),
            (10.0, -25.0, -35.0),
            (-3.0, -20.0, 30.0),
            (-0.25, -1.2, -20.0),
            (12.0, -40.0, 45.0),
        ];
        for ((name, _), (x, z, phi)) in PRESETS.iter().zip(expected) {
            let s = Scenario::preset(name).unwrap();
            assert_eq!(s.name, *name);
            assert_eq!(s.start, Pose::from_degrees(x, z, phi));
            assert_eq!(s.camera, Camera::seed());
            assert_eq!(s.plane, Plane::seed());
            assert_eq!(s.sim, SimParams::seed());
            assert_eq!((s.t1, s.t2), (40.0, 80.0));
        }
        let vii = Scenario::preset("thesis-vii").unwrap();
        assert_eq!(vii.target, Pose::from_degrees(-8.0, -5.0, -20.0));
    }

    #[test]
    fn minimal_file_gets_the_spec_defaults() {
        let s = Scenario::from_toml_str(START, "dir/my-run.toml").unwrap();
        assert_eq!(s.name, "my-run");
        assert_eq!(s.camera, Camera::seed());
        assert_eq!(s.controller_camera, Camera::seed());
        assert_eq!(s.controller_config().model.nz_over_d, -0.1);
        assert_eq!(s.noise_sigma, 0.0);
    }

    #[test]
    fn bad_inputs_name_the_key_and_cause() {
        let cases: &[(&str, &[&str])] = &[
            ("[start]\nx = 1.0\nz = -3.0\n", &["phi_deg", "missing"]),
            ("", &["start", "missing"]),
            (&format!("{START}bogus = 1\n"), &["bogus", "unknown"]),
            (
                &format!("{START}[plane]\nthickness = 1\n"),
                &["thickness", "unknown"],
            ),
            (&format!("{START}[plane]\nd = -1.0\n"), &["plane.d", "> 0"]),
            (
                &format!("{START}[plane]\nd = nan\n"),
                &["plane.d", "finite"],
            ),
            (
                &format!("{START}[plane]\nnormal = [1.0, 0.0, 0.0]\n"),
                &["plane.normal", "nz"],
            ),
            (
                &format!("{START}[plane]\nnormal = [0.0, 0.0, -2.0]\n"),
                &["plane.normal", "unit"],
            ),
            (
                &format!("{START}[controller]\nnz = 0.0\n"),
                &["controller.nz", "singular"],
            ),
            (
                &format!("{START}[controller]\nd = 0.0\n"),
                &["controller.d", "> 0"],
            ),
            (
                &format!("{START}[trajectory]\nt1 = 80.0\nt2 = 40.0\n"),
                &["trajectory.t1", "T2"],
            ),
            (
                &format!("{START}[simulation]\ndt = 0.0\n"),
                &["simulation.dt", "> 0"],
            ),
            (
                &format!("{START}[simulation]\nduration = -5.0\n"),
                &["simulation.duration", "> 0"],
            ),
            (
                &format!("{START}[simulation]\nduration = inf\n"),
                &["simulation.duration", "finite"],
            ),
            (
                &format!("{START}[simulation]\ndt = 0.01\ncontrol_period = 0.015\n"),
                &["control_period", "multiple"],
            ),
            (&format!("{START}[noise]\nsigma = -1.0\n"), &["noise.sigma"]),
            (
                &format!("{START}[simulation]\nhold_time = -1.0\n"),
                &["simulation.hold_time"],
            ),
            (
                &format!("{START}[camera]\nalpha_x = 800.0\nfocal_mm = 6.0\n"),
                &["camera.alpha_x", "not both"],
            ),
            (
                "[start]\nx = 0.0\nz = 12.0\nphi_deg = 0.0\n",
                &["start", "behind"],
            ),
            (
                "[start]\nx = 0.0\nz = -5.0\nphi_deg = 180.0\n",
                &["start", "behind"],
            ),
            (
                "[start]\nx = 0.0\nz = 1.0\nphi_deg = 0.0\n[simulation]\ndt = \"fast\"\n",
                &["dt"],
            ),
        ];
        for (text, needles) in cases {
            let e = err_of(text);
            assert!(e.contains("test.toml"), "{e}");
            for n in *needles {
                assert!(
                    e.contains(n),
                    "error for {text:?} should mention {n:?}: {e}"
                );
            }
        }
    }

    #[test]
    fn h33_not_positive_at_start_is_rejected() {
        // The plane is ahead of the camera (its optical axis meets it in front), yet h33 < 0:
        // strongly turned and far to the side of a near plane.
        let text = "[start]\nx = 30.0\nz = -2.0\nphi_deg = -75.0\n[plane]\nd = 2.0\n";
        let rel = Pose::from_degrees(30.0, -2.0, -75.0);
        let plane = Plane {
            d: 2.0,
            ..Plane::seed()
        };
        assert!(plane.is_ahead_of(&rel));
        assert!(homography_centred(&rel, &plane, 800.0, 800.0)[(2, 2)] < 0.0);
        let e = err_of(text);
        assert!(e.contains("`start`") && e.contains("h33"), "{e}");
    }

    #[test]
    fn unknown_preset() {
        assert!(matches!(
            Scenario::preset("thesis-viii"),
            Err(ScenarioError::UnknownPreset(_))
        ));
    }
}
