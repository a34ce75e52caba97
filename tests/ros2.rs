//! `homing ros2` over DDS on the loopback interface (feature `ros2`): a simulated robot and
//! camera in this test process (another DDS participant) drive the node's process; a Cyclone
//! DDS peer (Python) checks the wire format against an independent DDS.
//!
//! DDS discovery needs multicast on the loopback interface. Where lo has no multicast flag
//! these tests say so and are skipped; `.ci/run` runs them in a private network namespace
//! with lo up and multicast on (`unshare -n`, as root).
#![cfg(feature = "ros2")]

mod common;

use std::io::Write;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use homing::pose::Pose;
use homing::ros2::msg::{CameraInfo, Header, Image, StringMessage, Time, Twist};
use homing::servo::{image_sensor, PoseCamera, RenderedCamera};
use homing::vision::GrayImage;
use homing::Scenario;
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};

/// Whether the test may skip what this environment lacks: not where `HOMING_REQUIRE_DDS` is
/// set (`.ci/run` sets it where it made the namespace and the venv), so that CI cannot pass a
/// test that did not run.
fn skip(why: &str) {
    assert!(
        std::env::var_os("HOMING_REQUIRE_DDS").is_none(),
        "HOMING_REQUIRE_DDS is set but {why}"
    );
    eprintln!("skipped: {why}");
}

/// Whether DDS can discover peers here, and if not, why the test is skipped.
fn loopback_multicast() -> bool {
    let ok = homing::ros2::dds::loopback_has_multicast();
    if !ok {
        skip(
            "the loopback interface is down or has no multicast; run as .ci/run does: \
             unshare -n sh -c 'ip link set lo up multicast on && cargo test --release --features ros2 --test ros2'",
        );
    }
    ok
}

/// A domain of this test's own, so that parallel tests do not hear each other.
fn domain(k: u16) -> u16 {
    100 + k
}

/// The simulated robot's DDS side: camera out, command in.
struct RobotTopics {
    _node: Node,
    image: Publisher<Image>,
    info: Publisher<CameraInfo>,
    cmd: Subscription<Twist>,
    status: Subscription<StringMessage>,
}

fn topic(node: &mut Node, name: &str, pkg: &str, kind: &str) -> ros2_client::dds::rustdds::Topic {
    node.create_topic(
        &Name::parse(name).unwrap(),
        MessageTypeName::new(pkg, kind),
        &QosProfile::subscription_default(),
    )
    .unwrap()
}

fn robot_topics(context: &Context) -> RobotTopics {
    let mut node = context
        .new_node(
            NodeName::new("/", "sim_robot").unwrap(),
            NodeOptions::new().enable_rosout(false),
        )
        .unwrap();
    // A camera driver's usual QoS: reliable; the node's best-effort readers match it.
    let reliable = QosProfile::publisher_default();
    let t = topic(&mut node, "/camera/image_raw", "sensor_msgs", "Image");
    let image = node.create_publisher(&t, Some(reliable.clone())).unwrap();
    let t = topic(
        &mut node,
        "/camera/camera_info",
        "sensor_msgs",
        "CameraInfo",
    );
    let info = node.create_publisher(&t, Some(reliable)).unwrap();
    let t = topic(&mut node, "/cmd_vel", "geometry_msgs", "Twist");
    let cmd = node
        .create_subscription(
            &t,
            Some(
                QosProfile::publisher_default()
                    .history(ros2_client::qos::History::KeepLast { depth: 50 }),
            ),
        )
        .unwrap();
    let t = topic(&mut node, "/homing/status", "std_msgs", "String");
    let status = node
        .create_subscription(
            &t,
            Some(
                QosProfile::publisher_default()
                    .history(ros2_client::qos::History::KeepLast { depth: 50 }),
            ),
        )
        .unwrap();
    RobotTopics {
        _node: node,
        image,
        info,
        cmd,
        status,
    }
}

/// The message of a rendered gray image, as mono8.
fn image_message(img: &GrayImage, stamp: f64) -> Image {
    Image {
        header: Header {
            stamp: Time::from_seconds(stamp),
            frame_id: "camera".into(),
        },
        height: img.height as u32,
        width: img.width as u32,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: img.width as u32,
        data: img
            .data
            .iter()
            .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
            .collect(),
    }
}

fn camera_info(s: &Scenario) -> CameraInfo {
    let c = s.controller.camera;
    CameraInfo {
        header: Header::default(),
        height: c.height,
        width: c.width,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: [c.alpha_x, 0.0, c.x0, 0.0, c.alpha_y, c.y0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            c.alpha_x, 0.0, c.x0, 0.0, 0.0, c.alpha_y, c.y0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        ..CameraInfo::default()
    }
}

/// A robot in ROS's own terms (REP 103): position (X, Y) on the ground with X forward and Y
/// to the left of the start frame, yaw counter-clockwise seen from above.
#[derive(Debug, Clone, Copy)]
struct RosPose {
    x: f64,
    y: f64,
    yaw: f64,
}

impl RosPose {
    /// The project's frame is the camera's (x right, y down, z forward): X = z, Y = −x, and
    /// a turn to the left (positive yaw) is a positive φ.
    fn from_project(p: &Pose) -> Self {
        RosPose {
            x: p.z,
            y: -p.x,
            yaw: p.phi,
        }
    }

    fn to_project(self) -> Pose {
        Pose {
            x: -self.y,
            z: self.x,
            phi: self.yaw,
        }
    }

    /// Moves under a twist held for `dt` seconds (fine Euler steps of ẋ = v cos θ,
    /// ẏ = v sin θ, θ̇ = ω).
    fn drive(&mut self, t: &Twist, dt: f64) {
        let n = 200;
        let h = dt / n as f64;
        for _ in 0..n {
            self.x += t.linear.x * self.yaw.cos() * h;
            self.y += t.linear.x * self.yaw.sin() * h;
            self.yaw += t.angular.z * h;
        }
    }
}

/// The node's process on `domain`, with its goal image and scenario.
fn start_node(domain: u16, target: &std::path::Path, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_homing"))
        .args(["ros2", "--domain-id", &domain.to_string(), "--target"])
        .arg(target)
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("homing ros2 starts")
}

/// The next twist within `timeout`, if any.
fn next_twist(topics: &RobotTopics, timeout: Duration) -> Option<(Twist, Instant)> {
    let until = Instant::now() + timeout;
    while Instant::now() < until {
        if let Ok(Some((t, _))) = topics.cmd.take() {
            return Some((t, Instant::now()));
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    None
}

/// The world's camera at the servo-smooth scenario, and the goal image written for the node in
/// a scratch folder (which lives as long as the value returned).
fn world(
    tag: &str,
) -> (
    Scenario,
    RenderedCamera,
    common::Scratch,
    std::path::PathBuf,
) {
    let s = Scenario::from_toml_str(homing::scenario::SERVO_SMOOTH, "servo-smooth").unwrap();
    let (camera, _) = image_sensor(&s).unwrap();
    let dir = common::temp_dir(tag);
    let goal = dir.join("goal.png");
    camera.clean_image(&s.target).save_png(&goal).unwrap();
    (s, camera, dir, goal)
}

#[test]
fn drives_the_robot_home_over_dds() {
    if !loopback_multicast() {
        return;
    }
    let (s, mut camera, _dir, goal) = world("ros2-loop");
    let context = Context::with_options(ContextOptions::new().domain_id(domain(1))).unwrap();
    let topics = robot_topics(&context);
    let mut node = start_node(domain(1), &goal, &[]);
    let info = camera_info(&s);
    let period = s.sim.control_period;
    let mut robot = RosPose::from_project(&s.start);
    let t0 = 1000.0;
    let mut k = 0u64;
    let mut twists = 0;
    let mut sent_nonzero = false;
    let mut status_lines = 0;
    let started = Instant::now();
    // Lockstep: one frame, its twist, the robot moves by it for one period, the next frame.
    loop {
        assert!(
            started.elapsed() < Duration::from_secs(900),
            "the run took too long"
        );
        let t = t0 + k as f64 * period;
        let (_, img) = camera.capture(t, &robot.to_project()).unwrap();
        topics.info.publish(info.clone()).unwrap();
        topics.image.publish(image_message(&img, t)).unwrap();
        match next_twist(&topics, Duration::from_secs(2)) {
            Some((tw, _)) => {
                assert!(
                    tw.linear.x.is_finite() && tw.angular.z.is_finite(),
                    "non-finite twist {tw:?}"
                );
                assert!(
                    tw.linear.x.abs() <= 0.5 + 1e-12,
                    "{tw:?} beyond the 0.5 m/s limit"
                );
                sent_nonzero |= tw.linear.x != 0.0;
                twists += 1;
                robot.drive(&tw, period);
                k += 1;
                // The status topic carries one JSON line per image, with the measurement.
                while let Ok(Some((m, _))) = topics.status.take() {
                    let v: serde_json::Value =
                        serde_json::from_str(&m.data).expect("status is JSON");
                    assert!(v.get("phase").is_some() && v.get("h13").is_some(), "{v}");
                    status_lines += 1;
                }
            }
            // The node has ended, or is not discovered yet (or a frame was lost): then the
            // same frame again.
            None => {
                if let Ok(Some(_)) = node.try_wait() {
                    break;
                }
            }
        }
    }
    let out = node.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    let end = robot.to_project().relative_to(&s.target);
    let distance = end.x.hypot(end.z);
    eprintln!(
        "{twists} twists and {status_lines} status lines over {k} frames in {:.1} s; final error x = {:+.4} m, z = {:+.4} m, φ = {:+.3}°\n{stdout}",
        started.elapsed().as_secs_f64(),
        end.x,
        end.z,
        end.phi.to_degrees()
    );
    assert!(sent_nonzero, "the robot never moved");
    assert!(distance < 0.02, "{distance} m from the goal\n{stderr}");
    assert!(
        end.phi.abs() < 0.5f64.to_radians(),
        "{}° off",
        end.phi.to_degrees()
    );
    assert!(out.status.success(), "{:?}\n{stdout}\n{stderr}", out.status);
    assert!(stdout.contains("status        ok"), "{stdout}");
    assert!(status_lines > 0, "no status line received");
}

#[test]
fn watchdog_stops_the_robot_and_sigint_sends_a_zero_twist() {
    if !loopback_multicast() {
        return;
    }
    let (s, mut camera, _dir, goal) = world("ros2-watchdog");
    let context = Context::with_options(ContextOptions::new().domain_id(domain(2))).unwrap();
    let topics = robot_topics(&context);
    let mut node = start_node(domain(2), &goal, &["--image-timeout", "0.5"]);
    let info = camera_info(&s);
    let period = 0.1;
    let t0 = 1000.0;
    let mut k = 0u64;
    let mut frame = |k: u64| {
        let t = t0 + k as f64 * period;
        let (_, img) = camera.capture(t, &s.start).unwrap();
        topics.info.publish(info.clone()).unwrap();
        topics.image.publish(image_message(&img, t)).unwrap()
    };
    // Frames until the node drives (discovery first).
    let started = Instant::now();
    loop {
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "no command came"
        );
        frame(k);
        k += 1;
        if let Some((tw, _)) = next_twist(&topics, Duration::from_millis(500)) {
            if tw.linear.x != 0.0 || tw.angular.z != 0.0 {
                break;
            }
        }
    }
    // A few frames at 10 Hz, each one's twist taken (so that no twist sent before the silence,
    // a zero one of a node slowed by a loaded machine say, is taken for the watchdog's: the
    // command topic is reliable and in order), then the camera falls silent.
    let mut last_frame = Instant::now();
    for _ in 0..5 {
        std::thread::sleep(Duration::from_millis(100));
        frame(k);
        last_frame = Instant::now();
        k += 1;
        while let Some((tw, _)) = next_twist(&topics, Duration::from_secs(2)) {
            if tw != Twist::default() {
                break;
            }
        }
    }
    let zero_at = loop {
        let (tw, at) =
            next_twist(&topics, Duration::from_secs(3)).expect("a zero twist after the timeout");
        if tw == Twist::default() {
            break at;
        }
    };
    let delay = zero_at.duration_since(last_frame).as_secs_f64();
    eprintln!("zero twist {delay:.3} s after the last image");
    assert!(
        (0.5..=0.5 + period + 0.05).contains(&delay),
        "zero twist {delay:.3} s after the last image (timeout 0.5 s, period {period} s)"
    );
    // Images again: the robot drives again; then SIGINT.
    let resumed = loop {
        frame(k);
        k += 1;
        if let Some((tw, _)) = next_twist(&topics, Duration::from_millis(500)) {
            if tw != Twist::default() {
                break tw;
            }
        }
        assert!(k < 200, "the node did not resume");
    };
    assert!(resumed.linear.x.is_finite());
    // SIGINT while the frames flow and the robot drives: the last twist is zero.
    let mut last = resumed;
    let mut signalled = None;
    for i in 0..100 {
        frame(k);
        k += 1;
        if let Some((tw, _)) = next_twist(&topics, Duration::from_millis(300)) {
            last = tw;
        }
        if i == 3 {
            assert_ne!(last, Twist::default(), "driving before the signal");
            // SAFETY: sending a signal to our own child process.
            unsafe {
                libc::kill(node.id() as i32, libc::SIGINT);
            }
            signalled = Some(Instant::now());
        }
        if let Ok(Some(_)) = node.try_wait() {
            break;
        }
    }
    while let Some((tw, _)) = next_twist(&topics, Duration::from_millis(300)) {
        last = tw;
    }
    assert!(signalled.is_some());
    let out = node.wait_with_output().unwrap();
    assert_eq!(last, Twist::default(), "SIGINT must end with a zero twist");
    assert_eq!(out.status.code(), Some(130));
    let _ = std::io::stderr().flush();
}

/// Equal to the last bit: the numbers crossed CDR (exact) and JSON twice (shortest round-trip
/// text, read back exactly with serde_json's `float_roundtrip`).
fn same(a: f64, b: f64) -> bool {
    a == b
}

/// The Python with Cyclone DDS: `$HOMING_CYCLONE_PYTHON` (set by `.ci/run` to its venv), else
/// `python3` if it imports `cyclonedds`.
fn cyclone_python() -> Option<String> {
    let python = std::env::var("HOMING_CYCLONE_PYTHON").unwrap_or_else(|_| "python3".into());
    let ok = Command::new(&python)
        .args(["-c", "import cyclonedds.domain"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        skip(&format!(
            "'{python}' has no cyclonedds (pip install cyclonedds, or set HOMING_CYCLONE_PYTHON)"
        ));
    }
    ok.then_some(python)
}

#[test]
fn interoperates_with_cyclone_dds() {
    if !loopback_multicast() {
        return;
    }
    let Some(python) = cyclone_python() else {
        return;
    };
    let (s, mut camera, dir, goal) = world("ros2-cyclone");
    // The start view as an rgb8 message (gray in all three channels), its bytes for the peer.
    let (_, img) = camera.capture(0.0, &s.start).unwrap();
    let mono = image_message(&img, 0.0);
    let rgb = Image {
        encoding: "rgb8".into(),
        step: mono.width * 3,
        data: mono.data.iter().flat_map(|&g| [g, g, g]).collect(),
        ..mono
    };
    let rgb_path = dir.join("start.rgb");
    std::fs::write(&rgb_path, &rgb.data).unwrap();
    let mut node = start_node(domain(3), &goal, &[]);
    let c = s.controller.camera;
    let out = Command::new(&python)
        .arg(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/ros2_peer/cyclone_camera.py"
        ))
        .args(["--domain", &domain(3).to_string(), "--rgb"])
        .arg(&rgb_path)
        .args([
            "--width",
            &c.width.to_string(),
            "--height",
            &c.height.to_string(),
        ])
        .args([
            "--k",
            &format!("{},{},{},{}", c.alpha_x, c.alpha_y, c.x0, c.y0),
        ])
        .args(["--frames", "20"])
        .output()
        .expect("the Cyclone peer runs");
    let _ = node.kill();
    let _ = node.wait();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let heard: serde_json::Value = serde_json::from_slice(&out.stdout).expect("peer's JSON");
    let statuses = heard["statuses"].as_array().unwrap();
    let twists = heard["twists"].as_array().unwrap();
    let homing: Vec<_> = statuses
        .iter()
        .filter(|v| v["phase"] == "homing" && v["t"].is_number())
        .collect();
    assert!(
        homing.len() >= 20,
        "{} status lines while homing",
        homing.len()
    );
    // The same image through this library, at the trajectory times the node reported: the
    // node's measurement and commands, to the last bit (CDR carries f64 exactly).
    let gray = homing::ros2::convert::gray_from_image(&rgb).unwrap();
    let (params, check) = (s.servo.front_end(), s.servo.planar_motion_check());
    let target = homing::runtime::Target::from_image(GrayImage::load(&goal).unwrap(), &params);
    let mut local = homing::runtime::HomingRuntime::new(
        target,
        c,
        s.controller_config(),
        params,
        check,
        s.sim.hold_time,
    );
    for st in &homing {
        let t = st["t"].as_f64().unwrap();
        let step = local.step(t, &gray);
        let m = step.frame.measurement.as_ref().unwrap();
        assert!(same(st["h13"].as_f64().unwrap(), m.h[(0, 2)]), "{st}");
        assert!(same(st["h33"].as_f64().unwrap(), m.h[(2, 2)]), "{st}");
        let (v, w) = (st["v"].as_f64().unwrap(), st["omega"].as_f64().unwrap());
        assert!(
            same(v, step.decision.cmd.v) && same(w, step.decision.cmd.omega),
            "{st}"
        );
        // The twist the peer heard carries the same numbers (x forward, yaw rate about z).
        assert!(
            twists.iter().any(|tw| {
                let tw: Vec<f64> = tw
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect();
                same(tw[0], v) && same(tw[5], w) && tw[1..5] == [0.0; 4]
            }),
            "no twist ({v}, {w}) among those Cyclone heard"
        );
    }
}
