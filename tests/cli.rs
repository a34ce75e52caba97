//! The command-line interface: outputs, exit codes and clear errors on bad input.

mod common;
use common::{homing, temp_dir};

#[test]
fn presets_lists_seven_lines() {
    let o = homing(&["presets"]);
    assert!(o.status.success());
    let text = String::from_utf8(o.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 7);
    assert!(lines[0].starts_with("thesis-i "));
    assert!(lines[6].starts_with("thesis-vii "));
}

#[test]
fn simulate_writes_outputs_and_json_summary() {
    let dir = temp_dir("sim");
    let out = dir.join("run");
    let o = homing(&[
        "simulate",
        "--preset",
        "thesis-ii",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("stdout is JSON");
    assert_eq!(v["status"], "ok");
    assert_eq!(v["case"], "two-step");
    for key in ["x_m", "z_m", "phi_deg"] {
        assert!(v["final_error"][key].as_f64().unwrap().abs() < 0.01);
    }
    for key in [
        "h13_0",
        "h33_0",
        "max_abs_v_mps",
        "max_abs_omega_dps",
        "duration_s",
        "dt_s",
    ] {
        assert!(v[key].as_f64().is_some(), "{key}");
    }
    let on_disk: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(on_disk, v);
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 22);
    assert_eq!(header[21], "law");
    // The run ended at its arrival, before its cap: one row per step up to then.
    let simulated = v["simulated_s"].as_f64().unwrap();
    assert_eq!(v["arrived"], true);
    assert!(simulated < v["duration_s"].as_f64().unwrap());
    assert_eq!(lines.count(), (simulated / 0.01).round() as usize + 1);
    for f in ["state", "homography", "error"] {
        for ext in ["png", "svg"] {
            let meta = std::fs::metadata(out.join(format!("{f}.{ext}"))).unwrap();
            assert!(meta.len() > 10_000, "{f}.{ext} is too small");
        }
    }
    let png = std::fs::read(out.join("state.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn bad_scenarios_exit_2_with_the_key_and_cause() {
    let dir = temp_dir("bad");
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "unknown.toml",
            "[start]\nx = -5.0\nz = -15.0\nphi_deg = 5.0\nspeed = 3\n",
            &["unknown field", "speed"],
        ),
        (
            "missing.toml",
            "[start]\nx = -5.0\nz = -15.0\n",
            &["phi_deg"],
        ),
        (
            "nan.toml",
            "[start]\nx = nan\nz = -15.0\nphi_deg = 5.0\n",
            &["start.x", "finite"],
        ),
        (
            "d.toml",
            "[start]\nx = -5.0\nz = -15.0\nphi_deg = 5.0\n[plane]\nd = 0.0\n",
            &["plane.d", "> 0"],
        ),
        (
            "times.toml",
            "[start]\nx = -5.0\nz = -15.0\nphi_deg = 5.0\n[trajectory]\nt1 = 50.0\nt2 = 50.0\n",
            &["trajectory.t1"],
        ),
        (
            "behind.toml",
            "[start]\nx = 0.0\nz = 20.0\nphi_deg = 0.0\n",
            &["start", "behind the camera"],
        ),
        ("syntax.toml", "[start\nx = 1\n", &["syntax.toml"]),
    ];
    for (name, text, needles) in cases {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        let o = homing(&[
            "simulate",
            p.to_str().unwrap(),
            "--out",
            dir.join("o").to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert!(!err.contains("panicked"), "{name}: {err}");
        assert!(
            err.contains(name),
            "{name}: error should name the file: {err}"
        );
        for n in *needles {
            assert!(err.contains(n), "{name}: error should mention {n:?}: {err}");
        }
        assert!(o.stdout.is_empty(), "{name}: nothing on stdout");
    }
    let o = homing(&["simulate", dir.join("absent.toml").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("absent.toml"));
    let o = homing(&["simulate", "--preset", "nope"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope"));
}

#[test]
fn a_run_that_cannot_start_exits_3_with_its_status() {
    let dir = temp_dir("stop");
    let p = dir.join("straight-behind.toml");
    std::fs::write(&p, "[start]\nx = 0.0\nz = -15.0\nphi_deg = 0.0\n").unwrap();
    let out = dir.join("o");
    let o = homing(&[
        "simulate",
        p.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(3));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(v["status"].as_str().unwrap().contains("ψ(0)"));
    assert!(out.join("summary.json").exists());
}

#[test]
fn out_that_is_a_file_is_refused_and_kept() {
    let dir = temp_dir("outfile");
    let f = dir.join("precious.txt");
    std::fs::write(&f, "keep me").unwrap();
    let o = homing(&["simulate", "--out", f.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read_to_string(&f).unwrap(), "keep me");
}

fn write_png(path: &std::path::Path, w: u32, h: u32, f: impl Fn(u32, u32) -> u8) {
    image::GrayImage::from_fn(w, h, |x, y| image::Luma([f(x, y)]))
        .save(path)
        .unwrap();
}

fn textured(x: u32, y: u32) -> u8 {
    let v = ((x as f32 * 0.31).sin() * (y as f32 * 0.17).cos() * 60.0
        + ((x * 7 + y * 13) % 29) as f32 * 3.0
        + ((x / 9 + y / 7) % 2) as f32 * 60.0) as i32;
    (v + 60).clamp(0, 255) as u8
}

#[test]
fn match_and_features_refuse_bad_images_clearly() {
    let dir = temp_dir("img");
    let good = dir.join("good.png");
    write_png(&good, 160, 120, textured);
    let other_size = dir.join("other.png");
    write_png(&other_size, 120, 160, textured);
    let one = dir.join("one.png");
    write_png(&one, 1, 1, |_, _| 100);
    let tiny = dir.join("tiny.png");
    write_png(&tiny, 10, 8, textured);
    let empty = dir.join("empty.png");
    std::fs::write(&empty, b"").unwrap();
    let text = dir.join("notes.png");
    std::fs::write(&text, b"this is not an image").unwrap();
    let truncated = dir.join("truncated.png");
    let bytes = std::fs::read(&good).unwrap();
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let missing = dir.join("missing.png");
    let cases: &[(&std::path::Path, &[&str])] = &[
        (&missing, &["missing.png", "cannot read"]),
        (&empty, &["empty.png", "empty"]),
        (&text, &["notes.png", "not a readable"]),
        (&truncated, &["truncated.png"]),
        (&one, &["one.png", "too small"]),
        (&tiny, &["tiny.png", "too small"]),
    ];
    for (bad, needles) in cases {
        for args in [
            vec!["match", good.to_str().unwrap(), bad.to_str().unwrap()],
            vec![
                "match",
                bad.to_str().unwrap(),
                good.to_str().unwrap(),
                "--json",
            ],
            vec!["features", bad.to_str().unwrap()],
        ] {
            let o = homing(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
            assert!(!err.contains("panicked"), "{err}");
            for n in *needles {
                assert!(err.contains(n), "{args:?}: expected {n:?} in {err}");
            }
            assert!(o.stdout.is_empty(), "no matrix on stdout for {args:?}");
        }
    }
    let o = homing(&[
        "match",
        good.to_str().unwrap(),
        other_size.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("differ in size"));
    // A readable image without texture: no estimate, exit 4, no matrix.
    let flat = dir.join("flat.png");
    write_png(&flat, 160, 120, |_, _| 128);
    let o = homing(&[
        "match",
        flat.to_str().unwrap(),
        good.to_str().unwrap(),
        "--json",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(4), "{err}");
    assert!(err.contains("flat.png") && err.contains("texture"), "{err}");
    assert!(o.stdout.is_empty());
    let o = homing(&[
        "match",
        good.to_str().unwrap(),
        good.to_str().unwrap(),
        "--ratio",
        "1.5",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--ratio"));
}

#[test]
fn match_reports_json_and_draws_matches() {
    let dir = temp_dir("matchjson");
    let a = dir.join("a.png");
    let b = dir.join("b.png");
    write_png(&a, 320, 240, textured);
    // B is A shifted by 7 px right and 4 px down.
    write_png(&b, 320, 240, |x, y| {
        if x >= 7 && y >= 4 {
            textured(x - 7, y - 4)
        } else {
            90
        }
    });
    let out = dir.join("o");
    let o = homing(&[
        "match",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let h = &v["homography"];
    assert!((h[0][2].as_f64().unwrap() - 7.0).abs() < 0.3, "{h}");
    assert!((h[1][2].as_f64().unwrap() - 4.0).abs() < 0.3, "{h}");
    assert_eq!(h[2][2].as_f64().unwrap(), 1.0);
    assert!(v["homography_inliers"].as_u64().unwrap() >= 10);
    assert!(
        v["fundamental"].is_null() && v["epipole_a"].is_null(),
        "planar pair: no F"
    );
    for k in [
        "features_a",
        "features_b",
        "matching",
        "homography",
        "fundamental",
        "total",
    ] {
        assert!(v["timing_ms"][k].as_f64().is_some(), "{k}");
    }
    assert!(out.join("matches.png").exists() && out.join("match.json").exists());
    // Refined from the inliers' patches, the shift (whole pixels here) is found to a
    // hundredth of a pixel.
    let o = homing(&[
        "match",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--json",
        "--photometric",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let refined: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // The report says the refinement was applied, and to how many of the inliers' patches.
    assert_eq!(v["photometric"]["state"], "off");
    assert_eq!(refined["photometric"]["state"], "applied");
    let (aligned, points) = (
        refined["photometric"]["aligned"].as_u64().unwrap(),
        refined["photometric"]["points"].as_u64().unwrap(),
    );
    assert!(
        aligned >= 20 && aligned <= points && points == v["homography_inliers"].as_u64().unwrap(),
        "{aligned} of {points}"
    );
    // The largest error of H at the image's corners against the true shift, px.
    let corner_error = |h: &serde_json::Value| {
        let m = |r: usize, c: usize| h[r][c].as_f64().unwrap();
        [(0.0, 0.0), (319.0, 0.0), (319.0, 239.0), (0.0, 239.0)]
            .iter()
            .map(|&(x, y)| {
                let w = m(2, 0) * x + m(2, 1) * y + m(2, 2);
                let u = (m(0, 0) * x + m(0, 1) * y + m(0, 2)) / w;
                let v = (m(1, 0) * x + m(1, 1) * y + m(1, 2)) / w;
                (u - x - 7.0).hypot(v - y - 4.0)
            })
            .fold(0.0, f64::max)
    };
    let (keypoints_only, photometric) = (
        corner_error(&v["homography"]),
        corner_error(&refined["homography"]),
    );
    assert!(
        photometric < 0.01 && photometric < keypoints_only / 2.0,
        "{photometric} px refined against {keypoints_only} px"
    );
    // Without the guided rounds the homography comes from the ratio-test matches alone.
    let o = homing(&[
        "match",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--json",
        "--no-guided",
    ]);
    assert!(o.status.success());
    let plain: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(plain["guided_matches"].as_u64(), Some(0));
    assert!(plain["homography_inliers"].as_u64() <= plain["matches"].as_u64());
    assert!(v["homography_inliers"].as_u64() >= plain["homography_inliers"].as_u64());
    let o = homing(&[
        "features",
        a.to_str().unwrap(),
        "--json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        v["count"].as_u64().unwrap() as usize,
        v["keypoints"].as_array().unwrap().len()
    );
    assert!(out.join("keypoints.png").exists());
    assert!(v["keypoints"][0].get("descriptor").is_none());
    // With --descriptors, each keypoint's descriptor: the library's, unit length, in order.
    let o = homing(&["features", a.to_str().unwrap(), "--json", "--descriptors"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let img = homing::vision::GrayImage::load(&a).unwrap();
    let (f, _) = homing::vision::pipeline::timed_features(&img, &Default::default());
    let kps = v["keypoints"].as_array().unwrap();
    assert_eq!(kps.len(), f.len());
    // Which octave the scale space started from, as the library says; the line says so too.
    assert_eq!(v["first_octave"].as_i64(), Some(i64::from(f.first_octave)));
    for (flag, first) in [(None, f.first_octave), (Some("--upsample"), -1)] {
        let mut args = vec!["features", a.to_str().unwrap()];
        args.extend(flag);
        let o = homing(&args);
        assert!(o.status.success());
        let line = String::from_utf8_lossy(&o.stdout);
        assert_eq!(
            line.contains("(first octave doubled)"),
            first == -1,
            "{line}"
        );
    }
    for (k, d) in kps.iter().zip(&f.descriptors) {
        let got: Vec<f32> = k["descriptor"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap() as f32)
            .collect();
        assert_eq!(got.as_slice(), d.as_slice());
        let norm: f32 = got.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!((norm - 1.0).abs() < 1e-4, "{norm}");
    }
    // features takes only the options it uses: the matching ones are refused, and
    // --descriptors needs --json.
    for extra in [
        &["--ratio", "0.7"][..],
        &["--no-guided"],
        &["--descriptors"],
    ] {
        let mut args = vec!["features", a.to_str().unwrap()];
        args.extend_from_slice(extra);
        let o = homing(&args);
        assert_eq!(o.status.code(), Some(2), "{extra:?}");
    }
}

#[test]
fn compare_runs_both_trajectories() {
    let dir = temp_dir("compare");
    let o = homing(&[
        "compare",
        "--preset",
        "thesis-vi",
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["seed"]["case"], "two-step");
    assert_eq!(v["smooth"]["case"], "smooth");
    assert!(v["smooth"]["max_abs_v_mps"].as_f64().unwrap() <= 0.5 + 1e-9);
    assert!(dir.join("compare.png").exists() && dir.join("compare.json").exists());
}

#[test]
fn montecarlo_takes_the_trajectory_override() {
    let dir = temp_dir("mc-smooth");
    let o = homing(&[
        "montecarlo",
        "--runs",
        "12",
        "--preset",
        "thesis-i",
        "--trajectory",
        "smooth",
        "--duration",
        "300",
        "--out",
        dir.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    // The robot's limits come with the smooth trajectory.
    assert!(v["max_abs_v_mps"].as_f64().unwrap() <= 0.5 + 1e-9);
    let csv = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    assert!(csv
        .lines()
        .skip(1)
        .all(|l| !l.contains("two-step") && !l.contains("three-step")));
    let bad = homing(&["montecarlo", "--runs", "2", "--trajectory", "spline"]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--trajectory 'spline'"));
}

#[test]
fn ros2_bad_input_is_named() {
    let dir = common::temp_dir("ros2-args");
    let goal = dir.join("goal.png");
    homing::vision::GrayImage::filled(64, 48, 0.5)
        .save_png(&goal)
        .unwrap();
    let g = goal.to_str().unwrap();
    // Neither a goal image nor a capture; both; a missing image; a domain out of range; a
    // capture that would overwrite a file; a timeout that is no time.
    for (args, says) in [
        (vec!["ros2"], "--target"),
        (
            vec!["ros2", "--target", g, "--capture-target", "x.png"],
            "cannot be used with",
        ),
        (
            vec!["ros2", "--target", "/nonexistent/goal.png"],
            "/nonexistent/goal.png",
        ),
        (
            vec!["ros2", "--target", g, "--domain-id", "300"],
            "domain id 300",
        ),
        (vec!["ros2", "--capture-target", g], "not overwritten"),
        (
            vec!["ros2", "--target", g, "--image-timeout", "nan"],
            "--image-timeout",
        ),
    ] {
        let out = common::homing(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    // Without the feature the command says how to get it.
    if !cfg!(feature = "ros2") {
        let out = common::homing(&["ros2", "--target", g]);
        assert_eq!(out.status.code(), Some(1));
        assert!(String::from_utf8_lossy(&out.stderr).contains("--features ros2"));
    }
}

/// The README's command table is one table (no row split off by a blank line or a stray `|`),
/// and every command it names runs with `--help` (the `ros2` command only where built in).
#[test]
fn every_readme_command_row_is_a_table_row_whose_command_has_help() {
    let readme = include_str!("../README.md");
    let section = readme
        .split("\n## Commands\n")
        .nth(1)
        .expect("a Commands section")
        .split("\n## ")
        .next()
        .unwrap();
    let lines: Vec<&str> = section.trim().lines().collect();
    let table: Vec<&str> = lines
        .iter()
        .copied()
        .take_while(|l| l.starts_with('|'))
        .collect();
    assert!(table.len() > 10, "the table: {table:?}");
    assert!(
        lines[table.len()..].iter().all(|l| !l.starts_with('|')),
        "a row outside the table"
    );
    assert_eq!(table[1], "|---|---|");
    let mut commands = std::collections::BTreeSet::new();
    for row in &table[2..] {
        // Two cells: `| command | what it does |` (a `\|` inside a cell is not a border).
        let cells = row.replace("\\|", "").matches('|').count();
        assert_eq!(cells, 3, "{row}");
        if let Some(rest) = row.strip_prefix("| `homing ") {
            let name: String = rest
                .chars()
                .take_while(|c| c.is_ascii_alphanumeric())
                .collect();
            commands.insert(name);
        }
    }
    assert!(commands.len() >= 10, "{commands:?}");
    for name in &commands {
        let o = homing(&[name, "--help"]);
        if name == "ros2" && !o.status.success() {
            // Without the `ros2` feature the command says so.
            assert!(
                String::from_utf8_lossy(&o.stderr).contains("ros2"),
                "{name}"
            );
            continue;
        }
        assert!(
            o.status.success(),
            "{name} --help: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(
            String::from_utf8_lossy(&o.stdout).contains("Usage"),
            "{name}"
        );
    }
}

/// `--law` picks the law on every command that runs the loop; an unknown one is bad input.
#[test]
fn law_flag_is_applied_and_checked() {
    let dir = temp_dir("law");
    let out = dir.join("pbvs");
    let o = homing(&[
        "simulate",
        "--preset",
        "thesis-vi",
        "--law",
        "pbvs",
        "--out",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["law"], "pbvs");
    assert_eq!(v["case"], "none");
    assert_eq!(v["status"], "ok");
    // Each command's own required arguments given, so that --law is what is refused.
    for args in [
        vec!["simulate"],
        vec!["montecarlo", "--runs", "1"],
        vec!["servo"],
        vec!["sweep", "--param", "d"],
        vec!["replay", "--target", "none.png", "none"],
        vec!["ros2", "--target", "none.png"],
    ] {
        let o = homing(&[&args[..], &["--law", "lqr"]].concat());
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("--law 'lqr'"), "{args:?}: {err}");
    }
    let o = homing(&["montecarlo", "--runs", "1", "--sensor", "lidar"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr)
        .contains("--sensor 'lidar': unknown (one of analytic, images)"));
    let o = homing(&["simulate", "--law", "lqr"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("one of homography, ibvs, pbvs"));
}
