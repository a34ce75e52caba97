//! Sweeps and Monte Carlo studies: determinism across thread counts, a parameter without effect
//! in theory, and bad arguments.

mod common;

use std::process::Command;

use homing::app::montecarlo::{montecarlo, summarise, Region, SensorKind};
use homing::app::sweep::{sweep, SweepParam, SweepSpec};
use homing::scenario::Scenario;

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn montecarlo_is_the_same_for_any_thread_count() {
    let mut base = Scenario::preset("thesis-i").unwrap();
    base.sim.duration = 30.0;
    base.trajectory.t1 = 10.0;
    base.trajectory.t2 = 25.0;
    base.noise.sigma = 0.05;
    let region = Region::default();
    let one = in_pool(1, || montecarlo(&base, 64, 7, &region, &|| ()));
    let two = in_pool(2, || montecarlo(&base, 64, 7, &region, &|| ()));
    let three = in_pool(3, || montecarlo(&base, 64, 7, &region, &|| ()));
    assert_eq!(one, two);
    assert_eq!(one, three);
    assert_eq!(
        summarise(&base.name, 7, region, SensorKind::Analytic, &one),
        summarise(&base.name, 7, region, SensorKind::Analytic, &two)
    );
    // A different seed draws different starts.
    let other = in_pool(2, || montecarlo(&base, 64, 8, &region, &|| ()));
    assert_ne!(one[0].start, other[0].start);
}

#[test]
fn noise_sweep_is_the_same_for_any_thread_count() {
    let base = Scenario::preset("thesis-ii").unwrap();
    let spec = SweepSpec {
        param: SweepParam::Noise,
        from: 0.0,
        to: 0.2,
        steps: 3,
        runs: 4,
    };
    let a = in_pool(1, || sweep(&base, &spec, &|| ()));
    let b = in_pool(2, || sweep(&base, &spec, &|| ()));
    assert_eq!(a, b);
    // Runs at one noise level differ from each other (distinct seeds), and σ = 0 has no spread.
    let p = &a[2];
    assert_ne!(p.runs[0], p.runs[1]);
    assert_eq!(a[0].x_m.unwrap().std, 0.0);
}

/// With the controller knowing αx exactly, αx cancels from the closed loop (method §8: ω and v
/// scale out of h13 and ψ = −arctan(e_tx/αx)): every value gives the same final error.
#[test]
fn alpha_x_known_exactly_has_no_effect() {
    let base = Scenario::preset("thesis-iii").unwrap();
    let spec = SweepSpec {
        param: SweepParam::AlphaX,
        from: 400.0,
        to: 1600.0,
        steps: 7,
        runs: 1,
    };
    let points = sweep(&base, &spec, &|| ());
    let first = points[0].runs[0].final_error.unwrap();
    for p in &points {
        let e = p.runs[0].final_error.expect("runs to the end");
        assert!((e.x_m - first.x_m).abs() < 1e-7, "{} {}", e.x_m, first.x_m);
        assert!((e.z_m - first.z_m).abs() < 1e-7);
        assert!((e.phi_deg - first.phi_deg).abs() < 1e-6);
    }
    // While a wrong focal length assumed by the controller does change the result.
    let wrong = SweepSpec {
        param: SweepParam::Focal,
        from: 5.0,
        to: 7.0,
        steps: 2,
        runs: 1,
    };
    let w = sweep(&Scenario::preset("thesis-i").unwrap(), &wrong, &|| ());
    let (a, b) = (
        w[0].runs[0].final_error.unwrap(),
        w[1].runs[0].final_error.unwrap(),
    );
    assert!((a.x_m - b.x_m).abs() > 1e-6 || (a.phi_deg - b.phi_deg).abs() > 1e-5);
}

/// A principal-point offset in v has no effect while the plane has ny = 0: h13 and h33 do not
/// depend on it (the controller ignores y0 in method §8); one in u does.
#[test]
fn y0_offset_has_no_effect_with_a_vertical_plane() {
    let base = Scenario::preset("thesis-i").unwrap();
    let spec = |param| SweepSpec {
        param,
        from: -40.0,
        to: 40.0,
        steps: 3,
        runs: 1,
    };
    let y = sweep(&base, &spec(SweepParam::Y0), &|| ());
    let ys: Vec<f64> = y
        .iter()
        .map(|p| p.runs[0].final_error.unwrap().x_m)
        .collect();
    assert!((ys[0] - ys[2]).abs() < 1e-9, "{ys:?}");
    let x = sweep(&base, &spec(SweepParam::X0), &|| ());
    let xs: Vec<f64> = x
        .iter()
        .map(|p| p.runs[0].final_error.unwrap().x_m)
        .collect();
    assert!((xs[0] - xs[2]).abs() > 1e-3, "{xs:?}");
}

/// Values at which the run cannot start are reported with the reason, not dropped.
#[test]
fn invalid_values_are_reported_not_dropped() {
    let base = Scenario::preset("thesis-i").unwrap();
    let spec = SweepSpec {
        param: SweepParam::D,
        from: 0.0,
        to: 10.0,
        steps: 3,
        runs: 1,
    };
    let p = sweep(&base, &spec, &|| ());
    assert_eq!(p.len(), 3);
    assert_eq!(p[0].ended_runs, 0);
    assert!(p[0].x_m.is_none());
    assert!(p[0].runs[0].status.contains("controller.d"));
    assert_eq!(p[2].ended_runs, 1);
}

fn homing(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_homing"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bad_study_arguments_exit_2_with_a_clear_error() {
    let cases: &[(&[&str], &str)] = &[
        (&["sweep", "--param", "speed"], "unknown parameter"),
        (
            &["sweep", "--param", "d", "--from", "5", "--to", "1"],
            "--from",
        ),
        (&["sweep", "--param", "d", "--steps", "0"], "--steps"),
        (&["sweep", "--param", "noise", "--runs", "0"], "--runs"),
        (&["sweep", "--param", "d", "--from", "nan"], "finite"),
        (&["montecarlo", "--runs", "0"], "--runs"),
        (
            &["montecarlo", "--runs", "5", "--region", "-5,5,-20,0,-10,10"],
            "zmax",
        ),
        (
            &["montecarlo", "--runs", "5", "--region", "-5,5,-20"],
            "six numbers",
        ),
        (
            &[
                "montecarlo",
                "--runs",
                "5",
                "--region",
                "5,-5,-20,-2,-10,10",
            ],
            "exceeds",
        ),
    ];
    for (args, needle) in cases {
        let o = homing(args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(
            err.contains(needle),
            "{args:?}: expected {needle:?} in {err}"
        );
        assert!(!err.contains("panicked"));
    }
}

#[test]
fn cli_studies_write_their_outputs() {
    let dir = common::temp_dir("studies");
    let s = dir.join("sweep");
    let o = homing(&[
        "sweep",
        "--param",
        "nz",
        "--from",
        "-2",
        "--to",
        "-0.5",
        "--steps",
        "4",
        "--out",
        s.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["points"].as_array().unwrap().len(), 4);
    let csv = std::fs::read_to_string(s.join("sweep.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5);
    assert!(s.join("sweep.png").exists() && s.join("sweep.svg").exists());

    let m = dir.join("mc");
    let o = homing(&[
        "montecarlo",
        "--runs",
        "20",
        "--seed",
        "3",
        "--out",
        m.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["runs"], 20);
    assert_eq!(v["convergence"].as_array().unwrap().len(), 3);
    let csv = std::fs::read_to_string(m.join("runs.csv")).unwrap();
    assert_eq!(csv.lines().count(), 21);
    assert!(m.join("map.png").exists());
}

/// A Monte Carlo study run as three shards in separate processes and merged is, file for file
/// and byte for byte, the unsharded run; the merge refuses an incomplete, doubled or mixed set.
#[test]
fn shards_merge_into_the_unsharded_study_byte_for_byte() {
    let dir = common::temp_dir("shards");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let study = [
        "montecarlo",
        "--runs",
        "40",
        "--seed",
        "3",
        "--preset",
        "thesis-i",
    ];
    let run = |extra: &[&str]| {
        let o = homing(&[&study[..], extra].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run(&["--out", &path("whole")]);
    for k in 1..=3 {
        run(&[
            "--shard",
            &format!("{k}/3"),
            "--out",
            &path(&format!("s{k}")),
        ]);
    }
    // Another study's shard: another seed.
    let o = homing(&[
        "montecarlo",
        "--runs",
        "40",
        "--seed",
        "4",
        "--preset",
        "thesis-i",
        "--shard",
        "2/3",
        "--out",
        &path("other"),
    ]);
    assert!(o.status.success());
    let o = homing(&[
        "merge",
        &path("s3"),
        &path("s1"),
        &path("s2"),
        "--out",
        &path("merged"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let files = |d: &str| {
        let mut names: Vec<String> = std::fs::read_dir(dir.join(d))
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    };
    assert_eq!(files("whole"), files("merged"));
    assert!(files("whole").contains(&"map.png".to_string()));
    for f in files("whole") {
        let a = std::fs::read(dir.join("whole").join(&f)).unwrap();
        let b = std::fs::read(dir.join("merged").join(&f)).unwrap();
        assert!(a == b, "{f} differs");
    }
    // A hand-edited shard number is refused, not indexed with.
    let forged = dir.join("forged");
    std::fs::create_dir_all(&forged).unwrap();
    let text = std::fs::read_to_string(dir.join("s1").join("shard.json")).unwrap();
    let text = text.replacen("\"k\":1,", "\"k\":0,", 1);
    assert!(text.contains("\"k\":0,"));
    std::fs::write(forged.join("shard.json"), text).unwrap();
    // A shard from before the gate was counted: its runs lack the tally, which is not made up.
    let old = dir.join("old");
    std::fs::create_dir_all(&old).unwrap();
    let mut shard: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s1").join("shard.json")).unwrap())
            .unwrap();
    for r in shard["results"].as_array_mut().unwrap() {
        assert!(r.as_object_mut().unwrap().remove("gate").is_some());
    }
    std::fs::write(old.join("shard.json"), shard.to_string()).unwrap();
    for (args, expect) in [
        (
            vec![path("old"), path("s2"), path("s3")],
            "missing field `gate`",
        ),
        (
            vec![path("forged"), path("s2"), path("s3")],
            "is not a shard",
        ),
        (vec![path("s1"), path("s2")], "shards missing: [3] of 3"),
        (
            vec![path("s1"), path("s2"), path("s2"), path("s3")],
            "given twice",
        ),
        (
            vec![path("s1"), path("other"), path("s3")],
            "the seed differs",
        ),
        (vec![path("whole")], "shard.json"),
    ] {
        let mut a = vec!["merge".to_string()];
        a.extend(args);
        a.extend(["--out".to_string(), path("bad")]);
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        let o = homing(&a);
        assert_eq!(o.status.code(), Some(2), "{a:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(expect), "{a:?}: {err}");
        assert!(!dir.join("bad").exists());
    }
}

/// A Monte Carlo study on rendered images (short runs) as two shards in separate processes,
/// merged, is byte for byte the unsharded study; each run carries the analytic run from its
/// start, the same as the analytic study's; an image shard does not merge with an analytic one.
#[test]
fn image_studies_shard_merge_and_carry_their_analytic_twins() {
    let dir = common::temp_dir("image-shards");
    let path = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let study = [
        "montecarlo",
        "--sensor",
        "images",
        "--runs",
        "4",
        "--seed",
        "5",
        "--duration",
        "2",
    ];
    let run = |extra: &[&str]| {
        let o = homing(&[&study[..], extra].concat());
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        o
    };
    let o = run(&["--out", &path("whole"), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["sensor"], "images");
    assert_eq!(v["analytic_convergence"].as_array().unwrap().len(), 3);
    for k in 1..=2 {
        run(&[
            "--shard",
            &format!("{k}/2"),
            "--out",
            &path(&format!("s{k}")),
        ]);
    }
    let o = homing(&["merge", &path("s2"), &path("s1"), "--out", &path("merged")]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in ["runs.csv", "summary.json", "map.png", "map.svg"] {
        let a = std::fs::read(dir.join("whole").join(f)).unwrap();
        let b = std::fs::read(dir.join("merged").join(f)).unwrap();
        assert!(a == b, "{f} differs");
    }
    // The analytic twins are the analytic study's runs from the same starts.
    let text = homing::scenario::SERVO_SMOOTH;
    let scenario_file = dir.join("servo-smooth.toml");
    std::fs::write(&scenario_file, text).unwrap();
    let o = homing(&[
        "montecarlo",
        "--runs",
        "4",
        "--seed",
        "5",
        "--duration",
        "2",
        "--region",
        "-2,2,-8,-3,-15,15",
        scenario_file.to_str().unwrap(),
        "--out",
        &path("analytic"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The header, and the rows' fields.
    let table = |d: &str| -> (Vec<String>, Vec<Vec<String>>) {
        let text = std::fs::read_to_string(dir.join(d).join("runs.csv")).unwrap();
        let mut lines = text.lines().map(csv_fields);
        (lines.next().unwrap(), lines.collect())
    };
    let ((img_head, img), (ana_head, ana)) = (table("whole"), table("analytic"));
    let col = |head: &[String], name: &str| {
        head.iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("no column {name} in {head:?}"))
    };
    assert_eq!(img.len(), 4);
    for (i, a) in img.iter().zip(&ana) {
        // Same start; the twin's distance and heading are the analytic run's.
        assert_eq!(i[1..4], a[1..4]);
        assert_eq!(
            i[col(&img_head, "analytic_distance_m")],
            a[col(&ana_head, "distance_m")],
            "distance"
        );
        assert_eq!(
            i[col(&img_head, "analytic_phi_deg")],
            a[col(&ana_head, "phi_deg")],
            "heading"
        );
    }
    // An image shard and an analytic shard are different studies.
    let o = homing(&[
        "montecarlo",
        "--runs",
        "4",
        "--seed",
        "5",
        "--duration",
        "2",
        "--region",
        "-2,2,-8,-3,-15,15",
        scenario_file.to_str().unwrap(),
        "--shard",
        "2/2",
        "--out",
        &path("analytic-s2"),
    ]);
    assert!(o.status.success());
    let o = homing(&[
        "merge",
        &path("s1"),
        &path("analytic-s2"),
        "--out",
        &path("mixed"),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("the sensor differs"), "{err}");
}

/// The fields of a CSV line (quoted fields may hold commas; quotes doubled inside).
fn csv_fields(line: &str) -> Vec<String> {
    let (mut out, mut field, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match (c, quoted) {
            ('"', true) if chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            ('"', _) => quoted = !quoted,
            (',', false) => out.push(std::mem::take(&mut field)),
            _ => field.push(c),
        }
    }
    out.push(field);
    out
}
