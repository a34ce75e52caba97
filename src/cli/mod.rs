//! The command-line interface: one module per command, each a thin layer over the library;
//! the arguments they share and the mapping of failures to exit codes are here.
//!
//! Exit codes: 0 success; 1 an I/O or internal failure; 2 bad input (arguments, scenario or
//! image files); 3 the run stopped early (its outputs are written and `status` says why);
//! 4 the images are readable but no estimate can be made (too few keypoints, matches or inliers).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use homing::app::montecarlo::{summarise, Region};
use homing::app::report::{write_montecarlo_outputs, write_run_outputs, write_sweep_outputs};
use homing::app::sweep::{sweep, SweepParam, SweepSpec};
use homing::scenario::{Scenario, PRESETS};

mod compare;
mod montecarlo;
mod output;
mod presets;
mod render;
mod replay;
mod ros2;
mod servo;
mod signals;
mod simulate;
mod sweep;
mod vision;
use vision::{VisionFailure, VisionOptions, EXIT_NO_ESTIMATE};

/// Exit code for bad input.
const EXIT_BAD_INPUT: u8 = 2;
/// Exit code for a run that stopped before its end.
const EXIT_STOPPED: u8 = 3;
/// Exit code for a run interrupted by SIGINT or SIGTERM (128 + SIGINT, as shells report it).
const EXIT_INTERRUPTED: u8 = 130;

#[derive(Parser)]
#[command(
    name = "homing",
    version,
    about = "Homography-based visual homing of a unicycle robot with one camera"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

/// The control law of a command that runs the loop.
#[derive(clap::Args)]
struct LawArg {
    /// The control law: homography (method §8), or a baseline inside the robot's limits, ibvs
    /// or pbvs (method §21); overrides controller.law.
    #[arg(long)]
    law: Option<String>,
}

impl LawArg {
    /// Applies the law to `scenario` (the caller validates it again).
    fn apply(&self, scenario: &mut Scenario) -> Result<(), Failure> {
        let Some(name) = self.law.as_deref() else {
            return Ok(());
        };
        let law = homing::scenario::LawChoice::parse(name).ok_or_else(|| {
            Failure::BadInput(format!(
                "--law '{name}': unknown (one of {})",
                homing::scenario::LawChoice::NAMES.join(", ")
            ))
        })?;
        scenario.use_law(law);
        Ok(())
    }
}

/// Overrides of a scenario's trajectory, law and duration.
#[derive(clap::Args)]
struct RunArgs {
    /// Desired trajectories: seed (method §9) or smooth (method §14, with the robot's limits).
    #[arg(long)]
    trajectory: Option<String>,
    /// The longest a run may take, s (overrides simulation.duration; a run ends on arrival).
    #[arg(long)]
    duration: Option<f64>,
    #[command(flatten)]
    law: LawArg,
}

impl RunArgs {
    /// Applies the overrides to `scenario` and validates it again.
    fn apply(&self, scenario: &mut Scenario) -> Result<(), Failure> {
        self.law.apply(scenario)?;
        if let Some(d) = self.duration {
            scenario.sim.duration = d;
        }
        match self.trajectory.as_deref() {
            None => {}
            Some("seed") => scenario.use_seed_trajectory(),
            // As for `kind = "smooth"` in a file: the robot's limits and switching apply (a file
            // that is smooth already keeps its own settings).
            Some("smooth")
                if !matches!(
                    scenario.trajectory.kind,
                    homing::control::TrajectoryKind::Smooth { .. }
                ) =>
            {
                scenario.use_smooth_trajectory()
            }
            Some("smooth") => {}
            Some(other) => {
                return Err(Failure::BadInput(format!(
                    "--trajectory '{other}': unknown (seed or smooth)"
                )))
            }
        }
        scenario
            .validate()
            .map_err(|e| Failure::BadInput(e.to_string()))
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run the closed loop with the analytic measurement (method §4–§9) and write summary.json,
    /// trajectory.csv and figures. Without a scenario: the preset thesis-i.
    Simulate(simulate::SimulateArgs),
    /// Robustness study (method §10): vary one parameter, run the closed loop at each value, and
    /// report the final pose error (sweep.csv, summary.json, sweep.png/svg).
    Sweep(sweep::SweepArgs),
    /// Monte Carlo convergence map: N start poses drawn in a region (target frame), the closed
    /// loop from each (runs.csv, summary.json, map.png/svg).
    Montecarlo(montecarlo::MontecarloArgs),
    /// Join the outputs of `homing montecarlo --shard K/N` (all N shards of one study) into what
    /// one unsharded run writes: runs.csv, summary.json, map.png/svg.
    Merge(montecarlo::MergeArgs),
    /// Estimate the homography (A → B, pixels, H[2][2] = 1) and the fundamental matrix
    /// (x_Bᵀ F x_A = 0) between two images with this project's SIFT front end.
    Match(vision::MatchArgs),
    /// Detect SIFT keypoints in an image and report them (and draw them with --out).
    Features(vision::FeaturesArgs),
    /// The closed loop on rendered images (method §11): render, SIFT, homography and ψ from the
    /// target epipole, control, motion. Without a scenario: the embedded default.
    Servo(servo::ServoArgs),
    /// Run a scenario with the seed's and with the smooth trajectory (with the robot's limits)
    /// and draw their paths, v and ω overlaid (compare.png/svg, summaries in compare.json).
    Compare(compare::CompareArgs),
    /// Render the camera image of a world (default: the embedded world) from a pose.
    Render(render::RenderArgs),
    /// List the built-in presets, one per line.
    Presets(presets::PresetsArgs),
    /// Run as a ROS 2 node (cargo feature `ros2`): camera images and camera_info in, Twist on
    /// /cmd_vel and a JSON status line out; ends on arrival (exit 0) or when the scenario's
    /// duration is over (exit 0 if the robot is at the goal then, 3 if not), or captures the
    /// goal image with --capture-target.
    Ros2(ros2::Ros2Args),
    /// Replay recorded frames (a folder of images or a ROS 2 bag in MCAP) through the runtime,
    /// open loop: per frame h13, h33, ψ, the epipoles, the inliers and the command it would
    /// send (replay.csv, summary.json, replay.png/svg); with --poses, the truth and the errors.
    Replay(replay::ReplayArgs),
}

/// Which scenario: a file, or a preset (default: thesis-i; for montecarlo the start is ignored).
#[derive(clap::Args)]
struct ScenarioArgs {
    /// Scenario file (TOML).
    #[arg(conflicts_with = "preset")]
    scenario: Option<PathBuf>,
    /// A built-in preset (see `homing presets`).
    #[arg(long)]
    preset: Option<String>,
}

/// Where results go.
#[derive(clap::Args)]
struct OutputArgs {
    /// Output folder (default: a new folder under out/ named after the scenario and the command).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the summary as JSON on stdout instead of the human summary.
    #[arg(long)]
    json: bool,
}

/// The options of feature detection (`features` and `match`).
#[derive(clap::Args)]
struct DetectArgs {
    /// Start the scale space from the doubled image (more keypoints, about 4× slower).
    #[arg(long)]
    upsample: bool,
}

/// The options of matching and estimation (`match` only).
#[derive(clap::Args)]
struct VisionArgs {
    #[command(flatten)]
    detect: DetectArgs,
    /// Lowe's ratio for matching.
    #[arg(long, default_value_t = homing::vision::matching::LOWE_RATIO)]
    ratio: f32,
    /// Inlier threshold of the homography in pixels.
    #[arg(long, default_value_t = 3.0)]
    threshold: f64,
    /// Seed of the robust estimators.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Keep only mutual nearest neighbours.
    #[arg(long)]
    mutual: bool,
    /// Estimate the homography from the ratio-test matches alone, without the rounds of
    /// guided matching.
    #[arg(long)]
    no_guided: bool,
    /// Refine the homography from its inliers' image patches (aligned under it, shift and
    /// brightness): more accurate under noise, blur and compression, about 3 ms slower a
    /// frame; the report says whether it applied. Not with --camera (the patches are in the
    /// lens's image, the homography in the ideal one).
    #[arg(long)]
    photometric: bool,
}

impl DetectArgs {
    /// The front end's defaults with this detection.
    fn options(&self) -> VisionOptions {
        VisionOptions {
            upsample: self.upsample,
            ..VisionOptions::default()
        }
    }
}

impl VisionArgs {
    fn options(&self) -> VisionOptions {
        VisionOptions {
            ratio: self.ratio,
            threshold: self.threshold,
            seed: self.seed,
            mutual: self.mutual,
            guided: !self.no_guided,
            photometric: self.photometric,
            ..self.detect.options()
        }
    }
}

impl From<VisionFailure> for Failure {
    fn from(f: VisionFailure) -> Self {
        match f {
            VisionFailure::BadInput(m) => Failure::BadInput(m),
            VisionFailure::NoEstimate(m) => Failure::NoEstimate(m),
            VisionFailure::Other(e) => Failure::Other(e),
        }
    }
}

enum Failure {
    BadInput(String),
    NoEstimate(String),
    Other(anyhow::Error),
}

/// Parses the arguments, runs the command and maps its failure to an exit code.
pub fn main() -> ExitCode {
    signals::default_sigpipe();
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(Failure::BadInput(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(EXIT_BAD_INPUT)
        }
        Err(Failure::NoEstimate(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(EXIT_NO_ESTIMATE)
        }
        Err(Failure::Other(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

impl ScenarioArgs {
    /// Whether neither a file nor a preset was given.
    fn is_default(&self) -> bool {
        self.scenario.is_none() && self.preset.is_none()
    }
}

fn load_scenario(args: ScenarioArgs) -> Result<Scenario, Failure> {
    let s = match (args.scenario, args.preset) {
        (Some(path), _) => Scenario::load(&path),
        (None, Some(name)) => Scenario::preset(&name),
        (None, None) => Scenario::preset("thesis-i"),
    };
    s.map_err(|e| Failure::BadInput(e.to_string()))
}

/// Takes the calibration file `path` as the scenario's camera (`--camera FILE`).
fn use_camera_file(scenario: &mut Scenario, path: &std::path::Path) -> Result<(), Failure> {
    let camera =
        homing::calibration::load(path).map_err(|e| Failure::BadInput(format!("--camera: {e}")))?;
    scenario.use_camera(camera);
    scenario
        .validate()
        .map_err(|e| Failure::BadInput(e.to_string()))
}

/// The output folder, staged: the given one or out/<default> (the default made one folder
/// name, whatever the scenario's name holds).
fn output_dir(out: Option<PathBuf>, default: &str) -> Result<output::Staging, Failure> {
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(output::folder_name(default)));
    output::Staging::new(dir)
}

/// Parses `x,z,phi_deg`.
fn parse_pose(text: &str) -> Result<homing::Pose, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| {
            format!("--pose '{text}': three comma-separated numbers x,z,phi_deg expected: {e}")
        })?;
    if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
        return Err(format!(
            "--pose '{text}': three finite numbers x,z,phi_deg expected"
        ));
    }
    Ok(homing::Pose::from_degrees(v[0], v[1], v[2]))
}

/// A progress bar on stderr when it is a terminal, hidden otherwise.
fn progress_bar(len: usize, what: &str) -> indicatif::ProgressBar {
    use std::io::IsTerminal;
    if !std::io::stderr().is_terminal() {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new(len as u64);
    if let Ok(style) =
        indicatif::ProgressStyle::with_template("{msg} [{bar:40}] {pos}/{len} runs, {eta} left")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_string());
    bar
}

fn run(cli: Cli) -> Result<ExitCode, Failure> {
    match cli.command {
        Command::Simulate(a) => simulate::run_simulate(a),
        Command::Sweep(a) => sweep::run_sweep(a),
        Command::Montecarlo(a) => montecarlo::run_montecarlo(a),
        Command::Merge(a) => montecarlo::run_merge(a),
        Command::Match(a) => vision::run_match(a),
        Command::Features(a) => vision::run_features(a),
        Command::Servo(a) => servo::run_servo(a),
        Command::Compare(a) => compare::run_compare(a),
        Command::Render(a) => render::run_render(a),
        Command::Presets(a) => presets::run_presets(a),
        Command::Ros2(a) => ros2::run_ros2(a),
        Command::Replay(a) => replay::run_replay(a),
    }
}
