#![allow(clippy::unwrap_used, clippy::print_stdout)]
use std::path::Path;
use symoflow_motion::io::{MotionReadOptions, read_motion_file};
use symoflow_retarget::{RetargetMode, Retargeter};
use glam::DVec3;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let motion = read_motion_file(Path::new(&args[1]), &MotionReadOptions::default()).unwrap();
    let preset = std::env::var("PRESET").map(std::path::PathBuf::from).unwrap_or_else(|_| Path::new(env!("CARGO_MANIFEST_DIR")).join("../robots/g1/retarget.toml"));
    let mode = if std::env::var("UPPER").is_ok() { RetargetMode::UpperBody } else { RetargetMode::FullBody }; let mut r = Retargeter::from_preset_file(&preset, mode).unwrap();
    if let Some(sc) = r.self_collision() { println!("pairs {} geoms {}", sc.pairs().len(), r.model().geoms().len()); }
    let mut best = f64::INFINITY;
    for _ in 0..std::env::var("REPS").ok().and_then(|v| v.parse().ok()).unwrap_or(1) {
        let t0 = std::time::Instant::now();
        let _ = r.retarget(&motion).unwrap();
        best = best.min(t0.elapsed().as_secs_f64());
    }
    println!("best of reps: {:.0} fps", motion.len() as f64 / best);
    let t0 = std::time::Instant::now();
    let traj = r.retarget(&motion).unwrap();
    let el = t0.elapsed().as_secs_f64();
    let q = symoflow_retarget::assess(&r, &motion, &traj).unwrap();
    println!("QUALITY ee {:.2} cm jitter in {:.0} out {:.0} joint {:.0} vel {} pen {} min {:.3} fps {:.0}", q.end_effector_error.mean_m*100., q.jitter_in_m_s3, q.jitter_out_m_s3, q.joint_jitter_rad_s3, q.velocity_violations, q.self_penetration_frames, q.min_self_distance_m, motion.len() as f64/el);
    println!("HANDFOOT {:.2} cm drift {:?}", q.hand_foot_error.mean_m*100., q.planted_foot_drift);
    if std::env::var("SMOOTH").is_ok() { println!("{:?}", symoflow_retarget::assess_smoothing(&r, &motion).unwrap()); }
    if std::env::var("PEN").is_ok() {
        let mut n = 0;
        for (i, q) in traj.qpos.iter().enumerate() {
            for d in r.self_collision_distances(q).unwrap() { if d.distance < 0.0 && n < 20 { n += 1; let g = r.model().geoms(); println!("frame {i}: {:?} {:?} bodies {:?} d {:.3}", g[d.geoms.0].name, g[d.geoms.1].name, (r.model().bodies()[d.bodies.0].name.clone(), r.model().bodies()[d.bodies.1].name.clone()), d.distance); } }
        }
        if let Some(sc) = r.self_collision() { println!("avoid pairs {} report pairs {}", sc.pairs().len(), 0);
            if let Ok(fi) = std::env::var("PENFRAME") { let fi: usize = fi.parse().unwrap(); let fk = r.model().forward(&traj.qpos[fi]).unwrap(); let mut v = vec![]; sc.near(&fk, 0.05, &mut v); for d in v { let g = r.model().geoms(); println!("near {:?} {:?} d {:.3} n {:?} pa {:?} pb {:?}", g[d.geoms.0].name, g[d.geoms.1].name, d.distance, d.normal, d.point_a, d.point_b); } } }
    }
    if std::env::var("EPISODE").is_ok() {
        let k = r.preset().target.iter().position(|t| t.human == "left_ankle").unwrap();
        let mut start = None; let mut best = (0.0, 0, 0);
        let pts: Vec<_> = traj.targets.iter().zip(&traj.qpos).map(|(t, q)| r.tracked_points(t, q).unwrap()).collect();
        for (i, t) in traj.targets.iter().enumerate() {
            if t.planted[k] { let s0 = *start.get_or_insert(i); let d = (pts[i][k].robot - pts[s0][k].robot).truncate().length(); if d > best.0 { best = (d, s0, i); } } else { start = None; }
        }
        println!("worst episode start {} (drift {:.3} at {})", best.1, best.0, best.2);
        for i in best.1.saturating_sub(2)..(best.2 + 3) {
            let p = &pts[i];
            println!("{i} planted {} foot tgt {:.3} {:.3} {:.3} robot {:.3} {:.3} {:.3} | pelvis tgt {:.3} {:.3} {:.3} robot {:.3} {:.3} {:.3}", traj.targets[i].planted[k], p[k].target.x, p[k].target.y, p[k].target.z, p[k].robot.x, p[k].robot.y, p[k].robot.z, p[0].target.x, p[0].target.y, p[0].target.z, p[0].robot.x, p[0].robot.y, p[0].robot.z);
        }
    }
    if std::env::var("JOINTS").is_ok() {
        let fps = f64::from(motion.fps());
        let mut v: Vec<(f64, String)> = traj.joint_names.iter().enumerate().map(|(k, name)| {
            let series: Vec<Vec<f64>> = (0..traj.qpos.len()).map(|i| vec![traj.joint_positions(i).unwrap()[k]]).collect();
            (symoflow_retarget::mean_abs_jerk_scalar(&series, fps).unwrap(), name.clone())
        }).collect();
        v.sort_by(|a, b| b.0.total_cmp(&a.0));
        for (j, n) in v.iter().take(12) { print!("{n}={j:.0} "); }
        println!();
    }
    if std::env::var("QUIET").is_ok() { return; }
    let mut sums: Vec<(String, DVec3, f64, DVec3)> = Vec::new();
    let mut tz = vec![];
    for (f, q) in traj.targets.iter().zip(&traj.qpos) {
        let res = r.tracking_residuals(f, q).unwrap();
        let pts = r.tracked_points(f, q).unwrap();
        if sums.is_empty() { sums = res.iter().map(|(n, _)| (n.clone(), DVec3::ZERO, 0.0, DVec3::ZERO)).collect(); }
        for ((s, (_, v)), p) in sums.iter_mut().zip(&res).zip(&pts) { s.1 += *v; s.2 += v.length(); s.3 += p.target; }
        tz.push((pts[0].target.z, pts[0].robot.z, pts.iter().find(|p| p.human=="left_ankle").map(|p| (p.target.z, p.robot.z)).unwrap()));
    }
    let n = traj.qpos.len() as f64;
    for (name, v, e, t) in &sums {
        let m = *v / n; let tm = *t / n;
        println!("{name:14} bias fwd {:6.1} left {:6.1} up {:6.1} cm | mean err {:5.1} cm | mean target z {:5.2}", m.x*100., m.y*100., m.z*100., e/n*100., tm.z);
    }
    for i in (0..tz.len()).step_by(tz.len()/12+1) { println!("frame {i}: pelvis target z {:.3} robot {:.3}; l ankle target z {:.3} robot {:.3}", tz[i].0, tz[i].1, tz[i].2.0, tz[i].2.1); }
    let f0 = &motion.frames()[0];
    use symoflow_motion::skeleton::JOINT_NAMES;
    for j in [1usize,2,4,5,7,8,3,6,9] { let d = f0.positions[j] - f0.positions[symoflow_motion::skeleton::PARENTS[j].unwrap()]; println!("human bone {:12} {:6.3} {:6.3} {:6.3} len {:.3}", JOINT_NAMES[j], d.x, d.y, d.z, d.length()); }
    let pts = r.tracked_points(&traj.targets[0], &traj.qpos[0]).unwrap();
    for p in &pts { let d = p.target - pts[0].target; let e = p.robot - pts[0].robot; println!("f0 {:12} target-pelvis {:6.3} {:6.3} {:6.3} | robot-pelvis {:6.3} {:6.3} {:6.3}", p.human, d.x,d.y,d.z,e.x,e.y,e.z); }
    let rest = r.rest_qpos().to_vec();
    let fk = r.model().forward(&rest).unwrap();
    for b in ["pelvis","left_hip_pitch_link","left_knee_link","left_ankle_roll_link","torso_link","left_shoulder_pitch_link","left_elbow_link","left_wrist_yaw_link"] {
        if let Some(id) = r.model().body_id(b) { let p = fk.body(id).unwrap().pos; println!("rest {b:26} {:.3} {:.3} {:.3}", p.x, p.y, p.z); }
    }
}
#[allow(dead_code)]
fn _unused() {}
