//! The running daemon's status on its zenoh topic (read in-process and by `symoflow status`),
//! a prompt sent on the prompt topic, and live reload: live keys apply, restart keys are
//! reported, an invalid config changes nothing.
//!
//! Needs the MiniLM text encoder (the venv of `scripts/setup-python.sh`), as the shipped model
//! does.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::sync::Arc;
use std::time::{Duration, Instant};

use symoflow_daemon::config::{DaemonConfig, ZenohSection};
use symoflow_daemon::{Daemon, paths};
use symoflow_drivers::SystemClock;
use symoflow_drivers::zenoh::{
    ZenohPublisher, ZenohSessionConfig, ZenohSubscriber, free_loopback_port,
};

fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !f() {
        assert!(t0.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn status_topic_prompt_topic_and_reload() {
    let port = free_loopback_port().unwrap();
    let mut cfg = DaemonConfig::from_file(&paths::configs_dir().join("op3-mock.toml")).unwrap();
    cfg.telemetry.zenoh = ZenohSection {
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        ..ZenohSection::default()
    };
    cfg.telemetry.status_rate_hz = 10.0;
    let d = Daemon::start(cfg.clone(), Arc::new(SystemClock)).unwrap();

    // The status topic, as a subscriber elsewhere sees it.
    let session = ZenohSessionConfig::loopback_connector(port).open().unwrap();
    let sub = ZenohSubscriber::declare(&session, "symoflow/op3/status", 8).unwrap();
    let p = sub
        .recv_timeout(Duration::from_secs(10))
        .unwrap()
        .expect("a status within 10 s");
    let v: serde_json::Value = serde_json::from_slice(&p.payload).unwrap();
    assert_eq!(v["robot"], "op3");
    assert_eq!(v["driver"], "mock");
    assert!(v["control"]["ticks"].as_u64().is_some(), "{v}");

    // `symoflow status` reads the same topic.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_symoflow"))
        .args([
            "status",
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--robot",
            "op3",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success() && text.contains("op3 on mock"),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_symoflow"))
        .args([
            "status",
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--robot",
            "nao",
            "--timeout",
            "0.5",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("symoflow/nao/status"));

    // A prompt on the prompt topic reaches the engine (once the model has loaded).
    let prompts = ZenohPublisher::declare(&session, "symoflow/op3/prompt").unwrap();
    let new_prompt = "Two people shake hands.";
    wait_for("the new prompt", Duration::from_secs(30), || {
        prompts.put(new_prompt.as_bytes()).unwrap();
        d.status().engine.prompt == new_prompt
    });

    // Reload: the prompt and the safety limits apply, the control rate needs a restart.
    let mut next = d.config();
    next.model.prompt = "One person bows, and the other bows back.".into();
    next.safety.max_step_rad = 0.02;
    next.control.rate_hz = 200.0;
    let o = d.reload(next).unwrap();
    assert_eq!(o.applied, vec!["model.prompt", "safety"]);
    assert_eq!(o.need_restart, vec!["control"]);
    assert_eq!(d.config().safety.max_step_rad, 0.02);
    assert_eq!(d.config().control.rate_hz, cfg.control.rate_hz);
    // An invalid config changes nothing.
    let mut bad = d.config();
    bad.safety.max_step_rad = f64::NAN;
    bad.model.prompt = "Someone else.".into();
    let e = d.reload(bad).unwrap_err();
    assert_eq!(e.key, "safety.max_step_rad");
    assert_eq!(d.config().safety.max_step_rad, 0.02);
    assert_ne!(d.config().model.prompt, "Someone else.");
    let s = d.shutdown();
    assert_eq!((s.reloads, s.reload_errors), (1, 1));
}
