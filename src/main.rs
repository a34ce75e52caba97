//! `homing` command-line interface: a thin layer over the library.
//!
//! Exit codes: 0 success; 1 an I/O or internal failure; 2 bad input (arguments, scenario or
//! image files); 3 the run stopped early (its outputs are written and `status` says why);
//! 4 the images are readable but no estimate can be made (too few keypoints, matches or inliers).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use homing::montecarlo::{montecarlo, summarise, Region};
use homing::report::{write_montecarlo_outputs, write_run_outputs, write_sweep_outputs};
use homing::scenario::{Scenario, PRESETS};
use homing::sweep::{sweep, SweepParam, SweepSpec};

mod vision_cmd;
use vision_cmd::{run_features, run_match, VisionFailure, VisionOptions, EXIT_NO_ESTIMATE};

/// Exit code for bad input.
const EXIT_BAD_INPUT: u8 = 2;
/// Exit code for a run that stopped before its end.
const EXIT_STOPPED: u8 = 3;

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

/// Overrides of a scenario's trajectory and duration.
#[derive(clap::Args)]
struct RunArgs {
    /// Desired trajectories: seed (SPEC §9) or smooth (issue 6, with the robot's limits).
    #[arg(long)]
    trajectory: Option<String>,
    /// Simulated time in s (overrides simulation.duration; re-timed runs need longer).
    #[arg(long)]
    duration: Option<f64>,
}

impl RunArgs {
    /// Applies the overrides to `scenario` and validates it again.
    fn apply(&self, scenario: &mut Scenario) -> Result<(), Failure> {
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
    /// Run the closed loop with the analytic measurement (SPEC §4–§9) and write summary.json,
    /// trajectory.csv and figures. Without a scenario: the preset thesis-i.
    Simulate {
        #[command(flatten)]
        input: ScenarioArgs,
        #[command(flatten)]
        output: OutputArgs,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Robustness study (SPEC §10): vary one parameter, run the closed loop at each value, and
    /// report the final pose error (sweep.csv, summary.json, sweep.png/svg).
    Sweep {
        /// Parameter: d, nz, focal, x0, y0, noise, or alpha-x (αx known exactly: no effect in theory).
        #[arg(long)]
        param: String,
        /// First value (default: the seed's range for the parameter).
        #[arg(long, allow_hyphen_values = true)]
        from: Option<f64>,
        /// Last value.
        #[arg(long, allow_hyphen_values = true)]
        to: Option<f64>,
        /// Number of values from --from to --to.
        #[arg(long)]
        steps: Option<usize>,
        /// Runs per value with different noise seeds (default 10 for noise, else 1).
        #[arg(long)]
        runs: Option<usize>,
        #[command(flatten)]
        input: ScenarioArgs,
        #[command(flatten)]
        output: OutputArgs,
    },
    /// Monte Carlo convergence map: N start poses drawn in a region (target frame), the closed
    /// loop from each (runs.csv, summary.json, map.png/svg).
    Montecarlo {
        /// Number of runs.
        #[arg(long)]
        runs: usize,
        /// Seed of the start poses (and of per-run noise seeds).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// xmin,xmax,zmin,zmax,phimin,phimax in m and degrees, relative to the target
        /// (default -10,10,-30,-5,-30,30).
        #[arg(long, allow_hyphen_values = true)]
        region: Option<String>,
        #[command(flatten)]
        input: ScenarioArgs,
        #[command(flatten)]
        output: OutputArgs,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Estimate the homography (A → B, pixels, H[2][2] = 1) and the fundamental matrix
    /// (x_Bᵀ F x_A = 0) between two images with this project's SIFT front end.
    Match {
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
    },
    /// Detect SIFT keypoints in an image and report them (and draw them with --out).
    Features {
        /// The image (PNG, JPEG or PGM).
        image: PathBuf,
        #[command(flatten)]
        vision: VisionArgs,
        /// Print the keypoints as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// Write keypoints.png here.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// The closed loop on rendered images (SPEC §11): render, SIFT, homography and ψ from the
    /// target epipole, control, motion. Without a scenario: the embedded default.
    Servo {
        /// Scenario file (TOML) with a [servo] section.
        scenario: Option<PathBuf>,
        /// Output folder (default: out/<scenario name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as JSON on stdout.
        #[arg(long)]
        json: bool,
        /// Sensor noise σ in the current images (overrides servo.noise_sigma).
        #[arg(long)]
        noise: Option<f32>,
        /// Photometric gain of the current images against the target (overrides servo.gain).
        #[arg(long)]
        gain: Option<f32>,
        /// Show a gray occluder over the left half of the wall from 10 s to 14 s.
        #[arg(long)]
        occluder: bool,
    },
    /// Run a scenario with the seed's and with the smooth trajectory (with the robot's limits)
    /// and draw their paths, v and ω overlaid (compare.png/svg, summaries in compare.json).
    Compare {
        #[command(flatten)]
        input: ScenarioArgs,
        #[command(flatten)]
        output: OutputArgs,
        /// Simulated time of the smooth, re-timed run in s.
        #[arg(long, default_value_t = 400.0)]
        smooth_duration: f64,
    },
    /// Render the camera image of a world (default: the embedded world) from a pose.
    Render {
        /// Pose x,z,phi_deg in the world frame (m, m, degrees).
        #[arg(long, allow_hyphen_values = true)]
        pose: String,
        /// World file (TOML); default the embedded world.
        #[arg(long)]
        world: Option<PathBuf>,
        /// Output PNG (default render.png); an existing file is not overwritten.
        #[arg(long)]
        out: Option<PathBuf>,
        /// Samples per pixel along each axis.
        #[arg(long, default_value_t = homing::render::DEFAULT_SUPERSAMPLING)]
        supersampling: usize,
    },
    /// List the built-in presets, one per line.
    Presets,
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
    /// Output folder (default: out/<scenario name>, with -sweep-<param> or -montecarlo).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the summary as JSON on stdout instead of the human summary.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct VisionArgs {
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
    /// Start the scale space from the doubled image (more keypoints, about 4× slower).
    #[arg(long)]
    upsample: bool,
    /// Estimate the homography from the ratio-test matches alone, without the rounds of
    /// guided matching.
    #[arg(long)]
    no_guided: bool,
}

impl VisionArgs {
    fn options(&self) -> VisionOptions {
        VisionOptions {
            ratio: self.ratio,
            threshold: self.threshold,
            seed: self.seed,
            mutual: self.mutual,
            upsample: self.upsample,
            guided: !self.no_guided,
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

fn main() -> ExitCode {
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

fn load_scenario(args: ScenarioArgs) -> Result<Scenario, Failure> {
    let s = match (args.scenario, args.preset) {
        (Some(path), _) => Scenario::load(&path),
        (None, Some(name)) => Scenario::preset(&name),
        (None, None) => Scenario::preset("thesis-i"),
    };
    s.map_err(|e| Failure::BadInput(e.to_string()))
}

/// The output folder: the given one or out/<default>; refused if it is an existing file.
fn output_dir(out: Option<PathBuf>, default: &str) -> Result<PathBuf, Failure> {
    let dir = out.unwrap_or_else(|| PathBuf::from("out").join(default));
    if dir.exists() && !dir.is_dir() {
        return Err(Failure::BadInput(format!(
            "--out '{}' exists and is not a folder",
            dir.display()
        )));
    }
    Ok(dir)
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
        Command::Sweep {
            param,
            from,
            to,
            steps,
            runs,
            input,
            output,
        } => {
            let OutputArgs { out, json } = output;
            let param = SweepParam::from_name(&param).ok_or_else(|| {
                let names: Vec<&str> = SweepParam::ALL.iter().map(|p| p.name()).collect();
                Failure::BadInput(format!(
                    "--param '{param}': unknown parameter (one of: {})",
                    names.join(", ")
                ))
            })?;
            let (f0, t0, n0) = param.default_range();
            let spec = SweepSpec {
                param,
                from: from.unwrap_or(f0),
                to: to.unwrap_or(t0),
                steps: steps.unwrap_or(n0),
                runs: runs.unwrap_or(param.default_runs()),
            };
            spec.validate()
                .map_err(|e| Failure::BadInput(e.to_string()))?;
            let scenario = load_scenario(input)?;
            let dir = output_dir(out, &format!("{}-sweep-{}", scenario.name, param.name()))?;
            let bar = progress_bar(spec.steps * spec.runs, &format!("sweep {}", param.name()));
            let points = sweep(&scenario, &spec, &|| bar.inc(1));
            bar.finish_and_clear();
            let text =
                write_sweep_outputs(&dir, &scenario, &spec, &points).map_err(Failure::Other)?;
            if json {
                println!("{text}");
            } else {
                println!(
                    "sweep of {} on {}: {} values × {} runs",
                    param.name(),
                    scenario.name,
                    spec.steps,
                    spec.runs
                );
                println!(
                    "{:>10}  {:>6}  {:>12}  {:>12}  {:>12}",
                    "value", "ok", "x [m]", "z [m]", "φ [deg]"
                );
                for p in &points {
                    let f = |s: Option<homing::sweep::Stat>| {
                        s.map(|s| format!("{:+.5}", s.mean))
                            .unwrap_or_else(|| "-".into())
                    };
                    println!(
                        "{:>10.4}  {:>3}/{:<2}  {:>12}  {:>12}  {:>12}",
                        p.value,
                        p.ok_runs,
                        p.runs.len(),
                        f(p.x_m),
                        f(p.z_m),
                        f(p.phi_deg)
                    );
                }
                for p in points.iter().filter(|p| p.ok_runs < p.runs.len()) {
                    if let Some(r) = p.runs.iter().find(|r| r.final_error.is_none()) {
                        println!("value {}: {}", p.value, r.status);
                    }
                }
                println!("outputs in {}", dir.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Montecarlo {
            runs,
            seed,
            region,
            input,
            output,
            run,
        } => {
            let OutputArgs { out, json } = output;
            if runs == 0 {
                return Err(Failure::BadInput("--runs: must be at least 1".into()));
            }
            if runs > 10_000_000 {
                return Err(Failure::BadInput("--runs: at most 10000000".into()));
            }
            let region = match region {
                Some(text) => Region::parse(&text).map_err(|e| Failure::BadInput(e.to_string()))?,
                None => Region::default(),
            };
            let mut scenario = load_scenario(input)?;
            run.apply(&mut scenario)?;
            let dir = output_dir(out, &format!("{}-montecarlo", scenario.name))?;
            let bar = progress_bar(runs, "montecarlo");
            let results = montecarlo(&scenario, runs, seed, &region, &|| bar.inc(1));
            bar.finish_and_clear();
            let summary = summarise(&scenario, seed, region, &results);
            let text = write_montecarlo_outputs(&dir, &scenario, &summary, &results)
                .map_err(Failure::Other)?;
            if json {
                println!("{text}");
            } else {
                println!(
                    "montecarlo on {}: {} runs, seed {}",
                    scenario.name, runs, seed
                );
                for c in &summary.convergence {
                    println!(
                        "converged within {} m and {}°: {} ({:.1} %)",
                        c.position_m,
                        c.heading_deg,
                        c.converged,
                        100.0 * c.rate
                    );
                }
                println!(
                    "cannot start {}, stopped early {}, plane patch in view at start {}, left view {}",
                    summary.cannot_start,
                    summary.stopped_early,
                    summary.visible_at_start,
                    summary.plane_left_view
                );
                println!(
                    "peaks over all runs: |v| = {:.3} m/s, |ω| = {:.2}°/s",
                    summary.max_abs_v_mps, summary.max_abs_omega_dps
                );
                println!("outputs in {}", dir.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Match {
            a,
            b,
            vision,
            json,
            out,
        } => {
            run_match(&a, &b, &vision.options(), json, &out)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Features {
            image,
            vision,
            json,
            out,
        } => {
            run_features(&image, &vision.options(), json, &out)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Servo {
            scenario,
            out,
            json,
            noise,
            gain,
            occluder,
        } => {
            let mut s = match scenario {
                Some(p) => Scenario::load(&p),
                None => Scenario::from_toml_str(homing::scenario::SERVO_DEFAULT, "servo-default"),
            }
            .map_err(|e| Failure::BadInput(e.to_string()))?;
            if let Some(n) = noise {
                s.servo.noise_sigma = n;
            }
            if let Some(g) = gain {
                s.servo.gain = g;
            }
            if occluder {
                s.servo.occluder =
                    Some(homing::scenario::OccluderSettings::left_half_of_the_wall());
            }
            s.validate().map_err(|e| Failure::BadInput(e.to_string()))?;
            let dir = output_dir(out, &s.name)?;
            let (run, pictures, target) =
                homing::servo::run_servo(&s).map_err(|e| Failure::BadInput(e.to_string()))?;
            let analytic = s.run(true);
            let summary = homing::report::write_servo_outputs(
                &dir, &s, &run, &analytic, &pictures, &target,
            )
            .map_err(Failure::Other)?;
            if json {
                let text =
                    serde_json::to_string_pretty(&summary).map_err(|e| Failure::Other(e.into()))?;
                println!("{text}");
            } else {
                println!("{}", summary.run.human());
                let v = &summary.vision;
                println!(
                    "vision        {} frames, {} without estimate, {} without F; cycle mean {:.1} ms, worst {:.1} ms (rendering {:.1} ms)",
                    v.frames, v.frames_without_estimate, v.frames_without_fundamental, v.mean_cycle_ms, v.worst_cycle_ms, v.mean_render_ms
                );
                println!(
                    "vs truth      RMS h13 {:.3} px, h33 {:.5}, ψ {:.3}°",
                    v.rms_h13, v.rms_h33, v.rms_psi_deg
                );
                let a = &summary.analytic_final_error;
                println!(
                    "analytic run  final error x = {:+.4} m, z = {:+.4} m, φ = {:+.3}°",
                    a.x_m, a.z_m, a.phi_deg
                );
                println!("outputs       {}", dir.display());
            }
            Ok(if run.summary.status.is_ok() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_STOPPED)
            })
        }
        Command::Compare {
            input,
            output,
            smooth_duration,
        } => {
            let OutputArgs { out, json } = output;
            let base = load_scenario(input)?;
            let mut seed = base.clone();
            seed.use_seed_trajectory();
            seed.limits = None;
            let mut smooth = base.clone();
            smooth.use_smooth_trajectory();
            smooth.sim.duration = smooth_duration;
            for s in [&seed, &smooth] {
                s.validate().map_err(|e| Failure::BadInput(e.to_string()))?;
            }
            let dir = output_dir(out, &format!("{}-compare", base.name))?;
            let (rs, rm) = (seed.run(true), smooth.run(true));
            let summaries = serde_json::json!({
                "seed": homing::report::Summary::new(&seed, &rs),
                "smooth": homing::report::Summary::new(&smooth, &rm),
            });
            let text =
                serde_json::to_string_pretty(&summaries).map_err(|e| Failure::Other(e.into()))?;
            homing::report::write_file(&dir, "compare.json", &format!("{text}\n"))
                .map_err(Failure::Other)?;
            homing::plot::save(
                &homing::figures::comparison_figure(
                    &base,
                    &[("seed", &rs.samples), ("smooth, limited", &rm.samples)],
                ),
                &dir,
                "compare",
            )
            .map_err(Failure::Other)?;
            if json {
                println!("{text}");
            } else {
                for (name, s, r) in [("seed", &seed, &rs), ("smooth", &smooth, &rm)] {
                    let sm = homing::report::Summary::new(s, r);
                    let e = &sm.final_error;
                    println!(
                        "{name:<7} {}: final x = {:+.4} m, z = {:+.4} m, φ = {:+.3}°; |v| ≤ {:.2} m/s, |ω| ≤ {:.2}°/s; path {:.2} m; arrived {}",
                        sm.status,
                        e.x_m,
                        e.z_m,
                        e.phi_deg,
                        sm.max_abs_v_mps,
                        sm.max_abs_omega_dps,
                        sm.path_length_m,
                        sm.arrival_time_s.map(|t| format!("at {t:.1} s")).unwrap_or_else(|| "never".into())
                    );
                }
                println!("outputs in {}", dir.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Render {
            pose,
            world,
            out,
            supersampling,
        } => {
            let q = parse_pose(&pose).map_err(Failure::BadInput)?;
            homing::scenario::sections::check_supersampling(supersampling)
                .map_err(|e| Failure::BadInput(format!("--supersampling: {e}")))?;
            let world = match world {
                Some(p) => {
                    homing::render::World::load(&p).map_err(|e| Failure::BadInput(e.to_string()))?
                }
                None => homing::render::World::default_world(),
            };
            let out = out.unwrap_or_else(|| PathBuf::from("render.png"));
            if out.exists() {
                return Err(Failure::BadInput(format!(
                    "--out '{}' exists: choose another file (nothing is overwritten)",
                    out.display()
                )));
            }
            let opts = homing::render::RenderOptions {
                supersampling,
                ..Default::default()
            };
            let img = homing::render::render(&world, &q, &homing::Camera::seed(), &opts, &[]);
            img.save_png(&out).map_err(Failure::Other)?;
            println!("{}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        Command::Presets => {
            for (name, _) in PRESETS {
                let s = Scenario::preset(name).map_err(|e| Failure::Other(e.into()))?;
                println!("{name:<12} {}", s.description);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Simulate { input, output, run } => {
            let OutputArgs { out, json } = output;
            let mut scenario = load_scenario(input)?;
            run.apply(&mut scenario)?;
            let dir = output_dir(out, &scenario.name)?;
            let run = scenario.run(true);
            let summary = write_run_outputs(&dir, &scenario, &run).map_err(Failure::Other)?;
            if json {
                let text =
                    serde_json::to_string_pretty(&summary).map_err(|e| Failure::Other(e.into()))?;
                println!("{text}");
            } else {
                println!("{}", summary.human());
                println!("outputs       {}", dir.display());
            }
            Ok(if run.summary.status.is_ok() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_STOPPED)
            })
        }
    }
}
