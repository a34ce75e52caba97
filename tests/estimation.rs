//! The estimator on the closed loop (method §19): prediction over the vision latency and the
//! Kalman filter on the measured h13, h33 and ψ.

use homing::scenario::Scenario;
use homing::sim::Status;

fn preset_with(name: &str, extra: &str) -> Scenario {
    let text = homing::scenario::PRESETS
        .iter()
        .find(|(n, _)| *n == name)
        .unwrap()
        .1;
    let mut s = Scenario::from_toml_str(&format!("{text}\n{extra}"), name).unwrap();
    s.use_smooth_trajectory();
    s.validate().unwrap();
    s
}

fn with_latency(name: &str, latency: f64, predict: bool) -> Scenario {
    let mut s = preset_with(name, &format!("[filter]\npredict = {predict}\n"));
    s.sim.latency = latency;
    s.validate().unwrap();
    s
}

/// With a latency the controller measures the past: the first measurement is of the start
/// pose, taken before t = 0, and every command is computed from a pose one latency old.
#[test]
fn with_latency_the_measurements_are_of_the_past() {
    let s = with_latency("thesis-ii", 0.5, false);
    let r = s.run(true);
    let delay = (0.5 / s.sim.dt).round() as usize;
    // The robot turns in place first; the measured h13 at t is the true h13 at t − 0.5 s (the
    // start's before 0.5 s).
    let sensor = s.analytic_sensor();
    for k in [10usize, 60, 200, 1000] {
        let then = if k >= delay {
            r.samples[k - delay].error
        } else {
            r.samples[0].error
        };
        let truth = sensor.exact(&then).unwrap();
        let logged = r.samples[k].h;
        assert!(
            (logged[(0, 2)] - truth.h[(0, 2)]).abs() < 1e-9,
            "step {k}: {} against {}",
            logged[(0, 2)],
            truth.h[(0, 2)]
        );
    }
}

/// A latency of 100 ms: every preset still arrives, with and without the prediction. Of one
/// second: with it every preset arrives, without it each arrives later (or not at all) and
/// fights its limits (many more clipped commands).
#[test]
fn prediction_keeps_arrival_under_latency() {
    for (name, _) in homing::scenario::PRESETS {
        for predict in [true, false] {
            let r = with_latency(name, 0.1, predict).run(false);
            assert!(
                r.summary.status.is_ok(),
                "{name}, predict {predict}: {}",
                r.summary.status.describe()
            );
        }
        let with = with_latency(name, 1.0, true).run(false).summary;
        let without = with_latency(name, 1.0, false).run(false).summary;
        assert!(with.status.is_ok(), "{name}: {}", with.status.describe());
        let later = match (with.arrival_time, without.arrival_time) {
            (Some(a), Some(b)) => b > a,
            _ => true,
        };
        assert!(
            (later || !without.status.is_ok())
                && without.clipped_commands > 2 * with.clipped_commands,
            "{name}: with prediction {:?} s, {} clipped; without {:?} s, {} clipped",
            with.arrival_time,
            with.clipped_commands,
            without.arrival_time,
            without.clipped_commands
        );
    }
}

/// White noise σ = 0.05 on h13 and h33: unfiltered the robot never settles within 1 cm and
/// 0.1° (it ends `not arrived`); filtered it arrives.
#[test]
fn the_filter_lets_a_noisy_run_arrive() {
    let noisy = |extra: &str| {
        let mut s = preset_with("thesis-i", extra);
        s.noise.sigma = 0.05;
        s.noise.seed = 3;
        s
    };
    let raw = noisy("");
    let filtered = noisy("[filter]\nenabled = true\nh13_px = 0.05\nh33 = 0.05\n");
    assert!(raw.estimator.filter.is_none() && filtered.estimator.filter.is_some());
    let r = raw.run(false);
    assert!(
        matches!(r.summary.status, Status::NotArrived { .. }),
        "{}",
        r.summary.status.describe()
    );
    let f = filtered.run(false);
    assert!(f.summary.status.is_ok(), "{}", f.summary.status.describe());
    let e = f.summary.final_error;
    assert!(e.x.hypot(e.z) < 0.01 && e.phi.to_degrees().abs() < 0.1);
}
