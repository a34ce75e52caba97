//! `homing replay`: recorded frames through the runtime, open loop.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::Ordering;

use homing::app::replay::{write_replay_outputs, ReplayReport};
use homing::replay::{
    replay, BagFrames, FolderFrames, FolderTiming, PoseTrack, RecordedFrame, ReplayError,
    ReplaySummary,
};
use homing::run_bag::{RunBag, Value};
use homing::vision::GrayImage;

use super::*;

#[derive(clap::Args)]
pub(crate) struct ReplayArgs {
    /// The goal image (PNG, JPEG or PGM), taken by the same camera at the goal.
    #[arg(long)]
    target: PathBuf,
    /// The recorded frames: a folder of images (in name order) or a ROS 2 bag (.mcap).
    frames: PathBuf,
    /// The camera's calibration file (ROS camera_calibration or camera_info YAML, OpenCV
    /// FileStorage YAML, Kalibr camchain); default: the scenario's [camera].
    #[arg(long)]
    camera: Option<PathBuf>,
    /// Scenario file (TOML) for the controller: [controller] (plane nz and d at the goal),
    /// [trajectory], [limits], [simulation] hold_time, [servo] front end, and, with --poses,
    /// [target] and [plane] in the poses' world frame. Default: the embedded servo-smooth.
    #[arg(long)]
    scenario: Option<PathBuf>,
    /// Frame rate of a folder's frames, Hz (default: time stamps from the file names).
    #[arg(long)]
    rate: Option<f64>,
    /// The bag's image topic (default: its first sensor_msgs Image or CompressedImage topic).
    #[arg(long)]
    topic: Option<String>,
    /// The camera's poses (TUM: `t x y z qx qy qz qw`, in the scenario's world frame, y
    /// down): adds the true h13, h33, ψ and the errors.
    #[arg(long)]
    poses: Option<PathBuf>,
    /// Output folder (default: out/replay-<frames' name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the summary as JSON on stdout.
    #[arg(long)]
    json: bool,
    /// Also write the replay as a ROS 2 bag in MCAP (a new file) that Foxglove opens: the
    /// frames, h13, h33, ψ, the commands, and with --poses the truth, the pose and the path.
    #[arg(long)]
    mcap: Option<PathBuf>,
    #[command(flatten)]
    law: super::LawArg,
}

/// The recording: a folder or a bag.
enum Frames {
    Folder(FolderFrames),
    Bag(Box<BagFrames>),
}

impl Iterator for Frames {
    type Item = Result<RecordedFrame, ReplayError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self {
            Frames::Folder(f) => f.next(),
            Frames::Bag(b) => b.next(),
        }
    }
}

fn open_frames(a: &ReplayArgs) -> Result<Frames, Failure> {
    let bad = |m: String| Failure::BadInput(m);
    let bag_in_folder = a.frames.is_dir().then(|| rosbag2_file(&a.frames)).flatten();
    let p = bag_in_folder.as_ref().unwrap_or(&a.frames);
    if p.is_dir() {
        if a.topic.is_some() {
            return Err(bad(format!(
                "--topic: '{}' is a folder, not a bag",
                p.display()
            )));
        }
        let timing = a.rate.map_or(FolderTiming::FromNames, FolderTiming::Rate);
        return Ok(Frames::Folder(
            FolderFrames::open(p, timing).map_err(|e| bad(e.to_string()))?,
        ));
    }
    if !p.is_file() {
        return Err(bad(format!(
            "frames '{}': no such folder or file",
            p.display()
        )));
    }
    if !BagFrames::is_mcap(p) {
        return Err(bad(format!(
            "frames '{}': not a folder and not an MCAP file (a ROS 2 bag's .mcap; for rosbag2's sqlite3 storage, convert with `ros2 bag convert`)",
            p.display()
        )));
    }
    if a.rate.is_some() {
        return Err(bad(
            "--rate: a bag's frames have their own time stamps".into()
        ));
    }
    let bag = BagFrames::open(p, a.topic.as_deref()).map_err(|e| bad(e.to_string()))?;
    Ok(Frames::Bag(Box::new(bag)))
}

/// A row into the bag: its image, measurement, command, and the truth and pose where known.
fn record_row(bag: &mut RunBag, row: &homing::replay::ReplayRow, image: Option<&GrayImage>) {
    let t = row.stamp;
    if let Some(img) = image {
        bag.image(t, img);
    }
    for (which, v) in [
        (Value::H13, row.h13),
        (Value::H33, row.h33),
        (Value::PsiDeg, row.psi_deg),
    ] {
        if let Some(v) = v {
            bag.value(t, which, v);
        }
    }
    if let Some(truth) = &row.truth {
        bag.pose(t, &truth.pose);
        bag.value(t, Value::TrueH13, truth.h13);
        bag.value(t, Value::TrueH33, truth.h33);
        if let Some(p) = truth.psi_deg {
            bag.value(t, Value::TruePsiDeg, p);
        }
    }
    bag.command(
        t,
        homing::robot::Command {
            v: row.v,
            omega: row.omega,
        },
    );
}

/// The MCAP file of a rosbag2 folder (`metadata.yaml` and one `*.mcap`, no images), if the
/// folder is one.
fn rosbag2_file(dir: &Path) -> Option<PathBuf> {
    let mut mcaps = Vec::new();
    for e in std::fs::read_dir(dir).ok()? {
        let p = e.ok()?.path();
        match p.extension().and_then(|x| x.to_str()) {
            Some("mcap") => mcaps.push(p),
            Some(x)
                if ["png", "jpg", "jpeg", "pgm", "ppm", "pnm"]
                    .contains(&x.to_ascii_lowercase().as_str()) =>
            {
                return None
            }
            _ => {}
        }
    }
    (mcaps.len() == 1).then(|| mcaps.pop()).flatten()
}

fn default_out_name(frames: &Path) -> String {
    let stem = frames
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "frames".into());
    format!("replay-{stem}")
}

/// `homing replay`.
pub(crate) fn run_replay(a: ReplayArgs) -> Result<ExitCode, Failure> {
    let bad = |m: String| Failure::BadInput(m);
    let mut scenario = match &a.scenario {
        Some(p) => Scenario::load(p),
        None => Scenario::from_toml_str(homing::scenario::SERVO_SMOOTH, "servo-smooth"),
    }
    .map_err(|e| bad(e.to_string()))?;
    if let Some(cam) = &a.camera {
        use_camera_file(&mut scenario, cam)?;
    }
    a.law.apply(&mut scenario)?;
    scenario.validate().map_err(|e| bad(e.to_string()))?;
    let target = GrayImage::load(&a.target).map_err(|e| bad(format!("--target: {e}")))?;
    let poses = match &a.poses {
        Some(p) => Some(PoseTrack::load(p).map_err(|e| bad(e.to_string()))?),
        None => None,
    };
    let mut frames = open_frames(&a)?;
    let mut bag = match &a.mcap {
        Some(p) => Some(RunBag::create(p).map_err(|e| bad(e.to_string()))?),
        None => None,
    };
    let staging = output_dir(a.out.clone(), &default_out_name(&a.frames))?;
    let total = match &frames {
        Frames::Folder(f) => f.len(),
        Frames::Bag(_) => 0,
    };
    let bar = super::progress_bar(total, "replay");
    let stop = super::signals::interruption_flag();
    let (mut read, mut cut) = (0usize, None::<String>);
    let interrupted = stop.clone();
    let rows = replay(
        &scenario,
        target,
        std::iter::from_fn(|| {
            if stop.load(Ordering::Relaxed) {
                return None;
            }
            match frames.next() {
                // A recording cut short (a recorder killed mid-write) is replayed up to the cut.
                Some(Err(e)) if read > 0 => {
                    cut = Some(e.to_string());
                    None
                }
                next => {
                    read += 1;
                    next
                }
            }
        }),
        poses.as_ref(),
        |row, image| {
            bar.inc(1);
            bar.set_message(format!("replay {}", row.name));
            if let Some(b) = bag.as_mut() {
                record_row(b, row, image);
            }
        },
    );
    bar.finish_and_clear();
    let rows = rows.map_err(|e| bad(e.to_string()))?;
    let (topic, others) = match &frames {
        Frames::Bag(b) => (
            b.topic().map(str::to_string),
            b.other_image_topics().to_vec(),
        ),
        Frames::Folder(_) => (None, Vec::new()),
    };
    let bag_counts = match bag {
        Some(mut b) => {
            let path: Vec<(f64, homing::Pose)> = rows
                .iter()
                .filter_map(|r| r.truth.map(|t| (r.stamp, t.pose)))
                .collect();
            if !path.is_empty() {
                b.path(rows.last().map_or(0.0, |r| r.stamp), &path);
            }
            Some(b.finish().map_err(|e| Failure::Other(e.into()))?)
        }
        None => None,
    };
    let summary = ReplaySummary::of(&rows);
    let report = ReplayReport {
        target: a.target.display().to_string(),
        frames_source: a.frames.display().to_string(),
        topic,
        other_image_topics: others,
        scenario: scenario.name.clone(),
        camera: scenario.controller.camera,
        cut_short: cut.clone(),
        summary,
    };
    write_replay_outputs(staging.path(), &rows, &report).map_err(Failure::Other)?;
    if let (Some(counts), Some(path)) = (&bag_counts, &a.mcap) {
        super::servo::write_bag_note(staging.path(), path, counts).map_err(Failure::Other)?;
    }
    let dir = staging.commit()?;
    let s = &report.summary;
    if a.json {
        let text = serde_json::to_string_pretty(&report).map_err(|e| Failure::Other(e.into()))?;
        println!("{text}");
    } else {
        if let Some(t) = &report.topic {
            println!("topic         {t}");
        }
        for t in &report.other_image_topics {
            println!("also in bag   {t} (not read; --topic to choose)");
        }
        println!(
            "frames        {} over {:.2} s: {} measured, {} with ψ",
            s.frames, s.duration, s.measured, s.with_psi
        );
        for (why, n) in &s.rejected {
            println!("rejected      {n} × {why}");
        }
        println!(
            "vision        cycle mean {:.1} ms, worst {:.1} ms",
            s.cycle_ms[0], s.cycle_ms[1]
        );
        println!(
            "commands      peaks |v| = {:.3} m/s, |ω| = {:.2}°/s",
            s.peak_command[0],
            s.peak_command[1].to_degrees()
        );
        if s.with_truth > 0 {
            let f = |v: Option<f64>, d: usize| v.map_or("–".into(), |x| format!("{x:.d$}"));
            println!(
                "vs truth      {} frames; median |Δh13| {} px, |Δh33| {}, |Δψ| {}°",
                s.with_truth,
                f(s.median_abs_error[0], 3),
                f(s.median_abs_error[1], 5),
                f(s.median_abs_error[2], 3)
            );
        }
        if let (Some(counts), Some(path)) = (&bag_counts, &a.mcap) {
            println!("{}", super::servo::bag_line(path, counts));
        }
        println!("outputs       {}", dir.display());
    }
    if let Some(why) = &cut {
        eprintln!("warning: the recording ends early, replayed up to there: {why}");
    }
    if interrupted.load(Ordering::Relaxed) {
        return Ok(ExitCode::from(EXIT_INTERRUPTED));
    }
    Ok(if s.measured == 0 {
        eprintln!("error: no frame gave a measurement against the target (see replay.csv's rejected column)");
        ExitCode::from(EXIT_NO_ESTIMATE)
    } else {
        ExitCode::SUCCESS
    })
}
