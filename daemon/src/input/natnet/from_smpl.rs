//! Motive-like skeletons from SMPL-22 poses: what a simulated Motive streams (tests, the
//! benchmark, a stand-in server). The 21 bones of Motive's Baseline / Core markersets with
//! Motive's bone names and hierarchy, placed on the SMPL joints the `motive` preset maps them
//! back from.

use glam::{Quat, Vec3};
use symoflow_motion::NUM_JOINTS;
use symoflow_motion::skeleton::Joint;

use super::decode::{
    BoneDescription, BonePoses, FrameOfData, RigidBodyPose, SkeletonDescription, SkeletonPose,
};

/// Motive's bones: name, parent bone (index into this table + 1; 0: none), SMPL joint.
pub const MOTIVE_BONES: [(&str, usize, Joint); 21] = [
    ("Hip", 0, Joint::Pelvis),
    ("Ab", 1, Joint::Spine1),
    ("Chest", 2, Joint::Spine3),
    ("Neck", 3, Joint::Neck),
    ("Head", 4, Joint::Head),
    ("LShoulder", 3, Joint::LeftCollar),
    ("LUArm", 6, Joint::LeftShoulder),
    ("LFArm", 7, Joint::LeftElbow),
    ("LHand", 8, Joint::LeftWrist),
    ("RShoulder", 3, Joint::RightCollar),
    ("RUArm", 10, Joint::RightShoulder),
    ("RFArm", 11, Joint::RightElbow),
    ("RHand", 12, Joint::RightWrist),
    ("LThigh", 1, Joint::LeftHip),
    ("LShin", 14, Joint::LeftKnee),
    ("LFoot", 15, Joint::LeftAnkle),
    ("LToe", 16, Joint::LeftFoot),
    ("RThigh", 1, Joint::RightHip),
    ("RShin", 18, Joint::RightKnee),
    ("RFoot", 19, Joint::RightAnkle),
    ("RToe", 20, Joint::RightFoot),
];

/// The description of a Motive skeleton (bone ids 1..=21), bone names as Motive 2.x sends
/// them (`<skeleton>_<bone>`) when `prefixed`.
pub fn motive_description(id: i32, name: &str, prefixed: bool) -> SkeletonDescription {
    SkeletonDescription {
        name: name.to_string(),
        id,
        bones: MOTIVE_BONES
            .iter()
            .enumerate()
            .map(|(i, (bone, parent, _))| BoneDescription {
                name: if prefixed {
                    format!("{name}_{bone}")
                } else {
                    (*bone).to_string()
                },
                id: i as i32 + 1,
                parent_id: *parent as i32,
                offset: Vec3::ZERO,
            })
            .collect(),
    }
}

/// A rotation per bone that is not the identity (so that local poses exercise composition).
fn bone_rotation(i: usize, turn: f32) -> Quat {
    Quat::from_rotation_y(turn + 0.05 * i as f32) * Quat::from_rotation_x(0.02 * i as f32)
}

/// One frame of a Motive skeleton at `smpl` (Y-up positions, m), global or local poses.
/// `turn` rotates every bone (it changes local poses, not global positions).
pub fn motive_pose(
    id: i32,
    smpl: &[Vec3; NUM_JOINTS],
    poses: BonePoses,
    turn: f32,
) -> SkeletonPose {
    let global: Vec<(Vec3, Quat)> = MOTIVE_BONES
        .iter()
        .enumerate()
        .map(|(i, (_, _, joint))| (smpl[joint.index()], bone_rotation(i, turn)))
        .collect();
    let bones = MOTIVE_BONES
        .iter()
        .enumerate()
        .map(|(i, (_, parent, _))| {
            let (p, q) = global[i];
            let (position, rotation) = match (poses, parent.checked_sub(1)) {
                (BonePoses::Local, Some(pi)) => {
                    let (pp, pq) = global[pi];
                    let inv = pq.inverse();
                    (inv * (p - pp), inv * q)
                }
                _ => (p, q),
            };
            RigidBodyPose {
                id: (id << 16) | (i as i32 + 1),
                position,
                rotation,
                mean_error: 0.0005 * i as f32,
                tracking_valid: true,
            }
        })
        .collect();
    SkeletonPose { id, bones }
}

/// The clock Motive's frames are stamped with (ticks per second) in [`skeleton_frame`].
pub const MOTIVE_CLOCK_HZ: u64 = 10_000_000;

/// A frame of a skeleton-only scene as Motive streams it: no markers, rigid bodies, assets,
/// force plates or devices; mid-exposure, receive and transmit stamps on a 10 MHz clock from
/// `timestamp_s` (2 and 4 ms later: a 4 ms server latency), and the NatNet 4 precision stamp.
/// Other fields by struct update: `FrameOfData { unlabeled_markers, ..skeleton_frame(..) }`.
pub fn skeleton_frame(
    frame_number: i32,
    timestamp_s: f64,
    skeletons: Vec<SkeletonPose>,
) -> FrameOfData {
    let mid = (timestamp_s * MOTIVE_CLOCK_HZ as f64) as u64;
    FrameOfData {
        frame_number,
        marker_sets: vec![],
        unlabeled_markers: vec![],
        rigid_bodies: vec![],
        skeletons,
        asset_count: 0,
        labeled_markers: vec![],
        force_plate_count: 0,
        device_count: 0,
        timecode: 0,
        timecode_sub: 0,
        timestamp_s,
        camera_mid_exposure: mid,
        camera_data_received: mid + MOTIVE_CLOCK_HZ / 500,
        transmit: mid + MOTIVE_CLOCK_HZ / 250,
        precision_timestamp: Some((timestamp_s as u32, 0)),
        params: 0,
    }
}
