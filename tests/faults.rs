//! Faults of the camera in the image loop (`[servo.faults]`, an occluder): the robot holds its
//! command through short gaps, stops when the gap outlasts the hold time, and resumes when
//! usable frames come back; it still reaches the goal.

mod common;

use homing::pose::Pose;
use homing::scenario::Scenario;
use homing::servo::{FaultyCamera, PoseCamera};
use homing::vision::GrayImage;

/// The short run near the goal of the servo tests, which stands and resumes after a stop.
fn short_run_with(extra: &str) -> homing::sim::Run {
    let text = common::short_servo_text()
        .replace("duration = 30.0", "duration = 30.0\nend_on_stop = false")
        + extra;
    let s = Scenario::from_toml_str(&text, "faults.toml").unwrap();
    assert!(!s.sim.end_on_stop);
    homing::servo::run_servo(&s, s.recorder(true)).unwrap().0
}

fn arrived(run: &homing::sim::Run, what: &str) {
    assert!(
        run.summary.status.is_ok(),
        "{what}: {}",
        run.summary.status.describe()
    );
    let e = run.summary.final_error;
    assert!(
        e.x.hypot(e.z) < 0.05,
        "{what}: final distance {}",
        e.x.hypot(e.z)
    );
    assert!(
        e.phi.to_degrees().abs() < 1.0,
        "{what}: heading {}",
        e.phi.to_degrees()
    );
    assert!(run.samples.iter().all(|x| x.cmd.is_finite()), "{what}");
}

/// The robot stood still (v = ω = 0) for a while inside [a, b].
fn stood_within(run: &homing::sim::Run, a: f64, b: f64) -> bool {
    run.samples
        .iter()
        .filter(|x| x.t >= a && x.t <= b)
        .filter(|x| x.cmd == homing::robot::Command::STOP)
        .count()
        > 50
}

#[test]
fn a_gap_longer_than_the_hold_time_stops_the_robot_and_it_resumes() {
    for (what, extra) in [
        ("dropped", "[servo.faults]\ndropped = [5.0, 8.5]\n"),
        ("frozen", "[servo.faults]\nfrozen = [5.0, 8.5]\n"),
        // The whole view blocked (a hand over the lens): with only the wall occluded, the front
        // end measures a board's homography instead (see BENCHMARKS.md, faults).
        (
            "occluded",
            "[servo.occluder]\ncorners = [[-12.0, -6.0, 2.0], [12.0, -6.0, 2.0], [12.0, 6.0, 2.0], [-12.0, 6.0, 2.0]]\nfrom = 5.0\nto = 8.5\n",
        ),
    ] {
        let run = short_run_with(extra);
        assert!(run.summary.safety_stops > 0, "{what}: no safety stop");
        assert!(stood_within(&run, 7.4, 8.5), "{what}: the robot did not stand");
        arrived(&run, what);
    }
}

#[test]
fn short_gaps_late_frames_and_exposure_are_ridden_through() {
    for (what, extra) in [
        ("corrupted", "[servo.faults]\ncorrupted = [5.0, 5.6]\n"),
        ("late", "[servo.faults]\nlate_frames = 1\n"),
        (
            "exposure",
            "[servo.faults]\nexposure = { at = 5.0, gain = 0.6 }\n",
        ),
    ] {
        let run = short_run_with(extra);
        if what == "corrupted" {
            assert!(run.summary.rejected_frames > 0, "{what}: nothing rejected");
        }
        assert_eq!(run.summary.safety_stops, 0, "{what}");
        arrived(&run, what);
    }
}

#[test]
fn a_camera_that_stays_silent_is_no_ok_run() {
    let run = short_run_with("[servo.faults]\ndropped = [5.0, 100.0]\n");
    let status = run.summary.status.describe();
    assert!(!run.summary.status.is_ok(), "{status}");
    assert!(status.contains("stood stopped at the end"), "{status}");
}

/// A camera of numbered frames, to see what the faults do to them.
struct Numbered;
impl PoseCamera for Numbered {
    fn capture(&mut self, t: f64, _pose: &Pose) -> Option<(f64, GrayImage)> {
        Some((t, GrayImage::filled(16, 16, (t / 10.0) as f32)))
    }
}

#[test]
fn each_fault_does_what_it_says() {
    let faults =
        |text: &str| toml::from_str::<homing::scenario::sections::FaultSettings>(text).unwrap();
    let q = Pose::ORIGIN;
    let mut c = FaultyCamera::new(Numbered, faults("dropped = [1.0, 2.0]"));
    assert!(c.capture(0.5, &q).is_some());
    assert!(c.capture(1.5, &q).is_none());
    assert_eq!(c.capture(2.5, &q).unwrap().0, 2.5);
    let mut c = FaultyCamera::new(Numbered, faults("frozen = [1.0, 2.0]"));
    let a = c.capture(1.0, &q).unwrap();
    let b = c.capture(1.5, &q).unwrap();
    assert_eq!((a.0, &a.1), (b.0, &b.1));
    assert_eq!(c.capture(2.5, &q).unwrap().0, 2.5);
    let mut c = FaultyCamera::new(Numbered, faults("late_frames = 2"));
    assert!(c.capture(0.0, &q).is_none() && c.capture(0.2, &q).is_none());
    assert_eq!(c.capture(0.4, &q).unwrap().0, 0.0);
    let mut c = FaultyCamera::new(Numbered, faults("corrupted = [0.0, 1.0]"));
    let img = c.capture(0.5, &q).unwrap().1;
    assert!(img.data.iter().any(|v| (*v - img.data[0]).abs() > 0.1));
    let mut c = FaultyCamera::new(Numbered, faults("exposure = { at = 1.0, gain = 0.5 }"));
    let before = c.capture(8.0, &q).unwrap().1.data[0];
    assert!((before - ((0.8f32 * 0.5 * 255.0).round() / 255.0)).abs() < 1e-6);
}
