//! Switching between the homography law and the epipole law: the demo scenario, a
//! plane with nz → 0, and the scenario keys.

use homing::control::Law;
use homing::Scenario;

fn demo() -> Scenario {
    let text = include_str!("../scenarios/switching-demo.toml");
    Scenario::from_toml_str(text, "switching-demo.toml").unwrap()
}

/// From preset iii's start the plane is out of view: the epipole law turns the robot to the
/// goal, the homography law takes over once the patch has been in view for the dwell, and the
/// robot reaches the goal pose inside the limits, with a single change of law.
#[test]
fn the_epipole_law_bridges_the_start_out_of_view() {
    let s = demo();
    let r = s.run(true);
    assert!(r.summary.status.is_ok(), "{}", r.summary.status.describe());
    let e = r.summary.final_error;
    assert!(
        e.x.hypot(e.z) < 1e-3 && e.phi.to_degrees().abs() < 0.01,
        "{e:?}"
    );
    assert_eq!(r.summary.in_view_at_start, Some(false));
    assert_eq!(r.summary.switches, 1);
    assert!(r.summary.left_view_at.is_none());
    let first_h = r
        .samples
        .iter()
        .position(|x| x.law == Law::Homography)
        .expect("the homography law takes over");
    assert!(first_h > 0 && r.samples[..first_h].iter().all(|x| x.law == Law::Epipole));
    assert!(r.samples[first_h..]
        .iter()
        .all(|x| x.law == Law::Homography));
    // On the epipole law the robot turned in place towards the goal (ψ unchanged, |φ| down from
    // 25° to the goal's bearing) without driving off.
    let at = &r.samples[first_h];
    assert!((at.pose.x - 10.0).abs() < 0.05 && (at.pose.z + 35.0).abs() < 0.05);
    let l = s.limits.unwrap();
    for w in r.samples.windows(2) {
        let (a, b) = (w[0].cmd, w[1].cmd);
        assert!(b.v.abs() <= l.v_max + 1e-12 && b.omega.abs() <= l.omega_max + 1e-12);
        assert!((b.omega - a.omega).abs() <= l.alpha_max * s.sim.dt + 1e-12);
    }
}

/// With the controller's nz/d near 0 the decoupling matrix is singular (method §7): the plane is
/// never used; the epipole law alone turns to face the goal, then heads for the target's axis
/// (ψ, the target epipole, falls) while closing in.
#[test]
fn a_plane_with_nz_near_zero_leaves_the_epipole_law_in_charge() {
    let mut s = demo();
    s.controller.nz = -1e-3; // nz/d = 1e-4 /m, below nz_over_d_min
    s.sim.duration = 60.0;
    let r = s.run(true);
    assert!(r.samples.iter().all(|x| x.law == Law::Epipole));
    assert_eq!(r.summary.switches, 0);
    let (a, b) = (r.samples.first().unwrap(), r.samples.last().unwrap());
    let d = |p: &homing::Pose| p.x.hypot(p.z);
    assert!(d(&b.error) < d(&a.error) - 5.0, "{:?}", b.error);
    let psi = |p: &homing::Pose| homing::geometry::psi_from_pose(p).abs();
    assert!(psi(&b.error) < 0.5 * psi(&a.error), "{:?}", b.error);
    // The first step: a turn in place to face the goal (its bearing atan2(X, Z) of −R c, SPEC
    // §2), before any forward motion.
    let first_move = r.samples.iter().position(|x| x.cmd.v > 1e-9).unwrap();
    let bearing = |q: &homing::Pose| {
        (-(q.x * q.phi.cos() + q.z * q.phi.sin())).atan2(q.x * q.phi.sin() - q.z * q.phi.cos())
    };
    let faced = r.samples[..first_move]
        .iter()
        .map(|x| bearing(&x.error).abs())
        .fold(f64::INFINITY, f64::min);
    assert!(
        faced < 0.25 * homing::control::switching::BEARING_GO,
        "{faced}"
    );
    assert!((d(&r.samples[first_move].error) - d(&a.error)).abs() < 1e-9);
}

/// The seven seed presets with the smooth trajectory as shipped (limits and switching on): each
/// reaches the goal pose, every command inside the limits, and the plane patch, once wholly in
/// view, never leaves it.
#[test]
fn presets_with_switching_reach_the_goal_in_view() {
    for (name, _) in homing::scenario::PRESETS {
        let mut s = Scenario::preset(name).unwrap();
        s.use_smooth_trajectory();
        s.sim.duration = 400.0;
        let r = s.run(true);
        assert!(r.summary.status.is_ok(), "{name}");
        let e = r.summary.final_error;
        assert!(
            e.x.hypot(e.z) < 1e-3 && e.phi.to_degrees().abs() < 0.01,
            "{name}: {e:?}"
        );
        assert!(r.summary.left_view_at.is_none(), "{name}");
        let l = s.limits.unwrap();
        for w in r.samples.windows(2) {
            let (a, b) = (w[0].cmd, w[1].cmd);
            assert!(b.v.abs() <= l.v_max + 1e-12 && b.omega.abs() <= l.omega_max + 1e-12);
            assert!((b.v - a.v).abs() <= l.a_max * s.sim.dt + 1e-12, "{name}");
            assert!(
                (b.omega - a.omega).abs() <= l.alpha_max * s.sim.dt + 1e-12,
                "{name}"
            );
        }
    }
}

#[test]
fn switching_keys_are_checked() {
    let base = include_str!("../scenarios/switching-demo.toml");
    let bad = |from: &str, to: &str| {
        let text = base.replace(from, to);
        Scenario::from_toml_str(&text, "s.toml")
            .unwrap_err()
            .to_string()
    };
    let e = bad("kind = \"smooth\"\ngamma = 1.0", "kind = \"seed\"");
    assert!(
        e.contains("switching.enabled") && e.contains("smooth"),
        "{e}"
    );
    let e = bad("enabled = true", "enabled = false");
    assert!(e.contains("switching.enabled"), "{e}");
    let e = bad("margin_on_px = 20.0", "margin_on_px = -5.0");
    assert!(e.contains("switching.margin_on_px"), "{e}");
    let e = bad("margin_off_px = 0.0", "margin_off_px = 30.0");
    assert!(
        e.contains("switching.margin_on_px") && e.contains("hysteresis"),
        "{e}"
    );
    let e = bad("k_epipole = 0.5", "k_epipole = 0.0");
    assert!(e.contains("switching.k_epipole"), "{e}");
    let e = bad("dwell_s = 1.0", "dwell_s = nan");
    assert!(e.contains("switching.dwell_s"), "{e}");
    let e = bad("gamma_epipole = 2.0", "gamma_epipole = -1.0");
    assert!(e.contains("switching.gamma_epipole"), "{e}");
    // The view keeping's keys.
    let e = bad("view_margin_px = 20.0", "view_margin_px = -3.0");
    assert!(e.contains("plane.view_margin_px"), "{e}");
    let e = bad("view_margin_px = 20.0", "view_margin_px = inf");
    assert!(e.contains("plane.view_margin_px"), "{e}");
    let e = bad("kind = \"smooth\"", "kind = \"smooth\"\nkeep_view = 1");
    assert!(e.contains("keep_view"), "{e}");
    // Without the section, switching comes with the smooth trajectory; off, or with the seed's,
    // there is none.
    let plain = base.split("[switching]").next().unwrap();
    let parse = |t: &str| Scenario::from_toml_str(t, "p.toml").unwrap().switching;
    assert!(parse(plain).is_some());
    assert!(parse(&format!("{plain}\n[switching]\nenabled = false\n")).is_none());
    assert!(parse(&plain.replace("kind = \"smooth\"\ngamma = 1.0", "kind = \"seed\"")).is_none());
}

/// Over random starts in the Monte Carlo region (its own seeded draw), the smooth trajectory as
/// shipped never commands beyond the robot's limits — speeds or accelerations — and reaches the
/// goal.
#[test]
fn limits_hold_over_random_starts() {
    use homing::app::montecarlo::Region;
    let mut rng = homing::rng::Rng::new(11);
    let region = Region::default();
    let mut base = Scenario::preset("thesis-i").unwrap();
    base.use_smooth_trajectory();
    base.sim.duration = 400.0;
    let l = base.limits.unwrap();
    for k in 0..24 {
        let mut s = base.clone();
        s.start = region.sample(&mut rng).compose_from(&s.target);
        let r = s.run(true);
        let e = r.summary.final_error;
        assert!(
            r.summary.status.is_ok() && e.x.hypot(e.z) < 0.01,
            "start {k} {:?}: {e:?}",
            s.start
        );
        for w in r.samples.windows(2) {
            let (a, b) = (w[0].cmd, w[1].cmd);
            assert!(b.v.abs() <= l.v_max + 1e-12 && b.omega.abs() <= l.omega_max + 1e-12);
            assert!((b.v - a.v).abs() <= l.a_max * s.sim.dt + 1e-12, "start {k}");
            assert!(
                (b.omega - a.omega).abs() <= l.alpha_max * s.sim.dt + 1e-12,
                "start {k}"
            );
        }
    }
}
