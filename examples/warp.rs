use homing::vision::{synthetic, estimate_pair, FrontEndParams, pipeline::timed_features};
use nalgebra::{Matrix3, Vector2};
fn main() {
    let a = synthetic::texture(640, 480, 3);
    let mut p = FrontEndParams::default();
    p.sift.scale_space.upsample = std::env::var("UP").is_ok();
    for h in [
        Matrix3::new(1.0, 0.0, 0.5, 0.0, 1.0, 0.25, 0.0, 0.0, 1.0),
        Matrix3::new(0.95, 0.08, 12.0, -0.06, 1.02, -8.0, 1e-4, -5e-5, 1.0),
        Matrix3::new(0.8, 0.25, 40.0, -0.2, 0.85, 60.0, 2e-4, 1e-4, 1.0),
    ] {
        let b = synthetic::warp(&a, &h, 640, 480, 0.5);
        let (fa, _) = timed_features(&a, &p.sift);
        let (fb, _) = timed_features(&b, &p.sift);
        let e = estimate_pair(&fa, &fb, &p).unwrap();
        let c = [(0.0, 0.0), (639.0, 0.0), (639.0, 479.0), (0.0, 479.0)];
        let err: f64 = c.iter().map(|&(x, y)| { let q = Vector2::new(x, y); (homing::estimate::apply(&e.homography, &q) - homing::estimate::apply(&h, &q)).norm() }).sum::<f64>() / 4.0;
        println!("kp {} {} matches {} inliers {} corner err {:.4} rms {:.3}", fa.len(), fb.len(), e.matches.len(), e.n_homography_inliers(), err, e.homography_rms_px);
        let centre = homing::estimate::apply(&e.homography, &Vector2::new(320.0, 240.0)) - homing::estimate::apply(&h, &Vector2::new(320.0, 240.0));
        println!("  centre offset {:.4} {:.4}", centre.x, centre.y);
    }
}
