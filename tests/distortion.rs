//! Lens distortion on rendered images (method §3.1): measured with the lens model, h13, h33 and
//! ψ are as accurate as on an ideal pinhole's images; without it they are worse (the reason to
//! calibrate); the closed loop reaches the goal through a distorting lens.
//!
//! `cargo test --release --test distortion -- --nocapture` prints the table of BENCHMARKS.md.

mod common;

use homing::pose::Pose;
use homing::scenario::Scenario;

/// The lenses of the study, as `[camera]` keys.
const PLUMB_BOB: &str =
    "distortion_model = \"plumb_bob\"\ndistortion = [-0.3, 0.1, 0.0, 0.0, 0.0]\n";
const FISHEYE: &str =
    "distortion_model = \"equidistant\"\ndistortion = [-0.013, 0.02, -0.01, 0.002]\n";

/// The default servo scenario with `camera_keys` under `[camera]` and `controller_keys` under
/// `[controller]`.
fn scenario_text(base: &str, camera_keys: &str, controller_keys: &str) -> String {
    base.replace(
        "[controller]\n",
        &format!("[camera]\n{camera_keys}\n[controller]\n{controller_keys}"),
    )
}

/// Median absolute errors of h13 (px), h33 and ψ (°) over `poses`, and how many poses gave ψ.
fn errors(text: &str, poses: &[Pose]) -> ([f64; 3], usize) {
    let s = Scenario::from_toml_str(text, "distortion.toml").unwrap();
    let (camera, sensor) = homing::servo::image_sensor(&s).unwrap();
    let truth = s.analytic_sensor();
    let (mut h13, mut h33, mut psi) = (Vec::new(), Vec::new(), Vec::new());
    for (i, q) in poses.iter().enumerate() {
        let img = camera.image(&q.compose_from(&s.target), 0.0, i as u64);
        let t = truth.exact(q).unwrap();
        match sensor.measure(&img).measurement {
            Ok(m) => {
                h13.push((m.h13() - t.h13()).abs());
                h33.push((m.h33() - t.h33()).abs());
                if let (Some(a), Some(b)) = (m.psi, t.psi) {
                    psi.push((a - b).abs().to_degrees());
                }
            }
            // An unusable frame counts as a large error.
            Err(_) => {
                h13.push(f64::INFINITY);
                h33.push(f64::INFINITY);
            }
        }
    }
    let n = psi.len();
    ([median(h13), median(h33), median(psi)], n)
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Poses along and beside the default run's path (relative to the target), none of them tuned
/// on: a grid of lateral offsets, distances and headings.
fn poses() -> Vec<Pose> {
    let mut v = Vec::new();
    for (x, z) in [
        (-0.6, -5.5),
        (-0.3, -4.0),
        (0.4, -3.0),
        (-0.2, -2.0),
        (0.5, -1.5),
    ] {
        for phi in [-8.0, 0.0, 6.0] {
            v.push(Pose::from_degrees(x, z, phi));
        }
    }
    v
}

#[test]
fn with_the_lens_model_distortion_costs_no_accuracy() {
    let base = homing::scenario::SERVO_DEFAULT.replace("supersampling = 2", "supersampling = 1");
    let poses = poses();
    let (pinhole, n0) = errors(&base, &poses);
    println!("lens                       | model | med |Δh13| px | med |Δh33| | med |Δψ| ° | ψ at");
    println!(
        "pinhole                    |   —   | {:>12.3} | {:>10.4} | {:>9.3} | {n0}/{}",
        pinhole[0],
        pinhole[1],
        pinhole[2],
        poses.len()
    );
    for (name, keys) in [
        ("plumb_bob k1 -0.3, k2 0.1", PLUMB_BOB),
        ("equidistant (fisheye)", FISHEYE),
    ] {
        let (with, n1) = errors(&scenario_text(&base, keys, ""), &poses);
        let (without, n2) = errors(
            &scenario_text(&base, keys, "distortion_model = \"none\"\n"),
            &poses,
        );
        println!(
            "{name:<26} |  yes  | {:>12.3} | {:>10.4} | {:>9.3} | {n1}/{}",
            with[0],
            with[1],
            with[2],
            poses.len()
        );
        println!(
            "{name:<26} |  no   | {:>12.3} | {:>10.4} | {:>9.3} | {n2}/{}",
            without[0],
            without[1],
            without[2],
            poses.len()
        );
        // As accurate as the pinhole's images: within 0.3 px, 0.003 and 0.3° of them, and
        // within the servo's own bounds (1 px, 0.01).
        assert!(
            with[0] < 1.0 && with[0] < pinhole[0] + 0.3,
            "{name}: h13 {} against {}",
            with[0],
            pinhole[0]
        );
        assert!(
            with[1] < 0.01 && with[1] < pinhole[1] + 0.003,
            "{name}: h33 {} against {}",
            with[1],
            pinhole[1]
        );
        assert!(
            with[2] < pinhole[2] + 0.3,
            "{name}: ψ {} against {}",
            with[2],
            pinhole[2]
        );
        // Without the model h33 is several times worse, and h13 too.
        assert!(
            without[1] > 5.0 * with[1],
            "{name}: h33 {} without the model, {} with",
            without[1],
            with[1]
        );
        assert!(
            without[0] > 2.0 * with[0],
            "{name}: h13 {} without the model, {} with",
            without[0],
            with[0]
        );
    }
}

/// The closed loop through a plumb_bob lens from the short run's start reaches the goal as the
/// pinhole's does.
#[test]
fn the_closed_loop_arrives_through_a_distorting_lens() {
    let text = scenario_text(&common::short_servo_text(), PLUMB_BOB, "");
    let s = Scenario::from_toml_str(&text, "short-distorted.toml").unwrap();
    assert!(!s.camera.distortion.is_none());
    assert_eq!(s.controller.camera.distortion, s.camera.distortion);
    let (run, _, _) = homing::servo::run_servo(&s, s.recorder(true)).unwrap();
    common::assert_short_run_arrived(&run);
}

/// A rendered image through the lens is the pinhole's image seen through the distortion map:
/// a pixel of the distorted image shows what the pinhole image shows at its undistorted point.
#[test]
fn the_renderer_renders_through_the_lens() {
    use homing::render::{render, RenderOptions, World};
    let s = Scenario::from_toml_str(
        &scenario_text(homing::scenario::SERVO_DEFAULT, PLUMB_BOB, ""),
        "d.toml",
    )
    .unwrap();
    let opts = RenderOptions {
        supersampling: 1,
        ..RenderOptions::default()
    };
    let world = World::default_world();
    let pose = Pose::from_degrees(-0.3, -3.0, 4.0).compose_from(&s.target);
    let distorted = render(&world, &pose, &s.camera, &opts, &[]);
    let ideal = render(&world, &pose, &s.camera.pinhole(), &opts, &[]);
    // The lens map computed once gives the same image, bit for bit; a map of another
    // supersampling is not used.
    let map = homing::render::LensMap::new(&s.camera, 1).unwrap();
    assert!(homing::render::LensMap::new(&s.camera.pinhole(), 1).is_none());
    // A map that would be too large is not made (the camera then renders sample by sample).
    let mut big = s.camera;
    (big.width, big.height) = (4000, 3000);
    assert!(homing::render::LensMap::new(&big, 8).is_none());
    let mapped = homing::render::render_through(&world, &pose, &s.camera, &opts, &[], Some(&map));
    assert_eq!(mapped, distorted);
    let two = RenderOptions {
        supersampling: 2,
        ..opts
    };
    assert_eq!(
        homing::render::render_through(&world, &pose, &s.camera, &two, &[], Some(&map)),
        render(&world, &pose, &s.camera, &two, &[])
    );
    let mut diffs = Vec::new();
    for y in (20..460).step_by(37) {
        for x in (20..620).step_by(41) {
            let p = s
                .camera
                .undistort_pixel(&nalgebra::Vector2::new(x as f64, y as f64))
                .unwrap();
            if p.x < 1.0 || p.y < 1.0 || p.x > 638.0 || p.y > 478.0 {
                continue;
            }
            diffs.push((distorted.at(x, y) - ideal.bilinear(p.x, p.y)).abs());
        }
    }
    // Mostly equal up to interpolation of the texture; where the lens moves a pixel by tens of
    // pixels the images differ completely, so the median would be large if the map were wrong.
    let med = median(diffs.iter().map(|&d| f64::from(d)).collect());
    assert!(med < 0.03, "median difference {med}");
    let moved = s
        .camera
        .undistort_pixel(&nalgebra::Vector2::new(20.0, 20.0))
        .unwrap();
    assert!((moved - nalgebra::Vector2::new(20.0, 20.0)).norm() > 20.0);
}

/// `homing match --camera`: between two images rendered through a plumb_bob lens, the
/// homography of the undistorted keypoints is the ideal images' (the analytic one, to a pixel
/// at the corners); without the camera file it is not.
#[test]
fn match_with_the_camera_file_gives_the_ideal_homography() {
    use homing::estimate::apply;
    use homing::geometry::homography_pixel;
    let dir = common::temp_dir("match-camera");
    std::fs::write(
        dir.join("camera.yaml"),
        "image_width: 640\nimage_height: 480\ncamera_matrix: {rows: 3, cols: 3, data: [800, 0, 320, 0, 800, 240, 0, 0, 1]}\ndistortion_model: plumb_bob\ndistortion_coefficients: {rows: 1, cols: 5, data: [-0.3, 0.1, 0, 0, 0]}\n",
    )
    .unwrap();
    let text = scenario_text(homing::scenario::SERVO_DEFAULT, PLUMB_BOB, "");
    let s = Scenario::from_toml_str(&text, "d.toml").unwrap();
    let (camera, _) = homing::servo::image_sensor(&s).unwrap();
    let q = Pose::from_degrees(-0.4, -3.0, -5.0);
    camera
        .image(&s.target, 0.0, 0)
        .save_png(&dir.join("a.png"))
        .unwrap();
    camera
        .image(&q.compose_from(&s.target), 0.0, 1)
        .save_png(&dir.join("b.png"))
        .unwrap();
    let truth = homography_pixel(&q, &s.plane.plane(), &s.camera.pinhole());
    let corner_error = |extra: &[&str]| {
        let (a, b) = (dir.join("a.png"), dir.join("b.png"));
        let mut args = vec![
            "match",
            a.to_str().unwrap(),
            b.to_str().unwrap(),
            "--json",
            "--threshold",
            "1.5",
        ];
        args.extend_from_slice(extra);
        let o = common::homing(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let h = nalgebra::Matrix3::from_fn(|r, c| v["homography"][r][c].as_f64().unwrap());
        // Corners of the wall's middle region, where the wall is in view in both images.
        [
            (160.0, 120.0),
            (480.0, 120.0),
            (480.0, 360.0),
            (160.0, 360.0),
        ]
        .iter()
        .map(|&(x, y)| {
            let p = nalgebra::Vector2::new(x, y);
            (apply(&h, &p) - apply(&truth, &p)).norm()
        })
        .sum::<f64>()
            / 4.0
    };
    let cam = dir.join("camera.yaml");
    let with = corner_error(&["--camera", cam.to_str().unwrap()]);
    let without = corner_error(&[]);
    assert!(with < 1.0, "with the camera file: {with} px");
    assert!(
        without > 2.0 * with,
        "without: {without} px, with: {with} px"
    );
    // The photometric refinement reads the lens's image, H lives in the ideal one: refused.
    let o = common::homing(&[
        "match",
        dir.join("a.png").to_str().unwrap(),
        dir.join("b.png").to_str().unwrap(),
        "--photometric",
        "--camera",
        cam.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--photometric") && err.contains("--camera"),
        "{err}"
    );
    assert!(o.stdout.is_empty());
    // `features --camera`: each keypoint also in the ideal image, where the lens forms it back
    // at the detected position.
    let o = common::homing(&[
        "features",
        dir.join("a.png").to_str().unwrap(),
        "--json",
        "--camera",
        cam.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let kps = v["keypoints"].as_array().unwrap();
    assert!(kps.len() > 100);
    for k in kps.iter().step_by(17) {
        let f = |x: &serde_json::Value| x.as_f64().unwrap();
        let ideal = nalgebra::Vector2::new(f(&k["ideal"][0]), f(&k["ideal"][1]));
        let back = s.camera.distort_pixel(&ideal).unwrap();
        assert!(
            (back - nalgebra::Vector2::new(f(&k["x"]), f(&k["y"]))).norm() < 1e-3,
            "{k}"
        );
    }
    // A calibration of another size is refused.
    std::fs::write(
        dir.join("small.yaml"),
        std::fs::read_to_string(&cam)
            .unwrap()
            .replace("image_width: 640", "image_width: 320"),
    )
    .unwrap();
    let small = dir.join("small.yaml");
    let o = common::homing(&[
        "match",
        dir.join("a.png").to_str().unwrap(),
        dir.join("b.png").to_str().unwrap(),
        "--camera",
        small.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("320×480"));
}

/// The shipped lens scenario takes its camera from the calibration file beside it: the same
/// camera as the `[camera]` keys of the study.
#[test]
fn the_lens_scenario_reads_its_calibration_file() {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/servo-lens.toml");
    let s = Scenario::load(&path).unwrap();
    let keys = Scenario::from_toml_str(
        &scenario_text(homing::scenario::SERVO_DEFAULT, PLUMB_BOB, ""),
        "k.toml",
    )
    .unwrap();
    assert_eq!(s.camera, keys.camera);
    assert_eq!(s.controller.camera, keys.controller.camera);
    // Coefficients without a model, an unknown model, a wrong count: refused, naming the key.
    for (keys, needle) in [
        ("distortion = [-0.3, 0.1, 0.0, 0.0]\n", "camera.distortion"),
        (
            "distortion_model = \"rational_polynomial\"\ndistortion = [0.1, 0.0, 0.0, 0.0]\n",
            "rational_polynomial",
        ),
        (
            "distortion_model = \"equidistant\"\ndistortion = [0.1, 0.0]\n",
            "4 (k1, k2, k3, k4)",
        ),
    ] {
        let text = scenario_text(homing::scenario::SERVO_DEFAULT, keys, "");
        let e = Scenario::from_toml_str(&text, "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{keys}: {e}");
    }
    // Keys beside the file are refused, naming the key.
    let text = std::fs::read_to_string(&path)
        .unwrap()
        .replace("[camera]\n", "[camera]\nalpha_x = 700.0\n");
    let e = Scenario::from_toml_str(&text, path.to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("camera.alpha_x") && e.contains("camera.file"),
        "{e}"
    );
    // The photometric refinement with a lens model: refused, naming the key (the keypoints
    // are undistorted, the patches are not); without one it reaches the front end.
    let mut lens = Scenario::load(&path).unwrap();
    lens.servo.photometric = true;
    let e = lens.validate().unwrap_err().to_string();
    assert!(e.contains("servo.photometric") && e.contains("lens"), "{e}");
    let o = common::homing(&["servo", path.to_str().unwrap(), "--photometric"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("servo.photometric"), "{err}");
    let mut plain = Scenario::from_toml_str(homing::scenario::SERVO_DEFAULT, "d.toml").unwrap();
    assert_eq!(plain.servo.front_end().photometric, None);
    plain.servo.photometric = true;
    plain.validate().unwrap();
    assert_eq!(
        plain.servo.front_end().photometric,
        Some(homing::vision::refine::PhotometricParams::default())
    );
}
