//! `homing replay` on frames rendered along a known path through a distorting lens, with the
//! camera's calibration file and poses: per-frame h13 and h33 against the truth; and the same
//! frames from a ROS 2 bag written by the Python `mcap` + `mcap-ros2-support` packages (an
//! independent MCAP and CDR implementation) give the same rows.
//!
//! `cargo test --release --test replay -- --nocapture` prints the medians of BENCHMARKS.md.

mod common;

use std::path::{Path, PathBuf};

use homing::pose::Pose;
use homing::replay::PoseTrack;
use homing::scenario::Scenario;

const CAMERA_YAML: &str = "image_width: 640
image_height: 480
camera_name: rendered
camera_matrix:
  rows: 3
  cols: 3
  data: [800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.3, 0.1, 0.0, 0.0, 0.0]
";

/// The path: from the default servo start towards the goal, 0.25 s apart, as 24 frames.
fn path() -> Vec<(f64, Pose)> {
    let (a, b) = (
        Pose::from_degrees(-0.6, -5.5, -9.0),
        Pose::from_degrees(-0.05, -1.0, -0.5),
    );
    (0..24)
        .map(|i| {
            let s = i as f64 / 23.0;
            let p = Pose {
                x: a.x + s * (b.x - a.x),
                z: a.z + s * (b.z - a.z),
                phi: a.phi + s * (b.phi - a.phi),
            };
            (100.0 + 0.25 * i as f64, p)
        })
        .collect()
}

fn write_pgm(img: &homing::vision::GrayImage, path: &Path) {
    let mut bytes = format!("P5\n{} {}\n255\n", img.width, img.height).into_bytes();
    for y in 0..img.height {
        for x in 0..img.width {
            bytes.push((img.at(x, y) * 255.0).round() as u8);
        }
    }
    std::fs::write(path, bytes).unwrap();
}

/// Renders the target, the frames (PNG and PGM, named by their time stamps), the poses file,
/// the camera file and the scenario into `dir`.
fn recording(dir: &Path) -> (PathBuf, PathBuf) {
    let text = homing::scenario::SERVO_DEFAULT.replace("supersampling = 2", "supersampling = 1");
    std::fs::write(dir.join("scenario.toml"), &text).unwrap();
    std::fs::write(dir.join("camera.yaml"), CAMERA_YAML).unwrap();
    let mut s = Scenario::from_toml_str(&text, "scenario.toml").unwrap();
    s.use_camera(homing::calibration::load(&dir.join("camera.yaml")).unwrap());
    let (camera, _) = homing::servo::image_sensor(&s).unwrap();
    camera
        .image(&s.target, 0.0, 0)
        .save_png(&dir.join("target.png"))
        .unwrap();
    let (png, pgm) = (dir.join("png"), dir.join("pgm"));
    std::fs::create_dir_all(&png).unwrap();
    std::fs::create_dir_all(&pgm).unwrap();
    let mut tum = String::from("# t x y z qx qy qz qw\n");
    for (i, (t, q)) in path().iter().enumerate() {
        let world = q.compose_from(&s.target);
        let img = camera.image(&world, *t, i as u64);
        img.save_png(&png.join(format!("{t:.3}.png"))).unwrap();
        write_pgm(&img, &pgm.join(format!("{t:.3}.pgm")));
        tum.push_str(&PoseTrack::tum_line(*t, &world));
        tum.push('\n');
    }
    std::fs::write(dir.join("poses.txt"), tum).unwrap();
    (png, pgm)
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn replay(dir: &Path, frames: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let (d, f, o) = (
        dir.display().to_string(),
        frames.display().to_string(),
        out.display().to_string(),
    );
    let mut args = vec![
        "replay".to_string(),
        "--target".into(),
        format!("{d}/target.png"),
        f,
        "--camera".into(),
        format!("{d}/camera.yaml"),
        "--scenario".into(),
        format!("{d}/scenario.toml"),
        "--poses".into(),
        format!("{d}/poses.txt"),
        "--out".into(),
        o,
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    common::homing(&args)
}

#[test]
fn replaying_a_rendered_recording_measures_the_truth() {
    let dir = common::temp_dir("replay");
    let (png, pgm) = recording(&dir);
    let out = dir.join("out-png");
    let o = replay(&dir, &png, &out, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = summary(&out);
    assert_eq!(s["frames"], 24);
    assert_eq!(s["with_truth"], 24);
    assert_eq!(s["camera"]["distortion"]["model"], "plumb_bob");
    let med = |k: usize| s["median_abs_error"][k].as_f64().unwrap();
    assert!(med(0) < 1.0, "median |Δh13| {} px", med(0));
    assert!(med(1) < 0.01, "median |Δh33| {}", med(1));
    let csv = std::fs::read_to_string(out.join("replay.csv")).unwrap();
    assert_eq!(csv.lines().count(), 25);
    for f in ["replay.png", "replay.svg"] {
        assert!(out.join(f).is_file(), "{f}");
    }

    // The PGM copies of the same frames give the same rows, and without the camera file
    // (the scenario's pinhole) h33 is worse: the calibration matters.
    let out_pgm = dir.join("out-pgm");
    assert!(replay(&dir, &pgm, &out_pgm, &[]).status.success());
    let rows = |p: &Path| -> Vec<String> {
        std::fs::read_to_string(p.join("replay.csv"))
            .unwrap()
            .lines()
            .map(|l| l.split(',').skip(2).take(10).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(rows(&out), rows(&out_pgm));
    let pinhole = dir.join("out-pinhole");
    let (d, f, o) = (
        dir.display().to_string(),
        png.display().to_string(),
        pinhole.display().to_string(),
    );
    let t = format!("{d}/target.png");
    let (sc, po) = (format!("{d}/scenario.toml"), format!("{d}/poses.txt"));
    let p = common::homing(&[
        "replay",
        "--target",
        &t,
        &f,
        "--scenario",
        &sc,
        "--poses",
        &po,
        "--out",
        &o,
    ]);
    assert!(p.status.success(), "{}", String::from_utf8_lossy(&p.stderr));
    let without = summary(&pinhole);
    let wmed = |k: usize| without["median_abs_error"][k].as_f64().unwrap();
    eprintln!(
        "median |Δh13| px, |Δh33|, |Δψ|°: with --camera {:.3}, {:.5}, {:.3}; without {:.3}, {:.5}, {:.3}",
        med(0), med(1), med(2), wmed(0), wmed(1), wmed(2)
    );
    assert!(
        wmed(1) > 3.0 * med(1),
        "h33 without the camera file {} against {}",
        wmed(1),
        med(1)
    );

    // A bag of the same frames written by the Python mcap packages: raw mono8 on one topic,
    // PNG-compressed on another; both give the folder's rows.
    let Some(py) = common::mcap_python() else {
        return;
    };
    let bag = dir.join("frames.mcap");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_peer/write_bag.py");
    let w = std::process::Command::new(&py)
        .arg(&script)
        .args([pgm.as_os_str(), png.as_os_str(), bag.as_os_str()])
        .output()
        .unwrap();
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    for topic in ["/camera/image_raw", "/camera/image_raw/compressed"] {
        let out_bag = dir.join(format!("out-bag{}", topic.replace('/', "-")));
        let o = replay(&dir, &bag, &out_bag, &["--topic", topic]);
        assert!(
            o.status.success(),
            "{topic}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let s = summary(&out_bag);
        assert_eq!(s["topic"], topic);
        // The names differ (file names, topic#index); stamps and measurements are the same.
        assert_eq!(rows(&out), rows(&out_bag), "{topic}");
    }
    // The replay written as a bag (--mcap) reads back with the Python reader: every topic
    // and count as mcap.json says, h13 as replay.csv has it, the log times the frames' stamps.
    let out_mcap = dir.join("out-mcap");
    let written = dir.join("replay.mcap");
    let o = replay(
        &dir,
        &png,
        &out_mcap,
        &["--mcap", written.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = common::read_bag_with_python(&py, &written);
    let note: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_mcap.join("mcap.json")).unwrap())
            .unwrap();
    common::assert_counts_match(&read, &note);
    assert_eq!(read["topics"]["/camera/image"]["count"], 24);
    let csv = std::fs::read_to_string(out_mcap.join("replay.csv")).unwrap();
    let h13: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(4).unwrap().parse().unwrap())
        .collect();
    let stamps: Vec<f64> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
        .collect();
    let topic = &read["topics"]["/homing/h13"];
    for (i, (v, t)) in topic["values"]
        .as_array()
        .unwrap()
        .iter()
        .zip(topic["log_times"].as_array().unwrap())
        .enumerate()
    {
        assert!(
            (v.as_f64().unwrap() - h13[i]).abs() < 1e-6,
            "h13 of frame {i}"
        );
        assert_eq!(
            t.as_u64().unwrap(),
            (stamps[i] * 1e9).round() as u64,
            "log time of frame {i}"
        );
    }
    assert_eq!(read["topics"]["/homing/path"]["values"][0], 24);

    // Without --topic the first image topic is read and the other one reported.
    let out_default = dir.join("out-bag-default");
    assert!(replay(&dir, &bag, &out_default, &[]).status.success());
    let s = summary(&out_default);
    assert_eq!(s["topic"], "/camera/image_raw");
    assert_eq!(s["other_image_topics"][0], "/camera/image_raw/compressed");
    // A bag cut short (its recorder killed) is replayed up to the cut, and says so.
    let bytes = std::fs::read(&bag).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out_cut = dir.join("out-cut");
    let o = replay(&dir, &cut, &out_cut, &[]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("ends early"));
    let s = summary(&out_cut);
    let n = s["frames"].as_u64().unwrap();
    assert!(n > 0 && n < 24, "{n} frames of a half bag");
    assert!(s["cut_short"].as_str().unwrap().contains("cut.mcap"));
    assert_eq!(rows(&out)[..n as usize + 1], rows(&out_cut)[..]);

    // A rosbag2 folder (metadata.yaml and the .mcap) is read as its bag.
    let bag_dir = dir.join("my_bag");
    std::fs::create_dir_all(&bag_dir).unwrap();
    std::fs::copy(&bag, bag_dir.join("my_bag_0.mcap")).unwrap();
    std::fs::write(
        bag_dir.join("metadata.yaml"),
        "rosbag2_bagfile_information: {}\n",
    )
    .unwrap();
    let out_dir = dir.join("out-bag-folder");
    assert!(replay(&dir, &bag_dir, &out_dir, &[]).status.success());
    assert_eq!(rows(&out), rows(&out_dir));
}

#[test]
fn bad_recordings_are_named() {
    let dir = common::temp_dir("replay-bad");
    let img = homing::vision::GrayImage::new(64, 48, vec![0.5; 64 * 48]);
    img.save_png(&dir.join("target.png")).unwrap();
    std::fs::create_dir_all(dir.join("frames")).unwrap();
    img.save_png(&dir.join("frames/frame_a.png")).unwrap();
    std::fs::write(dir.join("not-a-bag.mcap"), "hello").unwrap();
    let d = dir.display().to_string();
    let run = |args: &[&str]| {
        let o = common::homing(args);
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    let target = format!("{d}/target.png");
    let frames = format!("{d}/frames");
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec![frames.clone()], "--rate"),
        (vec![frames.clone(), "--rate=-1".into()], "--rate"),
        (vec![format!("{d}/nothing")], "no such folder"),
        (vec![format!("{d}/not-a-bag.mcap")], "MCAP"),
        (
            vec![
                frames.clone(),
                "--rate".into(),
                "5".into(),
                "--topic".into(),
                "/x".into(),
            ],
            "--topic",
        ),
        (vec![frames.clone(), "--rate".into(), "5".into()], "640×480"),
        (
            vec![
                frames.clone(),
                "--rate".into(),
                "5".into(),
                "--camera".into(),
                format!("{d}/target.png"),
            ],
            "UTF-8",
        ),
        (
            vec![
                frames.clone(),
                "--rate".into(),
                "5".into(),
                "--poses".into(),
                format!("{d}/target.png"),
            ],
            "poses",
        ),
    ];
    for (extra, needle) in cases {
        let mut args = vec![
            "replay".to_string(),
            "--target".into(),
            target.clone(),
            "--out".into(),
            format!("{d}/out"),
        ];
        args.extend(extra);
        let a: Vec<&str> = args.iter().map(String::as_str).collect();
        let (code, err) = run(&a);
        assert_eq!(code, Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert!(!err.contains("panicked"), "{err}");
    }
    assert!(!dir.join("out").exists(), "no output for bad input");
}
