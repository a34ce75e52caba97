//! The node on DDS (`ros2-client` over RustDDS; no ROS installation, no C library): it
//! subscribes the camera's image and camera-info topics, publishes the velocity command and a
//! status line, and hands every message to [`HomingNode`].
//!
//! Quality of service as the data needs it: images and camera info best-effort, keep-last 1 (a
//! late frame is of no use; a best-effort reader also matches a reliable camera driver); the
//! command reliable, keep-last 1; the status reliable, keep-last 10.

use std::time::{Duration, Instant};

use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher,
    QosProfile, Subscription,
};

use super::msg::{CameraInfo, Image, StringMessage, Twist};
use super::node::{HomingNode, NodeError, Reply, Status};

/// The topics, as ROS names (remappable).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Topics {
    /// `sensor_msgs/Image` in.
    pub image: String,
    /// `sensor_msgs/CameraInfo` in.
    pub camera_info: String,
    /// `geometry_msgs/Twist` out.
    pub cmd_vel: String,
    /// `std_msgs/String` out: one JSON status line per image.
    pub status: String,
}

impl Default for Topics {
    /// `/camera/image_raw`, `/camera/camera_info`, `/cmd_vel`, `/homing/status`.
    fn default() -> Self {
        Topics {
            image: "/camera/image_raw".into(),
            camera_info: "/camera/camera_info".into(),
            cmd_vel: "/cmd_vel".into(),
            status: "/homing/status".into(),
        }
    }
}

/// Where and how the node runs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DdsOptions {
    /// The DDS domain (ROS_DOMAIN_ID), 0..=232.
    pub domain_id: u16,
    /// The node's name.
    pub node_name: String,
    /// The topics.
    pub topics: Topics,
    /// How often the watchdog looks, and how long the loop sleeps when nothing came.
    pub poll: Duration,
}

impl Default for DdsOptions {
    /// Domain 0, node `homing`, the default topics, 1 ms polling.
    fn default() -> Self {
        DdsOptions {
            domain_id: 0,
            node_name: "homing".into(),
            topics: Topics::default(),
            poll: Duration::from_millis(1),
        }
    }
}

/// A failure of the transport.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DdsError {
    /// A name is not a valid ROS name.
    #[error("'{name}' is not a valid ROS name: {cause}")]
    Name {
        /// The name.
        name: String,
        /// Why.
        cause: String,
    },
    /// DDS could not create an entity (participant, topic, reader, writer).
    #[error("DDS: cannot create the {what}: {cause}")]
    Create {
        /// What.
        what: String,
        /// Why.
        cause: String,
    },
    /// The node's configuration cannot work.
    #[error(transparent)]
    Node(#[from] NodeError),
}

/// How the node's run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    /// The trajectory's time is over (the status says whether the robot arrived).
    Finished(Status),
    /// A signal (or the caller) asked it to stop; a zero twist was sent.
    Interrupted,
}

/// The publishers of the node.
struct Outputs {
    cmd_vel: Publisher<Twist>,
    status: Publisher<StringMessage>,
}

impl Outputs {
    fn send(&self, reply: &Reply) {
        // A failed write is not fatal: the next period writes again, and the base's own
        // timeout stops it if none gets through.
        if let Some(t) = reply.twist {
            let _ = self.cmd_vel.publish(t);
        }
        if let Ok(line) = serde_json::to_string(&reply.status) {
            let _ = self.status.publish(StringMessage { data: line });
        }
    }
}

fn name(text: &str) -> Result<Name, DdsError> {
    Name::parse(text).map_err(|e| DdsError::Name {
        name: text.to_string(),
        cause: e.to_string(),
    })
}

fn create<T, E: std::fmt::Display>(what: &str, r: Result<T, E>) -> Result<T, DdsError> {
    r.map_err(|e| DdsError::Create {
        what: what.to_string(),
        cause: e.to_string(),
    })
}

fn subscription<M: 'static>(
    node: &mut Node,
    topic: &str,
    package: &str,
    kind: &str,
) -> Result<Subscription<M>, DdsError> {
    let qos = QosProfile::subscription_default();
    let t = create(
        &format!("topic {topic}"),
        node.create_topic(&name(topic)?, MessageTypeName::new(package, kind), &qos),
    )?;
    create(
        &format!("reader of {topic}"),
        node.create_subscription::<M>(&t, Some(qos)),
    )
}

fn publisher<M: serde::Serialize>(
    node: &mut Node,
    topic: &str,
    package: &str,
    kind: &str,
    depth: usize,
) -> Result<Publisher<M>, DdsError> {
    let qos =
        QosProfile::publisher_default().history(ros2_client::qos::History::KeepLast { depth });
    let t = create(
        &format!("topic {topic}"),
        node.create_topic(&name(topic)?, MessageTypeName::new(package, kind), &qos),
    )?;
    create(
        &format!("writer of {topic}"),
        node.create_publisher::<M>(&t, Some(qos)),
    )
}

/// Runs `homing` as a ROS 2 node until the trajectory's time is over or `stop` says so (a flag
/// a signal handler sets, say), calling `on_reply` after each message handled (for the console).
/// A zero twist goes out on the way out, in either case.
pub fn run_node(
    node: &mut HomingNode,
    options: &DdsOptions,
    stop: impl Fn() -> bool,
    mut on_reply: impl FnMut(&HomingNode, &Reply),
) -> Result<Ending, DdsError> {
    let context = create(
        "DDS participant",
        Context::with_options(ContextOptions::new().domain_id(options.domain_id)),
    )?;
    let node_name = create("node name", NodeName::new("/", &options.node_name))?;
    let mut ros = create(
        "node",
        context.new_node(node_name, NodeOptions::new().enable_rosout(false)),
    )?;
    let topics = &options.topics;
    let images: Subscription<Image> =
        subscription(&mut ros, &topics.image, "sensor_msgs", "Image")?;
    let infos: Subscription<CameraInfo> =
        subscription(&mut ros, &topics.camera_info, "sensor_msgs", "CameraInfo")?;
    let out = Outputs {
        cmd_vel: publisher(&mut ros, &topics.cmd_vel, "geometry_msgs", "Twist", 1)?,
        status: publisher(&mut ros, &topics.status, "std_msgs", "String", 10)?,
    };
    let clock = Instant::now();
    let now = || clock.elapsed().as_secs_f64();
    let ending = loop {
        if stop() {
            break Ending::Interrupted;
        }
        while let Ok(Some((info, _))) = infos.take() {
            if let Some(r) = node.on_camera_info(&info) {
                out.send(&r);
                on_reply(node, &r);
            }
        }
        // Keep-last: only the newest image waiting is measured.
        let mut newest = None;
        while let Ok(Some((img, _))) = images.take() {
            newest = Some(img);
        }
        let reply = match newest {
            Some(img) => Some(node.on_image(now(), &img)?),
            None => node.on_tick(now()),
        };
        match reply {
            Some(r) => {
                out.send(&r);
                on_reply(node, &r);
                if let Some(done) = node.finished() {
                    break Ending::Finished(done.clone());
                }
            }
            None => std::thread::sleep(options.poll),
        }
    };
    // The last word is a zero twist, given time to reach the base before the writer goes.
    let _ = out.cmd_vel.publish(Twist::default());
    std::thread::sleep(Duration::from_millis(200));
    Ok(ending)
}

/// Whether the loopback interface is up with multicast, in this process's network namespace:
/// DDS discovery between processes of one machine needs it (some containers turn it off;
/// `ip link set lo multicast on` turns it on).
pub fn loopback_has_multicast() -> bool {
    // SAFETY: an ioctl on a socket of our own with an ifreq that names "lo"; the socket is
    // closed on every path.
    let flags = unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_DGRAM, 0);
        if fd < 0 {
            return false;
        }
        let mut req: libc::ifreq = std::mem::zeroed();
        for (d, s) in req.ifr_name.iter_mut().zip(b"lo\0") {
            *d = *s as libc::c_char;
        }
        let ok = libc::ioctl(fd, libc::SIOCGIFFLAGS, &mut req) == 0;
        libc::close(fd);
        if !ok {
            return false;
        }
        i32::from(req.ifr_ifru.ifru_flags)
    };
    flags & libc::IFF_MULTICAST != 0 && flags & libc::IFF_UP != 0
}
