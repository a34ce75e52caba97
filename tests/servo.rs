//! The closed loop on pixels: the renderer against the analytic homography, the target image,
//! bad world files, and a short image-based run to the goal.

mod common;

use homing::camera::Camera;
use homing::estimate::apply;
use homing::geometry::{homography_pixel, Plane};
use homing::pose::Pose;
use homing::render::{render, RenderOptions, World};
use homing::scenario::Scenario;
use homing::vision::{detect_and_describe, estimate_pair, FrontEndParams};
use nalgebra::Vector2;

fn wall_world() -> World {
    // One textured wall on the seed plane z = 10 m, from the embedded textures' folder.
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/world");
    World::from_toml_str(
        "background = 0.3\n[[quad]]\ncorners = [[-6.0, -4.0, 10.0], [6.0, -4.0, 10.0], [6.0, 4.0, 10.0], [-6.0, 4.0, 10.0]]\ntexture = \"camera.png\"\n",
        "wall.toml",
        &dir,
    )
    .unwrap()
}

#[test]
fn rendered_views_give_the_analytic_homography() {
    let world = wall_world();
    let cam = Camera::seed();
    let opts = RenderOptions::default();
    let goal = render(&world, &Pose::ORIGIN, &cam, &opts, &[]);
    let fa = detect_and_describe(&goal, &FrontEndParams::default().sift);
    for q in [
        Pose::from_degrees(-0.5, -2.0, 4.0),
        Pose::from_degrees(0.8, -3.0, -6.0),
    ] {
        let img = render(&world, &q, &cam, &opts, &[]);
        let fb = detect_and_describe(&img, &FrontEndParams::default().sift);
        let e = estimate_pair(&fa, &fb, &FrontEndParams::default()).expect("estimate");
        let h = homography_pixel(&q, &Plane::seed(), &cam);
        let err = [(0.0, 0.0), (639.0, 0.0), (639.0, 479.0), (0.0, 479.0)]
            .iter()
            .map(|&(x, y)| {
                let p = Vector2::new(x, y);
                (apply(&e.homography, &p) - apply(&h, &p)).norm()
            })
            .sum::<f64>()
            / 4.0;
        assert!(err < 1.0, "corner error {err} px at {q:?}");
    }
}

#[test]
fn rendering_the_goal_again_gives_the_target_image() {
    let s = Scenario::from_toml_str(homing::scenario::SERVO_DEFAULT, "servo-default").unwrap();
    let (_, sensor) = homing::servo::image_sensor(&s).unwrap();
    let again = render(
        &World::default_world(),
        &s.target,
        &s.camera,
        &RenderOptions::default(),
        &[],
    );
    assert_eq!(&again, sensor.target().image());
    // And a view from elsewhere differs.
    let other = render(
        &World::default_world(),
        &Pose::from_degrees(0.3, -1.0, 2.0),
        &s.camera,
        &RenderOptions::default(),
        &[],
    );
    assert_ne!(&other, sensor.target().image());
}

#[test]
fn photometric_changes_and_noise_are_applied() {
    let world = wall_world();
    let cam = Camera::seed();
    let base = render(&world, &Pose::ORIGIN, &cam, &RenderOptions::default(), &[]);
    let bright = render(
        &world,
        &Pose::ORIGIN,
        &cam,
        &RenderOptions {
            gain: 1.2,
            ..Default::default()
        },
        &[],
    );
    let mean = |i: &homing::vision::GrayImage| i.data.iter().sum::<f32>() / i.data.len() as f32;
    assert!(mean(&bright) > mean(&base) * 1.1);
    let noisy = render(
        &world,
        &Pose::ORIGIN,
        &cam,
        &RenderOptions {
            noise_sigma: 0.05,
            ..Default::default()
        },
        &[],
    );
    let diff: f32 = noisy
        .data
        .iter()
        .zip(&base.data)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f32>()
        / base.data.len() as f32;
    assert!(
        (diff.sqrt() - 0.05).abs() < 0.01,
        "noise RMS {}",
        diff.sqrt()
    );
    // An occluder in front of the wall covers the image centre.
    let occ = homing::render::Quad::new(
        "occ",
        [
            [-1.0, -1.0, 5.0],
            [1.0, -1.0, 5.0],
            [1.0, 1.0, 5.0],
            [-1.0, 1.0, 5.0],
        ],
        homing::vision::GrayImage::filled(16, 16, 0.0),
    )
    .unwrap();
    let hidden = render(
        &world,
        &Pose::ORIGIN,
        &cam,
        &RenderOptions::default(),
        &[occ],
    );
    assert_eq!(hidden.at(320, 240), 0.0);
    assert_ne!(base.at(320, 240), 0.0);
}

#[test]
fn bad_world_files_give_clear_errors() {
    let dir = common::temp_dir("world-files");
    let cases: &[(&str, &[&str])] = &[
        ("[[quad]]\ncorners = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [1.0, 1.0, 5.0], [0.0, 1.0, 5.0]]\ntexture = \"nope.png\"\n", &["quad 1", "nope.png", "does not exist"]),
        ("[[quad]]\ncorners = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [2.0, 0.0, 5.0], [3.0, 0.0, 5.0]]\ngray = 0.5\n", &["quad 1", "degenerate"]),
        ("[[quad]]\ncorners = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [1.0, 1.0, 6.0], [0.0, 1.0, 4.0]]\ngray = 0.5\n", &["quad 1", "not on one plane"]),
        ("[[quad]]\ncorners = [[0.0, 0.0, -5.0], [1.0, 0.0, -5.0], [1.0, 1.0, -5.0], [0.0, 1.0, -5.0]]\ngray = 0.5\n", &["quad 1", "behind"]),
        ("[[quad]]\ncorners = [[0.0, 0.0, 5.0], [2.0, 0.0, 5.0], [0.5, 0.5, 5.0], [0.0, 2.0, 5.0]]\ngray = 0.5\n", &["convex"]),
        ("[[quad]]\ncorners = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [1.0, 1.0, 5.0], [0.0, 1.0, 5.0]]\ngray = 0.5\nshiny = true\n", &["unknown field", "shiny"]),
        ("fog = 1\n", &["unknown field", "fog"]),
        ("background = 0.5\n", &["no [[quad]]"]),
        ("[[quad]]\ncorners = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [1.0, 1.0, 5.0]]\ngray = 0.5\n", &["corners"]),
    ];
    for (i, (text, needles)) in cases.iter().enumerate() {
        let p = dir.join(format!("w{i}.toml"));
        std::fs::write(&p, text).unwrap();
        let e = World::load(&p).unwrap_err().to_string();
        assert!(e.contains(&format!("w{i}.toml")), "{e}");
        for n in *needles {
            assert!(e.contains(n), "case {i}: expected {n:?} in {e}");
        }
    }
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_homing"))
        .args([
            "render",
            "--pose",
            "0,0,0",
            "--world",
            dir.join("w0.toml").to_str().unwrap(),
            "--out",
            dir.join("x.png").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("nope.png"));
}

/// A short image-based run from close to the goal reaches it, from images alone.
#[test]
fn short_servo_run_reaches_the_goal() {
    let text = common::short_servo_text();
    let s = Scenario::from_toml_str(&text, "short.toml").unwrap();
    let (run, pictures, target) = homing::servo::run_servo(&s, s.recorder(true)).unwrap();
    common::assert_short_run_arrived(&run);
    let frames = run.samples.iter().filter(|x| x.frame.is_some()).count();
    // One per control period up to the end (which may fall between two).
    assert_eq!(
        frames,
        (run.summary.simulated / 0.2 + 1e-9).floor() as usize + 1
    );
    // The animation: frames at an even stride in time order, the last frame last, each with
    // the inliers of its homography; written as an APNG that an APNG reader (the image crate's)
    // reads back frame for frame.
    let anim = &pictures.animation;
    let max = homing::servo::MAX_ANIMATION_FRAMES as usize;
    assert!(anim.len() >= 2 && anim.len() <= max + 1, "{}", anim.len());
    assert!(anim.windows(2).all(|w| w[1].t > w[0].t));
    assert_eq!(anim.last().unwrap().t, pictures.end.as_ref().unwrap().t);
    assert!(anim.iter().all(|f| f.inliers.len() >= 10));
    let dir = common::temp_dir("animation");
    let path = dir.join("animation.png");
    let scene = homing::app::figures::Scene::of_plane(&s)
        .with_quads(homing::servo::scene_quads(&s).unwrap());
    homing::app::animation::write_animation(&path, anim, &target, &run.samples, &scene, (0.0, 0.0))
        .unwrap();
    use image::AnimationDecoder;
    let file = std::io::BufReader::new(std::fs::File::open(&path).unwrap());
    let decoded: Vec<image::Frame> = image::codecs::png::PngDecoder::new(file)
        .unwrap()
        .apng()
        .unwrap()
        .into_frames()
        .collect_frames()
        .unwrap();
    assert_eq!(decoded.len(), anim.len());
    assert_eq!(decoded[0].buffer().dimensions(), (760, 400));
    assert_ne!(decoded[0].buffer(), decoded[decoded.len() - 1].buffer());
}

/// With switching on, the image sensor reports the plane patch's margin in the current image,
/// from the measured homography alone; it agrees with the geometric margin at the true pose.
#[test]
fn image_sensor_reports_the_patch_margin_from_its_homography() {
    let s = Scenario::from_toml_str(homing::scenario::SERVO_DEFAULT, "servo-default").unwrap();
    let plain = homing::servo::image_sensor(&s).unwrap();
    // The shipped scenario with the smooth trajectory brings the limits; switching on.
    let smooth = Scenario::from_toml_str(
        &include_str!("../scenarios/servo-smooth.toml").replace(
            "[switching]\nenabled = false",
            "[switching]\nenabled = true",
        ),
        "servo-smooth.toml",
    )
    .unwrap();
    assert!(smooth.switching.is_some() && smooth.limits.is_some());
    assert_eq!((smooth.start, smooth.plane), (s.start, s.plane));
    let sensor = homing::servo::image_sensor(&smooth).unwrap();
    let check = s.view_check();
    for (k, q) in [
        s.start,
        Pose::from_degrees(s.start.x, s.start.z, s.start.phi.to_degrees() + 12.0),
        Pose::from_degrees(s.start.x, s.start.z, s.start.phi.to_degrees() - 14.0),
    ]
    .iter()
    .enumerate()
    {
        let m = measure_at(&sensor, &smooth, q, k as u64).expect("a measurement");
        let margin = m.plane_margin.expect("a margin with switching on");
        let truth = check.patch.view_margin(q, &check.camera);
        assert!(
            (margin - truth).abs() < 2.0,
            "{q:?}: {margin} px against {truth} px"
        );
        // Without switching, none is reported.
        assert!(measure_at(&plain, &s, q, k as u64)
            .unwrap()
            .plane_margin
            .is_none());
    }
}

/// On images, from a start turned away so that the plane patch is out of view, the epipole law
/// turns the robot towards the goal (its bearing from the signed current epipole of F; with F's
/// null vector's arbitrary sign it turned the other way, to a blank view) and hands back to the
/// homography law once the patch has been in view for the dwell.
#[test]
fn on_images_the_epipole_law_turns_towards_the_goal() {
    let text = include_str!("../scenarios/servo-switching.toml")
        .replace("duration = 120.0", "duration = 4.0")
        .replace("supersampling = 2", "supersampling = 1");
    let s = Scenario::from_toml_str(&text, "servo-switching.toml").unwrap();
    let (run, _, _) = homing::servo::run_servo(&s, s.recorder(true)).unwrap();
    // 4 s of it: not arrived, but neither stopped.
    assert!(
        matches!(run.summary.status, homing::sim::Status::NotArrived { .. }),
        "{}",
        run.summary.status.describe()
    );
    let first = &run.samples[0];
    assert_eq!(first.law, homing::control::Law::Epipole);
    assert_eq!(run.summary.in_view_at_start, Some(false));
    // Towards the goal: φ rises from −30° (the goal's bearing is about −21° from there).
    let last = run.samples.last().unwrap();
    let phi = |p: &Pose| p.phi.to_degrees();
    assert!(
        phi(&last.pose) > -20.0,
        "heading {} after 4 s",
        phi(&last.pose)
    );
    assert!(run.samples.iter().all(|x| phi(&x.pose) >= -30.0 - 1e-9));
    assert_eq!(last.law, homing::control::Law::Homography);
    assert_eq!(run.summary.switches, 1);
}

/// In the embedded world the boards stand in front of the wall whose homography is measured;
/// at 3 px the wall's consensus took in board points (h13 off by 9–10 px at these poses of the
/// default run), at the scenario's 1.5 px it does not.
#[test]
fn the_boards_do_not_pull_the_walls_homography() {
    let s = Scenario::from_toml_str(homing::scenario::SERVO_DEFAULT, "servo-default").unwrap();
    assert_eq!(s.servo.threshold_px, 1.5);
    let sensor = homing::servo::image_sensor(&s).unwrap();
    let truth = s.analytic_sensor();
    for q in [
        Pose::from_degrees(-0.591223, -5.452939, -9.732061),
        Pose::from_degrees(-0.445044, -4.582614, -9.224122),
    ] {
        let m = measure_at(&sensor, &s, &q, 0).expect("a measurement");
        let t = truth.exact(&q).unwrap();
        assert!(
            (m.h13() - t.h13()).abs() < 1.0,
            "{q:?}: h13 {} against {}",
            m.h13(),
            t.h13()
        );
        assert!(
            (m.h33() - t.h33()).abs() < 0.01,
            "{q:?}: h33 {} against {}",
            m.h33(),
            t.h33()
        );
    }
}

/// The measurement of the image the scenario's camera takes at `q` (relative to the target) as
/// frame `frame`.
fn measure_at(
    (camera, sensor): &(homing::servo::RenderedCamera, homing::runtime::VisualSensor),
    s: &Scenario,
    q: &Pose,
    frame: u64,
) -> Result<homing::measurement::Measurement, homing::measurement::MeasureError> {
    let img = camera.image(&q.compose_from(&s.target), 0.0, frame);
    sensor.measure(&img).measurement
}

/// `homing servo --mcap`: the run as a ROS 2 bag, read back by the Python `mcap` reader with
/// every topic and count as written, a frame, a pose, a command and the truth per control
/// period; and a second run does not overwrite it.
#[test]
fn a_servo_run_written_as_a_bag_reads_back_in_python() {
    let Some(py) = common::mcap_python() else {
        return;
    };
    let dir = common::temp_dir("servo-mcap");
    let scenario = dir.join("short.toml");
    std::fs::write(&scenario, common::short_servo_text()).unwrap();
    let (bag, out) = (dir.join("run.mcap"), dir.join("out"));
    let o = common::homing(&[
        "servo",
        scenario.to_str().unwrap(),
        "--mcap",
        bag.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = common::read_bag_with_python(&py, &bag);
    let note: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("mcap.json")).unwrap()).unwrap();
    common::assert_counts_match(&read, &note);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let simulated = summary["simulated_s"].as_f64().unwrap();
    assert!(simulated < 29.0, "ends at arrival: {simulated} s");
    let frames = (simulated / 0.2 + 1e-9).floor() as u64 + 1;
    for topic in ["/camera/image", "/cmd_vel", "/tf", "/homing/true/h13"] {
        assert_eq!(read["topics"][topic]["count"], frames, "{topic}");
    }
    // A second run does not overwrite the bag.
    let again = common::homing(&[
        "servo",
        scenario.to_str().unwrap(),
        "--mcap",
        bag.to_str().unwrap(),
        "--out",
        dir.join("out2").to_str().unwrap(),
    ]);
    assert_eq!(again.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&again.stderr).contains("exists"));
}

#[test]
fn the_plane_memory_keeps_the_boards_out_of_the_homography_near_the_goal() {
    // The default world has boards in front of the wall. Frames from 2.8 m out to 0.55 m, the
    // last where the boards' parallax is under the homography's threshold: without the memory
    // their points are inliers of H, and its h33 is off (BENCHMARKS.md).
    let s = Scenario::from_toml_str(homing::scenario::SERVO_DEFAULT, "servo-default").unwrap();
    let exact = s.analytic_sensor();
    let last_error = |plane_memory: bool| -> (f64, usize) {
        let mut s = s.clone();
        s.servo.plane_memory = plane_memory;
        let (camera, sensor) = homing::servo::image_sensor(&s).unwrap();
        let mut error = f64::NAN;
        for k in 0..=8u64 {
            let f = k as f64 / 8.0;
            let q = Pose::from_degrees(-0.21 + 0.196 * f, -2.77 + 2.22 * f, -6.96 + 4.08 * f);
            let img = camera.image(&q.compose_from(&s.target), 0.2 * k as f64, k);
            let m = sensor.measure(&img).measurement.expect("a measurement");
            error = (m.h33() - exact.exact(&q).unwrap().h33()).abs();
        }
        (error, sensor.off_plane_keypoints())
    };
    let ((without, none), (with, flagged)) = (last_error(false), last_error(true));
    assert_eq!(none, 0);
    assert!(flagged > 20, "{flagged} target keypoints flagged");
    assert!(
        without > 0.01 && with < without / 4.0,
        "h33 error {without} without the memory, {with} with it"
    );
}

#[test]
fn the_plane_memory_keeps_to_the_wall_when_a_board_takes_the_consensus() {
    // Seven frames of a Monte Carlo start 6.5 m out and 1.95 m to the side, turning by 30°
    // (BENCHMARKS.md): the sixth has too few keypoints at input resolution, is detected again with the first octave
    // doubled, and its consensus is a board's in front of the wall (F determined, the wall's
    // points "off the plane"). With the memory, that consensus is not of the plane it knows:
    // the estimate is made again without it and finds the wall, and the wall's keypoints are
    // not flagged, so the last frame's homography is the wall's too.
    let s = Scenario::from_toml_str(homing::scenario::SERVO_SMOOTH, "servo-smooth").unwrap();
    let exact = s.analytic_sensor();
    let poses = [
        (1.951130, -6.549247, -3.992945),
        (1.951601, -6.518160, 1.692974),
        (1.944079, -6.452744, 11.956226),
        (1.941899, -6.442740, 21.501034),
        (1.960661, -6.485032, 25.630958),
        (1.967308, -6.498876, 25.661973),
        (1.965315, -6.494683, 25.170361),
    ]
    .map(|(x, z, phi)| Pose::from_degrees(x, z, phi));
    let h33_errors = |plane_memory: bool| -> Vec<f64> {
        let mut s = s.clone();
        s.servo.plane_memory = plane_memory;
        let (camera, sensor) = homing::servo::image_sensor(&s).unwrap();
        poses
            .iter()
            .enumerate()
            .map(|(k, q)| {
                let img = camera.image(&q.compose_from(&s.target), 0.2 * k as f64, k as u64);
                let frame = sensor.measure(&img);
                let m = frame.measurement.expect("a measurement");
                (m.h33() - exact.exact(q).unwrap().h33()).abs()
            })
            .collect()
    };
    let (without, with) = (h33_errors(false), h33_errors(true));
    assert!(
        without[5] > 0.2,
        "the board's frame: h33 {} off",
        without[5]
    );
    assert!(
        with.iter().all(|&e| e < 0.01),
        "h33 errors with the memory {with:?}"
    );
}

#[test]
fn keypoints_left_out_of_the_homography_are_none_of_its_inliers() {
    use homing::vision::pipeline::estimate_pair_off_plane;
    let s = Scenario::from_toml_str(homing::scenario::SERVO_DEFAULT, "servo-default").unwrap();
    let (camera, sensor) = homing::servo::image_sensor(&s).unwrap();
    let q = Pose::from_degrees(-0.1, -1.5, -4.0);
    let img = camera.image(&q.compose_from(&s.target), 0.0, 0);
    let p = s.servo.front_end();
    let (a, b) = (
        sensor.target().features(),
        &detect_and_describe(&img, &p.sift),
    );
    let plain = estimate_pair(a, b, &p).unwrap();
    // Every keypoint flagged leaves too few: the estimate is the plain one.
    let all = vec![true; a.len()];
    assert_eq!(
        estimate_pair_off_plane(a, b, &p, &all).unwrap().homography,
        plain.homography
    );
    // All but the keypoints of 20 matches: enough to try (12) but too few to support H (25),
    // so the estimate without them fails and every match is taken back.
    let mut all_but_20 = vec![true; a.len()];
    for m in plain.matches.iter().take(20) {
        all_but_20[m.a] = false;
    }
    let left = plain.matches.iter().filter(|m| !all_but_20[m.a]).count();
    assert!(left >= p.min_matches && left < p.min_support, "{left} left");
    assert_eq!(
        estimate_pair_off_plane(a, b, &p, &all_but_20)
            .unwrap()
            .homography,
        plain.homography
    );
    // Every second one: none of them is an inlier of H, and H is still the plane's.
    let every_second: Vec<bool> = (0..a.len()).map(|i| i % 2 == 0).collect();
    let est = estimate_pair_off_plane(a, b, &p, &every_second).unwrap();
    let (support, inliers) = est.homography_support();
    let used: Vec<_> = support.iter().zip(inliers).filter(|(_, &i)| i).collect();
    assert!(used.len() >= p.min_support, "{} inliers", used.len());
    assert!(used.iter().all(|(m, _)| !every_second[m.a]));
    let truth = homography_pixel(&q, &Plane::seed(), &s.camera);
    let worst = [(0.0, 0.0), (639.0, 0.0), (639.0, 479.0), (0.0, 479.0)]
        .iter()
        .map(|&(x, y)| {
            let c = Vector2::new(x, y);
            (apply(&est.homography, &c) - apply(&truth, &c)).norm()
        })
        .fold(0.0, f64::max);
    assert!(worst < 2.0, "corner error {worst} px");
}
