//! `homing match` and `homing features`: the vision front end on image files.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use homing::vision::draw::{keypoints_picture, matches_picture};
use homing::vision::pipeline::{timed_features, Timing};
use homing::vision::refine::PhotometricOutcome;
use homing::vision::undistort::undistort_features;
use homing::vision::{estimate_pair, FrontEndParams, FundamentalState, GrayImage};

use super::{DetectArgs, Failure, VisionArgs};

/// Exit code when the images are fine but no estimate can be made (too few keypoints, matches
/// or inliers).
pub const EXIT_NO_ESTIMATE: u8 = 4;

/// How a vision command failed.
pub enum VisionFailure {
    /// Bad input: a missing, unreadable or unsuitable file, or a bad option (exit 2).
    BadInput(String),
    /// No estimate possible (exit 4).
    NoEstimate(String),
    /// Anything else (exit 1).
    Other(anyhow::Error),
}

/// Options shared by `match` and `features`.
pub struct VisionOptions {
    /// Lowe's ratio.
    pub ratio: f32,
    /// Inlier threshold of the homography, px.
    pub threshold: f64,
    /// Random seed of the robust estimators.
    pub seed: u64,
    /// Mutual nearest-neighbour check.
    pub mutual: bool,
    /// Doubled first octave.
    pub upsample: bool,
    /// Rounds of guided matching for the homography.
    pub guided: bool,
    /// Photometric refinement of the homography from its inliers' patches.
    pub photometric: bool,
    /// The camera's calibration file (`--camera`): keypoints are undistorted before
    /// estimation, and the images must be of its size.
    pub camera: Option<PathBuf>,
}

impl Default for VisionOptions {
    /// The front end's defaults ([`FrontEndParams::default`]), no calibration file.
    fn default() -> Self {
        let p = FrontEndParams::default();
        VisionOptions {
            ratio: p.matching.ratio,
            threshold: p.homography.threshold_px,
            seed: p.homography.seed,
            mutual: p.matching.mutual,
            upsample: p.sift.scale_space.upsample,
            guided: p.guided.is_some(),
            photometric: p.photometric.is_some(),
            camera: None,
        }
    }
}

impl VisionOptions {
    fn params(&self) -> Result<FrontEndParams, VisionFailure> {
        use homing::scenario::sections::{check_ratio, check_threshold};
        check_ratio(self.ratio)
            .map_err(|e| VisionFailure::BadInput(format!("--ratio {}: {e}", self.ratio)))?;
        check_threshold(self.threshold).map_err(|e| {
            VisionFailure::BadInput(format!("--threshold {} px: {e}", self.threshold))
        })?;
        let mut p = FrontEndParams::default().with_seed(self.seed);
        p.matching.ratio = self.ratio;
        p.matching.mutual = self.mutual;
        p.homography.threshold_px = self.threshold;
        p.sift.scale_space.upsample = self.upsample;
        if !self.guided {
            p.guided = None;
        }
        if self.photometric && self.camera.is_some() {
            return Err(VisionFailure::BadInput(
                "--photometric with --camera: the patches are in the lens's image and the homography in the ideal one, so the refinement does not apply; drop one of the two".into(),
            ));
        }
        if self.photometric {
            p.photometric = Some(homing::vision::refine::PhotometricParams::default());
        }
        Ok(p)
    }
}

/// The camera of `--camera`, checked against the images' size.
fn calibration(
    opts: &VisionOptions,
    width: usize,
    height: usize,
) -> Result<Option<homing::Camera>, VisionFailure> {
    let Some(path) = &opts.camera else {
        return Ok(None);
    };
    let c = homing::calibration::load(path)
        .map_err(|e| VisionFailure::BadInput(format!("--camera: {e}")))?;
    if (width, height) != (c.width as usize, c.height as usize) {
        return Err(VisionFailure::BadInput(format!(
            "--camera '{}' is calibrated for {}×{} images, the images are {width}×{height}",
            path.display(),
            c.width,
            c.height,
        )));
    }
    Ok(Some(c))
}

fn load(path: &Path) -> Result<GrayImage, VisionFailure> {
    GrayImage::load(path).map_err(|e| VisionFailure::BadInput(e.to_string()))
}

fn out_dir(out: &Option<PathBuf>) -> Result<Option<PathBuf>, VisionFailure> {
    match out {
        Some(d) if d.exists() && !d.is_dir() => Err(VisionFailure::BadInput(format!(
            "--out '{}' exists and is not a folder",
            d.display()
        ))),
        Some(d) => {
            std::fs::create_dir_all(d).map_err(|e| {
                VisionFailure::Other(anyhow::anyhow!("cannot create '{}': {e}", d.display()))
            })?;
            Ok(Some(d.clone()))
        }
        None => Ok(None),
    }
}

fn rows(m: &Matrix3<f64>) -> [[f64; 3]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

fn pixel(e: &Option<Vector3<f64>>) -> Option<[f64; 2]> {
    e.and_then(|e| {
        let (x, y) = (e.x / e.z, e.y / e.z);
        (x.is_finite() && y.is_finite()).then_some([x, y])
    })
}

#[derive(Serialize)]
struct MatchReport {
    image_a: String,
    image_b: String,
    /// The calibration file whose lens model undistorted the keypoints: H, F and the epipoles
    /// are then those of the ideal pinhole images.
    undistorted_with: Option<String>,
    homography: [[f64; 3]; 3],
    homography_inliers: usize,
    homography_rms_px: f64,
    matches: usize,
    guided_matches: usize,
    keypoints: [usize; 2],
    fundamental: Option<[[f64; 3]; 3]>,
    fundamental_inliers: Option<usize>,
    fundamental_state: FundamentalState,
    epipole_a: Option<[f64; 2]>,
    epipole_b: Option<[f64; 2]>,
    /// What the photometric refinement (`--photometric`) did.
    photometric: PhotometricOutcome,
    timing_ms: Timing,
}

/// `homing match A B`.
pub fn match_images(
    a_path: &Path,
    b_path: &Path,
    opts: &VisionOptions,
    json: bool,
    out: &Option<PathBuf>,
) -> Result<(), VisionFailure> {
    let p = opts.params()?;
    let dir = out_dir(out)?;
    let a = load(a_path)?;
    let b = load(b_path)?;
    if (a.width, a.height) != (b.width, b.height) {
        return Err(VisionFailure::BadInput(format!(
            "images '{}' ({}×{}) and '{}' ({}×{}) differ in size: both views must come from the same camera",
            a_path.display(),
            a.width,
            a.height,
            b_path.display(),
            b.width,
            b.height
        )));
    }
    let camera = calibration(opts, a.width, a.height)?;
    let start = std::time::Instant::now();
    let (fa, ta) = timed_features(&a, &p.sift);
    let (fb, tb) = timed_features(&b, &p.sift);
    // With a calibration, the estimate relates the ideal (undistorted) images; the kept
    // keypoints are drawn where they were detected.
    let (fa, fb, ia, ib) = match &camera {
        Some(c) => {
            let (fa, ia) = undistort_features(fa, c);
            let (fb, ib) = undistort_features(fb, c);
            (fa, fb, Some(ia), Some(ib))
        }
        None => (fa, fb, None, None),
    };
    let mut est = estimate_pair(ia.as_ref().unwrap_or(&fa), ib.as_ref().unwrap_or(&fb), &p)
        .map_err(|e| {
            let e = e
                .to_string()
                .replace("image A", &format!("image '{}'", a_path.display()))
                .replace("image B", &format!("image '{}'", b_path.display()));
            VisionFailure::NoEstimate(format!("no estimate between the images: {e}"))
        })?;
    est.timing.features_a = ta;
    est.timing.features_b = tb;
    est.timing.total = start.elapsed().as_secs_f64() * 1e3;
    let report = MatchReport {
        image_a: a_path.display().to_string(),
        image_b: b_path.display().to_string(),
        undistorted_with: opts.camera.as_ref().map(|p| p.display().to_string()),
        homography: rows(&est.homography),
        homography_inliers: est.n_homography_inliers(),
        homography_rms_px: est.homography_rms_px,
        matches: est.matches.len(),
        guided_matches: est.guided.len(),
        keypoints: [fa.len(), fb.len()],
        fundamental: est.fundamental.as_ref().map(rows),
        fundamental_inliers: est
            .fundamental
            .is_some()
            .then(|| est.fundamental_inliers.iter().filter(|&&b| b).count()),
        fundamental_state: est.fundamental_state.clone(),
        epipole_a: pixel(&est.epipole_a),
        epipole_b: pixel(&est.epipole_b),
        photometric: est.photometric.clone(),
        timing_ms: est.timing,
    };
    let text = serde_json::to_string_pretty(&report).map_err(|e| VisionFailure::Other(e.into()))?;
    if let Some(d) = &dir {
        std::fs::write(d.join("match.json"), format!("{text}\n"))
            .map_err(|e| VisionFailure::Other(e.into()))?;
        let (support, inliers) = est.homography_support();
        matches_picture(&a, &b, &fa, &fb, support, inliers)
            .save(&d.join("matches.png"))
            .map_err(VisionFailure::Other)?;
    }
    if json {
        println!("{text}");
    } else {
        println!("keypoints     {} in A, {} in B", fa.len(), fb.len());
        println!("matches       {} by the ratio test", report.matches);
        println!(
            "homography    {} inliers of {} {}, RMS {:.3} px",
            report.homography_inliers,
            est.homography_support().0.len(),
            if est.guided.is_empty() {
                "ratio-test matches"
            } else {
                "guided matches"
            },
            report.homography_rms_px
        );
        println!("              (maps A to B, H[2][2] = 1)");
        for r in report.homography {
            println!(
                "              [{:>14.6e} {:>14.6e} {:>14.6e}]",
                r[0], r[1], r[2]
            );
        }
        match &est.photometric {
            PhotometricOutcome::Off => {}
            PhotometricOutcome::Applied { aligned, points } => {
                println!("photometric   refitted to {aligned} aligned patches of {points} inliers")
            }
            PhotometricOutcome::Declined { reason } => {
                println!("photometric   not applied, the keypoints' estimate is kept: {reason}")
            }
        }
        match &est.fundamental_state {
            FundamentalState::Determined { inliers, off_plane } => {
                println!("fundamental   determined: {inliers} inliers, {off_plane} off the plane");
                if let (Some(ea), Some(eb)) = (report.epipole_a, report.epipole_b) {
                    println!(
                        "epipoles      A ({:.1}, {:.1}) px, B ({:.1}, {:.1}) px",
                        ea[0], ea[1], eb[0], eb[1]
                    );
                }
            }
            FundamentalState::Planar { inliers, off_plane } => println!(
                "fundamental   not determined: the matches are (close to) one plane or a pure rotation ({off_plane} of {inliers} inliers off the plane)"
            ),
            FundamentalState::Failed { reason } => println!("fundamental   not determined: {reason}"),
        }
        let t = report.timing_ms;
        println!(
            "time          features {:.1} + {:.1} ms, matching {:.1} ms, homography {:.1} ms, fundamental {:.1} ms, total {:.1} ms",
            t.features_a, t.features_b, t.matching, t.homography, t.fundamental, t.total
        );
        if let Some(d) = &dir {
            println!("outputs       {}", d.display());
        }
    }
    Ok(())
}

#[derive(Serialize)]
struct KeypointReport {
    x: f32,
    y: f32,
    /// With `--camera`: the keypoint in the ideal (undistorted) image.
    #[serde(skip_serializing_if = "Option::is_none")]
    ideal: Option<[f32; 2]>,
    sigma: f32,
    angle_deg: f32,
    response: f32,
    /// With `--descriptors`.
    #[serde(skip_serializing_if = "Option::is_none")]
    descriptor: Option<Vec<f32>>,
}

/// What `homing features` prints.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Print {
    /// One line.
    Summary,
    /// The keypoints as JSON.
    Json,
    /// The keypoints and their descriptors as JSON.
    JsonWithDescriptors,
}

#[derive(Serialize)]
struct FeaturesReport {
    image: String,
    width: usize,
    height: usize,
    count: usize,
    /// The doubled image's octave (−1) or the input's (0): see `SiftParams::double_below`.
    first_octave: i32,
    time_ms: f64,
    keypoints: Vec<KeypointReport>,
}

/// `homing features IMAGE`.
pub fn detect_features(
    path: &Path,
    opts: &VisionOptions,
    print: Print,
    out: &Option<PathBuf>,
) -> Result<(), VisionFailure> {
    let p = opts.params()?;
    let dir = out_dir(out)?;
    let img = load(path)?;
    let camera = calibration(opts, img.width, img.height)?;
    let (f, t) = timed_features(&img, &p.sift);
    let (f, ideal) = match &camera {
        Some(c) => {
            let (kept, ideal) = undistort_features(f, c);
            (kept, Some(ideal))
        }
        None => (f, None),
    };
    let report = FeaturesReport {
        image: path.display().to_string(),
        width: img.width,
        height: img.height,
        count: f.len(),
        first_octave: f.first_octave,
        time_ms: t,
        keypoints: f
            .keypoints
            .iter()
            .enumerate()
            .map(|(i, k)| KeypointReport {
                x: k.x,
                y: k.y,
                ideal: ideal.as_ref().map(|f| [f.keypoints[i].x, f.keypoints[i].y]),
                sigma: k.sigma,
                angle_deg: k.angle.to_degrees(),
                response: k.response,
                descriptor: (print == Print::JsonWithDescriptors)
                    .then(|| f.descriptors[i].to_vec()),
            })
            .collect(),
    };
    if let Some(d) = &dir {
        keypoints_picture(&img, &f)
            .save(&d.join("keypoints.png"))
            .map_err(VisionFailure::Other)?;
    }
    if print != Print::Summary {
        let text =
            serde_json::to_string_pretty(&report).map_err(|e| VisionFailure::Other(e.into()))?;
        println!("{text}");
    } else {
        let doubled = if report.first_octave < 0 {
            " (first octave doubled)"
        } else {
            ""
        };
        println!(
            "{}: {}×{}, {} keypoints in {:.1} ms{doubled}",
            report.image, report.width, report.height, report.count, report.time_ms
        );
        if let Some(d) = &dir {
            println!("outputs in {}", d.display());
        }
    }
    Ok(())
}

#[derive(clap::Args)]
pub(crate) struct MatchArgs {
    /// Image A (PNG, JPEG or PGM).
    a: PathBuf,
    /// Image B, of the same size.
    b: PathBuf,
    #[command(flatten)]
    vision: VisionArgs,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Also write match.json and a side-by-side picture of the inlier matches here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The camera's calibration file (ROS, OpenCV or Kalibr YAML): keypoints are undistorted
    /// before estimation, so H, F and the epipoles are those of the ideal pinhole images.
    #[arg(long)]
    camera: Option<PathBuf>,
}

/// `homing match`.
pub(crate) fn run_match(args: MatchArgs) -> Result<ExitCode, Failure> {
    let MatchArgs {
        a,
        b,
        vision,
        json,
        out,
        camera,
    } = args;
    let options = VisionOptions {
        camera,
        ..vision.options()
    };
    match_images(&a, &b, &options, json, &out)?;
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
pub(crate) struct FeaturesArgs {
    /// The image (PNG, JPEG or PGM).
    image: PathBuf,
    #[command(flatten)]
    detect: DetectArgs,
    /// Print the keypoints as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// With --json: each keypoint's descriptor too (128 unit-length values, the order of
    /// Lowe's SIFT: 4 × 4 cells of 8 orientation bins, row by row).
    #[arg(long, requires = "json")]
    descriptors: bool,
    /// Write keypoints.png here.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The camera's calibration file: each keypoint also in the ideal (undistorted) image.
    #[arg(long)]
    camera: Option<PathBuf>,
}

/// `homing features`.
pub(crate) fn run_features(args: FeaturesArgs) -> Result<ExitCode, Failure> {
    let FeaturesArgs {
        image,
        detect,
        json,
        descriptors,
        out,
        camera,
    } = args;
    let options = VisionOptions {
        camera,
        ..detect.options()
    };
    let print = match (json, descriptors) {
        (false, _) => Print::Summary,
        (true, false) => Print::Json,
        (true, true) => Print::JsonWithDescriptors,
    };
    detect_features(&image, &options, print, &out)?;
    Ok(ExitCode::SUCCESS)
}
