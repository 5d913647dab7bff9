//! MVN-like samples from SMPL-22 poses: what a simulated MVN streamer sends (tests, the
//! benchmark). The 23 segments placed on the SMPL joints the `mvn` preset maps them back from
//! (L5 half-way between the pelvis and spine1), Z up, in the given unit.

use glam::{Quat, Vec3};
use symoflow_motion::NUM_JOINTS;
use symoflow_motion::frames::yup_to_zup;
use symoflow_motion::skeleton::Joint;

use super::LengthUnit;
use super::decode::{PoseSample, SegmentPose};

/// The SMPL joint each MVN segment sits on (id - 1 order); `None`: L5.
const SEGMENT_JOINTS: [Option<Joint>; 23] = [
    Some(Joint::Pelvis),
    None,
    Some(Joint::Spine1),
    Some(Joint::Spine2),
    Some(Joint::Spine3),
    Some(Joint::Neck),
    Some(Joint::Head),
    Some(Joint::RightCollar),
    Some(Joint::RightShoulder),
    Some(Joint::RightElbow),
    Some(Joint::RightWrist),
    Some(Joint::LeftCollar),
    Some(Joint::LeftShoulder),
    Some(Joint::LeftElbow),
    Some(Joint::LeftWrist),
    Some(Joint::RightHip),
    Some(Joint::RightKnee),
    Some(Joint::RightAnkle),
    Some(Joint::RightFoot),
    Some(Joint::LeftHip),
    Some(Joint::LeftKnee),
    Some(Joint::LeftAnkle),
    Some(Joint::LeftFoot),
];

/// One type-02 sample of character `character_id` at `smpl` (Y-up positions, m).
pub fn mvn_sample(
    sample_counter: u32,
    time_code_ms: u32,
    character_id: u8,
    smpl: &[Vec3; NUM_JOINTS],
    unit: LengthUnit,
) -> PoseSample {
    let scale = 1.0 / unit.metres();
    let items = SEGMENT_JOINTS
        .iter()
        .enumerate()
        .map(|(i, joint)| {
            let p = match joint {
                Some(j) => smpl[j.index()],
                None => smpl[Joint::Pelvis.index()].lerp(smpl[Joint::Spine1.index()], 0.5),
            };
            SegmentPose {
                id: i as i32 + 1,
                position: yup_to_zup(p) * scale,
                rotation: Quat::from_rotation_z(0.03 * i as f32),
            }
        })
        .collect();
    PoseSample {
        sample_counter,
        time_code_ms,
        character_id,
        body_segments: 23,
        props: 0,
        finger_segments: 0,
        items,
    }
}
