//! Helpers shared by the integration tests: the binary, scratch folders, the short image run.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};

/// Runs the `homing` binary with `args`.
pub fn homing(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_homing"))
        .args(args)
        .output()
        .expect("the binary runs")
}

/// A scratch folder of a test, removed with what it holds when the value is dropped (also when
/// the test fails: the unwinding drops it).
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// An empty scratch folder of this test process, named by `tag`, removed when dropped.
pub fn temp_dir(tag: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("homing-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// The embedded servo scenario from near the goal, short and at one sample per pixel: a run of
/// 15 s that reaches the goal in a few seconds of computing.
pub fn short_servo_text() -> String {
    homing::scenario::SERVO_DEFAULT
        .replace("x = -0.6\n", "x = -0.3\n")
        .replace("z = -5.5\n", "z = -2.5\n")
        .replace("phi_deg = -9.0\n", "phi_deg = -8.0\n")
        .replace("t1 = 20.0", "t1 = 6.0")
        .replace("t2 = 40.0", "t2 = 12.0")
        .replace("duration = 50.0", "duration = 30.0")
        .replace("supersampling = 2", "supersampling = 1")
}

/// The Python `mcap` reader's view of a bag (tests/mcap_peer/read_bag.py): profile, and per
/// topic the schema, count, log times and some decoded values.
pub fn read_bag_with_python(python: &str, bag: &std::path::Path) -> serde_json::Value {
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/mcap_peer/read_bag.py");
    let o = Command::new(python)
        .arg(script)
        .arg(bag)
        .output()
        .expect("python runs");
    assert!(
        o.status.success(),
        "read_bag.py: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_slice(&o.stdout).expect("read_bag.py prints JSON")
}

/// The topics and counts the Python reader found are those `mcap.json` says were written, and
/// the file is a ROS 2 bag.
pub fn assert_counts_match(read: &serde_json::Value, note: &serde_json::Value) {
    assert_eq!(read["profile"], "ros2");
    let written = note["messages"].as_object().expect("mcap.json messages");
    let found = read["topics"].as_object().expect("topics");
    assert_eq!(
        written.len(),
        found.len(),
        "topics: wrote {written:?}, read {:?}",
        found.keys()
    );
    let mut total = 0;
    for (topic, n) in written {
        assert_eq!(found[topic]["count"], *n, "{topic}");
        total += n.as_u64().unwrap();
    }
    assert_eq!(read["statistics_messages"], total);
}

/// The python with `mcap` and `mcap_ros2` (HOMING_MCAP_PYTHON, else python3), if it has them.
pub fn mcap_python() -> Option<String> {
    let py = std::env::var("HOMING_MCAP_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = std::process::Command::new(&py)
        .args(["-c", "import mcap, mcap_ros2"])
        .output()
        .is_ok_and(|o| o.status.success());
    if ok {
        return Some(py);
    }
    if std::env::var_os("HOMING_REQUIRE_MCAP").is_some() {
        panic!("HOMING_REQUIRE_MCAP is set but {py} has no mcap and mcap_ros2 packages");
    }
    eprintln!(
        "SKIPPED: no python with the mcap and mcap-ros2-support packages (set HOMING_MCAP_PYTHON)"
    );
    None
}

/// The short image run arrived: status ok, within 5 cm and 1° of the goal, every command finite.
pub fn assert_short_run_arrived(run: &homing::sim::Run) {
    assert!(
        run.summary.status.is_ok(),
        "{}",
        run.summary.status.describe()
    );
    // It ended at its arrival, before the cap.
    assert!(
        run.summary.simulated < 30.0 - 1.0,
        "{}",
        run.summary.simulated
    );
    let e = run.summary.final_error;
    assert!(e.x.hypot(e.z) < 0.05, "final distance {}", e.x.hypot(e.z));
    assert!(
        e.phi.to_degrees().abs() < 1.0,
        "final heading {}",
        e.phi.to_degrees()
    );
    assert!(run.samples.iter().all(|x| x.cmd.is_finite()));
}
