//! `homing ros2`: the runtime as a ROS 2 node (cargo feature `ros2`).

use std::process::ExitCode;

use super::*;

#[derive(clap::Args)]
pub(crate) struct Ros2Args {
    /// The goal image (PNG, JPEG or PGM), taken by this camera at the goal.
    #[arg(
        long,
        required_unless_present = "capture_target",
        conflicts_with = "capture_target"
    )]
    target: Option<PathBuf>,
    /// Take the first usable frame as the goal image and save it here (a new file); the node
    /// then holds the robot still (run it again with --target to drive home).
    #[arg(long)]
    capture_target: Option<PathBuf>,
    /// Scenario file (TOML) for the controller: [controller] (the plane's nz and distance d
    /// at the goal, m), [trajectory], [limits], [switching], [simulation] duration (s, the
    /// trajectory's clock at which the node ends) and hold_time, [servo] front end. Default:
    /// the embedded servo-smooth scenario (plane 10 m ahead).
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// DDS domain (ROS_DOMAIN_ID), 0..=232; default: $ROS_DOMAIN_ID, else 0.
    #[arg(long)]
    domain_id: Option<u16>,
    /// Node name.
    #[arg(long, default_value = "homing")]
    node_name: String,
    /// Image topic (sensor_msgs/Image).
    #[arg(long, default_value = "/camera/image_raw")]
    image_topic: String,
    /// Camera-info topic (sensor_msgs/CameraInfo).
    #[arg(long, default_value = "/camera/camera_info")]
    camera_info_topic: String,
    /// Command topic (geometry_msgs/Twist).
    #[arg(long, default_value = "/cmd_vel")]
    cmd_vel_topic: String,
    /// Status topic (std_msgs/String, one JSON object per image).
    #[arg(long, default_value = "/homing/status")]
    status_topic: String,
    /// Zero twist when no image has come for this long, s.
    #[arg(long, default_value_t = 0.5)]
    image_timeout: f64,
    /// Use the scenario's [controller] camera instead of camera_info.
    #[arg(long)]
    no_camera_info: bool,
    /// The camera's calibration file (ROS, OpenCV or Kalibr YAML) as the camera model, in
    /// place of camera_info (implies --no-camera-info).
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Print every status line (JSON) on stdout as it is published.
    #[arg(long)]
    echo: bool,
    /// Print the final status as JSON on stdout.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    law: super::LawArg,
}

/// The checked settings of the node, and the goal image.
#[cfg_attr(not(feature = "ros2"), allow(dead_code))]
struct Ros2Setup {
    scenario: Scenario,
    target: Option<homing::vision::GrayImage>,
    settings: homing::ros2::node::NodeSettings,
    domain_id: u16,
}

fn setup(a: &Ros2Args) -> Result<Ros2Setup, Failure> {
    let bad = |m: String| Failure::BadInput(m);
    let mut scenario = match &a.scenario {
        Some(p) => Scenario::load(p),
        None => Scenario::from_toml_str(homing::scenario::SERVO_SMOOTH, "servo-smooth"),
    }
    .map_err(|e| bad(e.to_string()))?;
    if let Some(c) = &a.camera {
        super::use_camera_file(&mut scenario, c)?;
    }
    a.law.apply(&mut scenario)?;
    scenario.validate().map_err(|e| bad(e.to_string()))?;
    if !(a.image_timeout.is_finite() && a.image_timeout > 0.0 && a.image_timeout <= 60.0) {
        return Err(bad(format!(
            "--image-timeout {}: a time in s in (0, 60] expected",
            a.image_timeout
        )));
    }
    let domain_id = match a.domain_id {
        Some(d) => d,
        None => match std::env::var("ROS_DOMAIN_ID") {
            Ok(v) if !v.trim().is_empty() => v.trim().parse::<u16>().map_err(|_| {
                bad(format!(
                    "ROS_DOMAIN_ID '{v}': a domain number 0..=232 expected"
                ))
            })?,
            _ => 0,
        },
    };
    if domain_id > 232 {
        return Err(bad(format!(
            "domain id {domain_id}: DDS domains are 0..=232"
        )));
    }
    let target = match &a.target {
        Some(p) => Some(homing::vision::GrayImage::load(p).map_err(|e| bad(e.to_string()))?),
        None => None,
    };
    if let Some(p) = &a.capture_target {
        if p.exists() {
            return Err(bad(format!(
                "--capture-target '{}': the file exists (it is not overwritten)",
                p.display()
            )));
        }
    }
    let settings = homing::ros2::node::NodeSettings {
        image_timeout: a.image_timeout,
        use_camera_info: !a.no_camera_info && a.camera.is_none(),
        ..Default::default()
    };
    Ok(Ros2Setup {
        scenario,
        target,
        settings,
        domain_id,
    })
}

/// `homing ros2`.
#[cfg(feature = "ros2")]
pub(crate) fn run_ros2(a: Ros2Args) -> Result<ExitCode, Failure> {
    use homing::ros2::dds::{run_node, DdsOptions, Ending, Topics};
    use homing::ros2::node::HomingNode;
    use std::sync::atomic::{AtomicBool, Ordering};

    let setup = setup(&a)?;
    let capture = a.capture_target.clone();
    let mut node = HomingNode::new(setup.scenario, setup.target, setup.settings);
    let options = DdsOptions {
        domain_id: setup.domain_id,
        node_name: a.node_name.clone(),
        topics: Topics {
            image: a.image_topic.clone(),
            camera_info: a.camera_info_topic.clone(),
            cmd_vel: a.cmd_vel_topic.clone(),
            status: a.status_topic.clone(),
        },
        ..DdsOptions::default()
    };
    let interrupted = super::signals::interruption_flag();
    // Capturing ends the run once the goal image is saved.
    let captured = AtomicBool::new(false);
    let stop = || interrupted.load(Ordering::Relaxed) || captured.load(Ordering::Relaxed);
    let mut save_error = None;
    eprintln!(
        "homing ros2: node '{}' on domain {}, images from {}, commands to {}",
        options.node_name, options.domain_id, options.topics.image, options.topics.cmd_vel
    );
    let ending = run_node(&mut node, &options, stop, |n, reply| {
        if let Some(w) = &reply.warning {
            eprintln!("warning: {w}");
        }
        if a.echo {
            if let Ok(line) = serde_json::to_string(&reply.status) {
                println!("{line}");
            }
        }
        if let (Some(path), Some(img), false) =
            (&capture, n.target(), captured.load(Ordering::Relaxed))
        {
            if let Err(e) = img.save_png(path) {
                save_error = Some(e);
            } else {
                eprintln!("goal image saved to {}", path.display());
            }
            captured.store(true, Ordering::Relaxed);
        }
    })
    .map_err(|e| match e {
        homing::ros2::dds::DdsError::Node(n) => Failure::BadInput(n.to_string()),
        other => Failure::Other(anyhow::anyhow!(other)),
    })?;
    if let Some(e) = save_error {
        return Err(Failure::Other(e));
    }
    match ending {
        Ending::Interrupted if captured.load(Ordering::Relaxed) => Ok(ExitCode::SUCCESS),
        Ending::Interrupted => {
            eprintln!("interrupted: zero twist sent");
            Ok(ExitCode::from(EXIT_INTERRUPTED))
        }
        Ending::Finished(status) => {
            if a.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&status).map_err(|e| Failure::Other(e.into()))?
                );
            } else {
                println!(
                    "status        {}",
                    if status.arrived == Some(true) {
                        "ok"
                    } else {
                        "not arrived"
                    }
                );
                println!("frames        {}", status.frames);
                println!(
                    "last measure  h13 = {}, h33 = {}",
                    status.h13.map_or("-".into(), |v| format!("{v:+.2} px")),
                    status.h33.map_or("-".into(), |v| format!("{v:.4}"))
                );
            }
            Ok(if status.arrived == Some(true) {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_STOPPED)
            })
        }
    }
}

/// `homing ros2` in a build without the feature: says how to get it.
#[cfg(not(feature = "ros2"))]
pub(crate) fn run_ros2(a: Ros2Args) -> Result<ExitCode, Failure> {
    setup(&a)?;
    Err(Failure::Other(anyhow::anyhow!(
        "this homing was built without ROS 2 support: build it with `cargo build --release --features ros2`"
    )))
}
