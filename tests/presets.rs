//! The seed's seven configurations run end to end (method §10), and the behaviours method §12
//! describes for the seed's trajectories show where they occur.

use homing::scenario::{Scenario, PRESETS};
use homing::sim::Run;

fn run(name: &str) -> (Scenario, Run) {
    let s = Scenario::preset(name).unwrap();
    let r = s.run(true);
    (s, r)
}

fn all_finite(r: &Run) -> bool {
    r.samples.iter().all(|s| {
        s.pose.is_finite()
            && s.cmd.is_finite()
            && s.h.iter().all(|v| v.is_finite())
            && s.desired.is_finite()
    })
}

/// Every preset runs with finite values until it arrives; the seed's configuration i never does
/// (its 3.1 cm residual, method §12): it runs to its cap and says so.
#[test]
fn all_presets_run_to_their_end_with_finite_values() {
    for (name, _) in PRESETS {
        let (s, r) = run(name);
        let status = &r.summary.status;
        let last_t = r.samples.last().unwrap().t;
        if *name == "thesis-i" {
            let homing::sim::Status::NotArrived { distance_m, .. } = *status else {
                panic!("{name}: {}", status.describe());
            };
            assert!((distance_m - 0.031).abs() < 0.001, "{}", status.describe());
            assert_eq!(r.samples.len(), s.sim.steps() + 1, "{name}");
        } else {
            assert!(status.is_ok(), "{name}: {}", status.describe());
            // It ended at arrival, before its cap: the settling time after T2, within the
            // tolerance throughout.
            let at = r.summary.arrival_time.unwrap();
            let settle = s.sim.arrival.settle_s;
            assert!(last_t < s.sim.duration, "{name}");
            assert!(last_t >= s.trajectory.t2 + settle - s.sim.dt, "{name}");
            assert!(at <= last_t - settle + 0.5 * s.sim.dt, "{name}");
        }
        assert!(all_finite(&r), "{name}: non-finite sample");
        let e = r.summary.final_error;
        // Every seed configuration ends near the goal; i keeps a few centimetres (below).
        assert!(
            e.x.hypot(e.z) < 0.05,
            "{name}: final distance {}",
            e.x.hypot(e.z)
        );
        assert!(
            e.phi.to_degrees().abs() < 0.5,
            "{name}: final heading {}",
            e.phi.to_degrees()
        );
        // The output errors are regulated: h13 → 0, h33 → 1 at the end.
        let last = r.samples.last().unwrap();
        assert!(
            last.h[(0, 2)].abs() < 0.5 && (last.h[(2, 2)] - 1.0).abs() < 1e-3,
            "{name}"
        );
    }
}

/// Where ψ(T2) ≠ 0, h13ᵈ jumps to 0 at T2 and ω jumps with it; where ψ(T2) ≈ 0 there is no jump.
#[test]
fn omega_jumps_at_t2_exactly_when_psi_has_not_decayed() {
    let (s, r) = run("thesis-i");
    let psi_t2 = r.summary.psi_t2.unwrap().to_degrees();
    assert!(psi_t2.abs() > 5.0, "ψ(T2) = {psi_t2}°");
    let jump_t = r.summary.max_omega_step_t;
    assert!(
        jump_t > s.trajectory.t2 && jump_t <= s.trajectory.t2 + s.sim.control_period + 1e-9,
        "jump at {jump_t}"
    );
    assert!(r.summary.max_omega_step.to_degrees() > 10.0);
    // Residual error: the robot is not at the goal, it is on the family h13 = 0, h33 = 1.
    let e = r.summary.final_error;
    assert!(e.x.abs() > 0.01, "residual lateral error {}", e.x);

    let (_, r2) = run("thesis-ii");
    assert!(r2.summary.psi_t2.unwrap().to_degrees().abs() < 0.01);
    assert!(r2.summary.max_omega_step.to_degrees() < 0.1);
    assert!(r2.summary.final_error.x.abs() < 1e-3);
}

/// With exact knowledge of αx and nz/d the law makes ė = −k e (method §8): the outputs track the
/// desired trajectories closely until T2 (the zero-order hold costs a little).
#[test]
fn outputs_track_the_desired_trajectories() {
    for name in ["thesis-ii", "thesis-iii", "thesis-v"] {
        let (s, r) = run(name);
        let h13_scale = r.summary.h13_0.abs();
        for x in r.samples.iter().filter(|x| x.t <= s.trajectory.t2) {
            assert!(
                (x.h[(0, 2)] - x.desired.h13).abs() < 1e-3 * h13_scale,
                "{name} t = {}",
                x.t
            );
            assert!(
                (x.h[(2, 2)] - x.desired.h33).abs() < 1e-3,
                "{name} t = {}",
                x.t
            );
        }
    }
}

/// φ passes 90° in configuration iv (method §12): the analytic simulation ignores visibility.
#[test]
fn configuration_iv_turns_past_ninety_degrees() {
    let (_, r) = run("thesis-iv");
    let max_phi = r
        .samples
        .iter()
        .map(|x| x.pose.phi.to_degrees())
        .fold(f64::MIN, f64::max);
    assert!(max_phi > 90.0, "max φ = {max_phi}");
}

/// A slower control period (the seed's Matlab ran at 0.8 Hz) still homes, close to the 100 Hz run.
#[test]
fn slow_control_period_still_homes() {
    let mut s = Scenario::preset("thesis-ii").unwrap();
    s.sim.control_period = 1.25;
    s.sim.dt = 0.01;
    s.validate().unwrap();
    let r = s.run(false);
    assert!(r.summary.status.is_ok());
    let e = r.summary.final_error;
    assert!(e.x.hypot(e.z) < 0.05, "distance {}", e.x.hypot(e.z));
}

/// A start straight behind the target has ψ(0) = 0: the seed's case-1 trajectory cannot start,
/// and the run says so instead of dividing by zero (method §12).
#[test]
fn psi_zero_at_start_is_reported() {
    let s = Scenario::from_toml_str(
        "[start]\nx = 0.0\nz = -15.0\nphi_deg = 0.0\n",
        "behind.toml",
    )
    .unwrap();
    let r = s.run(true);
    let status = r.summary.status.describe();
    assert!(!r.summary.status.is_ok());
    assert!(status.contains("ψ(0)"), "{status}");
    assert!(r.samples.is_empty());
}

/// Noise is repeatable from its seed and changes with it.
#[test]
fn noisy_runs_are_repeatable() {
    let mut s = Scenario::preset("thesis-i").unwrap();
    s.noise.sigma = 0.3;
    let a = s.run(false).summary;
    let b = s.run(false).summary;
    assert_eq!(a, b);
    s.noise.seed = 2;
    let c = s.run(false).summary;
    assert_ne!(a.final_error, c.final_error);
}

/// A preset run with the smooth trajectory, checked to end at the goal pose (< 1 mm, < 0.01°).
fn smooth_run(
    name: &str,
    limits: Option<homing::control::Limits>,
    duration: Option<f64>,
) -> (Scenario, Run) {
    let mut s = Scenario::preset(name).unwrap();
    s.trajectory.kind = homing::control::TrajectoryKind::Smooth { gamma: 1.0 };
    // Without limits the trajectory runs on its nominal clock; a view-keeping γ < 1 then needs
    // fast turns in the last centimetres (φ ∝ ρ^γ), which only the re-timing absorbs.
    s.trajectory.keep_view = limits.is_some();
    s.limits = limits;
    if let Some(d) = duration {
        s.sim.duration = d;
    }
    let r = s.run(true);
    assert_arrived_at_the_goal_pose(name, &r);
    (s, r)
}

/// The run arrived, within 1 mm and 0.01° of the goal.
fn assert_arrived_at_the_goal_pose(name: &str, r: &Run) {
    assert!(
        r.summary.status.is_ok(),
        "{name}: {}",
        r.summary.status.describe()
    );
    let e = r.summary.final_error;
    assert!(e.x.hypot(e.z) < 1e-3, "{name}: {} m", e.x.hypot(e.z));
    assert!(
        e.phi.to_degrees().abs() < 0.01,
        "{name}: {}°",
        e.phi.to_degrees()
    );
}

/// The smooth trajectory without limits: from every seed configuration it reaches
/// the goal pose itself, without the seed's jump at T2 (or any other), and h13ᵈ starts at the
/// measured h13.
#[test]
fn smooth_trajectory_arrives_without_jumps() {
    for (name, _) in PRESETS {
        let (_, r) = smooth_run(name, None, None);
        // No jump anywhere: the largest change of ω between two 10 ms commands stays tiny.
        assert!(
            r.summary.max_omega_step.to_degrees() < 0.2,
            "{name}: ω step {}",
            r.summary.max_omega_step.to_degrees()
        );
        assert!(
            r.summary.max_abs_omega.to_degrees() < 10.0,
            "{name}: |ω| {}",
            r.summary.max_abs_omega.to_degrees()
        );
        assert_eq!(r.summary.case.map(|c| c.name()), Some("smooth"));
        // Continuous desired values: no step in h13ᵈ or h33ᵈ between samples larger than 0.5 %
        // of h13's range (the seed's T2 jump of h13ᵈ to 0 is of the order of the range).
        let range = r
            .samples
            .iter()
            .map(|x| x.desired.h13.abs())
            .fold(0.0, f64::max);
        for w in r.samples.windows(2) {
            assert!(
                (w[1].desired.h13 - w[0].desired.h13).abs() < 0.005 * range + 0.5,
                "{name} at {}",
                w[1].t
            );
            assert!(
                (w[1].desired.h33 - w[0].desired.h33).abs() < 0.005 * r.summary.h33_0,
                "{name} at {}",
                w[1].t
            );
        }
    }
    // ψ(0) = 0 needs no special case: straight behind the target, turned away a little.
    let mut s = Scenario::from_toml_str(
        "[start]\nx = 0.0\nz = -15.0\nphi_deg = 3.0\n",
        "behind.toml",
    )
    .unwrap();
    s.trajectory.kind = homing::control::TrajectoryKind::Smooth { gamma: 1.0 };
    let r = s.run(false);
    assert!(r.summary.status.is_ok(), "{}", r.summary.status.describe());
    assert!(r.summary.final_error.x.hypot(r.summary.final_error.z) < 1e-3);
}

/// As `homing simulate --preset X --trajectory smooth` runs them (paced by a Pioneer's limits,
/// view keeping and switching, each preset's own cap): every preset arrives within 1 mm and
/// 0.01° and the run ends there, before its cap.
#[test]
fn smooth_presets_arrive_and_end_there() {
    for (name, _) in PRESETS {
        let mut s = Scenario::preset(name).unwrap();
        s.use_smooth_trajectory();
        s.validate().unwrap();
        let r = s.run(false);
        assert_arrived_at_the_goal_pose(name, &r);
        assert!(r.summary.simulated < s.sim.duration - 1.0, "{name}");
    }
}

/// Path length and arrival time: the path is at least the straight distance, and a run that ends
/// at the goal has arrived by then; the seed's configuration i never arrives (its residual).
#[test]
fn path_length_and_arrival_time() {
    let (s, r) = run("thesis-ii");
    let straight = s.start.relative_to(&s.target);
    let straight = straight.x.hypot(straight.z);
    assert!(r.summary.path_length >= straight - 1e-9 && r.summary.path_length < 1.2 * straight);
    let sum: f64 = r
        .samples
        .windows(2)
        .map(|w| (w[1].pose.x - w[0].pose.x).hypot(w[1].pose.z - w[0].pose.z))
        .sum();
    assert!((sum - r.summary.path_length).abs() < 1e-6);
    let at = r.summary.arrival_time.expect("arrives");
    assert!(at > 0.0 && at <= s.sim.duration);
    assert!(r.summary.status.is_ok());
    let after = r.samples.iter().filter(|x| x.t >= at);
    for x in after {
        assert!(x.error.x.hypot(x.error.z) <= s.sim.arrival.position_m);
    }
    let (_, r1) = run("thesis-i");
    assert!(r1.summary.arrival_time.is_none());
}

/// With a Pioneer's limits the smooth trajectory is re-timed: every command stays inside the
/// limits, the robot still reaches the goal pose, later, and the clipping guard rarely acts.
#[test]
fn smooth_trajectory_respects_the_limits() {
    let l = homing::control::Limits::default();
    for (name, _) in PRESETS {
        let (s, r) = smooth_run(name, Some(l), Some(400.0));
        let dt = s.sim.dt;
        for w in r.samples.windows(2) {
            let (a, b) = (w[0].cmd, w[1].cmd);
            assert!(
                b.v.abs() <= l.v_max + 1e-12 && b.omega.abs() <= l.omega_max + 1e-12,
                "{name} at {}",
                w[1].t
            );
            assert!(
                (b.v - a.v).abs() <= l.a_max * dt + 1e-12,
                "{name}: v̇ at {}",
                w[1].t
            );
            assert!(
                (b.omega - a.omega).abs() <= l.alpha_max * dt + 1e-12,
                "{name}: ω̇ at {}",
                w[1].t
            );
        }
        assert!(
            r.summary.clipped_commands < r.samples.len() / 100,
            "{name}: clipped {}",
            r.summary.clipped_commands
        );
        let arrival = r.summary.arrival_time.expect("arrives");
        assert!(arrival > 0.0);
        // Once the whole plane patch is in view it stays in view; where the
        // trajectory found a γ predicted to keep the margin and the patch was in view from the
        // start, the margin held to within a few pixels of the prediction.
        assert!(
            r.summary.left_view_at.is_none(),
            "{name}: the patch left the view at {:?}",
            r.summary.left_view_at
        );
        let predicted = r.summary.predicted_margin.expect("view kept");
        if predicted >= s.plane.view_margin_px && r.summary.in_view_at_start == Some(true) {
            let m = r.summary.min_view_margin.unwrap();
            assert!(
                m > 0.0 && m > predicted - 10.0,
                "{name}: {m} vs {predicted}"
            );
        }
    }
}
