//! The doubled first octave against the boards (BENCHMARKS.md, "Why the doubled octave finds
//! the boards, probed"): four frames of Monte Carlo starts of `servo-smooth` (seed 7), each
//! rendered once and measured by the scenario's sensor without the plane's memory, with
//! `double_below` 0 (input resolution only), 200 (the default: a frame with fewer keypoints is
//! detected again doubled, the target is not) and 10⁶ (the target doubled too), against the
//! true h13 and h33. `cargo run --release --example doubled_octave_probe`.

use homing::pose::Pose;
use homing::scenario::Scenario;

/// The frames: start and time, and the robot's pose relative to the target (x, z in m, φ in °).
const FRAMES: [(&str, f64, f64, f64); 4] = [
    ("start 12, t = 0", -1.3572, -6.8530, 11.378),
    ("start 97, t = 0", -1.8202, -7.0162, 9.1675),
    ("start 142, t = 2.2 s", 1.864150, -4.658835, 27.947529),
    ("start 142, t = 2.4 s", 1.877662, -4.682800, 30.881508),
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let base = Scenario::from_toml_str(homing::scenario::SERVO_SMOOTH, "servo-smooth")?;
    let exact = base.analytic_sensor();
    for (name, x, z, phi) in FRAMES {
        let q = Pose::from_degrees(x, z, phi);
        let truth = exact.exact(&q)?;
        for double_below in [0usize, 200, 1_000_000] {
            let mut s = base.clone();
            s.servo.plane_memory = false;
            s.servo.double_below = double_below;
            let (camera, sensor) = homing::servo::image_sensor(&s)?;
            let frame = sensor.measure(&camera.image(&q.compose_from(&s.target), 0.0, 0));
            let (kp, inliers) = (frame.stats.keypoints, frame.stats.inliers);
            match frame.measurement {
                Ok(m) => println!(
                    "{name}, double_below {double_below}: {kp} keypoints, {inliers} inliers, \
                     h33 {:.4} (true {:.4}), h13 {:.3} px (true {:.3})",
                    m.h33(),
                    truth.h33(),
                    m.h13(),
                    truth.h13()
                ),
                Err(e) => println!("{name}, double_below {double_below}: {kp} keypoints, {e}"),
            }
        }
    }
    Ok(())
}
