//! Latency of `homing ros2` over DDS on loopback, 640×480 mono8: from publishing an image to
//! receiving its Twist, against the node's own vision cycle (from its status lines), over 200
//! frames of the servo start view at 10 Hz. Needs multicast on lo (see `.ci/run`):
//! `unshare -n sh -c 'ip link set lo up multicast on && cargo bench --features ros2 --bench ros2_latency'`.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use homing::ros2::msg::{CameraInfo, Header, Image, StringMessage, Time, Twist};
use homing::servo::{image_sensor, PoseCamera};
use homing::Scenario;
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, NodeName, NodeOptions, QosProfile,
};

const FRAMES: usize = 200;
const DOMAIN: u16 = 150;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

fn main() {
    if !homing::ros2::dds::loopback_has_multicast() {
        eprintln!("ros2_latency skipped: lo is down or has no multicast (run it under unshare -n with lo up and multicast on)");
        return;
    }
    let s = Scenario::from_toml_str(homing::scenario::SERVO_SMOOTH, "servo-smooth").unwrap();
    let (mut camera, _) = image_sensor(&s).unwrap();
    let dir = std::env::temp_dir().join(format!("homing-bench-ros2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let goal = dir.join("goal.png");
    camera.clean_image(&s.target).save_png(&goal).unwrap();
    let (_, img) = camera.capture(0.0, &s.start).unwrap();
    let data: Vec<u8> = img
        .data
        .iter()
        .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
        .collect();
    let c = s.controller.camera;

    let mut node = Command::new(env!("CARGO_BIN_EXE_homing"))
        .args(["ros2", "--domain-id", &DOMAIN.to_string(), "--target"])
        .arg(&goal)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("homing ros2 starts");

    let context = Context::with_options(ContextOptions::new().domain_id(DOMAIN)).unwrap();
    let mut ros = context
        .new_node(
            NodeName::new("/", "latency_probe").unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .unwrap();
    let qos = QosProfile::publisher_default();
    let topic = |name: &str, pkg: &str, kind: &str| {
        ros.create_topic(
            &Name::parse(name).unwrap(),
            MessageTypeName::new(pkg, kind),
            &qos,
        )
        .unwrap()
    };
    let (ti, tc, tt, ts) = (
        topic("/camera/image_raw", "sensor_msgs", "Image"),
        topic("/camera/camera_info", "sensor_msgs", "CameraInfo"),
        topic("/cmd_vel", "geometry_msgs", "Twist"),
        topic("/homing/status", "std_msgs", "String"),
    );
    let images = ros
        .create_publisher::<Image>(&ti, Some(qos.clone()))
        .unwrap();
    let infos = ros
        .create_publisher::<CameraInfo>(&tc, Some(qos.clone()))
        .unwrap();
    let twists = ros
        .create_subscription::<Twist>(&tt, Some(qos.clone()))
        .unwrap();
    let statuses = ros
        .create_subscription::<StringMessage>(&ts, Some(qos.clone()))
        .unwrap();
    let info = CameraInfo {
        width: c.width,
        height: c.height,
        k: [c.alpha_x, 0.0, c.x0, 0.0, c.alpha_y, c.y0, 0.0, 0.0, 1.0],
        ..CameraInfo::default()
    };

    let mut latency = Vec::new();
    let mut cycle = Vec::new();
    let mut k = 0u32;
    let started = Instant::now();
    while latency.len() < FRAMES && started.elapsed() < Duration::from_secs(300) {
        let stamp = 1000.0 + 0.1 * f64::from(k);
        k += 1;
        let msg = Image {
            header: Header {
                stamp: Time::from_seconds(stamp),
                frame_id: "camera".into(),
            },
            width: c.width,
            height: c.height,
            encoding: "mono8".into(),
            is_bigendian: 0,
            step: c.width,
            data: data.clone(),
        };
        infos.publish(info.clone()).unwrap();
        let sent = Instant::now();
        images.publish(msg).unwrap();
        let mut got = None;
        while sent.elapsed() < Duration::from_millis(1000) {
            if let Ok(Some(_)) = twists.take() {
                got = Some(sent.elapsed());
                break;
            }
            std::thread::sleep(Duration::from_micros(100));
        }
        while let Ok(Some((st, _))) = statuses.take() {
            let v: serde_json::Value = serde_json::from_str(&st.data).unwrap();
            if let (Some(ms), Some(_)) = (v["cycle_ms"].as_f64(), v["t"].as_f64()) {
                cycle.push(ms);
            }
        }
        // Discovery takes the first frames; then every frame is one sample.
        if let (Some(d), true) = (got, cycle.len() > 3) {
            latency.push(d.as_secs_f64() * 1e3);
        }
        std::thread::sleep(Duration::from_millis(100).saturating_sub(sent.elapsed()));
    }
    let _ = node.kill();
    let _ = node.wait();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        latency.len() >= FRAMES / 2,
        "only {} frames answered",
        latency.len()
    );
    latency.sort_by(f64::total_cmp);
    cycle.sort_by(f64::total_cmp);
    println!(
        "ros2 latency, 640x480 mono8 over DDS on loopback, {} frames:",
        latency.len()
    );
    for (name, v) in [
        ("image -> Twist", &latency),
        ("vision cycle (node)", &cycle),
    ] {
        println!(
            "  {name:<20} median {:7.2} ms  p90 {:7.2} ms  max {:7.2} ms",
            percentile(v, 0.5),
            percentile(v, 0.9),
            v[v.len() - 1]
        );
    }
    println!(
        "  transport + conversion (median difference) {:.2} ms",
        percentile(&latency, 0.5) - percentile(&cycle, 0.5)
    );
}
