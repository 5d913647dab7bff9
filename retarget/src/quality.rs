//! Quality metrics of a retargeted trajectory, as pure functions over point series: end-effector
//! error statistics and jitter (mean |jerk|).
//!
//! Jitter is defined once, for both sides of the comparison: for every tracked point and every
//! window of four consecutive frames, the third finite difference
//! `(p[t+3] - 3 p[t+2] + 3 p[t+1] - p[t]) * fps^3` (m/s^3), and its Euclidean norm averaged over
//! all windows and points. The input side is the scaled human target a robot frame is asked to
//! follow, the output side the robot frame's forward-kinematics position at the same frames, so
//! the two are in the same units and the same frame.

use glam::DVec3;
use serde::Serialize;
use symoflow_motion::Motion;

use crate::error::RetargetError;
use crate::retarget::{JointTrajectory, RetargetMode, Retargeter};

/// The SMPL-22 joints reported as end effectors. In upper-body mode the legs hold their posture,
/// so the ankles are left out there.
pub const END_EFFECTORS: [&str; 5] = [
    "head",
    "left_wrist",
    "right_wrist",
    "left_ankle",
    "right_ankle",
];
const UPPER_END_EFFECTORS: [&str; 3] = ["head", "left_wrist", "right_wrist"];
/// Hands and feet: the points a comparison with other retargeters pools (feet in full-body mode
/// only).
const HANDS_FEET: [&str; 4] = ["left_wrist", "right_wrist", "left_ankle", "right_ankle"];

/// Error of one tracked robot frame over a trajectory.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PointQuality {
    /// The SMPL-22 joint it follows.
    pub human: String,
    /// Distance robot frame - scaled target.
    pub error: ErrorStats,
}

/// How well a trajectory follows its motion (see the module doc for jitter).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct QualityReport {
    /// Frames.
    pub frames: usize,
    /// End effectors pooled (head, wrists, and in full-body mode ankles).
    pub end_effector_error: ErrorStats,
    /// Hands and (full body) feet pooled: wrists and ankles.
    pub hand_foot_error: ErrorStats,
    /// How far the robot's feet slide while the human's are planted (full body with contact
    /// targets; `None` otherwise).
    pub planted_foot_drift: Option<FootDrift>,
    /// Per tracked frame, end effectors and the rest.
    pub per_target: Vec<PointQuality>,
    /// Jitter of the end effectors' scaled human targets (m/s^3).
    pub jitter_in_m_s3: f64,
    /// Jitter of the robot's end effectors (m/s^3), same definition.
    pub jitter_out_m_s3: f64,
    /// Jitter of the robot's joint angles (rad/s^3), mean over hinge and slide joints.
    pub joint_jitter_rad_s3: f64,
    /// Samples outside a joint's range.
    pub range_violations: usize,
    /// Frame-to-frame steps faster than a velocity limit.
    pub velocity_violations: usize,
    /// Frames in which some collision-geom pair (those MuJoCo would collide, fixed base in
    /// upper-body mode) overlaps, by the retargeter's own geometry.
    pub self_penetration_frames: usize,
    /// Smallest signed distance (m) between such a pair over the trajectory (negative: overlap).
    pub min_self_distance_m: f64,
}

/// The end effectors reported in `mode` (ankles only in full-body mode).
fn end_effectors(mode: RetargetMode) -> &'static [&'static str] {
    match mode {
        RetargetMode::FullBody => &END_EFFECTORS,
        RetargetMode::UpperBody => &UPPER_END_EFFECTORS,
    }
}

/// Jitter of a trajectory's hinge and slide joints (rad/s^3; 0 when too short).
fn joint_jitter(traj: &JointTrajectory, fps: f64) -> f64 {
    let joints: Vec<Vec<f64>> = (0..traj.qpos.len())
        .filter_map(|i| traj.joint_positions(i))
        .collect();
    mean_abs_jerk_scalar(&joints, fps).unwrap_or(0.0)
}

/// Sliding of the robot's planted feet: per contact episode (consecutive frames in which a foot's
/// target is held), the largest horizontal distance of the robot's foot frame from where it was
/// in the episode's first frame (a foot still settling vertically is not sliding).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct FootDrift {
    /// Contact episodes (both feet).
    pub episodes: usize,
    /// Frames with a planted foot (counted per foot).
    pub planted_frames: usize,
    /// Mean over episodes (m).
    pub mean_m: f64,
    /// Largest (m).
    pub max_m: f64,
}

fn foot_drift(traj: &JointTrajectory, robot: &[Vec<DVec3>]) -> Option<FootDrift> {
    let tracked = traj.targets.first()?.planted.len();
    let mut drifts = Vec::new();
    let mut planted_frames = 0;
    for k in 0..tracked {
        let mut start: Option<DVec3> = None;
        let mut worst = 0.0f64;
        for (t, frame) in traj.targets.iter().enumerate() {
            if frame.planted[k] {
                planted_frames += 1;
                let p = robot[t][k];
                let s = *start.get_or_insert(p);
                worst = worst.max((p - s).truncate().length());
            } else if start.take().is_some() {
                drifts.push(worst);
                worst = 0.0;
            }
        }
        if start.is_some() {
            drifts.push(worst);
        }
    }
    if drifts.is_empty() {
        return None;
    }
    Some(FootDrift {
        episodes: drifts.len(),
        planted_frames,
        mean_m: drifts.iter().sum::<f64>() / drifts.len() as f64,
        max_m: drifts.iter().copied().fold(0.0, f64::max),
    })
}

/// Measures `traj`, the output of `retargeter.retarget(motion)` (the retargeter must still hold
/// that motion's calibration: call this before retargeting anything else).
pub fn assess(
    retargeter: &Retargeter,
    motion: &Motion,
    traj: &JointTrajectory,
) -> Result<QualityReport, RetargetError> {
    if traj.qpos.len() != motion.len() || traj.targets.len() != motion.len() {
        return Err(RetargetError::BadInput(format!(
            "trajectory has {} frames ({} with targets), motion {}",
            traj.qpos.len(),
            traj.targets.len(),
            motion.len()
        )));
    }
    let ee = end_effectors(retargeter.mode());
    let mut targets_in = Vec::with_capacity(motion.len());
    let mut robot_out = Vec::with_capacity(motion.len());
    let mut per_target: Vec<(String, Vec<f64>)> = Vec::new();
    let (mut self_penetration_frames, mut min_self_distance_m) = (0, f64::INFINITY);
    let mut all_robot = Vec::with_capacity(motion.len());
    for (targets, q) in traj.targets.iter().zip(&traj.qpos) {
        let closest = retargeter
            .self_collision_distances(q)?
            .iter()
            .map(|d| d.distance)
            .fold(f64::INFINITY, f64::min);
        self_penetration_frames += usize::from(closest < 0.0);
        min_self_distance_m = min_self_distance_m.min(closest);
        let points = retargeter.tracked_points(targets, q)?;
        if per_target.is_empty() {
            per_target = points
                .iter()
                .map(|p| (p.human.to_string(), Vec::new()))
                .collect();
        }
        for (slot, p) in per_target.iter_mut().zip(&points) {
            slot.1.push(p.robot.distance(p.target));
        }
        all_robot.push(points.iter().map(|p| p.robot).collect::<Vec<_>>());
        let chosen = points.iter().filter(|p| ee.contains(&p.human));
        targets_in.push(chosen.clone().map(|p| p.target).collect::<Vec<_>>());
        robot_out.push(chosen.map(|p| p.robot).collect::<Vec<_>>());
    }
    let fps = f64::from(motion.fps());
    let end_effector_error = ErrorStats::of(
        per_target
            .iter()
            .filter(|(h, _)| ee.contains(&h.as_str()))
            .flat_map(|(_, e)| e.iter().copied()),
    );
    let hand_foot_error = ErrorStats::of(
        per_target
            .iter()
            .filter(|(h, _)| HANDS_FEET.contains(&h.as_str()) && ee.contains(&h.as_str()))
            .flat_map(|(_, e)| e.iter().copied()),
    );
    let limits = retargeter.check_limits(traj);
    Ok(QualityReport {
        frames: motion.len(),
        end_effector_error,
        hand_foot_error,
        planted_foot_drift: foot_drift(traj, &all_robot),
        per_target: per_target
            .into_iter()
            .map(|(human, e)| PointQuality {
                human,
                error: ErrorStats::of(e),
            })
            .collect(),
        jitter_in_m_s3: mean_abs_jerk(&targets_in, fps).unwrap_or(0.0),
        jitter_out_m_s3: mean_abs_jerk(&robot_out, fps).unwrap_or(0.0),
        joint_jitter_rad_s3: joint_jitter(traj, fps),
        range_violations: limits.range_violations,
        velocity_violations: limits.velocity_violations,
        self_penetration_frames,
        min_self_distance_m,
    })
}

/// Mean |third finite difference| * fps^3 of a set of point series (`series[t][k]`: point `k`
/// at frame `t`), m/s^3 for positions in m. `None` with fewer than four frames, no points, or
/// rows of different lengths.
pub fn mean_abs_jerk(series: &[Vec<DVec3>], fps: f64) -> Option<f64> {
    let points = series.first()?.len();
    if series.len() < 4 || points == 0 || series.iter().any(|row| row.len() != points) {
        return None;
    }
    let mut sum = 0.0;
    let mut n = 0usize;
    for w in series.windows(4) {
        for k in 0..points {
            let d = w[3][k] - 3.0 * w[2][k] + 3.0 * w[1][k] - w[0][k];
            sum += d.length();
            n += 1;
        }
    }
    Some(sum / n as f64 * fps.powi(3))
}

/// Mean |third finite difference| * fps^3 of scalar series (`series[t][k]`), e.g. joint angles
/// in rad/s^3. Same conventions as [`mean_abs_jerk`].
pub fn mean_abs_jerk_scalar(series: &[Vec<f64>], fps: f64) -> Option<f64> {
    let points = series.first()?.len();
    if series.len() < 4 || points == 0 || series.iter().any(|row| row.len() != points) {
        return None;
    }
    let mut sum = 0.0;
    let mut n = 0usize;
    for w in series.windows(4) {
        for k in 0..points {
            sum += (w[3][k] - 3.0 * w[2][k] + 3.0 * w[1][k] - w[0][k]).abs();
            n += 1;
        }
    }
    Some(sum / n as f64 * fps.powi(3))
}

/// Mean and maximum of a set of distances (m).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct ErrorStats {
    /// Mean (m).
    pub mean_m: f64,
    /// Maximum (m).
    pub max_m: f64,
    /// Number of samples.
    pub samples: usize,
}

impl ErrorStats {
    /// Statistics of `errors`; all zero when empty.
    pub fn of(errors: impl IntoIterator<Item = f64>) -> Self {
        let mut s = ErrorStats::default();
        let mut sum = 0.0;
        for e in errors {
            sum += e;
            s.max_m = s.max_m.max(e);
            s.samples += 1;
        }
        if s.samples > 0 {
            s.mean_m = sum / s.samples as f64;
        }
        s
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn jerk_of_a_cubic_is_its_third_derivative() {
        // p(t) = a t^3 along x: jerk 6a everywhere, and the third difference is exact.
        let fps = 30.0;
        let a = 0.5;
        let series: Vec<Vec<DVec3>> = (0..10)
            .map(|i| {
                let t = i as f64 / fps;
                vec![DVec3::new(a * t * t * t, 1.0, 0.0), DVec3::splat(2.0)]
            })
            .collect();
        let j = mean_abs_jerk(&series, fps).unwrap();
        // Two points, one with jerk 6a, one still.
        assert!((j - 3.0 * a).abs() < 1e-9, "{j}");
        let scalar: Vec<Vec<f64>> = series.iter().map(|r| vec![r[0].x]).collect();
        assert!((mean_abs_jerk_scalar(&scalar, fps).unwrap() - 6.0 * a).abs() < 1e-9);
    }

    #[test]
    fn jerk_of_a_parabola_is_zero_and_noise_is_not() {
        let series: Vec<Vec<DVec3>> = (0..8)
            .map(|i| vec![DVec3::new((i * i) as f64, 0.0, 0.0)])
            .collect();
        assert!(mean_abs_jerk(&series, 60.0).unwrap().abs() < 1e-9);
        let noisy: Vec<Vec<DVec3>> = (0..8)
            .map(|i| vec![DVec3::new(if i % 2 == 0 { 0.01 } else { 0.0 }, 0.0, 0.0)])
            .collect();
        // Alternating 0.01 / 0 m: each third difference is 1 + 3 = 4 times 0.01.
        assert!((mean_abs_jerk(&noisy, 1.0).unwrap() - 0.04).abs() < 1e-12);
    }

    #[test]
    fn short_or_ragged_series_have_no_jerk() {
        assert_eq!(mean_abs_jerk(&vec![vec![DVec3::ZERO]; 3], 30.0), None);
        assert_eq!(mean_abs_jerk(&[], 30.0), None);
        let ragged = vec![
            vec![DVec3::ZERO],
            vec![],
            vec![DVec3::ZERO],
            vec![DVec3::ZERO],
        ];
        assert_eq!(mean_abs_jerk(&ragged, 30.0), None);
    }

    #[test]
    fn error_stats() {
        let s = ErrorStats::of([0.1, 0.3, 0.2]);
        assert!((s.mean_m - 0.2).abs() < 1e-12);
        assert_eq!(s.max_m, 0.3);
        assert_eq!(s.samples, 3);
        assert_eq!(ErrorStats::of([]), ErrorStats::default());
    }
}

/// What an output smoothing costs against the same clip solved without any
/// ([`Retargeter::without_smoothing`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SmoothingCost {
    /// Mean hand/foot error (m) with the smoothing.
    pub hand_foot_error_m: f64,
    /// That minus the unsmoothed solve's (m): the error the smoothing adds.
    pub added_error_m: f64,
    /// The time shift (ms) that best aligns the smoothed hands and feet with the unsmoothed ones
    /// (least squares, 0.1-frame steps; positive: the smoothed ones are behind).
    pub lag_ms: f64,
    /// Joint jitter with the smoothing (rad/s^3).
    pub joint_jitter_rad_s3: f64,
}

/// The output smoothing of both paths, measured on one clip: whole-clip retargeting
/// ([`Retargeter::retarget`]: zero-phase when the preset sets `filter.zero_phase_hz`) and
/// streaming ([`Retargeter::retarget_streaming`]: the causal filter, as the daemon runs it).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SmoothingReport {
    /// Mean hand/foot error (m) of the unsmoothed solve.
    pub unsmoothed_hand_foot_error_m: f64,
    /// Joint jitter (rad/s^3) of the unsmoothed solve.
    pub unsmoothed_joint_jitter_rad_s3: f64,
    /// Whole-clip retargeting.
    pub whole_clip: SmoothingCost,
    /// Streaming.
    pub streaming: SmoothingCost,
}

/// Hands and feet (robot frame positions and their errors) of a trajectory with targets.
fn hands_feet(
    retargeter: &Retargeter,
    traj: &JointTrajectory,
) -> Result<(Vec<Vec<DVec3>>, f64), RetargetError> {
    let ee = end_effectors(retargeter.mode());
    let mut points = Vec::with_capacity(traj.qpos.len());
    let (mut sum, mut n) = (0.0, 0usize);
    for (targets, q) in traj.targets.iter().zip(&traj.qpos) {
        let chosen: Vec<_> = retargeter
            .tracked_points(targets, q)?
            .into_iter()
            .filter(|p| HANDS_FEET.contains(&p.human) && ee.contains(&p.human))
            .collect();
        sum += chosen
            .iter()
            .map(|p| p.robot.distance(p.target))
            .sum::<f64>();
        n += chosen.len();
        points.push(chosen.into_iter().map(|p| p.robot).collect());
    }
    Ok((points, if n > 0 { sum / n as f64 } else { 0.0 }))
}

/// The shift (frames) minimising the mean squared distance between `smoothed[t]` and
/// `reference[t - shift]` (linearly interpolated), over -5..=15 frames in 0.1-frame steps.
fn best_shift_frames(smoothed: &[Vec<DVec3>], reference: &[Vec<DVec3>]) -> f64 {
    let n = smoothed.len().min(reference.len());
    let mut best = (f64::INFINITY, 0.0);
    for step in -50i32..=150 {
        let shift = f64::from(step) * 0.1;
        let (mut sum, mut count) = (0.0, 0usize);
        for (t, row) in smoothed.iter().enumerate().take(n) {
            #[allow(clippy::cast_precision_loss)]
            let at = t as f64 - shift;
            if at < 0.0 || at > (n - 1) as f64 {
                continue;
            }
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let i = (at.floor() as usize).min(n.saturating_sub(2));
            let w = at - i as f64;
            for (k, p) in row.iter().enumerate() {
                let r = reference[i][k].lerp(reference[(i + 1).min(n - 1)][k], w);
                sum += p.distance_squared(r);
                count += 1;
            }
        }
        if count > 0 && sum / (count as f64) < best.0 {
            best = (sum / count as f64, shift);
        }
    }
    best.1
}

/// Measures the output smoothing of `retargeter`'s preset on `motion`: solves it unsmoothed,
/// whole-clip and streaming, and compares (see [`SmoothingReport`]). Three solves of the clip.
pub fn assess_smoothing(
    retargeter: &Retargeter,
    motion: &Motion,
) -> Result<SmoothingReport, RetargetError> {
    let fps = f64::from(motion.fps());
    let mut raw = retargeter.without_smoothing()?;
    let raw_traj = raw.retarget(motion)?;
    let (raw_points, raw_error) = hands_feet(&raw, &raw_traj)?;
    let mut smoothed = Retargeter::new(
        retargeter.model().clone(),
        retargeter.preset().clone(),
        retargeter.mode(),
    )?;
    let cost = |traj: &JointTrajectory| -> Result<SmoothingCost, RetargetError> {
        let (points, error) = hands_feet(retargeter, traj)?;
        Ok(SmoothingCost {
            hand_foot_error_m: error,
            added_error_m: error - raw_error,
            lag_ms: best_shift_frames(&points, &raw_points) / fps * 1000.0,
            joint_jitter_rad_s3: joint_jitter(traj, fps),
        })
    };
    let whole = smoothed.retarget(motion)?;
    let whole_clip = cost(&whole)?;
    let streamed = smoothed.retarget_streaming(motion)?;
    let streaming = cost(&streamed)?;
    Ok(SmoothingReport {
        unsmoothed_hand_foot_error_m: raw_error,
        unsmoothed_joint_jitter_rad_s3: joint_jitter(&raw_traj, fps),
        whole_clip,
        streaming,
    })
}
