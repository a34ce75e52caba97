//! `homing servo`: the closed loop on rendered images.

use std::process::ExitCode;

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
    /// Sensor noise σ in the current images (overrides servo.noise_sigma).
    #[arg(long)]
    noise: Option<f32>,
    /// Photometric gain of the current images against the target (overrides servo.gain).
    #[arg(long)]
    gain: Option<f32>,
    /// Show a gray occluder over the left half of the wall from 10 s to 14 s.
    #[arg(long)]
    occluder: bool,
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
    s.validate().map_err(|e| Failure::BadInput(e.to_string()))?;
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
        homing::servo::run_servo(&s, recorder).map_err(|e| Failure::BadInput(e.to_string()))?;
    bar.finish_and_clear();
    let analytic = s.run(true);
    let summary = homing::app::report::write_servo_outputs(
        staging.path(),
        &s,
        &run,
        &analytic,
        &pictures,
        &target,
    )
    .map_err(Failure::Other)?;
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
        println!("outputs       {}", dir.display());
    }
    Ok(match run.summary.status {
        homing::sim::Status::Ok => ExitCode::SUCCESS,
        homing::sim::Status::Interrupted { .. } => ExitCode::from(EXIT_INTERRUPTED),
        homing::sim::Status::Stopped { .. } => ExitCode::from(EXIT_STOPPED),
    })
}
