//! The control laws on the same loop (method §21): each drives a start near the goal to it
//! under the robot's limits and the arrival rule; the choice is read and checked.

use homing::scenario::{LawChoice, Scenario};

/// A scenario from `start` (x, z, φ in degrees) with `law`; the rest the defaults.
fn scenario(start: (f64, f64, f64), law: &str) -> Scenario {
    let text = format!(
        "[start]\nx = {}\nz = {}\nphi_deg = {}\n[controller]\nlaw = \"{law}\"\n",
        start.0, start.1, start.2
    );
    Scenario::from_toml_str(&text, "near").unwrap()
}

/// Every law arrives (1 cm, 0.1°, held 3 s) from starts near the goal and near its axis,
/// inside the limits, on the analytic measurement.
#[test]
fn each_law_drives_a_near_start_home() {
    for law in LawChoice::NAMES {
        for start in [(0.004, -1.0, 0.3), (0.0, -2.0, 0.0), (-0.003, -0.5, -0.2)] {
            let mut s = scenario(start, law);
            if law == "homography" {
                s.use_smooth_trajectory();
            }
            let r = s.run(false).summary;
            assert!(
                r.status.is_ok(),
                "{law} from {start:?}: {}",
                r.status.describe()
            );
            let l = s.limits.expect("the laws run inside the limits");
            assert!(r.max_abs_v <= l.v_max + 1e-9 && r.max_abs_omega <= l.omega_max + 1e-9);
        }
    }
}

/// PBVS arrives from every preset's start on the analytic measurement; IBVS, from the same
/// starts, stalls short of the goal (the unicycle's limitation, method §13) and says so.
#[test]
fn pbvs_arrives_from_the_presets_and_ibvs_stalls() {
    for p in ["thesis-i", "thesis-iv", "thesis-vii"] {
        let mut s = Scenario::preset(p).unwrap();
        s.use_law(LawChoice::Pbvs);
        let r = s.run(false).summary;
        assert!(r.status.is_ok(), "pbvs {p}: {}", r.status.describe());
        s.use_law(LawChoice::Ibvs);
        let r = s.run(false).summary;
        assert!(!r.status.is_ok(), "ibvs {p}");
        assert!(
            r.status.describe().starts_with("not arrived"),
            "{}",
            r.status.describe()
        );
        assert!(
            r.final_error.x.hypot(r.final_error.z) > 0.5,
            "ibvs {p}: {:?}",
            r.final_error
        );
    }
}

/// An unknown law, or a bad baseline parameter, is refused with the key named.
#[test]
fn bad_law_settings_are_named() {
    let bad = |text: &str| {
        Scenario::from_toml_str(text, "bad")
            .unwrap_err()
            .to_string()
    };
    let start = "[start]\nx = 0.0\nz = -3.0\nphi_deg = 0.0\n";
    let e = bad(&format!("{start}[controller]\nlaw = \"lqr\"\n"));
    assert!(
        e.contains("controller.law") && e.contains("lqr") && e.contains("pbvs"),
        "{e}"
    );
    let e = bad(&format!("{start}[pbvs]\ngamma = -1.0\n"));
    assert!(e.contains("pbvs.gamma"), "{e}");
    let e = bad(&format!("{start}[ibvs]\ninteraction = \"inverse\"\n"));
    assert!(
        e.contains("ibvs.interaction") && e.contains("current"),
        "{e}"
    );
    let e = bad(&format!("{start}[ibvs]\ngain = 0.0\n"));
    assert!(e.contains("ibvs.gain"), "{e}");
}

/// The baselines default to the robot's limits even with the seed's trajectory, which has none.
#[test]
fn baselines_run_inside_the_limits_by_default() {
    let s = scenario((-2.0, -8.0, 5.0), "pbvs");
    assert!(s.limits.is_some());
    let s = scenario((-2.0, -8.0, 5.0), "homography");
    assert!(s.limits.is_none());
}

/// IBVS needs the patch's corners in the target image: a patch reaching behind the target
/// camera is refused with the key named, for IBVS only.
#[test]
fn ibvs_refuses_a_patch_behind_the_target_camera() {
    let text = |law: &str| {
        format!(
            "[start]\nx = 0.0\nz = -1.0\nphi_deg = 0.0\n[plane]\nnormal = [0.99498743710662, 0.0, -0.1]\nd = 1.0\nextent = [40.0, 3.0]\n[controller]\nlaw = \"{law}\"\n"
        )
    };
    let e = Scenario::from_toml_str(&text("ibvs"), "steep")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("plane.extent") && e.contains("behind the target camera"),
        "{e}"
    );
    assert!(Scenario::from_toml_str(&text("pbvs"), "steep").is_ok());
}
