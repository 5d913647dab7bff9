//! NatNet messages, encoded: the client's requests, and what a server sends (for tests, the
//! benchmark and a simulated Motive). The inverse of [`super::decode`], layout for layout.

use glam::{Quat, Vec3};

use super::decode::{
    BoneDescription, FrameOfData, ModelDefinitions, NAME_BYTES, NAT_CONNECT, NAT_FRAMEOFDATA,
    NAT_KEEPALIVE, NAT_MODELDEF, NAT_REQUEST_MODELDEF, NAT_SERVERINFO, NatNetVersion,
    RigidBodyPose, ServerInfo,
};

/// The NatNet version this client asks for in its connect request.
pub const CLIENT_NATNET_VERSION: NatNetVersion = NatNetVersion([4, 1, 0, 0]);

/// A message: id, byte count (saturating at `u16::MAX`: a payload that long cannot be sent
/// anyway) and payload.
pub fn message(id: u16, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(4 + payload.len());
    out.extend(id.to_le_bytes());
    out.extend(
        u16::try_from(payload.len())
            .unwrap_or(u16::MAX)
            .to_le_bytes(),
    );
    out.extend(payload);
    out
}

/// The connect / ping request, as the SDK's sample client sends it: "Ping" in a 264-byte name
/// field, the requested NatNet version, a NUL.
pub fn encode_connect(version: NatNetVersion) -> Vec<u8> {
    let mut p = vec![0u8; 271];
    p[..4].copy_from_slice(b"Ping");
    p[265..269].copy_from_slice(&version.0);
    message(NAT_CONNECT, &p)
}

/// The model-definitions request.
pub fn encode_request_model_definitions() -> Vec<u8> {
    message(NAT_REQUEST_MODELDEF, &[])
}

/// The unicast keep-alive.
pub fn encode_keep_alive() -> Vec<u8> {
    message(NAT_KEEPALIVE, &[])
}

/// A server-info message (the ping reply); the optional tail only when every field is set.
pub fn encode_server_info(info: &ServerInfo) -> Vec<u8> {
    let mut p = vec![0u8; NAME_BYTES];
    let name = info.app_name.as_bytes();
    let n = name.len().min(NAME_BYTES - 1);
    p[..n].copy_from_slice(&name[..n]);
    p.extend(info.app_version);
    p.extend(info.natnet_version.0);
    if let (Some(hz), Some(port), Some(mc), Some(group)) = (
        info.clock_hz,
        info.data_port,
        info.multicast,
        info.multicast_group,
    ) {
        p.extend(hz.to_le_bytes());
        p.extend(port.to_le_bytes());
        p.push(u8::from(mc));
        p.extend(group);
    }
    message(NAT_SERVERINFO, &p)
}

fn cstr(out: &mut Vec<u8>, s: &str) {
    out.extend(s.bytes().filter(|b| *b != 0));
    out.push(0);
}

fn vec3(out: &mut Vec<u8>, v: Vec3) {
    for x in v.to_array() {
        out.extend(x.to_le_bytes());
    }
}

fn quat(out: &mut Vec<u8>, q: Quat) {
    for x in [q.x, q.y, q.z, q.w] {
        out.extend(x.to_le_bytes());
    }
}

fn count(out: &mut Vec<u8>, n: usize) {
    out.extend(i32::try_from(n).unwrap_or(i32::MAX).to_le_bytes());
}

/// A section: from 4.1 the items' byte size goes between the count and the items.
fn section(out: &mut Vec<u8>, version: NatNetVersion, n: usize, items: &[u8]) {
    count(out, n);
    if version.sized_sections() {
        count(out, items.len());
    }
    out.extend(items);
}

fn pose(out: &mut Vec<u8>, p: &RigidBodyPose) {
    out.extend(p.id.to_le_bytes());
    vec3(out, p.position);
    quat(out, p.rotation);
    out.extend(p.mean_error.to_le_bytes());
    out.extend(i16::from(p.tracking_valid).to_le_bytes());
}

/// A frame-of-data message. Assets, force plates and devices are sent empty (the decoder
/// counts them only).
pub fn encode_frame(frame: &FrameOfData, version: NatNetVersion) -> Vec<u8> {
    let mut p = Vec::with_capacity(256 + 40 * frame.skeletons.len() * 21);
    p.extend(frame.frame_number.to_le_bytes());
    let mut items = Vec::new();
    for set in &frame.marker_sets {
        cstr(&mut items, &set.name);
        count(&mut items, set.markers.len());
        for m in &set.markers {
            vec3(&mut items, *m);
        }
    }
    section(&mut p, version, frame.marker_sets.len(), &items);
    items.clear();
    for m in &frame.unlabeled_markers {
        vec3(&mut items, *m);
    }
    section(&mut p, version, frame.unlabeled_markers.len(), &items);
    items.clear();
    for rb in &frame.rigid_bodies {
        pose(&mut items, rb);
    }
    section(&mut p, version, frame.rigid_bodies.len(), &items);
    items.clear();
    for s in &frame.skeletons {
        items.extend(s.id.to_le_bytes());
        count(&mut items, s.bones.len());
        for b in &s.bones {
            pose(&mut items, b);
        }
    }
    section(&mut p, version, frame.skeletons.len(), &items);
    if version.sized_sections() {
        section(&mut p, version, 0, &[]);
    }
    items.clear();
    for m in &frame.labeled_markers {
        items.extend(m.id.to_le_bytes());
        vec3(&mut items, m.position);
        items.extend(m.size.to_le_bytes());
        items.extend(m.params.to_le_bytes());
        items.extend(m.residual.to_le_bytes());
    }
    section(&mut p, version, frame.labeled_markers.len(), &items);
    section(&mut p, version, 0, &[]);
    section(&mut p, version, 0, &[]);
    p.extend(frame.timecode.to_le_bytes());
    p.extend(frame.timecode_sub.to_le_bytes());
    p.extend(frame.timestamp_s.to_le_bytes());
    p.extend(frame.camera_mid_exposure.to_le_bytes());
    p.extend(frame.camera_data_received.to_le_bytes());
    p.extend(frame.transmit.to_le_bytes());
    if version.four() {
        let (s, f) = frame.precision_timestamp.unwrap_or((0, 0));
        p.extend(s.to_le_bytes());
        p.extend(f.to_le_bytes());
    }
    p.extend(frame.params.to_le_bytes());
    message(NAT_FRAMEOFDATA, &p)
}

fn rigid_body_description(out: &mut Vec<u8>, b: &BoneDescription) {
    cstr(out, &b.name);
    out.extend(b.id.to_le_bytes());
    out.extend(b.parent_id.to_le_bytes());
    vec3(out, b.offset);
    // No markers: offsets, active labels and (4.0+) names are all empty.
    count(out, 0);
}

/// A model-definitions message: marker sets (no markers), rigid bodies, skeletons.
pub fn encode_model_definitions(defs: &ModelDefinitions, version: NatNetVersion) -> Vec<u8> {
    let mut p = Vec::new();
    count(
        &mut p,
        defs.marker_sets.len() + defs.rigid_bodies.len() + defs.skeletons.len(),
    );
    let put = |p: &mut Vec<u8>, kind: i32, body: Vec<u8>| {
        p.extend(kind.to_le_bytes());
        if version.sized_sections() {
            count(p, body.len());
        }
        p.extend(body);
    };
    for name in &defs.marker_sets {
        let mut b = Vec::new();
        cstr(&mut b, name);
        count(&mut b, 0);
        put(&mut p, 0, b);
    }
    for rb in &defs.rigid_bodies {
        let mut b = Vec::new();
        rigid_body_description(&mut b, rb);
        put(&mut p, 1, b);
    }
    for s in &defs.skeletons {
        let mut b = Vec::new();
        cstr(&mut b, &s.name);
        b.extend(s.id.to_le_bytes());
        count(&mut b, s.bones.len());
        for bone in &s.bones {
            rigid_body_description(&mut b, bone);
        }
        put(&mut p, 2, b);
    }
    message(NAT_MODELDEF, &p)
}
