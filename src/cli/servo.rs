//! `homing servo`: the closed loop on rendered images.

use std::process::ExitCode;

use homing::run_bag::{RunBag, Value};

use super::*;

#[derive(clap::Args)]
pub(crate) struct ServoArgs {
    /// Scenario file (TOML) with a [servo] section.
    scenario: Option<PathBuf>,
    /// Output folder (default: out/<scenario name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Sensor noise σ in the current images, a fraction of the full gray range (0.03: about 8
    /// of 255 levels; overrides servo.noise_sigma).
    #[arg(long)]
    noise: Option<f32>,
    /// Photometric gain of the current images against the target, a factor (1: none;
    /// overrides servo.gain).
    #[arg(long)]
    gain: Option<f32>,
    /// Show a gray occluder over the left half of the wall from 10 s to 14 s.
    #[arg(long)]
    occluder: bool,
    /// Refine each frame's homography from its inliers' image patches (sets
    /// servo.photometric): more accurate, a few ms a frame slower; not with a lens model.
    #[arg(long)]
    photometric: bool,
    /// Forget the target keypoints frames show off the wall's plane (sets servo.plane_memory =
    /// false): by default they are left out of the homography, which near the goal they would
    /// pull off the plane.
    #[arg(long)]
    no_plane_memory: bool,
    /// The camera's calibration file (ROS, OpenCV or Kalibr YAML): the rendering camera and
    /// the controller's model, in place of the scenario's [camera].
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Also write the run as a ROS 2 bag in MCAP (a new file) that Foxglove opens: the frames,
    /// the pose on /tf, the path, h13, h33, ψ (measured and true) and /cmd_vel.
    #[arg(long)]
    mcap: Option<PathBuf>,
    #[command(flatten)]
    law: LawArg,
}

/// The run's measurements, truth, commands and path into the bag (its frames and poses went in
/// as they were taken), and the bag finished: the messages written per topic.
fn write_run_bag(
    mut bag: RunBag,
    s: &Scenario,
    run: &homing::sim::Run,
) -> Result<std::collections::BTreeMap<String, u64>, homing::run_bag::BagError> {
    let truth = s.analytic_sensor();
    for x in &run.samples {
        let Some(frame) = &x.frame else { continue };
        if frame.rejected.is_none() {
            bag.value(x.t, Value::H13, x.h[(0, 2)]);
            bag.value(x.t, Value::H33, x.h[(2, 2)]);
            if let Some(psi) = x.psi {
                bag.value(x.t, Value::PsiDeg, psi.to_degrees());
            }
        }
        if let Ok(m) = truth.exact(&x.error) {
            bag.value(x.t, Value::TrueH13, m.h13());
            bag.value(x.t, Value::TrueH33, m.h33());
            if let Some(psi) = m.psi {
                bag.value(x.t, Value::TruePsiDeg, psi.to_degrees());
            }
        }
        bag.command(x.t, x.cmd);
    }
    let path: Vec<(f64, homing::Pose)> = run
        .samples
        .iter()
        .filter(|x| x.frame.is_some())
        .map(|x| (x.t, x.error))
        .collect();
    let end = run.samples.last().map_or(0.0, |x| x.t);
    bag.path(end, &path);
    bag.finish()
}

/// The summary's line for a bag written.
pub(crate) fn bag_line(
    bag: &std::path::Path,
    counts: &std::collections::BTreeMap<String, u64>,
) -> String {
    format!(
        "mcap          {} ({} messages on {} topics)",
        bag.display(),
        counts.values().sum::<u64>(),
        counts.len()
    )
}

/// `mcap.json` in the output folder: the bag written and its messages per topic.
pub(crate) fn write_bag_note(
    dir: &std::path::Path,
    bag: &std::path::Path,
    counts: &std::collections::BTreeMap<String, u64>,
) -> anyhow::Result<()> {
    let note = serde_json::json!({ "file": bag.display().to_string(), "messages": counts });
    homing::app::report::write_file(
        dir,
        "mcap.json",
        &(serde_json::to_string_pretty(&note)? + "\n"),
    )
}

/// `homing servo`.
pub(crate) fn run_servo(args: ServoArgs) -> Result<ExitCode, Failure> {
    let ServoArgs {
        scenario,
        out,
        json,
        noise,
        gain,
        occluder,
        photometric,
        no_plane_memory,
        camera,
        mcap,
        law,
    } = args;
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
        s.servo.occluder = Some(homing::scenario::OccluderSettings::left_half_of_the_wall());
    }
    s.servo.photometric |= photometric;
    s.servo.plane_memory &= !no_plane_memory;
    if let Some(c) = &camera {
        use_camera_file(&mut s, c)?;
    }
    law.apply(&mut s)?;
    s.validate().map_err(|e| Failure::BadInput(e.to_string()))?;
    let mut bag = match &mcap {
        Some(p) => Some(RunBag::create(p).map_err(|e| Failure::BadInput(e.to_string()))?),
        None => None,
    };
    let staging = output_dir(out, &s.name)?;
    // SIGINT or SIGTERM ends the run at its next frame; what it did is written.
    let steps = s.sim.steps() as f64;
    let bar = super::progress_bar(s.sim.steps(), "servo");
    if let Ok(style) = indicatif::ProgressStyle::with_template("{msg} [{bar:30}] {eta} left") {
        bar.set_style(style.progress_chars("=> "));
    }
    let shown = bar.clone();
    let recorder = s
        .recorder(true)
        .cancelled_by(super::signals::interruption_flag())
        .reporting(move |p| {
            shown.set_position((p.t / p.duration * steps) as u64);
            shown.set_message(format!(
                "servo t = {:.1} s: {:.2} m and {:+.1}° to the goal, {} law",
                p.t,
                p.distance,
                p.heading.to_degrees(),
                p.law.name()
            ));
        });
    let (run, pictures, target) =
        homing::servo::run_servo_observed(&s, recorder, |t, pose, img| {
            if let Some(b) = bag.as_mut() {
                b.image(t, img);
                b.pose(t, &pose.relative_to(&s.target));
            }
        })
        .map_err(|e| Failure::BadInput(e.to_string()))?;
    bar.finish_and_clear();
    let bag_counts = match bag {
        Some(b) => Some(write_run_bag(b, &s, &run).map_err(|e| Failure::Other(e.into()))?),
        None => None,
    };
    let analytic = s.run(true);
    let scene = homing::app::figures::Scene::of_plane(&s)
        .with_quads(homing::servo::scene_quads(&s).map_err(|e| Failure::BadInput(e.to_string()))?);
    let summary = homing::app::report::write_servo_outputs(
        staging.path(),
        &s,
        &run,
        &analytic,
        &pictures,
        &target,
        &scene,
    )
    .map_err(Failure::Other)?;
    if let (Some(counts), Some(path)) = (&bag_counts, &mcap) {
        write_bag_note(staging.path(), path, counts).map_err(Failure::Other)?;
    }
    let dir = staging.commit()?;
    if json {
        let text = serde_json::to_string_pretty(&summary).map_err(|e| Failure::Other(e.into()))?;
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
        if let (Some(counts), Some(path)) = (&bag_counts, &mcap) {
            println!("{}", super::servo::bag_line(path, counts));
        }
        println!("outputs       {}", dir.display());
    }
    Ok(match run.summary.status {
        homing::sim::Status::Ok => ExitCode::SUCCESS,
        homing::sim::Status::Interrupted { .. } => ExitCode::from(EXIT_INTERRUPTED),
        homing::sim::Status::Stopped { .. } | homing::sim::Status::NotArrived { .. } => {
            ExitCode::from(EXIT_STOPPED)
        }
    })
}
