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

/// An empty scratch folder of this test process, named by `tag`.
pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("homing-test-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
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
        .replace("duration = 50.0", "duration = 15.0")
        .replace("supersampling = 2", "supersampling = 1")
}
