//! A live reload (new safety limits, a new prompt) in the middle of a recorded run: the
//! recording carries both, and `replay` reproduces every plan and command across them.
//!
//! Needs the MiniLM text encoder (the venv of `scripts/setup-python.sh`), as the shipped model
//! does.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::Duration;

use symoflow_daemon::config::DaemonConfig;
use symoflow_daemon::daemon::StartOptions;
use symoflow_daemon::record::ReplayInput;
use symoflow_daemon::replay::{PlanSource, Recording, replay};
use symoflow_daemon::{Daemon, paths};
use symoflow_drivers::SystemClock;

#[test]
fn a_reload_mid_run_replays_to_the_same_plans_and_commands() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("reload.mcap");
    let cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    let d = Daemon::start_with(
        cfg.clone(),
        Arc::new(SystemClock),
        &StartOptions {
            record: Some(file.clone()),
        },
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    let mut next = cfg.clone();
    next.safety.velocity_rad_s = Some(0.8);
    next.model.prompt = "Two people greet each other with a handshake.".into();
    let o = d.reload(next).unwrap();
    assert!(o.applied.contains(&"safety"), "{o:?}");
    assert!(o.applied.contains(&"model.prompt"), "{o:?}");
    std::thread::sleep(Duration::from_millis(2500));
    let status = d.shutdown();
    assert!(status.control.ticks > 400, "{}", status.control.ticks);

    let rec = Recording::read(&file).unwrap();
    assert!(rec.cut_short.is_none(), "{:?}", rec.cut_short);
    let limits: Vec<_> = rec
        .inputs
        .iter()
        .filter_map(|(_, t, i)| match i {
            ReplayInput::Limits { safety } => Some((*t, safety.velocity_rad_s)),
            _ => None,
        })
        .collect();
    assert_eq!(limits.len(), 1, "{limits:?}");
    assert_eq!(limits[0].1, Some(0.8));
    assert!(
        rec.inputs.iter().any(
            |(_, _, i)| matches!(i, ReplayInput::Prompt { text } if text.contains("handshake"))
        ),
        "the prompt change is an engine input"
    );
    let r = replay(&rec, PlanSource::Rerun).unwrap();
    assert!(r.reproduced, "{r:?}");
    let e = r.engine.unwrap();
    assert_eq!(e.plans_equal, e.plans);
    assert!(e.plans >= 10, "{e:?}");
    assert_eq!(r.control.commands_equal, r.control.commands_recorded);
    assert!(r.control.commands_equal > 400, "{:?}", r.control);
}
