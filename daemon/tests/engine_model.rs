//! The engine's model-backed generator with the shipped model (needs the MiniLM encoder of
//! `scripts/setup-python.sh`): the plan follows the robot. On a fixed base the reaction's pelvis
//! is pinned to the robot, and the executed past the next window clamps is the re-encoded
//! pinned motion, so it decodes standing where the robot stands.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use symoflow_daemon::config::{DaemonConfig, RobotMode};
use symoflow_daemon::engine::{GeneratorSettings, ModelGenerator, ReactionGenerator};
use symoflow_daemon::partner;
use symoflow_daemon::paths;
use symoflow_model::pipeline::{MODEL_FPS, SymoflowModel, text_encoder_by_name};
use symoflow_motion::Frame;
use symoflow_motion::features::decode_motion;

fn placed_partner(cfg: &DaemonConfig) -> Vec<Frame> {
    let m = symoflow_motion::io::read_motion_file(
        &cfg.resolve(cfg.partner.file.as_ref().unwrap()),
        &Default::default(),
    )
    .unwrap();
    let mut ingest = partner::ingest_for(cfg).unwrap();
    let mut out = Vec::new();
    for (i, f) in m.frames().iter().enumerate() {
        let raw = symoflow_daemon::input::RawPartnerFrame {
            seq: i as u64,
            source_time: std::time::Duration::from_secs_f64(i as f64 / f64::from(m.fps())),
            receive_time: std::time::Duration::ZERO,
            joints: symoflow_daemon::input::RawJoints::Smpl22 {
                positions: f.positions,
                rotations: None,
            },
        };
        let _ = ingest.push(raw);
        out.extend(ingest.drain().into_iter().map(|f| f.frame));
    }
    out
}

/// Horizontal pelvis distance from the robot (the model frame's origin) of the committed
/// steps the generator holds, decoded; and of the last plan's frames.
fn run(pin: bool) -> (f32, f32) {
    let mut cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    cfg.robot.mode = if pin {
        RobotMode::UpperBody
    } else {
        RobotMode::FullBody
    };
    let device = symoflow_model::backend::default_device().unwrap();
    let model = SymoflowModel::load(&paths::model_dir(), &device).unwrap();
    let encoder = text_encoder_by_name(&model.text_encoder, &device).unwrap();
    let settings = GeneratorSettings::from_config(&cfg);
    assert_eq!(settings.pin_root, pin);
    let mut g = ModelGenerator::new(&model, encoder, &cfg.model.prompt, &settings).unwrap();
    let mut plan_far = 0.0f32;
    for f in placed_partner(&cfg).into_iter().take(100) {
        g.push_partner(f);
        if g.ready() {
            let h = g.hop().unwrap();
            plan_far = h
                .frames
                .iter()
                .map(|f| (f.positions[0].x.powi(2) + f.positions[0].z.powi(2)).sqrt())
                .fold(0.0, f32::max);
        }
    }
    let s = g.stream();
    let tokens = s.held_committed_tokens();
    let feats = model.denormalise(&model.decode_tokens(&tokens).unwrap());
    let m = decode_motion(&feats, &s.canonical_frame().unwrap(), MODEL_FPS).unwrap();
    eprintln!(
        "held from {} committed {}: {:?}",
        s.held_from(),
        s.committed_steps(),
        m.frames()
            .iter()
            .step_by(4)
            .map(|f| (f.positions[0].x.powi(2) + f.positions[0].z.powi(2)).sqrt())
            .collect::<Vec<_>>()
    );
    let executed_far = m
        .frames()
        .iter()
        .map(|f| (f.positions[0].x.powi(2) + f.positions[0].z.powi(2)).sqrt())
        .fold(0.0, f32::max);
    (plan_far, executed_far)
}

#[test]
fn on_a_fixed_base_the_plan_and_the_executed_past_stand_where_the_robot_stands() {
    let (plan, executed) = run(true);
    assert!(plan < 1e-5, "pinned plan pelvis {plan} m from the robot");
    // Decoded from the re-encoded tokens: the VQ-VAE's error only (test MPJPE ~4 cm).
    assert!(
        executed < 0.15,
        "executed past decodes {executed} m from the robot"
    );
}

/// `model.contact_candidates` reaches the engine's stream while the prompt asks for touch, and
/// a new prompt that does not turns it off (and back on).
#[test]
fn contact_guidance_follows_the_prompt() {
    let mut cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    assert_eq!(cfg.model.contact_candidates, 1, "off by default");
    cfg.model.contact_candidates = 3;
    let device = symoflow_model::backend::default_device().unwrap();
    let model = SymoflowModel::load(&paths::model_dir(), &device).unwrap();
    let encoder = text_encoder_by_name(&model.text_encoder, &device).unwrap();
    let settings = GeneratorSettings::from_config(&cfg);
    assert_eq!(settings.contact_candidates, 3);
    let mut g = ModelGenerator::new(&model, encoder, "Two people shake hands.", &settings).unwrap();
    assert_eq!(g.stream().contact_candidates(), 3);
    g.set_prompt("One person waves, and the other waves back.")
        .unwrap();
    assert_eq!(g.stream().contact_candidates(), 1);
    g.set_prompt("The two people hug.").unwrap();
    assert_eq!(g.stream().contact_candidates(), 3);
    // Hops run guided: the plan still comes.
    let mut hops = 0;
    for f in placed_partner(&cfg).into_iter().take(40) {
        g.push_partner(f);
        if g.ready() {
            assert!(!g.hop().unwrap().frames.is_empty());
            hops += 1;
        }
    }
    assert!(hops > 0);
}
