//! The vision front end: warps with known homographies, repeatability, two-view geometry from
//! synthetic scenes, the homing measurement (method §4–§6), and real pairs when present.

use homing::camera::Camera;
use homing::estimate::{apply, Correspondence};
use homing::geometry::{homography_centred, psi_from_pose, Plane};
use homing::measurement::{AnalyticSensor, Measurement, PlanarMotionCheck};
use homing::pose::Pose;
use homing::vision::pipeline::estimate_from_correspondences;
use homing::vision::synthetic::{texture, warp};
use homing::vision::{
    detect_and_describe, estimate_pair, FrontEndParams, FundamentalState, GrayImage, SiftParams,
};
use nalgebra::{Matrix3, Vector2, Vector3};

use homing::app::generalisation::corner_error;

#[test]
fn known_warps_are_recovered_to_half_a_pixel() {
    let a = texture(640, 480, 3);
    let p = FrontEndParams::default();
    let fa = detect_and_describe(&a, &p.sift);
    for h in [
        Matrix3::new(1.0, 0.0, 0.5, 0.0, 1.0, 0.25, 0.0, 0.0, 1.0),
        Matrix3::new(0.95, 0.08, 12.0, -0.06, 1.02, -8.0, 1e-4, -5e-5, 1.0),
        Matrix3::new(0.8, 0.25, 40.0, -0.2, 0.85, 60.0, 2e-4, 1e-4, 1.0),
    ] {
        let b = warp(&a, &h, 640, 480, 0.5);
        let fb = detect_and_describe(&b, &p.sift);
        let e = estimate_pair(&fa, &fb, &p).expect("an estimate");
        let err = corner_error(&e.homography, &h, 640.0, 480.0);
        assert!(err < 0.5, "corner error {err} px for {h}");
        assert_eq!(e.homography[(2, 2)], 1.0);
        // A single textured plane: F is not determined, and the front end says so.
        assert!(
            matches!(e.fundamental_state, FundamentalState::Planar { .. }),
            "{:?}",
            e.fundamental_state
        );
        assert!(e.epipole_a.is_none() && e.fundamental.is_none());
        // The support is what decides: asked for more inliers than the pair has, no estimate.
        let support = e.support_points;
        let strict = FrontEndParams {
            min_support: support + 1,
            ..p
        };
        let refused = estimate_pair(&fa, &fb, &strict).unwrap_err().to_string();
        assert!(
            refused.contains(&format!(
                "{} inliers lie at only {support} distinct points of an image (at least {} needed)",
                e.n_homography_inliers(),
                support + 1
            )),
            "{refused}"
        );
        let exact = FrontEndParams {
            min_support: support,
            ..p
        };
        assert!(estimate_pair(&fa, &fb, &exact).is_ok());
    }
}

#[test]
fn the_photometric_refinement_says_what_it_did() {
    use homing::vision::refine::{PhotometricOutcome, PhotometricParams};
    let a = texture(640, 480, 3);
    let h = Matrix3::new(0.95, 0.08, 12.0, -0.06, 1.02, -8.0, 1e-4, -5e-5, 1.0);
    let b = warp(&a, &h, 640, 480, 0.5);
    let off = FrontEndParams::default();
    let (fa, fb) = (
        detect_and_describe(&a, &off.sift),
        detect_and_describe(&b, &off.sift),
    );
    let keypoints_only = estimate_pair(&fa, &fb, &off).unwrap();
    assert_eq!(keypoints_only.photometric, PhotometricOutcome::Off);
    // Asked for: applied, to the inliers of the set H was estimated from.
    let on = FrontEndParams {
        photometric: Some(PhotometricParams::default()),
        ..off
    };
    let refined = estimate_pair(&fa, &fb, &on).unwrap();
    let tried = keypoints_only.n_homography_inliers();
    assert!(tried > 100, "{tried}");
    match refined.photometric {
        PhotometricOutcome::Applied { aligned, points } => {
            assert_eq!(points, tried);
            assert!(aligned >= 20 && aligned <= points, "{aligned} of {points}");
        }
        ref other => panic!("{other:?}"),
    }
    assert!(
        corner_error(&refined.homography, &h, 640.0, 480.0)
            < corner_error(&keypoints_only.homography, &h, 640.0, 480.0)
    );
    // Declined (more aligned patches asked for than there are inliers): the reason, and H is
    // the keypoints' estimate to the bit.
    let strict = FrontEndParams {
        photometric: Some(PhotometricParams {
            min_points: tried + 1,
            ..PhotometricParams::default()
        }),
        ..off
    };
    let declined = estimate_pair(&fa, &fb, &strict).unwrap();
    assert_eq!(
        declined.photometric,
        PhotometricOutcome::Declined {
            reason: format!(
                "only {tried} inliers to align (at least {} needed)",
                tried + 1
            )
        }
    );
    assert_eq!(declined.homography, keypoints_only.homography);
    assert_eq!(declined.homography_rms_px, keypoints_only.homography_rms_px);
    // Features without their base image (as after undistortion): declined, saying so.
    let (mut ga, gb) = (fa.clone(), fb.clone());
    ga.base = None;
    let e = estimate_pair(&ga, &gb, &on).unwrap();
    assert!(
        matches!(&e.photometric, PhotometricOutcome::Declined { reason } if reason.contains("no base image")),
        "{:?}",
        e.photometric
    );
    assert_eq!(e.homography, keypoints_only.homography);
}

#[test]
fn inliers_that_repeat_a_point_are_no_more_support() {
    // Every keypoint of the target twice (the same position and descriptor, as when one point
    // is found at two scales): the ratio-test inliers double, the points supporting the
    // homography do not, and the refusal rule counts the points.
    let a = texture(640, 480, 3);
    let p = FrontEndParams {
        guided: None,
        ..FrontEndParams::default()
    };
    let fa = detect_and_describe(&a, &p.sift);
    let h = Matrix3::new(0.95, 0.08, 12.0, -0.06, 1.02, -8.0, 1e-4, -5e-5, 1.0);
    let fb = detect_and_describe(&warp(&a, &h, 640, 480, 0.5), &p.sift);
    let mut twice = fa.clone();
    twice.keypoints.extend(fa.keypoints.iter().copied());
    twice.descriptors.extend(fa.descriptors.iter().copied());
    let once = estimate_pair(&fa, &fb, &p).expect("an estimate");
    let doubled = estimate_pair(&twice, &fb, &p).expect("an estimate");
    let points = once.support_points;
    assert!(
        points >= 100 && points <= once.n_homography_inliers(),
        "{points}"
    );
    // Both copies of a point pass the ratio test (taken among B's keypoints) and have the same
    // residual: every inlier comes twice, every point once.
    let (inliers, repeated) = (doubled.n_homography_inliers(), doubled.support_points);
    assert!(
        repeated >= 100 && 2 * repeated <= inliers,
        "{repeated} of {inliers}"
    );
    // Asked for one point more than there are, no estimate, though the inliers would do.
    let strict = FrontEndParams {
        min_support: repeated + 1,
        ..p
    };
    assert!(inliers > repeated + 1);
    let refused = estimate_pair(&twice, &fb, &strict).unwrap_err().to_string();
    assert!(refused.contains("distinct points"), "{refused}");
}

/// Fraction of A's keypoints that, mapped by `h` into B's image, have a keypoint of B within
/// 2.5 px and of a scale within 25 %.
fn repeatability(
    a: &homing::vision::Features,
    b: &homing::vision::Features,
    h: &Matrix3<f64>,
    scale: f32,
) -> f64 {
    let mut seen = 0;
    let mut found = 0;
    for k in &a.keypoints {
        let q = apply(h, &Vector2::new(k.x as f64, k.y as f64));
        if q.x < 20.0 || q.y < 20.0 || q.x > b.width as f64 - 20.0 || q.y > b.height as f64 - 20.0 {
            continue;
        }
        seen += 1;
        let hit = b.keypoints.iter().any(|m| {
            let d = ((m.x as f64 - q.x).powi(2) + (m.y as f64 - q.y).powi(2)).sqrt();
            d < 2.5 && (m.sigma / (k.sigma * scale) - 1.0).abs() < 0.25
        });
        if hit {
            found += 1;
        }
    }
    found as f64 / seen.max(1) as f64
}

#[test]
fn keypoints_repeat_under_rotation_and_scaling() {
    let a = texture(480, 480, 5);
    let p = SiftParams::default();
    let fa = detect_and_describe(&a, &p);
    assert!(fa.len() > 200, "{} keypoints", fa.len());
    let c = 240.0;
    for (angle_deg, s) in [(30.0f64, 1.0f64), (0.0, 0.7), (45.0, 0.8), (90.0, 1.0)] {
        let (sn, cs) = angle_deg.to_radians().sin_cos();
        // Rotate by the angle and scale by s about the image centre.
        let h = Matrix3::new(
            s * cs,
            -s * sn,
            c - s * (cs * c - sn * c),
            s * sn,
            s * cs,
            c - s * (sn * c + cs * c),
            0.0,
            0.0,
            1.0,
        );
        let b = warp(&a, &h, 480, 480, 0.5);
        let fb = detect_and_describe(&b, &p);
        let r = repeatability(&fa, &fb, &h, s as f32);
        assert!(r > 0.5, "repeatability {r:.2} at {angle_deg}° × {s}");
        // And matching still recovers the transform.
        let e = estimate_pair(&fa, &fb, &FrontEndParams::default()).expect("estimate");
        assert!(corner_error(&e.homography, &h, 480.0, 480.0) < 1.0);
    }
}

/// Correspondences of a synthetic scene seen by the seed camera from the goal (A) and from
/// `pose` (B): points on the plane π and, optionally, points off it.
fn scene(pose: &Pose, plane: &Plane, off_plane: usize) -> Vec<Correspondence> {
    let cam = Camera::seed();
    let mut rng = homing::rng::Rng::new(17);
    let mut c = Vec::new();
    let n = plane.normal;
    let e1 = n.cross(&Vector3::y()).normalize();
    let e2 = n.cross(&e1);
    let foot = -plane.d * n;
    let push = |x: Vector3<f64>, c: &mut Vec<Correspondence>| {
        if let (Some(a), Some(b)) = (cam.project(&x), cam.project(&pose.to_camera(&x))) {
            if cam.in_view(&a) && cam.in_view(&b) {
                c.push((a, b));
            }
        }
    };
    for _ in 0..400 {
        let x = foot + rng.uniform_in(-4.0, 4.0) * e1 + rng.uniform_in(-3.0, 3.0) * e2;
        push(x, &mut c);
    }
    for _ in 0..off_plane {
        let x = Vector3::new(
            rng.uniform_in(-6.0, 6.0),
            rng.uniform_in(-2.0, 2.0),
            rng.uniform_in(3.0, 9.0),
        );
        push(x, &mut c);
    }
    c
}

/// Whether F is of the form [e]× H for the estimate's H: then Hᵀ F is antisymmetric (e's
/// cross product conjugated by H), which the 8-point F of noisy or non-planar data is not.
fn is_of_plane_and_parallax(est: &homing::vision::pipeline::PairEstimate) -> bool {
    let htf = est.homography.transpose() * est.fundamental.expect("F");
    (htf + htf.transpose()).norm() < 1e-9 * htf.norm()
}

#[test]
fn the_epipoles_come_from_the_plane_and_the_parallax_where_asked_and_long() {
    // Far from the goal the points off the plane lie tens of pixels off H. Asked for, the
    // epipoles and F are those of H and the parallax (method §6), and ψ is the pose's to H's
    // accuracy (the off-plane points within H's threshold pull it a little: 5 · 10⁻⁶ rad
    // here). By default, or where the parallax is shorter than asked, they are the 8-point
    // F's, exact on exact data.
    let cam = Camera::seed();
    let plane = Plane::seed();
    let pose = Pose::from_degrees(-1.0, -4.0, 5.0);
    let c = scene(&pose, &plane, 150);
    for (plane_parallax_px, plane_and_parallax, bound) in [
        (Some(15.0), true, 2e-5),
        (None, false, 1e-6),
        (Some(1e6), false, 1e-6),
    ] {
        let p = FrontEndParams {
            plane_parallax_px,
            ..FrontEndParams::default()
        };
        let est = estimate_from_correspondences(&c, &p).expect("estimate");
        assert_eq!(is_of_plane_and_parallax(&est), plane_and_parallax);
        let m = Measurement::from_estimate(&est, &cam, &PlanarMotionCheck::default()).unwrap();
        let psi = m.psi.expect("ψ");
        assert!((psi - psi_from_pose(&pose)).abs() < bound, "{psi}");
    }
}

#[test]
fn homing_measurement_from_two_views_agrees_with_spec() {
    let cam = Camera::seed();
    let plane = Plane::seed();
    let p = FrontEndParams::default();
    for pose in [
        Pose::from_degrees(-1.0, -4.0, 5.0),
        Pose::from_degrees(1.5, -6.0, -10.0),
        Pose::from_degrees(-0.5, -3.0, -3.0),
    ] {
        let c = scene(&pose, &plane, 150);
        let est = estimate_from_correspondences(&c, &p).expect("estimate");
        // The homography in centred coordinates with h22 = 1 is method §4's (off-plane points that
        // fall within the 3 px threshold pull it a little, as they would on real images).
        let m = Measurement::from_estimate(&est, &cam, &PlanarMotionCheck::default())
            .expect("measurement");
        let h = homography_centred(&pose, &plane, cam.alpha_x, cam.alpha_y);
        assert!(
            (m.h13() - h[(0, 2)]).abs() < 0.05,
            "h13 {} vs {}",
            m.h13(),
            h[(0, 2)]
        );
        assert!(
            (m.h33() - h[(2, 2)]).abs() < 1e-3,
            "h33 {} vs {}",
            m.h33(),
            h[(2, 2)]
        );
        assert!(
            m.h[(1, 0)].abs() < 1e-4 && m.h[(1, 2)].abs() < 0.05,
            "second row {}",
            m.h
        );
        // On the plane's points alone it is exact.
        let exact = estimate_from_correspondences(&scene(&pose, &plane, 0), &p).unwrap();
        let me = Measurement::from_estimate(&exact, &cam, &PlanarMotionCheck::default()).unwrap();
        assert!((me.h - h).norm() < 1e-6 * h.norm(), "{} vs {}", me.h, h);
        assert_eq!(m.h[(1, 1)], 1.0);
        // F is determined (points off the plane) and ψ from its target epipole is the pose's.
        assert!(
            matches!(est.fundamental_state, FundamentalState::Determined { .. }),
            "{:?}",
            est.fundamental_state
        );
        let psi = m.psi.expect("ψ");
        assert!(
            (psi - psi_from_pose(&pose)).abs() < 1e-6,
            "{psi} vs {}",
            psi_from_pose(&pose)
        );
        // The epipoles are the projected camera centres (method §6).
        let et = cam.k() * pose.centre();
        let ea = est.epipole_a.unwrap();
        assert!((ea.x / ea.z - et.x / et.z).abs() < 1e-3);
        // With their signs: the measurement's epipoles are the analytic sensor's up to a
        // positive factor (the current camera lies behind the target camera, e_t,z < 0, and
        // the goal in front of the current camera, e_c,z > 0), so the goal's bearing is right.
        let truth = AnalyticSensor::new(cam, plane, cam, None)
            .exact(&pose)
            .unwrap();
        for (e, t) in [(m.e_target, truth.e_target), (m.e_current, truth.e_current)] {
            let (e, t) = (e.expect("an epipole"), t.unwrap());
            assert!(
                e.normalize().dot(&t.normalize()) > 0.999,
                "{e:?} against {t:?}"
            );
        }
        let bearing = |m: &homing::measurement::Measurement| {
            homing::control::switching::goal_bearing(m.e_current.as_ref(), cam.alpha_x).unwrap()
        };
        assert!((bearing(&m) - bearing(&truth)).abs() < 1e-3);
        // Without the off-plane points F is not determined, and ψ is not reported.
        // (Exactly planar points leave the 8-point system rank-deficient: no F at all.)
        assert!(exact.fundamental.is_none());
        assert!(!matches!(
            exact.fundamental_state,
            FundamentalState::Determined { .. }
        ));
        assert!(me.psi.is_none());
    }
}

#[test]
fn textureless_images_give_a_clear_error() {
    let flat = GrayImage::filled(320, 240, 0.5);
    let p = FrontEndParams::default();
    let f = detect_and_describe(&flat, &p.sift);
    assert!(f.is_empty());
    let tex = detect_and_describe(&texture(320, 240, 1), &p.sift);
    let e = estimate_pair(&f, &tex, &p).unwrap_err().to_string();
    assert!(e.contains("image A") && e.contains("texture"), "{e}");
}

/// On the Oxford pairs (all planar or pure rotation), F must be reported as not determined,
/// and, for three seeds of the sampler, the homography must be within 3 px and no worse than
/// OpenCV's RANSAC wherever OpenCV's is under 3 px (the goal of issue 3), with the guided rounds
/// keeping at least the ratio-test matches' inliers. Skipped without the data.
#[test]
fn real_pairs_when_present() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/pairs");
    let Ok(text) = std::fs::read_to_string(root.join("opencv-baseline.json")) else {
        eprintln!("skipped: ../shared/data/pairs not present");
        return;
    };
    let base: serde_json::Value = serde_json::from_str(&text).unwrap();
    let p = FrontEndParams::default();
    for pair in base["pairs"].as_array().unwrap() {
        let seq = pair["seq"].as_str().unwrap();
        let a = GrayImage::load(&root.join(seq).join(pair["a"].as_str().unwrap())).unwrap();
        let b = GrayImage::load(&root.join(seq).join(pair["b"].as_str().unwrap())).unwrap();
        let t =
            std::fs::read_to_string(root.join(seq).join(pair["ground_truth"].as_str().unwrap()))
                .unwrap();
        let v: Vec<f64> = t.split_whitespace().map(|s| s.parse().unwrap()).collect();
        let gt = Matrix3::from_row_slice(&v[..9]);
        let fa = detect_and_describe(&a, &p.sift);
        let fb = detect_and_describe(&b, &p.sift);
        let opencv = pair["corner_err_px"]["opencv_ransac_3px"].as_f64().unwrap();
        for seed in 1..=3 {
            let ps = p.with_seed(seed);
            let name = format!("{seq} {} (seed {seed})", pair["b"]);
            match estimate_pair(&fa, &fb, &ps) {
                Ok(e) => {
                    assert!(
                        e.fundamental.is_none(),
                        "{name}: F reported on a planar pair"
                    );
                    let err = corner_error(&e.homography, &gt, 640.0, 480.0);
                    if opencv < 3.0 {
                        assert!(err <= opencv, "{name}: {err} px (OpenCV {opencv})");
                    }
                    // The ratio-test estimate alone, however thin its support.
                    let plain = FrontEndParams {
                        guided: None,
                        min_support: 0,
                        ..ps
                    };
                    let first = estimate_pair(&fa, &fb, &plain).unwrap();
                    assert!(
                        e.n_homography_inliers() >= first.n_homography_inliers(),
                        "{name}"
                    );
                }
                Err(e) => assert!(
                    opencv >= 3.0,
                    "{name}: {e} where OpenCV reaches {opencv} px"
                ),
            }
        }
    }
}
