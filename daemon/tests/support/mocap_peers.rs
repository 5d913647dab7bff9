//! Test peers for the motion-capture inputs, shared by path (`#[path = "support/mocap_peers.rs"]
//! mod mocap_peers;`): a simulated Motive (answers pings and model-definition requests on its
//! command port, streams NatNet frames unicast to whoever pinged, or to a multicast group) and
//! a simulated MVN streamer (MXTP samples split over datagrams). Loopback only.

#![allow(dead_code, clippy::unwrap_used, clippy::expect_used)]

use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use glam::Vec3;
use symoflow_daemon::input::mxtp::LengthUnit;
use symoflow_daemon::input::mxtp::decode::encode_pose_sample;
use symoflow_daemon::input::mxtp::from_smpl::mvn_sample;
use symoflow_daemon::input::natnet::decode::{
    BonePoses, FrameOfData, ModelDefinitions, NAT_CONNECT, NAT_KEEPALIVE, NAT_REQUEST_MODELDEF,
    NatNetVersion, ServerInfo, split_message,
};
use symoflow_daemon::input::natnet::encode::{
    encode_frame, encode_model_definitions, encode_server_info,
};
use symoflow_daemon::input::natnet::from_smpl::{motive_description, motive_pose, skeleton_frame};
use symoflow_motion::NUM_JOINTS;

/// SMPL-22 poses (Y up, m) of the bundled partner motion `daemon/configs/partners/<name>`,
/// at its own rate.
pub fn partner_motion(name: &str) -> (f32, Vec<[Vec3; NUM_JOINTS]>) {
    let path = symoflow_daemon::paths::configs_dir()
        .join("partners")
        .join(name);
    let m = symoflow_motion::io::read_motion_file(
        &path,
        &symoflow_motion::io::MotionReadOptions::default(),
    )
    .unwrap();
    (m.fps(), m.frames().iter().map(|f| f.positions).collect())
}

/// The pose at time `t_s` of a looped motion (nearest frame).
pub fn pose_at(motion: &(f32, Vec<[Vec3; NUM_JOINTS]>), t_s: f64) -> [Vec3; NUM_JOINTS] {
    let i = (t_s * f64::from(motion.0)).round() as usize % motion.1.len();
    motion.1[i]
}

/// A free UDP port on loopback (bound and released: another test could take it, rarely).
pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// What a [`FakeMotive`] streams.
#[derive(Clone)]
pub struct MotiveScript {
    pub version: NatNetVersion,
    pub rate_hz: f64,
    pub bone_poses: BonePoses,
    /// Skeleton names (ids 1, 2, ...): the partner first, others beside.
    pub skeletons: Vec<String>,
    /// Unicast to the pinging client, or multicast to this group and port.
    pub multicast: Option<SocketAddrV4>,
    /// Bone names as Motive 2.x sends them (`Skeleton_Hip`).
    pub prefixed_names: bool,
}

impl Default for MotiveScript {
    fn default() -> Self {
        Self {
            version: NatNetVersion::new(4, 1),
            rate_hz: 120.0,
            bone_poses: BonePoses::Global,
            skeletons: vec!["Partner".into(), "Bystander".into()],
            multicast: None,
            prefixed_names: false,
        }
    }
}

/// Counters of a [`FakeMotive`].
#[derive(Debug, Default)]
pub struct MotiveCounters {
    pub pings: AtomicU64,
    pub modeldef_requests: AtomicU64,
    pub keep_alives: AtomicU64,
    pub frames_sent: AtomicU64,
}

/// A simulated Motive on loopback, streaming `motion` from its first frame.
pub struct FakeMotive {
    pub command_addr: SocketAddr,
    pub counters: Arc<MotiveCounters>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl FakeMotive {
    /// Starts on `port` (0: any) of 127.0.0.1.
    pub fn start(
        port: u16,
        script: MotiveScript,
        motion: Arc<(f32, Vec<[Vec3; NUM_JOINTS]>)>,
    ) -> Self {
        let socket = UdpSocket::bind(("127.0.0.1", port)).unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(1)))
            .unwrap();
        let command_addr = socket.local_addr().unwrap();
        let counters = Arc::new(MotiveCounters::default());
        let stop = Arc::new(AtomicBool::new(false));
        let (c, s) = (counters.clone(), stop.clone());
        let thread = std::thread::spawn(move || serve(socket, script, motion, &c, &s));
        Self {
            command_addr,
            counters,
            stop,
            thread: Some(thread),
        }
    }

    /// Stops serving and closes the port (a Motive that quit).
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
    }
}

impl Drop for FakeMotive {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The frame a Motive following `script` sends at index `i`.
pub fn motive_frame(
    script: &MotiveScript,
    motion: &(f32, Vec<[Vec3; NUM_JOINTS]>),
    i: u64,
) -> FrameOfData {
    let t = i as f64 / script.rate_hz;
    let pose = pose_at(motion, t);
    let skeletons = script
        .skeletons
        .iter()
        .enumerate()
        .map(|(k, _)| {
            // Bystanders stand 2 m to the side.
            let shifted = pose.map(|p| p + Vec3::new(2.0 * k as f32, 0.0, 0.0));
            motive_pose(k as i32 + 1, &shifted, script.bone_poses, 0.3)
        })
        .collect();
    skeleton_frame(i as i32, t, skeletons)
}

pub fn motive_models(script: &MotiveScript) -> ModelDefinitions {
    ModelDefinitions {
        marker_sets: vec!["all".into()],
        rigid_bodies: vec![],
        skeletons: script
            .skeletons
            .iter()
            .enumerate()
            .map(|(k, name)| motive_description(k as i32 + 1, name, script.prefixed_names))
            .collect(),
        other_count: 0,
    }
}

fn serve(
    socket: UdpSocket,
    script: MotiveScript,
    motion: Arc<(f32, Vec<[Vec3; NUM_JOINTS]>)>,
    counters: &MotiveCounters,
    stop: &AtomicBool,
) {
    let info = ServerInfo {
        app_name: "Motive".into(),
        app_version: [3, 1, 0, 0],
        natnet_version: script.version,
        clock_hz: Some(10_000_000),
        data_port: Some(1511),
        multicast: Some(script.multicast.is_some()),
        multicast_group: Some([239, 255, 42, 99]),
    };
    let models = encode_model_definitions(&motive_models(&script), script.version);
    let sender = script.multicast.map(|_| {
        let s = socket2::Socket::new(
            socket2::Domain::IPV4,
            socket2::Type::DGRAM,
            Some(socket2::Protocol::UDP),
        )
        .unwrap();
        s.set_multicast_if_v4(&Ipv4Addr::LOCALHOST).unwrap();
        s.set_multicast_loop_v4(true).unwrap();
        UdpSocket::from(s)
    });
    let client: Mutex<Option<SocketAddr>> = Mutex::new(None);
    let start = Instant::now();
    let mut sent = 0u64;
    let mut buf = [0u8; 2048];
    while !stop.load(Ordering::Relaxed) {
        while let Ok((n, from)) = socket.recv_from(&mut buf) {
            let Ok((id, _)) = split_message(&buf[..n]) else {
                continue;
            };
            match id {
                NAT_CONNECT => {
                    counters.pings.fetch_add(1, Ordering::Relaxed);
                    *client.lock().unwrap() = Some(from);
                    let _ = socket.send_to(&encode_server_info(&info), from);
                }
                NAT_REQUEST_MODELDEF => {
                    counters.modeldef_requests.fetch_add(1, Ordering::Relaxed);
                    let _ = socket.send_to(&models, from);
                }
                NAT_KEEPALIVE => {
                    counters.keep_alives.fetch_add(1, Ordering::Relaxed);
                }
                _ => {}
            }
        }
        // Frames on schedule, whether anyone listens or not (as Motive does).
        let due = (start.elapsed().as_secs_f64() * script.rate_hz) as u64;
        while sent < due {
            let d = encode_frame(&motive_frame(&script, &motion, sent), script.version);
            match (&sender, script.multicast) {
                (Some(s), Some(group)) => {
                    let _ = s.send_to(&d, group);
                }
                _ => {
                    if let Some(to) = *client.lock().unwrap() {
                        let _ = socket.send_to(&d, to);
                    }
                }
            }
            sent += 1;
            counters.frames_sent.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// A simulated MVN streamer: sends `motion` to `to` at `rate_hz`, each sample split into
/// datagrams of `items_per_datagram` segments, time codes from `time_origin_ms`.
pub struct FakeMvn {
    pub sent: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl FakeMvn {
    pub fn start(
        to: SocketAddr,
        rate_hz: f64,
        items_per_datagram: usize,
        unit: LengthUnit,
        motion: Arc<(f32, Vec<[Vec3; NUM_JOINTS]>)>,
    ) -> Self {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let sent = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let (c, s) = (sent.clone(), stop.clone());
        let thread = std::thread::spawn(move || {
            let start = Instant::now();
            let mut i = 0u64;
            while !s.load(Ordering::Relaxed) {
                let due = (start.elapsed().as_secs_f64() * rate_hz) as u64;
                while i < due {
                    let t = i as f64 / rate_hz;
                    let sample =
                        mvn_sample(i as u32, (t * 1000.0) as u32, 0, &pose_at(&motion, t), unit);
                    for d in encode_pose_sample(&sample, items_per_datagram) {
                        let _ = socket.send_to(&d, to);
                    }
                    i += 1;
                    c.store(i, Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
        });
        Self {
            sent,
            stop,
            thread: Some(thread),
        }
    }

    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            t.join().unwrap();
        }
    }
}

impl Drop for FakeMvn {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
