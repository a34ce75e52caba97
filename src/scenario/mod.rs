//! Scenario files (TOML): everything one closed-loop run needs, with the defaults of the
//! method document (§3–§4, §9), and the seven configurations of the seed's study (§10) as
//! presets.
//!
//! A [`Scenario`] is the composition of its sections ([`sections`]): each section's type holds
//! its keys' defaults and checks. Every section but `[start]` is optional; every key in a section
//! is optional except the three of a pose. Unknown keys are errors. See
//! `scenarios/thesis-i.toml` for a file with every key.

pub mod sections;

use std::path::Path;

use serde::Deserialize;

use crate::camera::Camera;
use crate::control::{
    ControllerConfig, EstimatorConfig, Gains, IbvsConfig, IbvsParams, LawKind, LawModel, Limits,
    PbvsConfig, PbvsGains, SwitchConfig, Timing, TrajectoryKind, ViewKeep,
};
use crate::geometry::{homography_centred, PlanePatch};
use crate::measurement::{AnalyticSensor, OutputNoise};
use crate::pose::Pose;
use crate::runtime::ControlLoop;
use crate::sim::{simulate, Course, Run, RunRecorder, SensorPilot, SimParams, ViewCheck};
pub use sections::{
    ControllerSettings, LawChoice, NoiseSettings, OccluderSettings, PlaneSettings, ServoSettings,
    TrajectorySettings, DEFAULT_FOCAL_MM, DEFAULT_PIXEL_PITCH_UM, DEFAULT_PLANE_EXTENT,
    DEFAULT_VIEW_MARGIN_PX, MAX_STEPS,
};

/// The presets built into the binary: (name, TOML text). The same files are in `scenarios/`.
pub const PRESETS: &[(&str, &str)] = &[
    ("thesis-i", include_str!("../../scenarios/thesis-i.toml")),
    ("thesis-ii", include_str!("../../scenarios/thesis-ii.toml")),
    (
        "thesis-iii",
        include_str!("../../scenarios/thesis-iii.toml"),
    ),
    ("thesis-iv", include_str!("../../scenarios/thesis-iv.toml")),
    ("thesis-v", include_str!("../../scenarios/thesis-v.toml")),
    ("thesis-vi", include_str!("../../scenarios/thesis-vi.toml")),
    (
        "thesis-vii",
        include_str!("../../scenarios/thesis-vii.toml"),
    ),
];

/// The embedded default scenario of `homing servo` (`scenarios/servo-default.toml`).
pub const SERVO_DEFAULT: &str = include_str!("../../scenarios/servo-default.toml");

/// The image-based loop with the smooth trajectory inside a robot's limits, view keeping and
/// switching (`scenarios/servo-smooth.toml`): the default of `homing ros2`.
pub const SERVO_SMOOTH: &str = include_str!("../../scenarios/servo-smooth.toml");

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

/// The checks of one scenario's values: each error names the scenario, the key and the cause.
pub(crate) struct Check<'a> {
    source_name: &'a str,
}

impl Check<'_> {
    pub(crate) fn invalid(&self, key: &str, cause: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            source_name: self.source_name.to_string(),
            key: key.to_string(),
            cause: cause.into(),
        }
    }

    pub(crate) fn finite(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(self.invalid(key, format!("must be a finite number, got {v}")))
        }
    }

    pub(crate) fn positive(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if v > 0.0 {
            Ok(())
        } else {
            Err(self.invalid(key, format!("must be > 0, got {v}")))
        }
    }

    pub(crate) fn positive_finite(&self, key: &str, v: f64) -> Result<(), ScenarioError> {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(self.invalid(key, format!("must be a finite number > 0, got {v}")))
        }
    }

    pub(crate) fn at_least(&self, key: &str, v: f64, min: f64) -> Result<(), ScenarioError> {
        if v >= min && v.is_finite() {
            Ok(())
        } else {
            Err(self.invalid(key, format!("must be a finite number ≥ {min}, got {v}")))
        }
    }
}

/// A validated scenario: the composition of its sections.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name, used for the default output folder.
    pub name: String,
    /// One line of description.
    pub description: String,
    /// Where the scenario came from (path or preset name), for error messages.
    pub source_name: String,
    /// Start pose in the world frame (`[start]`).
    pub start: Pose,
    /// Target pose in the world frame (`[target]`, method §2).
    pub target: Pose,
    /// The true camera that makes the measurements (`[camera]`).
    pub camera: Camera,
    /// Pixel pitch in µm of the true camera (converts focal lengths in mm to αx).
    pub pixel_pitch_um: f64,
    /// The true scene plane and the patch of it to keep in view (`[plane]`).
    pub plane: PlaneSettings,
    /// What the controller believes (`[controller]`).
    pub controller: ControllerSettings,
    /// Gains (`[gains]`).
    pub gains: Gains,
    /// The desired trajectory (`[trajectory]`).
    pub trajectory: TrajectorySettings,
    /// Robot limits (`[limits]`), enforced when `Some`: by default with the smooth trajectory
    /// only, so that the seed's study stays the seed's.
    pub limits: Option<Limits>,
    /// Switching to the epipole law when the homography cannot serve (`[switching]`, on by
    /// default with the smooth trajectory only).
    pub switching: Option<SwitchConfig>,
    /// What the controller is given: prediction over the latency, filter (`[filter]`).
    pub estimator: EstimatorConfig,
    /// Timing (`[simulation]`).
    pub sim: SimParams,
    /// Noise on h13 and h33 of the analytic measurement (`[noise]`).
    pub noise: NoiseSettings,
    /// Settings of the image-based loop (`[servo]`).
    pub servo: ServoSettings,
    /// PBVS's gains (`[pbvs]`), used with `controller.law = "pbvs"`.
    pub pbvs: PbvsGains,
    /// IBVS's parameters (`[ibvs]`), used with `controller.law = "ibvs"`.
    pub ibvs: IbvsParams,
}

/// The file as TOML has it: one field per section.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct ScenarioFile {
    name: Option<String>,
    description: Option<String>,
    start: sections::PoseSection,
    target: Option<sections::PoseSection>,
    #[serde(default)]
    camera: sections::CameraSection,
    #[serde(default)]
    plane: PlaneSettings,
    #[serde(default)]
    controller: sections::ControllerSection,
    #[serde(default)]
    gains: sections::GainsSection,
    #[serde(default)]
    trajectory: sections::TrajectorySection,
    #[serde(default)]
    simulation: sections::SimulationSection,
    #[serde(default)]
    noise: NoiseSettings,
    #[serde(default)]
    servo: ServoSettings,
    #[serde(default)]
    limits: sections::LimitsSection,
    #[serde(default)]
    switching: sections::SwitchingSection,
    #[serde(default)]
    filter: sections::FilterSection,
    #[serde(default)]
    pbvs: sections::PbvsSection,
    #[serde(default)]
    ibvs: sections::IbvsSection,
}

impl ScenarioFile {
    /// The sections resolved into the settings of a run (keys whose defaults come from other
    /// sections filled in).
    fn resolve(self, source_name: &str) -> Result<Scenario, ScenarioError> {
        let c = Check { source_name };
        let camera = self.camera.resolve(&c)?;
        let pixel_pitch_um = self.camera.pixel_pitch_um;
        let controller =
            self.controller
                .resolve(&c, &camera, pixel_pitch_um, &self.plane.plane())?;
        let smooth = self.trajectory.is_smooth();
        // The baselines run inside the limits by default, as the smooth trajectory does.
        let limits = self
            .limits
            .resolve(smooth || controller.law != LawChoice::Homography);
        let trajectory = self.trajectory.resolve(&c)?;
        if let (Some(key), true, Some(_)) = (
            self.trajectory.set_time(),
            smooth && trajectory.timing != Some(Timing::Fixed),
            limits,
        ) {
            // Paced, the smooth trajectory takes its times from the start and the limits.
            return Err(c.invalid(
                key,
                "is not used by the smooth trajectory paced by the limits (its times come from \
                 the start and the limits); set trajectory.timing = \"fixed\" to use it",
            ));
        }
        Ok(Scenario {
            name: self.name.unwrap_or_else(|| default_name(source_name)),
            description: self.description.unwrap_or_default(),
            source_name: source_name.to_string(),
            start: self.start.into(),
            target: self.target.map(Pose::from).unwrap_or(Pose::ORIGIN),
            camera,
            pixel_pitch_um,
            plane: self.plane,
            controller,
            gains: self.gains.into(),
            trajectory,
            limits,
            switching: self.switching.resolve(&c, smooth)?,
            estimator: self.filter.resolve(&c)?,
            sim: self.simulation.into(),
            noise: self.noise,
            servo: self.servo.relative_to(source_name),
            pbvs: self.pbvs.resolve(&c)?,
            ibvs: self.ibvs.resolve(&c)?,
        })
    }
}

impl Scenario {
    /// Parses and validates a scenario from TOML text; `source_name` names it in errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Scenario, ScenarioError> {
        let file: ScenarioFile = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            source_name: source_name.to_string(),
            cause: e.to_string().trim_end().to_string(),
        })?;
        let s = file.resolve(source_name)?;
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

    /// Takes `camera` (a calibration file's, say) as both the true camera and the controller's
    /// model, in place of `[camera]` and the camera estimates of `[controller]`.
    pub fn use_camera(&mut self, camera: Camera) {
        self.camera = camera;
        self.controller.camera = camera;
    }

    /// Checks every value against its domain, section by section; the error names the key and
    /// the cause. Call it again after changing fields in code (sweeps do).
    pub fn validate(&self) -> Result<(), ScenarioError> {
        let c = Check {
            source_name: &self.source_name,
        };
        sections::check_pose(&c, "start", &self.start)?;
        sections::check_pose(&c, "target", &self.target)?;
        sections::check_camera(&c, &self.camera, self.pixel_pitch_um)?;
        self.plane.check(&c)?;
        self.controller.check(&c)?;
        sections::check_gains(&c, &self.gains)?;
        self.trajectory.check(&c)?;
        if let Some(l) = &self.limits {
            sections::check_limits(&c, l)?;
        }
        if self.trajectory.timing == Some(Timing::Limits) && self.limits.is_none() {
            return Err(c.invalid(
                "trajectory.timing",
                "\"limits\" needs the robot's limits ([limits] enabled = true)",
            ));
        }
        if let Some(w) = &self.switching {
            sections::check_switching(&c, w, &self.trajectory.kind)?;
        }
        sections::check_simulation(&c, &self.sim)?;
        self.noise.check(&c)?;
        self.servo.check(&c)?;
        if self.servo.photometric && !self.controller.camera.distortion.is_none() {
            return Err(c.invalid(
                "servo.photometric",
                "not with a lens model: the keypoints are undistorted and the image patches are \
                 not, so the refinement does not apply; drop one of the two",
            ));
        }
        if self.controller.law == LawChoice::Ibvs && self.target_image_patch().is_none() {
            return Err(c.invalid(
                "plane.extent",
                "IBVS's features are the plane patch's corners in the target image, and a corner \
                 of this patch is behind the target camera: make the patch smaller",
            ));
        }
        self.check_start(&c)
    }

    fn check_start(&self, c: &Check) -> Result<(), ScenarioError> {
        let rel = self.start.relative_to(&self.target);
        let plane = self.plane.plane();
        if !plane.is_ahead_of(&rel) {
            return Err(c.invalid(
                "start",
                format!(
                    "the scene plane is behind the camera at the start pose (relative to the target: x = {:.3} m, z = {:.3} m, φ = {:.2}°)",
                    rel.x, rel.z, rel.phi.to_degrees()
                ),
            ));
        }
        let h = homography_centred(&rel, &plane, self.camera.alpha_x, self.camera.alpha_y);
        if h[(2, 2)] <= 0.0 {
            return Err(c.invalid(
                "start",
                format!(
                    "h33 = {:.4} ≤ 0 at the start pose: the control law is singular there (method §8)",
                    h[(2, 2)]
                ),
            ));
        }
        Ok(())
    }

    /// The controller's configuration.
    pub fn controller_config(&self) -> ControllerConfig {
        let k = &self.controller;
        ControllerConfig {
            gains: self.gains,
            model: LawModel {
                alpha_x: k.camera.alpha_x,
                nz_over_d: k.nz / k.d,
            },
            t1: self.trajectory.t1,
            t2: self.trajectory.t2,
            psi_from_homography: k.psi_from_homography,
            psi_rate_window: k.psi_rate_window,
            psi_hold_time: k.psi_hold_time,
            trajectory: self.trajectory.kind,
            timing: self.trajectory.timing.unwrap_or(if self.limits.is_some() {
                Timing::Limits
            } else {
                Timing::Fixed
            }),
            limits: self.limits,
            view: if self.trajectory.keep_view {
                self.view_keep()
            } else {
                None
            },
            switching: self.switching,
            estimator: self.estimator,
            law: match k.law {
                LawChoice::Homography => LawKind::Homography,
                LawChoice::Ibvs => LawKind::Ibvs(IbvsConfig {
                    // Validated scenarios have the corners; an unvalidated one gets the
                    // principal point, where IBVS has no usable interaction and refuses to act.
                    points: self.target_image_patch().unwrap_or_default(),
                    params: self.ibvs,
                    alpha_y: k.camera.alpha_y,
                }),
                LawChoice::Pbvs => LawKind::Pbvs(PbvsConfig {
                    gains: self.pbvs,
                    alpha_y: k.camera.alpha_y,
                }),
            },
        }
    }

    /// The plane patch's corners in the target image, centred on the controller's principal
    /// point (IBVS's desired features); `None` if a corner is behind the target camera (a
    /// steep plane with a wide patch), which [`Scenario::validate`] refuses for IBVS.
    fn target_image_patch(&self) -> Option<[[f64; 2]; 4]> {
        let (x0, y0) = (self.controller.camera.x0, self.controller.camera.y0);
        let corners = self.view_check().patch;
        let mut out = [[0.0; 2]; 4];
        for (o, x) in out.iter_mut().zip(corners.corners()) {
            let p = self.camera.project(x)?;
            *o = [p.x - x0, p.y - y0];
        }
        Some(out)
    }

    /// Drives with `law`; a baseline (IBVS, PBVS) inside the robot's limits (their defaults
    /// unless set).
    pub fn use_law(&mut self, law: LawChoice) {
        self.controller.law = law;
        if law != LawChoice::Homography {
            self.limits.get_or_insert_with(Limits::default);
        }
    }

    /// The seed's trajectory, without switching.
    pub fn use_seed_trajectory(&mut self) {
        self.trajectory.kind = TrajectoryKind::Seed;
        self.switching = None;
    }

    /// A lower bound on the time to reach the target inside the limits (the scenario's, else
    /// a Pioneer's, [`Limits::default`]), [`Limits::time_lower_bound`].
    pub fn time_lower_bound(&self) -> f64 {
        self.limits
            .unwrap_or_default()
            .time_lower_bound(&self.start.relative_to(&self.target))
    }

    /// The smooth trajectory (γ = 1 unless it is smooth already) with the limits and switching
    /// (their defaults unless set).
    pub fn use_smooth_trajectory(&mut self) {
        if !matches!(self.trajectory.kind, TrajectoryKind::Smooth { .. }) {
            self.trajectory.kind = TrajectoryKind::Smooth { gamma: 1.0 };
        }
        self.limits.get_or_insert_with(Limits::default);
        self.switching.get_or_insert_with(SwitchConfig::default);
    }

    /// What the smooth trajectory keeps in view: the patch's extent in the target image
    /// (centred on the controller's principal point) and the image's, with the margin.
    pub fn view_keep(&self) -> Option<ViewKeep> {
        let patch = self.view_check().patch;
        let mut u = [f64::INFINITY, f64::NEG_INFINITY];
        for x in patch.corners() {
            let p = self.camera.project(x)?;
            u = [u[0].min(p.x), u[1].max(p.x)];
        }
        let x0 = self.controller.camera.x0;
        Some(ViewKeep {
            patch_u: [u[0] - x0, u[1] - x0],
            image_u: [-x0, f64::from(self.camera.width) - x0],
            margin: self.plane.view_margin_px,
        })
    }

    /// The analytic sensor of this scenario (with the patch's margin where switching needs it).
    pub fn analytic_sensor(&self) -> AnalyticSensor {
        let noise =
            (self.noise.sigma > 0.0).then(|| OutputNoise::new(self.noise.sigma, self.noise.seed));
        let sensor = AnalyticSensor::new(
            self.camera,
            self.plane.plane(),
            self.controller.camera,
            noise,
        );
        if self.switching.is_some() {
            // The switching rule needs to know whether the plane is in view.
            sensor.with_view(self.view_check().patch, self.camera)
        } else {
            sensor
        }
    }

    /// Runs the closed loop on the analytic measurement (samples kept if `record`).
    pub fn run(&self, record: bool) -> Run {
        let pilot = SensorPilot::new(
            self.analytic_sensor(),
            ControlLoop::new(self.controller_config(), self.sim.hold_time),
        );
        simulate(&self.course(), pilot, self.recorder(record)).0
    }

    /// The standard recorder of this scenario's runs: the summary with the view figures, and
    /// the samples if `record`.
    pub fn recorder(&self, record: bool) -> RunRecorder {
        RunRecorder::new(
            &self.course(),
            self.trajectory.t2,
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

    /// The patch to watch and the true camera.
    pub fn view_check(&self) -> ViewCheck {
        ViewCheck {
            patch: PlanePatch::centred_on_axis(
                &self.plane.plane(),
                self.plane.extent[0],
                self.plane.extent[1],
            ),
            camera: self.camera,
        }
    }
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
    use crate::geometry::Plane;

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
            assert_eq!(s.plane.plane(), Plane::seed());
            assert_eq!(s.sim, SimParams::seed());
            assert_eq!((s.trajectory.t1, s.trajectory.t2), (40.0, 80.0));
        }
        let vii = Scenario::preset("thesis-vii").unwrap();
        assert_eq!(vii.target, Pose::from_degrees(-8.0, -5.0, -20.0));
    }

    #[test]
    fn minimal_file_gets_the_spec_defaults() {
        let s = Scenario::from_toml_str(START, "dir/my-run.toml").unwrap();
        assert_eq!(s.name, "my-run");
        assert_eq!(s.camera, Camera::seed());
        assert_eq!(s.controller.camera, Camera::seed());
        assert_eq!(s.controller_config().model.nz_over_d, -0.1);
        assert_eq!(s.noise.sigma, 0.0);
        assert_eq!(
            s.servo.ratio,
            crate::vision::matching::MatchParams::default().ratio
        );
        let sift = crate::vision::SiftParams::default();
        assert_eq!(s.servo.front_end().sift, sift);
        let never =
            Scenario::from_toml_str(&format!("{START}[servo]\ndouble_below = 0\n"), "t").unwrap();
        assert_eq!(never.servo.front_end().sift.double_below, 0);
        assert_ne!(sift.double_below, 0);
        assert!(s.servo.front_end().plane_memory);
        let forget =
            Scenario::from_toml_str(&format!("{START}[servo]\nplane_memory = false\n"), "t")
                .unwrap();
        assert!(!forget.servo.front_end().plane_memory);
        assert_eq!(s.servo.front_end().plane_parallax_px, None);
        let pp =
            Scenario::from_toml_str(&format!("{START}[servo]\nplane_parallax_px = 15.0\n"), "t")
                .unwrap();
        assert_eq!(pp.servo.front_end().plane_parallax_px, Some(15.0));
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
                &format!("{START}[servo]\ndouble_below = -1\n"),
                &["double_below", "usize"],
            ),
            (
                &format!("{START}[servo]\nplane_memory = \"yes\"\n"),
                &["plane_memory", "boolean"],
            ),
            (
                &format!("{START}[servo]\nplane_parallax_px = -1.0\n"),
                &["servo.plane_parallax_px", "> 0"],
            ),
            (
                &format!("{START}[servo]\nplane_parallax_px = inf\n"),
                &["servo.plane_parallax_px"],
            ),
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
                &format!("{START}[simulation]\narrival_position_m = 0.0\n"),
                &["simulation.arrival_position_m", "> 0"],
            ),
            (
                &format!("{START}[simulation]\narrival_heading_deg = -1.0\n"),
                &["simulation.arrival_heading_deg", "-1"],
            ),
            (
                &format!("{START}[simulation]\nsettle_time = -2.0\n"),
                &["simulation.settle_time", "-2"],
            ),
            (
                &format!("{START}[trajectory]\ntiming = \"limits\"\n"),
                &["trajectory.timing", "smooth"],
            ),
            (
                &format!("{START}[trajectory]\nkind = \"smooth\"\nt2 = 50.0\n"),
                &["trajectory.t2", "timing = \"fixed\""],
            ),
            (
                &format!("{START}[filter]\nh33 = 0.0\n"),
                &["filter.h33", "> 0"],
            ),
            (
                &format!("{START}[filter]\ngate = -1.0\n"),
                &["filter.gate", "-1"],
            ),
            (
                &format!("{START}[filter]\ngate_reset_s = nan\n"),
                &["filter.gate_reset_s", "finite"],
            ),
            (
                &format!("{START}[filter]\ndrift_psi_deg = -1.0\n"),
                &["filter.drift_psi_deg", "-1"],
            ),
            (
                &format!("{START}[simulation]\nlatency = 0.015\n"),
                &["simulation.latency", "whole multiple"],
            ),
            (
                &format!("{START}[simulation]\nlatency = 9.0\n"),
                &["simulation.latency", "at most"],
            ),
            (
                &format!("{START}[trajectory]\nkind = \"smooth\"\ntiming = \"quick\"\n"),
                &["trajectory.timing", "quick"],
            ),
            (
                &format!(
                    "{START}[trajectory]\nkind = \"smooth\"\ntiming = \"limits\"\n[limits]\nenabled = false\n"
                ),
                &["trajectory.timing", "[limits]"],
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
