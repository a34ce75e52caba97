//! The sections of a scenario file, one type each: its TOML form (the serde target, with the
//! defaults of every key that has a fixed one), how it resolves into the settings a run uses
//! (keys whose default depends on another section), and the checks of those settings. A key's
//! default and its check are written here once.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::Check;
use crate::camera::Camera;
use crate::control::{
    EstimatorConfig, FilterNoise, Gains, IbvsParams, Interaction, Limits, PbvsGains, SwitchConfig,
    Timing, TrajectoryKind,
};
use crate::distortion::Distortion;
use crate::geometry::Plane;
use crate::pose::Pose;
use crate::render::{DEFAULT_SUPERSAMPLING, MAX_SUPERSAMPLING};
use crate::sim::SimParams;
use crate::vision::matching::MatchParams;

/// Default pixel pitch, µm: with f = 6 mm it gives αx = 800 px (method §3).
pub const DEFAULT_PIXEL_PITCH_UM: f64 = 7.5;
/// Default focal length, mm (method §3).
pub const DEFAULT_FOCAL_MM: f64 = 6.0;
/// Default extent of the plane patch that must stay in view, m: 4 m × 3 m, which spans half of
/// the target image of the seed camera at 10 m (a 160 px × 120 px margin).
pub const DEFAULT_PLANE_EXTENT: [f64; 2] = [4.0, 3.0];
/// Default margin, px, that the smooth trajectory keeps between the patch and the image border.
pub const DEFAULT_VIEW_MARGIN_PX: f64 = 20.0;
/// Gray level of an occluder when none is given.
pub const DEFAULT_OCCLUDER_GRAY: f32 = 0.25;

/// `[start]`, `[target]`: a world pose (x right, z forward, φ in degrees; method §2).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSection {
    /// x, m.
    pub x: f64,
    /// z, m.
    pub z: f64,
    /// φ, degrees.
    pub phi_deg: f64,
}

impl From<PoseSection> for Pose {
    fn from(p: PoseSection) -> Pose {
        Pose::from_degrees(p.x, p.z, p.phi_deg)
    }
}

/// Checks of a pose given as `key`.
pub(crate) fn check_pose(c: &Check, key: &str, p: &Pose) -> Result<(), super::ScenarioError> {
    c.finite(&format!("{key}.x"), p.x)?;
    c.finite(&format!("{key}.z"), p.z)?;
    c.finite(&format!("{key}.phi_deg"), p.phi)
}

/// `[camera]`: the true camera (640×480, 6 mm at 7.5 µm ⇒ αx = 800 px, principal point at
/// the centre, no distortion), or a calibration file's.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraSection {
    /// A calibration file (ROS, OpenCV, Kalibr YAML; relative to the scenario file) that gives
    /// the size, K and distortion; the other keys but `pixel_pitch_um` are then not given.
    pub file: Option<String>,
    /// Image width, px.
    pub width: u32,
    /// Image height, px.
    pub height: u32,
    /// Focal length, mm (with `pixel_pitch_um`); or give `alpha_x`.
    pub focal_mm: Option<f64>,
    /// Pixel pitch, µm.
    pub pixel_pitch_um: f64,
    /// αx, px.
    pub alpha_x: Option<f64>,
    /// αy, px (default αx).
    pub alpha_y: Option<f64>,
    /// Principal point x0, px (default the centre).
    pub x0: Option<f64>,
    /// Principal point y0, px (default the centre).
    pub y0: Option<f64>,
    /// Lens distortion model: "none" (default), "plumb_bob", "equidistant".
    pub distortion_model: Option<String>,
    /// Its coefficients: plumb_bob k1, k2, p1, p2[, k3]; equidistant k1…k4.
    pub distortion: Option<Vec<f64>>,
}

impl Default for CameraSection {
    fn default() -> Self {
        CameraSection {
            file: None,
            width: 640,
            height: 480,
            focal_mm: None,
            pixel_pitch_um: DEFAULT_PIXEL_PITCH_UM,
            alpha_x: None,
            alpha_y: None,
            x0: None,
            y0: None,
            distortion_model: None,
            distortion: None,
        }
    }
}

/// The distortion of a section's `distortion_model` and `distortion` keys (`prefix` names the
/// section in errors); `None` where neither is given.
fn distortion_keys(
    c: &Check,
    prefix: &str,
    model: &Option<String>,
    coefficients: &Option<Vec<f64>>,
) -> Result<Option<Distortion>, super::ScenarioError> {
    match (model, coefficients) {
        (None, None) => Ok(None),
        (None, Some(_)) => Err(c.invalid(
            &format!("{prefix}.distortion"),
            format!(
                "give {prefix}.distortion_model (plumb_bob or equidistant) with the coefficients"
            ),
        )),
        (Some(m), d) => Distortion::from_model(m, d.as_deref().unwrap_or(&[]))
            .map(Some)
            .map_err(|e| c.invalid(&format!("{prefix}.distortion_model"), e.to_string())),
    }
}

impl CameraSection {
    /// The camera model.
    pub(crate) fn resolve(&self, c: &Check) -> Result<Camera, super::ScenarioError> {
        if let Some(file) = &self.file {
            return self.calibration_file(c, file);
        }
        if self.alpha_x.is_some() && self.focal_mm.is_some() {
            return Err(c.invalid(
                "camera.alpha_x",
                "give either camera.focal_mm (with camera.pixel_pitch_um) or camera.alpha_x, not both",
            ));
        }
        let alpha_x = self.alpha_x.unwrap_or_else(|| {
            Camera::alpha_from_focal(
                self.focal_mm.unwrap_or(DEFAULT_FOCAL_MM),
                self.pixel_pitch_um,
            )
        });
        Ok(Camera {
            width: self.width,
            height: self.height,
            alpha_x,
            alpha_y: self.alpha_y.unwrap_or(alpha_x),
            x0: self.x0.unwrap_or(f64::from(self.width) / 2.0),
            y0: self.y0.unwrap_or(f64::from(self.height) / 2.0),
            distortion: distortion_keys(c, "camera", &self.distortion_model, &self.distortion)?
                .unwrap_or_default(),
        })
    }

    /// The camera of `[camera] file`, taken relative to the scenario's folder.
    fn calibration_file(&self, c: &Check, file: &str) -> Result<Camera, super::ScenarioError> {
        let d = CameraSection::default();
        let also_given = [
            ("width", self.width != d.width),
            ("height", self.height != d.height),
            ("focal_mm", self.focal_mm.is_some()),
            ("alpha_x", self.alpha_x.is_some()),
            ("alpha_y", self.alpha_y.is_some()),
            ("x0", self.x0.is_some()),
            ("y0", self.y0.is_some()),
            ("distortion_model", self.distortion_model.is_some()),
            ("distortion", self.distortion.is_some()),
        ];
        if let Some((key, _)) = also_given.iter().find(|(_, given)| *given) {
            return Err(c.invalid(
                &format!("camera.{key}"),
                "the calibration file camera.file gives the camera; leave this key out",
            ));
        }
        let base = Path::new(c.source_name).parent().unwrap_or(Path::new(""));
        crate::calibration::load(&base.join(file))
            .map_err(|e| c.invalid("camera.file", e.to_string()))
    }
}

/// Checks of the true camera and its pixel pitch.
pub(crate) fn check_camera(
    c: &Check,
    cam: &Camera,
    pixel_pitch_um: f64,
) -> Result<(), super::ScenarioError> {
    c.positive("camera.width", f64::from(cam.width))?;
    c.positive("camera.height", f64::from(cam.height))?;
    let (w, h) = (u64::from(cam.width), u64::from(cam.height));
    let (max_side, max_pixels) = (
        crate::vision::image::MAX_SIDE,
        crate::vision::image::MAX_PIXELS,
    );
    if cam.width > max_side || cam.height > max_side || w * h > max_pixels {
        return Err(c.invalid(
            "camera.width",
            format!("{w}×{h} pixels is larger than the front end takes (at most {max_side} a side and {max_pixels} pixels in all)"),
        ));
    }
    c.positive_finite("camera.alpha_x", cam.alpha_x)?;
    c.positive_finite("camera.alpha_y", cam.alpha_y)?;
    c.finite("camera.x0", cam.x0)?;
    c.finite("camera.y0", cam.y0)?;
    c.positive_finite("camera.pixel_pitch_um", pixel_pitch_um)
}

/// `[plane]`: the true scene plane in the target frame, nᵀX = −d, and the patch of it that must
/// stay in view.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlaneSettings {
    /// Unit normal, nz < 0.
    pub normal: [f64; 3],
    /// Distance d > 0, m.
    pub d: f64,
    /// Width and height in m of the patch centred where the target camera's optical axis meets
    /// the plane.
    pub extent: [f64; 2],
    /// Margin in px that the smooth trajectory keeps between the patch and the image border.
    pub view_margin_px: f64,
}

impl Default for PlaneSettings {
    fn default() -> Self {
        let seed = Plane::seed();
        PlaneSettings {
            normal: seed.normal.into(),
            d: seed.d,
            extent: DEFAULT_PLANE_EXTENT,
            view_margin_px: DEFAULT_VIEW_MARGIN_PX,
        }
    }
}

impl PlaneSettings {
    /// The plane.
    pub fn plane(&self) -> Plane {
        Plane {
            normal: self.normal.into(),
            d: self.d,
        }
    }

    pub(crate) fn check(&self, c: &Check) -> Result<(), super::ScenarioError> {
        for v in self.normal {
            c.finite("plane.normal", v)?;
        }
        c.finite("plane.d", self.d)?;
        c.finite("plane.extent", self.extent[0])?;
        c.finite("plane.extent", self.extent[1])?;
        c.finite("plane.view_margin_px", self.view_margin_px)?;
        let n = self.plane().normal;
        if (n.norm() - 1.0).abs() > 1e-6 {
            return Err(c.invalid(
                "plane.normal",
                format!("must be a unit vector, got |n| = {:.6}", n.norm()),
            ));
        }
        if n.z >= 0.0 {
            return Err(c.invalid(
                "plane.normal",
                format!(
                    "nz must be < 0 (a plane ahead of the target camera, facing it), got nz = {}",
                    n.z
                ),
            ));
        }
        c.positive("plane.d", self.d)?;
        c.positive("plane.extent", self.extent[0].min(self.extent[1]))?;
        c.at_least("plane.view_margin_px", self.view_margin_px, 0.0)
    }
}

/// `[controller]` in its TOML form: what the controller believes, each defaulting to the truth.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    psi_from_homography: Option<bool>,
    psi_rate_window: Option<f64>,
    psi_hold_time: Option<f64>,
    nz: Option<f64>,
    d: Option<f64>,
    focal_mm: Option<f64>,
    alpha_x: Option<f64>,
    x0: Option<f64>,
    y0: Option<f64>,
    distortion_model: Option<String>,
    distortion: Option<Vec<f64>>,
    law: Option<String>,
}

/// Which control law a scenario asks for (`[controller] law`, `--law`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LawChoice {
    /// The homography law on its desired trajectory (method §8).
    Homography,
    /// Image-based servoing on the plane patch's corners (method §21).
    Ibvs,
    /// Position-based servoing from the homography's decomposition (method §21).
    Pbvs,
}

impl LawChoice {
    /// Every choice, in the order of [`LawChoice::NAMES`].
    pub const ALL: [LawChoice; 3] = [LawChoice::Homography, LawChoice::Ibvs, LawChoice::Pbvs];
    /// The names `[controller] law` and `--law` take.
    pub const NAMES: [&'static str; 3] = ["homography", "ibvs", "pbvs"];

    /// The choice of a name, `None` for an unknown one.
    pub fn parse(name: &str) -> Option<LawChoice> {
        Self::NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| Self::ALL[i])
    }

    /// Its name.
    pub fn name(&self) -> &'static str {
        Self::NAMES[Self::ALL.iter().position(|c| c == self).unwrap_or(0)]
    }
}

/// What the controller believes and how it treats ψ (`[controller]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControllerSettings {
    /// The camera the controller assumes (αx, the principal point and the distortion it
    /// corrects keypoints with are its estimates).
    pub camera: Camera,
    /// The controller's estimate of nz.
    pub nz: f64,
    /// The controller's estimate of d, m.
    pub d: f64,
    /// ψ from the homography where the epipoles are undetermined.
    pub psi_from_homography: bool,
    /// Window of the ψ̇ estimate, s (0: the seed's two-point difference).
    pub psi_rate_window: f64,
    /// How long the last ψ stands in for a missing one, s.
    pub psi_hold_time: f64,
    /// The control law.
    pub law: LawChoice,
}

impl ControllerSection {
    /// The settings, with the true camera, its pixel pitch and the true plane as defaults.
    pub(crate) fn resolve(
        &self,
        c: &Check,
        camera: &Camera,
        pixel_pitch_um: f64,
        plane: &Plane,
    ) -> Result<ControllerSettings, super::ScenarioError> {
        if self.alpha_x.is_some() && self.focal_mm.is_some() {
            return Err(c.invalid(
                "controller.alpha_x",
                "give either controller.focal_mm or controller.alpha_x, not both",
            ));
        }
        Ok(ControllerSettings {
            camera: Camera {
                alpha_x: match (self.alpha_x, self.focal_mm) {
                    (Some(a), _) => a,
                    (None, Some(f)) => Camera::alpha_from_focal(f, pixel_pitch_um),
                    (None, None) => camera.alpha_x,
                },
                x0: self.x0.unwrap_or(camera.x0),
                y0: self.y0.unwrap_or(camera.y0),
                distortion: distortion_keys(
                    c,
                    "controller",
                    &self.distortion_model,
                    &self.distortion,
                )?
                .unwrap_or(camera.distortion),
                ..*camera
            },
            nz: self.nz.unwrap_or(plane.normal.z),
            d: self.d.unwrap_or(plane.d),
            psi_from_homography: self.psi_from_homography.unwrap_or(false),
            psi_rate_window: self.psi_rate_window.unwrap_or(0.0),
            psi_hold_time: self.psi_hold_time.unwrap_or(0.0),
            law: match self.law.as_deref() {
                None => LawChoice::Homography,
                Some(name) => LawChoice::parse(name).ok_or_else(|| {
                    c.invalid(
                        "controller.law",
                        format!(
                            "unknown law \"{name}\" (one of {})",
                            LawChoice::NAMES.join(", ")
                        ),
                    )
                })?,
            },
        })
    }
}

impl ControllerSettings {
    pub(crate) fn check(&self, c: &Check) -> Result<(), super::ScenarioError> {
        c.finite("controller.alpha_x", self.camera.alpha_x)?;
        c.finite("controller.x0", self.camera.x0)?;
        c.finite("controller.y0", self.camera.y0)?;
        c.finite("controller.nz", self.nz)?;
        c.finite("controller.d", self.d)?;
        c.at_least("controller.psi_hold_time", self.psi_hold_time, 0.0)?;
        c.at_least("controller.psi_rate_window", self.psi_rate_window, 0.0)?;
        c.positive("controller.alpha_x", self.camera.alpha_x)?;
        c.positive("controller.d", self.d)?;
        if self.nz == 0.0 {
            return Err(c.invalid(
                "controller.nz",
                "must not be 0: the decoupling matrix is singular (det L = −αx h33 nz/d, method §7)",
            ));
        }
        if self.nz > 0.0 {
            return Err(c.invalid(
                "controller.nz",
                format!("must be < 0, got {}: the plane is ahead of the target camera and faces it (nz < 0, method §4); the opposite sign turns the law's h33 loop unstable", self.nz),
            ));
        }
        Ok(())
    }
}

/// `[gains]`: k13, k33 (1, 1).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GainsSection {
    k13: f64,
    k33: f64,
}

impl Default for GainsSection {
    fn default() -> Self {
        let g = Gains::default();
        GainsSection {
            k13: g.k13,
            k33: g.k33,
        }
    }
}

impl From<GainsSection> for Gains {
    fn from(g: GainsSection) -> Gains {
        Gains {
            k13: g.k13,
            k33: g.k33,
        }
    }
}

/// Checks of the gains.
pub(crate) fn check_gains(c: &Check, g: &Gains) -> Result<(), super::ScenarioError> {
    c.finite("gains.k13", g.k13)?;
    c.finite("gains.k33", g.k33)?;
    c.positive("gains.k13", g.k13)?;
    c.positive("gains.k33", g.k33)
}

/// `[trajectory]` in its TOML form.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySection {
    kind: Option<String>,
    gamma: Option<f64>,
    keep_view: Option<bool>,
    timing: Option<String>,
    t1: Option<f64>,
    t2: Option<f64>,
}

/// The desired trajectory (`[trajectory]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySettings {
    /// Which family (`kind`: "seed" or "smooth", with `gamma`).
    pub kind: TrajectoryKind,
    /// Whether the smooth trajectory chooses γ to keep the plane patch in view.
    pub keep_view: bool,
    /// How the smooth trajectory is timed (`timing`: "limits" or "fixed"); `None`: from the
    /// limits where they are enforced, else fixed.
    pub timing: Option<Timing>,
    /// T1, s.
    pub t1: f64,
    /// T2, s.
    pub t2: f64,
}

impl TrajectorySection {
    /// Whether the file asks for the smooth trajectory (the limits and switching default on
    /// with it).
    pub(crate) fn is_smooth(&self) -> bool {
        self.kind.as_deref() == Some("smooth")
    }

    /// The first of `t1`, `t2` the file sets, if any.
    pub(crate) fn set_time(&self) -> Option<&'static str> {
        match (self.t1, self.t2) {
            (Some(_), _) => Some("trajectory.t1"),
            (None, Some(_)) => Some("trajectory.t2"),
            (None, None) => None,
        }
    }

    pub(crate) fn resolve(&self, c: &Check) -> Result<TrajectorySettings, super::ScenarioError> {
        let kind = match (self.kind.as_deref(), self.gamma) {
            (None | Some("seed"), None) => TrajectoryKind::Seed,
            (None | Some("seed"), Some(_)) => {
                return Err(c.invalid("trajectory.gamma", "applies to kind = \"smooth\" only"))
            }
            (Some("smooth"), g) => TrajectoryKind::Smooth {
                gamma: g.unwrap_or(1.0),
            },
            (Some(other), _) => {
                return Err(c.invalid(
                    "trajectory.kind",
                    format!("unknown trajectory '{other}' (\"seed\" or \"smooth\")"),
                ))
            }
        };
        let timing = match self.timing.as_deref() {
            None => None,
            Some(_) if kind == TrajectoryKind::Seed => {
                return Err(c.invalid("trajectory.timing", "applies to kind = \"smooth\" only"))
            }
            Some("limits") => Some(Timing::Limits),
            Some("fixed") => Some(Timing::Fixed),
            Some(other) => {
                return Err(c.invalid(
                    "trajectory.timing",
                    format!("unknown timing '{other}' (\"limits\" or \"fixed\")"),
                ))
            }
        };
        Ok(TrajectorySettings {
            kind,
            keep_view: self.keep_view.unwrap_or(true),
            timing,
            t1: self.t1.unwrap_or(40.0),
            t2: self.t2.unwrap_or(80.0),
        })
    }
}

impl TrajectorySettings {
    pub(crate) fn check(&self, c: &Check) -> Result<(), super::ScenarioError> {
        c.finite("trajectory.t1", self.t1)?;
        c.finite("trajectory.t2", self.t2)?;
        c.positive("trajectory.t1", self.t1)?;
        if let TrajectoryKind::Smooth { gamma } = self.kind {
            c.positive_finite("trajectory.gamma", gamma)?;
        }
        if self.t1 >= self.t2 {
            return Err(c.invalid(
                "trajectory.t1",
                format!(
                    "must be less than trajectory.t2 (got T1 = {} s, T2 = {} s)",
                    self.t1, self.t2
                ),
            ));
        }
        Ok(())
    }
}

/// `[limits]` in its TOML form (degrees); on by default with the smooth trajectory only.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LimitsSection {
    enabled: Option<bool>,
    v_max: f64,
    omega_max_dps: f64,
    a_max: f64,
    alpha_max_dps2: f64,
}

impl Default for LimitsSection {
    fn default() -> Self {
        let d = Limits::default();
        LimitsSection {
            enabled: None,
            v_max: d.v_max,
            omega_max_dps: d.omega_max.to_degrees(),
            a_max: d.a_max,
            alpha_max_dps2: d.alpha_max.to_degrees(),
        }
    }
}

impl LimitsSection {
    pub(crate) fn resolve(&self, smooth: bool) -> Option<Limits> {
        let d = Limits::default();
        let dflt = LimitsSection::default();
        // A key left at its default keeps the default's exact value (no round trip through degrees).
        let rad = |v: f64, dv: f64, r: f64| if v == dv { r } else { v.to_radians() };
        self.enabled.unwrap_or(smooth).then(|| Limits {
            v_max: self.v_max,
            omega_max: rad(self.omega_max_dps, dflt.omega_max_dps, d.omega_max),
            a_max: self.a_max,
            alpha_max: rad(self.alpha_max_dps2, dflt.alpha_max_dps2, d.alpha_max),
        })
    }
}

/// Checks of the robot's limits.
pub(crate) fn check_limits(c: &Check, l: &Limits) -> Result<(), super::ScenarioError> {
    c.positive_finite("limits.v_max", l.v_max)?;
    c.positive_finite("limits.omega_max_dps", l.omega_max)?;
    c.positive_finite("limits.a_max", l.a_max)?;
    c.positive_finite("limits.alpha_max_dps2", l.alpha_max)
}

/// `[switching]` in its TOML form; on by default with the smooth trajectory only.
#[derive(Debug, Clone, Copy, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwitchingSection {
    enabled: Option<bool>,
    margin_off_px: Option<f64>,
    margin_on_px: Option<f64>,
    dwell_s: Option<f64>,
    nz_over_d_min: Option<f64>,
    v_cruise: Option<f64>,
    k_epipole: Option<f64>,
    gamma_epipole: Option<f64>,
}

impl SwitchingSection {
    pub(crate) fn resolve(
        &self,
        c: &Check,
        smooth: bool,
    ) -> Result<Option<SwitchConfig>, super::ScenarioError> {
        let d = SwitchConfig::default();
        let any_key = [
            self.margin_off_px,
            self.margin_on_px,
            self.dwell_s,
            self.nz_over_d_min,
            self.v_cruise,
            self.k_epipole,
            self.gamma_epipole,
        ]
        .iter()
        .any(Option::is_some);
        let enabled = self.enabled.unwrap_or(smooth);
        if any_key && !enabled {
            return Err(c.invalid(
                "switching.enabled",
                "the [switching] keys apply only with switching on (enabled = true, the default with kind = \"smooth\")",
            ));
        }
        Ok(enabled.then(|| SwitchConfig {
            margin_off: self.margin_off_px.unwrap_or(d.margin_off),
            margin_on: self.margin_on_px.unwrap_or(d.margin_on),
            dwell: self.dwell_s.unwrap_or(d.dwell),
            nz_over_d_min: self.nz_over_d_min.unwrap_or(d.nz_over_d_min),
            v_cruise: self.v_cruise.unwrap_or(d.v_cruise),
            k_epipole: self.k_epipole.unwrap_or(d.k_epipole),
            gamma_epipole: self.gamma_epipole.unwrap_or(d.gamma_epipole),
        }))
    }
}

/// Checks of the switching rule (it needs the smooth trajectory).
pub(crate) fn check_switching(
    c: &Check,
    w: &SwitchConfig,
    kind: &TrajectoryKind,
) -> Result<(), super::ScenarioError> {
    if !matches!(kind, TrajectoryKind::Smooth { .. }) {
        return Err(c.invalid(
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
        c.at_least(key, v, 0.0)?;
    }
    c.positive_finite("switching.k_epipole", w.k_epipole)?;
    c.positive_finite("switching.gamma_epipole", w.gamma_epipole)?;
    if w.margin_on < w.margin_off {
        return Err(c.invalid(
            "switching.margin_on_px",
            format!(
                "must be at least switching.margin_off_px (the hysteresis band), got {} < {}",
                w.margin_on, w.margin_off
            ),
        ));
    }
    Ok(())
}

/// `[simulation]` in its TOML form: the seed's timing, the control period defaulting to dt,
/// the arrival tolerance (1 cm, 0.1°, held for 3 s).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimulationSection {
    duration: f64,
    dt: Option<f64>,
    control_period: Option<f64>,
    hold_time: f64,
    end_on_stop: bool,
    arrival_position_m: f64,
    arrival_heading_deg: f64,
    settle_time: f64,
    latency: f64,
}

impl Default for SimulationSection {
    fn default() -> Self {
        let s = SimParams::seed();
        SimulationSection {
            duration: s.duration,
            dt: None,
            control_period: None,
            hold_time: s.hold_time,
            end_on_stop: s.end_on_stop,
            arrival_position_m: s.arrival.position_m,
            arrival_heading_deg: s.arrival.heading_rad.to_degrees(),
            settle_time: s.arrival.settle_s,
            latency: s.latency,
        }
    }
}

impl From<SimulationSection> for SimParams {
    fn from(f: SimulationSection) -> SimParams {
        let s = SimParams::seed();
        SimParams {
            duration: f.duration,
            dt: f.dt.unwrap_or(s.dt),
            control_period: f.control_period.or(f.dt).unwrap_or(s.control_period),
            hold_time: f.hold_time,
            end_on_stop: f.end_on_stop,
            arrival: crate::sim::Arrival {
                position_m: f.arrival_position_m,
                heading_rad: f.arrival_heading_deg.to_radians(),
                settle_s: f.settle_time,
            },
            latency: f.latency,
        }
    }
}

/// Longest vision latency a run may have, s.
pub const MAX_LATENCY_S: f64 = 5.0;

/// Most integration steps a run may have (guards memory and time against a mistyped step).
pub const MAX_STEPS: f64 = 1e7;

/// Checks of the timing.
pub(crate) fn check_simulation(c: &Check, s: &SimParams) -> Result<(), super::ScenarioError> {
    c.finite("simulation.duration", s.duration)?;
    c.finite("simulation.dt", s.dt)?;
    c.finite("simulation.control_period", s.control_period)?;
    c.at_least("simulation.hold_time", s.hold_time, 0.0)?;
    c.positive_finite("simulation.arrival_position_m", s.arrival.position_m)?;
    c.positive_finite(
        "simulation.arrival_heading_deg",
        s.arrival.heading_rad.to_degrees(),
    )?;
    c.finite("simulation.settle_time", s.arrival.settle_s)?;
    c.at_least("simulation.settle_time", s.arrival.settle_s, 0.0)?;
    c.finite("simulation.latency", s.latency)?;
    c.at_least("simulation.latency", s.latency, 0.0)?;
    if s.latency > MAX_LATENCY_S {
        return Err(c.invalid(
            "simulation.latency",
            format!("at most {MAX_LATENCY_S} s, got {} s", s.latency),
        ));
    }
    c.positive("simulation.duration", s.duration)?;
    c.positive("simulation.dt", s.dt)?;
    c.positive("simulation.control_period", s.control_period)?;
    if s.dt > s.duration {
        return Err(c.invalid(
            "simulation.dt",
            format!("must not exceed simulation.duration ({} s)", s.duration),
        ));
    }
    if s.duration / s.dt > MAX_STEPS {
        return Err(c.invalid(
            "simulation.dt",
            format!(
                "gives {:.0} steps over simulation.duration, more than the limit of {MAX_STEPS:.0}",
                s.duration / s.dt
            ),
        ));
    }
    let periods = s.latency / s.control_period;
    if (periods - periods.round()).abs() > 1e-6 * periods.max(1.0) {
        return Err(c.invalid(
            "simulation.latency",
            format!(
                "must be a whole multiple of simulation.control_period = {} s, got {} s",
                s.control_period, s.latency
            ),
        ));
    }
    let ratio = s.control_period / s.dt;
    if ratio < 1.0 - 1e-9 || (ratio - ratio.round()).abs() > 1e-6 * ratio {
        return Err(c.invalid(
            "simulation.control_period",
            format!(
                "must be a whole multiple of simulation.dt = {} s, got {} s",
                s.dt, s.control_period
            ),
        ));
    }
    Ok(())
}

/// `[filter]` in its TOML form (degrees): what the controller is given (method §19).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterSection {
    enabled: bool,
    predict: bool,
    h13_px: f64,
    h33: f64,
    psi_deg: f64,
    drift_h13_px: f64,
    drift_h33: f64,
    drift_psi_deg: f64,
    gate: f64,
    gate_reset_s: f64,
}

impl Default for FilterSection {
    fn default() -> Self {
        let e = EstimatorConfig::default();
        let n = FilterNoise::default();
        FilterSection {
            enabled: e.filter.is_some(),
            predict: e.predict,
            h13_px: n.h13_px,
            h33: n.h33,
            psi_deg: n.psi.to_degrees(),
            drift_h13_px: n.drift_h13_px,
            drift_h33: n.drift_h33,
            drift_psi_deg: n.drift_psi.to_degrees(),
            gate: n.gate,
            gate_reset_s: n.gate_reset_s,
        }
    }
}

impl FilterSection {
    /// The estimator's configuration, its values checked.
    pub(crate) fn resolve(&self, c: &Check) -> Result<EstimatorConfig, super::ScenarioError> {
        for (key, v) in [
            ("filter.h13_px", self.h13_px),
            ("filter.h33", self.h33),
            ("filter.psi_deg", self.psi_deg),
        ] {
            c.positive_finite(key, v)?;
        }
        for (key, v) in [
            ("filter.drift_h13_px", self.drift_h13_px),
            ("filter.drift_h33", self.drift_h33),
            ("filter.drift_psi_deg", self.drift_psi_deg),
            ("filter.gate", self.gate),
            ("filter.gate_reset_s", self.gate_reset_s),
        ] {
            c.finite(key, v)?;
            c.at_least(key, v, 0.0)?;
        }
        Ok(EstimatorConfig {
            predict: self.predict,
            filter: self.enabled.then(|| FilterNoise {
                h13_px: self.h13_px,
                h33: self.h33,
                psi: self.psi_deg.to_radians(),
                drift_h13_px: self.drift_h13_px,
                drift_h33: self.drift_h33,
                drift_psi: self.drift_psi_deg.to_radians(),
                gate: self.gate,
                gate_reset_s: self.gate_reset_s,
            }),
        })
    }
}

/// `[noise]`: white Gaussian noise on h13 and h33 (σ = 0: none; seed 1).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoiseSettings {
    /// σ, the same on h13 and h33.
    pub sigma: f64,
    /// Seed of the noise generator.
    pub seed: u64,
}

impl Default for NoiseSettings {
    fn default() -> Self {
        NoiseSettings {
            sigma: 0.0,
            seed: 1,
        }
    }
}

impl NoiseSettings {
    pub(crate) fn check(&self, c: &Check) -> Result<(), super::ScenarioError> {
        c.at_least("noise.sigma", self.sigma, 0.0)
    }
}

/// An occluding quad in the current images (`[servo.occluder]`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OccluderSettings {
    /// Corners in world coordinates, m.
    pub corners: [[f64; 3]; 4],
    /// Gray level in [0, 1].
    #[serde(default = "default_occluder_gray")]
    pub gray: f32,
    /// First time shown, s.
    pub from: f64,
    /// Last time shown, s.
    pub to: f64,
}

fn default_occluder_gray() -> f32 {
    DEFAULT_OCCLUDER_GRAY
}

impl OccluderSettings {
    /// The gray quad over the left half of the wall from 10 s to 14 s (`homing servo --occluder`).
    pub fn left_half_of_the_wall() -> Self {
        OccluderSettings {
            corners: [
                [-7.5, -3.0, 9.9],
                [0.0, -3.0, 9.9],
                [0.0, 2.0, 9.9],
                [-7.5, 2.0, 9.9],
            ],
            gray: DEFAULT_OCCLUDER_GRAY,
            from: 10.0,
            to: 14.0,
        }
    }
}

/// `[servo]`: the image-based loop's world, the rendering of the current images, the front end
/// and the planar-motion check of the homography.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ServoSettings {
    /// World file (relative to the scenario file; `"default"` or absent: the embedded world).
    pub world: Option<PathBuf>,
    /// Multisampling per axis: coverage samples a pixel (the renderer's `supersampling`).
    pub supersampling: usize,
    /// σ of the sensor noise in the current images, as a fraction of the full gray range.
    pub noise_sigma: f32,
    /// Photometric gain of the current images against the target image.
    pub gain: f32,
    /// Photometric offset, a fraction of the full gray range.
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
    /// An occluder.
    pub occluder: Option<OccluderSettings>,
    /// Faults of the camera (`[servo.faults]`).
    pub faults: FaultSettings,
    /// Refine each frame's homography from its inliers' image patches (method §5, item 5;
    /// `homing servo --photometric`): more accurate, at a few ms a frame. Not with a lens
    /// model (the keypoints are undistorted, the patches are not).
    pub photometric: bool,
    /// Remember the target keypoints a frame shows off the plane and leave them out of the
    /// homography from then on (`FrontEndParams::plane_memory`; off with `homing servo
    /// --no-plane-memory`): near the goal the parallax of points off the plane falls under the
    /// homography's threshold and they would pull it off the plane. On by default.
    pub plane_memory: bool,
    /// The epipoles from the homography and the parallax where the median parallax of F's
    /// inliers off the plane is at least this many pixels (`FrontEndParams::plane_parallax_px`,
    /// method §6); absent (the default): from the 8-point F.
    pub plane_parallax_px: Option<f64>,
    /// A frame with fewer keypoints than this is detected again with the first octave doubled
    /// (`SiftParams::double_below`, 200 by default): four to five times the features' time on
    /// such frames. 0 never doubles it, for a frame time that does not depend on the view.
    pub double_below: usize,
}

/// A sudden change of exposure: from `at` seconds on, the images are `gain` times as bright.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExposureStep {
    /// Time of the change, s.
    pub at: f64,
    /// Gain from then on.
    pub gain: f32,
}

/// Faults of the simulated camera (`[servo.faults]`), each in a time window [from, to] in s:
/// none by default.
#[derive(Debug, Clone, Copy, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultSettings {
    /// No frame arrives.
    pub dropped: Option<[f64; 2]>,
    /// The camera repeats the frame it took at the window's start (with its time stamp).
    pub frozen: Option<[f64; 2]>,
    /// The frames are noise.
    pub corrupted: Option<[f64; 2]>,
    /// Every frame arrives this many control periods late.
    pub late_frames: usize,
    /// A sudden change of exposure.
    pub exposure: Option<ExposureStep>,
    /// Seed of the corrupted frames.
    pub seed: u64,
}

impl FaultSettings {
    pub(crate) fn check(&self, c: &Check) -> Result<(), super::ScenarioError> {
        for (key, w) in [
            ("servo.faults.dropped", self.dropped),
            ("servo.faults.frozen", self.frozen),
            ("servo.faults.corrupted", self.corrupted),
        ] {
            if let Some([a, b]) = w {
                if !(a.is_finite() && b.is_finite() && a <= b) {
                    return Err(c.invalid(
                        key,
                        format!("must be a window [from, to] of finite times with from ≤ to, got [{a}, {b}]"),
                    ));
                }
            }
        }
        if self.late_frames > 100 {
            return Err(c.invalid(
                "servo.faults.late_frames",
                format!("at most 100 control periods, got {}", self.late_frames),
            ));
        }
        if let Some(e) = self.exposure {
            c.finite("servo.faults.exposure.at", e.at)?;
            c.positive_finite("servo.faults.exposure.gain", f64::from(e.gain))?;
        }
        Ok(())
    }
}

impl Default for ServoSettings {
    fn default() -> Self {
        let check = crate::measurement::PlanarMotionCheck::default();
        ServoSettings {
            world: None,
            supersampling: DEFAULT_SUPERSAMPLING,
            noise_sigma: 0.0,
            gain: 1.0,
            offset: 0.0,
            ratio: MatchParams::default().ratio,
            threshold_px: 1.5,
            seed: 1,
            max_h21: check.max_h21,
            max_h23_px: check.max_h23_px,
            occluder: None,
            faults: FaultSettings::default(),
            photometric: false,
            plane_memory: crate::vision::FrontEndParams::default().plane_memory,
            plane_parallax_px: crate::vision::FrontEndParams::default().plane_parallax_px,
            double_below: crate::vision::SiftParams::default().double_below,
        }
    }
}

impl ServoSettings {
    /// The front end's parameters these settings give (seed, Lowe's ratio, inlier threshold).
    pub fn front_end(&self) -> crate::vision::FrontEndParams {
        let mut params = crate::vision::FrontEndParams::default().with_seed(self.seed);
        params.matching.ratio = self.ratio;
        params.homography.threshold_px = self.threshold_px;
        params.sift.double_below = self.double_below;
        params.photometric = self
            .photometric
            .then(crate::vision::refine::PhotometricParams::default);
        params.plane_memory = self.plane_memory;
        params.plane_parallax_px = self.plane_parallax_px;
        params
    }

    /// The planar-motion check of the measured homography.
    pub fn planar_motion_check(&self) -> crate::measurement::PlanarMotionCheck {
        crate::measurement::PlanarMotionCheck {
            max_h21: self.max_h21,
            max_h23_px: self.max_h23_px,
        }
    }

    /// The world path taken relative to the scenario file's folder.
    pub(crate) fn relative_to(mut self, source_name: &str) -> Self {
        let base = Path::new(source_name)
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        self.world = self
            .world
            .filter(|w| w.as_os_str() != "default")
            .map(|w| base.join(w));
        self
    }

    pub(crate) fn check(&self, c: &Check) -> Result<(), super::ScenarioError> {
        check_supersampling(self.supersampling)
            .map_err(|cause| c.invalid("servo.supersampling", cause))?;
        for (key, x) in [
            ("servo.noise_sigma", self.noise_sigma),
            ("servo.gain", self.gain),
            ("servo.offset", self.offset),
        ] {
            c.finite(key, f64::from(x))?;
        }
        c.at_least("servo.noise_sigma", f64::from(self.noise_sigma), 0.0)?;
        c.positive("servo.gain", f64::from(self.gain))?;
        check_ratio(self.ratio).map_err(|cause| c.invalid("servo.ratio", cause))?;
        check_threshold(self.threshold_px)
            .map_err(|cause| c.invalid("servo.threshold_px", cause))?;
        if let Some(px) = self.plane_parallax_px {
            c.positive_finite("servo.plane_parallax_px", px)?;
        }
        self.faults.check(c)?;
        c.positive("servo.max_h21", self.max_h21)?;
        c.positive("servo.max_h23_px", self.max_h23_px)?;
        if let Some(o) = &self.occluder {
            if o.corners.iter().flatten().any(|x| !x.is_finite())
                || !o.from.is_finite()
                || !o.to.is_finite()
            {
                return Err(c.invalid("servo.occluder", "corners and times must be finite numbers"));
            }
            if o.from > o.to {
                return Err(c.invalid(
                    "servo.occluder.from",
                    format!("must not exceed servo.occluder.to ({} > {})", o.from, o.to),
                ));
            }
            if !(0.0..=1.0).contains(&o.gray) {
                return Err(c.invalid(
                    "servo.occluder.gray",
                    format!("must be in [0, 1], got {}", o.gray),
                ));
            }
        }
        Ok(())
    }
}

/// The check of a supersampling factor, shared by the scenario and the command line.
pub fn check_supersampling(n: usize) -> Result<(), String> {
    if n == 0 || n > MAX_SUPERSAMPLING {
        return Err(format!("must be 1 to {MAX_SUPERSAMPLING}, got {n}"));
    }
    Ok(())
}

/// The check of Lowe's ratio, shared by the scenario and the command line.
pub fn check_ratio(r: f32) -> Result<(), String> {
    if !(r > 0.0 && r <= 1.0) {
        return Err(format!("must be in (0, 1], got {r}"));
    }
    Ok(())
}

/// The check of a homography inlier threshold in pixels, shared by the scenario and the
/// command line.
pub fn check_threshold(px: f64) -> Result<(), String> {
    if !(px > 0.0 && px.is_finite()) {
        return Err(format!("must be a finite number > 0, got {px}"));
    }
    Ok(())
}

/// `[pbvs]`: the gains of PBVS's polar law (method §21).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PbvsSection {
    gamma: f64,
    k: f64,
    h: f64,
}

impl Default for PbvsSection {
    fn default() -> Self {
        let g = PbvsGains::default();
        PbvsSection {
            gamma: g.gamma,
            k: g.k,
            h: g.h,
        }
    }
}

impl PbvsSection {
    /// The gains, each checked positive and finite.
    pub(crate) fn resolve(&self, c: &Check) -> Result<PbvsGains, super::ScenarioError> {
        c.positive_finite("pbvs.gamma", self.gamma)?;
        c.positive_finite("pbvs.k", self.k)?;
        c.positive_finite("pbvs.h", self.h)?;
        Ok(PbvsGains {
            gamma: self.gamma,
            k: self.k,
            h: self.h,
        })
    }
}

/// `[ibvs]`: the parameters of IBVS's law (method §21).
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IbvsSection {
    gain: f64,
    damping: f64,
    interaction: String,
    offset_m: f64,
}

/// The names `ibvs.interaction` takes, in the order of [`INTERACTIONS`].
const INTERACTION_NAMES: [&str; 3] = ["current", "desired", "mean"];
/// The interactions named by [`INTERACTION_NAMES`].
const INTERACTIONS: [Interaction; 3] = [
    Interaction::Current,
    Interaction::Desired,
    Interaction::Mean,
];

impl Default for IbvsSection {
    fn default() -> Self {
        let p = IbvsParams::default();
        IbvsSection {
            gain: p.gain,
            damping: p.damping,
            interaction: INTERACTION_NAMES[INTERACTIONS
                .iter()
                .position(|i| *i == p.interaction)
                .unwrap_or(0)]
            .to_string(),
            offset_m: p.offset,
        }
    }
}

impl IbvsSection {
    /// The parameters, checked.
    pub(crate) fn resolve(&self, c: &Check) -> Result<IbvsParams, super::ScenarioError> {
        c.positive_finite("ibvs.gain", self.gain)?;
        c.finite("ibvs.damping", self.damping)?;
        c.at_least("ibvs.damping", self.damping, 0.0)?;
        c.finite("ibvs.offset_m", self.offset_m)?;
        let interaction = INTERACTION_NAMES
            .iter()
            .position(|n| *n == self.interaction)
            .map(|i| INTERACTIONS[i])
            .ok_or_else(|| {
                c.invalid(
                    "ibvs.interaction",
                    format!(
                        "unknown interaction \"{}\" (one of {})",
                        self.interaction,
                        INTERACTION_NAMES.join(", ")
                    ),
                )
            })?;
        Ok(IbvsParams {
            gain: self.gain,
            damping: self.damping,
            interaction,
            offset: self.offset_m,
        })
    }
}
