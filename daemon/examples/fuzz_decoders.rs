//! The long randomised run over every decoder of bytes from outside (not part of CI's test
//! run; the property tests in each crate's `tests/*_arbitrary_*.rs` are its short form).
//!
//! For each decoder in turn, for `--minutes-each` minutes: random bytes, or a valid encoding
//! edited (`tests/support/mutate.rs`: truncations, bit flips, 4 GiB length fields, duplicated
//! tails, inserted tokens). Every call runs under `catch_unwind` and the allocation probe
//! (`tests/support/alloc_probe.rs`); a panic or an allocation out of proportion to the input is
//! a finding, reported with the decoder and the input as hex. The JSON report has, per decoder:
//! cases, cases/s, `Ok` count, errors by kind, panics, oversized allocations, the largest
//! allocation and input, and the duration. Exit status 1 when anything was found.
//!
//! ```sh
//! cargo build --release --workspace --examples
//! target/release/examples/fuzz_decoders --minutes-each 10 --out fuzz-report.json
//! ```
//! It lives in the daemon crate because that crate reaches every decoder (motion, drivers and
//! the daemon's own config, partner message and motion-capture inputs).
//!
//! The NatNet inputs start with a byte that picks the version whose framing is read (mod 3:
//! 3.1, 4.0, 4.1); the inputs of the MXTP reassembler and of the two sources are several
//! datagrams, each behind a little-endian u16 length. A source is opened afresh each case.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::io::Write as _;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Parser;
use glam::Vec3;
use serde::Serialize;
use symoflow_daemon::config::DaemonConfig;
use symoflow_daemon::input::mxtp::decode::{
    Reassembler, decode_header, decode_pose_items, encode_pose_sample,
};
use symoflow_daemon::input::mxtp::from_smpl::mvn_sample;
use symoflow_daemon::input::mxtp::{LengthUnit, MxtpConfig, MxtpSource};
use symoflow_daemon::input::natnet::decode::{
    BonePoses, FrameOfData, MarkerSet, ModelDefinitions, NatNetVersion, ServerInfo,
    SkeletonDescription, bone_positions, decode_frame, decode_model_definitions,
    decode_server_info, decode_server_message, split_message,
};
use symoflow_daemon::input::natnet::encode::{
    encode_frame, encode_model_definitions, encode_server_info,
};
use symoflow_daemon::input::natnet::from_smpl::{motive_description, motive_pose, skeleton_frame};
use symoflow_daemon::input::natnet::{NatNetConfig, NatNetSource, NatNetTransport, StreamUpAxis};
use symoflow_daemon::input::{
    DropReason, PartnerMessage, PartnerSource, RawJoints, decode_partner_message,
    encode_partner_message,
};
use symoflow_daemon::paths;
use symoflow_drivers::can::{
    CanFrame, CanId, FakeCanTransport, MitGroupConfig, MitMotorConfig, MitMotorGroup, cybergear,
    mit, odrive, slcan,
};
use symoflow_drivers::dynamixel::{
    DecodeStep, decode_packet, encode_instruction, encode_status, instruction, parse_status,
    parse_sync_read_params, parse_sync_write_params, parse_write_params, sync_write_params,
};
use symoflow_drivers::robot_file::{BusKind, DriverFile};
use symoflow_drivers::zenoh::{
    CompactDecoder, JointStateMessage, Stamp, decode_cdr, decode_joint_state, encode_cdr,
    encode_compact,
};
use symoflow_drivers::{Clock, JointGroup, JointTargets, ManualClock, SoftStart, SystemClock};
use symoflow_motion::bvh::{BvhReadOptions, UpAxis, bvh_string, parse_bvh};
use symoflow_motion::deepmimic::{DEEPMIMIC_FRAME_VALUES, parse_deepmimic};
use symoflow_motion::interhuman::{PROCESSED_COLUMNS, person_to_processed};
use symoflow_motion::io::{MotionReadOptions, parse_joint_map, read_motion_file};
use symoflow_motion::npy::{npy_bytes, parse_npy};
use symoflow_motion::rng::Rng;
use symoflow_motion::skeleton::rest_positions_on_floor;
use symoflow_motion::testing::random_motion;

#[path = "../../tests/support/alloc_probe.rs"]
mod alloc_probe;
#[path = "../../tests/support/mutate.rs"]
mod mutate;

use mutate::{TEXT_TOKENS, hex, mutate};

#[global_allocator]
static PROBE: alloc_probe::Probe = alloc_probe::Probe;

/// Findings kept per decoder and kind (the counts go on).
const EXAMPLES_KEPT: usize = 5;
/// Bytes of input shown for a finding (the length is always given).
const EXAMPLE_HEX_BYTES: usize = 4096;
/// A motion holds 616 bytes a frame, and a BVH row can be two bytes: what the motion readers
/// build may be a frame per input byte (`motion/tests/decoders_arbitrary_bytes.rs`).
const MOTION_BYTES_PER_INPUT_BYTE: usize = 1024;

#[derive(Debug, Parser)]
#[command(
    name = "fuzz_decoders",
    about = "Long randomised run of every decoder of outside bytes (not in CI): random and \
             edited inputs, panics caught and reported with the input, allocations checked \
             against the input's size, figures as JSON.",
    after_help = "Exit status: 0 nothing found, 1 a panic or an oversized allocation (see the \
                  report), 2 a usage error."
)]
struct Args {
    /// Minutes to spend on each decoder (fractions allowed: 0.05 is 3 s).
    #[arg(long, value_name = "MINUTES", default_value_t = 10.0, value_parser = minutes,
          allow_negative_numbers = true)]
    minutes_each: f64,
    /// Where the JSON report goes.
    #[arg(long, value_name = "FILE", default_value = "fuzz-report.json")]
    out: PathBuf,
    /// Seed of the input generator (the same seed replays the same sequence of inputs).
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Only these decoders (repeatable; see --list).
    #[arg(long = "decoder", value_name = "NAME")]
    decoders: Vec<String>,
    /// Largest input generated, bytes.
    #[arg(long, value_name = "BYTES", default_value_t = 16 * 1024)]
    max_input_bytes: usize,
    /// Print the decoder names and exit.
    #[arg(long)]
    list: bool,
}

fn minutes(s: &str) -> Result<f64, String> {
    let m: f64 = s
        .parse()
        .map_err(|_| format!("{s:?} is not a number of minutes"))?;
    if m.is_finite() && m >= 0.0 {
        Ok(m)
    } else {
        Err(format!("{s} is not a duration: give minutes >= 0"))
    }
}

/// A decoder call: `Ok(())`, or the kind of error it returned.
type Decode = Box<dyn Fn(&[u8]) -> Result<(), String>>;

/// One decoder under test: its valid encodings to edit, the tokens worth inserting, the call.
struct Target {
    name: &'static str,
    seeds: Vec<Vec<u8>>,
    tokens: &'static [&'static [u8]],
    /// Largest input for this decoder (the pseudo-terminal one is bounded by the tty buffer).
    max_input_bytes: usize,
    /// Allowed bytes at once per input byte (`None`: the probe's default).
    bytes_per_input_byte: Option<usize>,
    run: Decode,
}

fn target(
    name: &'static str,
    seeds: Vec<Vec<u8>>,
    tokens: &'static [&'static [u8]],
    run: impl Fn(&[u8]) -> Result<(), String> + 'static,
) -> Target {
    Target {
        name,
        seeds,
        tokens,
        max_input_bytes: usize::MAX,
        bytes_per_input_byte: None,
        run: Box::new(run),
    }
}

/// The variant name of an error, from its `Debug` form (`Truncated { .. }` -> `Truncated`).
fn kind(e: &impl std::fmt::Debug) -> String {
    let d = format!("{e:?}");
    let end = d
        .find(|c: char| !(c.is_alphanumeric() || c == '_'))
        .unwrap_or(d.len());
    d[..end].to_string()
}

/// A CAN frame from bytes: `flags` (bit 7 extended, low nibble length, capped at 8), a
/// little-endian u32 id (a standard id keeps the low 16 bits, so above 0x7FF too), the data.
fn frame_from(b: &[u8]) -> Option<(CanFrame, &[u8])> {
    let (&flags, rest) = b.split_first()?;
    let id = rest.get(..4)?;
    let raw = u32::from_le_bytes([id[0], id[1], id[2], id[3]]);
    let rest = &rest[4..];
    let len = usize::from(flags & 0xF).min(8).min(rest.len());
    let id = if flags & 0x80 != 0 {
        CanId::Extended(raw)
    } else {
        CanId::Standard(raw as u16)
    };
    let frame = CanFrame::new(id, &rest[..len]).ok()?;
    Some((frame, &rest[len..]))
}

fn frame_bytes(f: &CanFrame) -> Vec<u8> {
    let flags = if f.id().is_extended() { 0x80 } else { 0 } | f.data().len() as u8;
    let mut b = vec![flags];
    b.extend_from_slice(&f.id().raw().to_le_bytes());
    b.extend_from_slice(f.data());
    b
}

fn frames_from(mut b: &[u8]) -> Vec<CanFrame> {
    let mut out = Vec::new();
    while let Some((f, rest)) = frame_from(b) {
        out.push(f);
        b = rest;
    }
    out
}

fn joint_state(n: usize) -> JointStateMessage {
    JointStateMessage {
        stamp: Stamp {
            sec: 1_700_000_000,
            nanosec: 250,
        },
        frame_id: "base".into(),
        names: (0..n).map(|i| format!("joint_{i}")).collect(),
        positions_rad: (0..n).map(|i| i as f64 * 0.1).collect(),
        velocities_rad_s: vec![0.5; n],
        efforts_nm: Vec::new(),
    }
}

/// A DeepMimic clip of `frames` rest poses (identity rotations, root at 0.9 m).
fn deepmimic_clip(frames: usize) -> Vec<u8> {
    let mut v = vec![0.0f64; DEEPMIMIC_FRAME_VALUES];
    v[0] = 1.0 / 30.0;
    v[2] = 0.9;
    for start in [4, 8, 12, 16, 21, 25, 30, 35, 39] {
        v[start] = 1.0;
    }
    serde_json::json!({"Loop": "wrap", "Frames": vec![v; frames]})
        .to_string()
        .into_bytes()
}

/// A small BVH with two roots, a space in a name and mixed channel orders.
const SMALL_BVH: &str = "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition \
Zposition Zrotation Xrotation Yrotation\n JOINT Bip01 L Thigh\n {\n  OFFSET 10 0 0\n  CHANNELS 3 \
Xrotation Yrotation Zrotation\n  End Site\n  {\n   OFFSET 0 -40 0\n  }\n }\n}\nROOT Prop\n{\n \
OFFSET 0 100 0\n CHANNELS 1 Yrotation\n}\nMOTION\nFrames: 2\nFrame Time: 0.0333333\n0 90 0 0 0 0 \
0 0 0 0\n1 91 2 10 20 30 -5 5 15 45\n";

fn shipped(dir: &Path, pick: impl Fn(&Path) -> Option<PathBuf>) -> Vec<Vec<u8>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|d| d.flatten().filter_map(|e| pick(&e.path())).collect())
        .unwrap_or_default();
    paths.sort();
    paths.iter().filter_map(|p| std::fs::read(p).ok()).collect()
}

fn with_extension(ext: &'static str) -> impl Fn(&Path) -> Option<PathBuf> {
    move |p| {
        p.extension()
            .is_some_and(|e| e == ext)
            .then(|| p.to_path_buf())
    }
}

fn targets(tmp: &Path) -> Result<Vec<Target>, String> {
    let e = |e: &dyn std::fmt::Debug| format!("building the seed inputs: {e:?}");
    let status = |id, err, params: &[u8]| encode_status(id, err, params).map_err(|x| e(&x));
    let dxl_seeds = vec![
        status(1, 0, &[0x06, 0x04, 0x26])?,
        [
            status(1, 0, &[0xFF, 0xFF, 0xFD, 0x00, 1, 2, 3, 4, 5, 6])?,
            status(2, 0x80, &[0; 10])?,
            status(3, 0, &[0xFD; 10])?,
        ]
        .concat(),
        encode_instruction(1, instruction::READ, &[0x84, 0, 4, 0]).map_err(|x| e(&x))?,
    ];
    let params_seeds = vec![
        sync_write_params(116, 4, &[(1, &[1, 2, 3, 4]), (2, &[5, 6, 7, 8])]).map_err(|x| e(&x))?,
        vec![0x84, 0, 10, 0, 1, 2, 3],
    ];

    let mit_limits = mit::MitModel::Dm4310.limits();
    let mit_fb = |id: u8, q: f64| mit::MitFeedback {
        motor_id: id,
        error: 1,
        position_rad: q,
        velocity_rad_s: 0.5,
        torque_nm: -1.0,
        mosfet_temp_c: 40,
        rotor_temp_c: 35,
    };
    let mit_frame = |id: u8, q: f64| -> Result<CanFrame, String> {
        let data = mit::encode_feedback(&mit_fb(id, q), &mit_limits).map_err(|x| e(&x))?;
        Ok(CanFrame::new8(CanId::Standard(0), data))
    };
    let cg = cybergear::encode_feedback(&cybergear::CyberGearFeedback {
        host_id: 0,
        motor_id: 0x7F,
        fault_bits: 0,
        mode: 2,
        position_rad: 1.0,
        velocity_rad_s: -2.0,
        torque_nm: 0.5,
        temperature_c: 31.5,
    })
    .map_err(|x| e(&x))?;
    let hb = odrive::encode_heartbeat(
        3,
        &odrive::Heartbeat {
            axis_error: 0,
            axis_state: 8,
            procedure_result: 0,
            trajectory_done: true,
        },
    )
    .map_err(|x| e(&x))?;
    let est = odrive::encode_encoder_estimates(
        3,
        &odrive::EncoderEstimates {
            position_turns: 0.5,
            velocity_turns_s: -1.0,
        },
    )
    .map_err(|x| e(&x))?;
    let pos = odrive::set_input_pos(3, 1.0, 0.5, -0.25).map_err(|x| e(&x))?;

    let js = joint_state(6);
    let cdr_seeds = vec![
        encode_cdr(&js).map_err(|x| e(&x))?,
        encode_cdr(&joint_state(0)).map_err(|x| e(&x))?,
    ];
    let compact_seeds = vec![
        encode_compact(&js, 7, true).map_err(|x| e(&x))?,
        encode_compact(&js, 8, false).map_err(|x| e(&x))?,
    ];
    let names_message = compact_seeds[0].clone();

    let npy_seeds = vec![
        npy_bytes(2, 3, &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]),
        npy_bytes(
            2,
            PROCESSED_COLUMNS,
            &person_to_processed(&random_motion(3, 2)),
        ),
    ];
    let bvh_seeds = vec![
        SMALL_BVH.as_bytes().to_vec(),
        bvh_string(&random_motion(1, 3)).into_bytes(),
    ];
    let partner = |names: Option<Vec<String>>, n: usize| PartnerMessage {
        seq: 12,
        stamp_s: 1_718_000_000.4,
        up: UpAxis::Z,
        names,
        joints: (0..n).map(|i| [i as f32 * 0.1, 0.0, 0.93]).collect(),
    };
    let driver_files = shipped(&paths::robots_dir(), |p| {
        let f = p.join("driver.toml");
        f.is_file().then_some(f)
    });
    let configs = shipped(&paths::configs_dir(), with_extension("toml"));
    if driver_files.is_empty() || configs.is_empty() {
        return Err(format!(
            "no shipped driver files in {} or configs in {}",
            paths::robots_dir().display(),
            paths::configs_dir().display()
        ));
    }
    let slcan_lines = [
        slcan::encode_frame(&CanFrame::new8(
            CanId::Standard(0x123),
            [1, 2, 3, 4, 5, 6, 7, 8],
        )),
        slcan::encode_frame(
            &CanFrame::new(CanId::Extended(0x1ABC_DEF0), &[0xFF, 0]).map_err(|x| e(&x))?,
        ),
    ];
    let npy_path = tmp.join("person.npy");
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();

    Ok(vec![
        target("dynamixel.decode_packet", dxl_seeds.clone(), &[], |b| {
            // A receive loop: drop what each step used until more bytes are needed.
            let (mut rest, mut last, mut packets) = (b, String::from("NeedMore"), 0);
            while !rest.is_empty() {
                let used = match decode_packet(rest) {
                    DecodeStep::NeedMore => break,
                    DecodeStep::Skip(n) => n,
                    DecodeStep::Packet { consumed, .. } => {
                        packets += 1;
                        consumed
                    }
                    DecodeStep::Corrupt { error, consumed } => {
                        last = kind(&error);
                        consumed
                    }
                };
                if used == 0 || used > rest.len() {
                    panic!("a step used {used} of {} bytes", rest.len());
                }
                rest = &rest[used..];
            }
            if packets > 0 { Ok(()) } else { Err(last) }
        }),
        target("dynamixel.parse_status", dxl_seeds.clone(), &[], |b| {
            parse_status(b).map(drop).map_err(|e| kind(&e))
        }),
        target("dynamixel.parameter_layouts", params_seeds, &[], |b| {
            let _ = parse_write_params(b);
            let _ = parse_sync_read_params(b);
            parse_sync_write_params(b).map(drop).map_err(|e| kind(&e))
        }),
        Target {
            max_input_bytes: 2000,
            ..target(
                "dynamixel2.read_status_response",
                dxl_seeds,
                &[],
                read_with_dynamixel2,
            )
        },
        target(
            "slcan.decode_line",
            slcan_lines
                .iter()
                .map(|l| l[..l.len() - 1].to_vec())
                .collect(),
            &[b"t", b"T", b"8", b"9", b"F"],
            |b| slcan::decode_line(b).map(drop).map_err(|e| kind(&e)),
        ),
        target(
            "slcan.SlcanDecoder",
            vec![[slcan_lines.concat(), b"\x07\rz\r".to_vec()].concat()],
            &[b"\r", b"\n", b"\x07", b"t", b"T"],
            |b| {
                let mut d = slcan::SlcanDecoder::new();
                let mut last = Err("nothing".to_string());
                for chunk in b.chunks(7) {
                    d.push(chunk);
                    while let Some(ev) = d.next_event() {
                        last = ev.map(drop).map_err(|e| kind(&e));
                    }
                }
                last
            },
        ),
        target(
            "can.mit.decode_feedback",
            vec![mit_frame(3, 1.0)?.data().to_vec()],
            &[],
            move |b| {
                let _ = mit::decode_command(b, &mit_limits);
                mit::decode_feedback(b, &mit_limits)
                    .map(drop)
                    .map_err(|e| kind(&e))
            },
        ),
        target(
            "can.cybergear.decode_feedback",
            vec![frame_bytes(&cg)],
            &[],
            |b| {
                let Some((f, _)) = frame_from(b) else {
                    return Err("short".into());
                };
                let _ = cybergear::decode_motion(&f);
                cybergear::decode_feedback(&f)
                    .map(drop)
                    .map_err(|e| kind(&e))
            },
        ),
        target(
            "can.odrive.decode",
            vec![frame_bytes(&hb), frame_bytes(&est), frame_bytes(&pos)],
            &[],
            |b| {
                let Some((f, _)) = frame_from(b) else {
                    return Err("short".into());
                };
                let _ = odrive::decode_encoder_estimates(&f);
                let _ = odrive::decode_set_input_pos(&f);
                let _ = odrive::decode_set_input_vel(&f);
                odrive::decode_heartbeat(&f).map(drop).map_err(|e| kind(&e))
            },
        ),
        target(
            "can.MitMotorGroup",
            vec![
                [
                    frame_bytes(&mit_frame(1, 0.2)?),
                    frame_bytes(&mit_frame(2, -0.3)?),
                ]
                .concat(),
            ],
            &[],
            mit_group_on_frames,
        ),
        target("zenoh.decode_cdr", cdr_seeds.clone(), &[], |b| {
            decode_cdr(b).map(drop).map_err(|e| kind(&e))
        }),
        target(
            "zenoh.CompactDecoder",
            compact_seeds.clone(),
            &[],
            move |b| {
                // A receiver that has seen the names, as a stream's has.
                let mut d = CompactDecoder::default();
                let _ = d.decode(&names_message);
                d.decode(b).map(drop).map_err(|e| kind(&e))
            },
        ),
        target(
            "zenoh.decode_joint_state",
            [cdr_seeds, compact_seeds].concat(),
            &[],
            |b| {
                decode_joint_state(b, &mut CompactDecoder::default())
                    .map(drop)
                    .map_err(|e| kind(&e))
            },
        ),
        target("motion.parse_npy", npy_seeds.clone(), TEXT_TOKENS, |b| {
            parse_npy(b).map(drop).map_err(|e| kind(&e))
        }),
        Target {
            bytes_per_input_byte: Some(MOTION_BYTES_PER_INPUT_BYTE),
            ..target(
                "motion.read_motion_file.npy",
                npy_seeds,
                TEXT_TOKENS,
                move |b| {
                    std::fs::write(&npy_path, b).map_err(|e| format!("writing: {e}"))?;
                    read_motion_file(&npy_path, &MotionReadOptions::default())
                        .map(drop)
                        .map_err(|e| kind(&e.kind))
                },
            )
        },
        Target {
            bytes_per_input_byte: Some(MOTION_BYTES_PER_INPUT_BYTE),
            ..target("motion.parse_bvh", bvh_seeds, TEXT_TOKENS, move |b| {
                let file = parse_bvh(&text(b)).map_err(|e| kind(&e))?;
                let _ = file.detect_unit();
                file.to_motion(&BvhReadOptions::default())
                    .map(drop)
                    .map_err(|e| format!("to_motion:{}", kind(&e)))
            })
        },
        Target {
            bytes_per_input_byte: Some(MOTION_BYTES_PER_INPUT_BYTE),
            ..target(
                "motion.parse_deepmimic",
                vec![deepmimic_clip(1), deepmimic_clip(3)],
                TEXT_TOKENS,
                move |b| parse_deepmimic(&text(b)).map(drop).map_err(|e| kind(&e)),
            )
        },
        target(
            "motion.parse_joint_map",
            vec![b"pelvis=Hips, left_wrist = LeftHand,head=Head".to_vec()],
            TEXT_TOKENS,
            move |b| parse_joint_map(&text(b)).map(drop).map_err(|e| kind(&e)),
        ),
        target(
            "robot_file.DriverFile",
            driver_files,
            TEXT_TOKENS,
            move |b| {
                let file = DriverFile::from_toml_str(&text(b), Path::new("driver.toml"))
                    .map_err(|e| kind(&e))?;
                let ranges = file
                    .joint_names()
                    .into_iter()
                    .map(|j| (j, (-1.0, 1.0)))
                    .collect();
                match file.bus_kind() {
                    BusKind::Dynamixel => file.to_dynamixel_config(&ranges).map(drop),
                    BusKind::Can => file.to_mit_group_configs(&ranges).map(drop),
                }
                .map_err(|e| format!("convert:{}", kind(&e)))
            },
        ),
        target("daemon.DaemonConfig", configs, TEXT_TOKENS, move |b| {
            let c = DaemonConfig::from_toml_str(&text(b), Path::new("daemon/configs"))
                .map_err(|_| "parse".to_string())?;
            c.validate()
                .map_err(|e| format!("validate:{}", e.key.split('.').next().unwrap_or("")))
        }),
        target(
            "daemon.decode_partner_message",
            vec![
                encode_partner_message(&partner(None, 22)),
                encode_partner_message(&partner(
                    Some(vec!["Hips".into(), "LeftUpLeg".into(), "Head".into()]),
                    3,
                )),
            ],
            TEXT_TOKENS,
            |b| {
                let m = decode_partner_message(b).map_err(|e| kind(&e))?;
                let _ = m.to_raw(Duration::from_secs(1));
                Ok(())
            },
        ),
    ]
    .into_iter()
    .chain(mocap_targets())
    .collect())
}

/// The NatNet versions whose framing is read: 3.1 (unsized sections), 4.0 (marker names,
/// precision timestamp) and 4.1 (sized sections, assets).
const NATNET_VERSIONS: [NatNetVersion; 3] = [
    NatNetVersion::new(3, 1),
    NatNetVersion::new(4, 0),
    NatNetVersion::new(4, 1),
];

/// The version a NatNet input is read with: its first byte (mod 3) picks one of
/// [`NATNET_VERSIONS`]; the rest is the datagram or payload.
fn with_version(b: &[u8]) -> (NatNetVersion, &[u8]) {
    match b.split_first() {
        Some((&v, rest)) => (
            NATNET_VERSIONS[usize::from(v) % NATNET_VERSIONS.len()],
            rest,
        ),
        None => (NATNET_VERSIONS[0], b),
    }
}

fn versioned(i: usize, b: &[u8]) -> Vec<u8> {
    [&[i as u8][..], b].concat()
}

/// Several datagrams in one input: each a little-endian u16 length, then that many bytes
/// (the last one cut short where the input ends).
fn datagrams(mut b: &[u8]) -> Vec<&[u8]> {
    let mut out = Vec::new();
    while let [lo, hi, rest @ ..] = b {
        let n = usize::from(u16::from_le_bytes([*lo, *hi])).min(rest.len());
        out.push(&rest[..n]);
        b = &rest[n..];
    }
    out
}

fn framed(ds: &[Vec<u8>]) -> Vec<u8> {
    let mut out = Vec::new();
    for d in ds {
        out.extend((d.len().min(usize::from(u16::MAX)) as u16).to_le_bytes());
        out.extend(d);
    }
    out
}

/// The payload of a NatNet datagram built here (the seeds of the payload decoders).
fn natnet_payload(datagram: &[u8]) -> Vec<u8> {
    split_message(datagram).map_or_else(|_| datagram.to_vec(), |(_, p)| p.to_vec())
}

/// Valid NatNet datagrams per version (index into [`NATNET_VERSIONS`]): the ping reply, the
/// model definitions (two skeletons, one with prefixed bone names) and a frame of those two
/// skeletons (global and local poses), as `tests/inputs_arbitrary_bytes.rs` builds them.
struct NatNetSeeds {
    server_info: Vec<(usize, Vec<u8>)>,
    models: Vec<(usize, Vec<u8>)>,
    frames: Vec<(usize, Vec<u8>)>,
}

fn natnet_seeds() -> NatNetSeeds {
    let rest = rest_positions_on_floor();
    let mut s = NatNetSeeds {
        server_info: Vec::new(),
        models: Vec::new(),
        frames: Vec::new(),
    };
    for (i, v) in NATNET_VERSIONS.into_iter().enumerate() {
        let skeletons = vec![
            motive_pose(1, &rest, BonePoses::Global, 0.1),
            motive_pose(2, &rest, BonePoses::Local, 0.2),
        ];
        let frame = FrameOfData {
            marker_sets: vec![MarkerSet {
                name: "m".into(),
                markers: vec![Vec3::X],
            }],
            unlabeled_markers: vec![Vec3::ONE],
            camera_mid_exposure: 1,
            camera_data_received: 2,
            transmit: 3,
            precision_timestamp: v.four().then_some((1, 2)),
            ..skeleton_frame(10, 1.5, skeletons)
        };
        s.frames.push((i, encode_frame(&frame, v)));
        let models = ModelDefinitions {
            marker_sets: vec!["m".into()],
            rigid_bodies: vec![],
            skeletons: natnet_descriptions(),
            other_count: 0,
        };
        s.models.push((i, encode_model_definitions(&models, v)));
        s.server_info.push((
            i,
            encode_server_info(&ServerInfo {
                app_name: "Motive".into(),
                app_version: [3, 1, 0, 0],
                natnet_version: v,
                clock_hz: v.four().then_some(1),
                data_port: v.four().then_some(1511),
                multicast: v.four().then_some(true),
                multicast_group: v.four().then_some([239, 255, 42, 99]),
            }),
        ));
    }
    s
}

/// The descriptions of the seed frames' two skeletons.
fn natnet_descriptions() -> Vec<SkeletonDescription> {
    vec![
        motive_description(1, "Partner", false),
        motive_description(2, "B", true),
    ]
}

/// Valid MXTP datagrams: one sample in one datagram, the same sample in three of at most 9
/// items, and the next sample of a second character in two.
fn mxtp_seeds() -> Vec<Vec<u8>> {
    let rest = rest_positions_on_floor();
    let mut v = encode_pose_sample(&mvn_sample(7, 700, 0, &rest, LengthUnit::Cm), 23);
    v.extend(encode_pose_sample(
        &mvn_sample(7, 700, 0, &rest, LengthUnit::Cm),
        9,
    ));
    v.extend(encode_pose_sample(
        &mvn_sample(8, 716, 1, &rest, LengthUnit::Cm),
        12,
    ));
    v
}

fn system_clock() -> Arc<dyn Clock> {
    Arc::new(SystemClock)
}

/// A fresh source a case (its sockets on loopback, never fed by a server), so that a
/// finding replays from its input alone: a NatNet one as `tests/inputs_arbitrary_bytes.rs`
/// opens it (unicast, pings to the discard port), fed each datagram of the input.
fn natnet_source_on(b: &[u8]) -> Result<(), String> {
    let cfg = NatNetConfig {
        server: "127.0.0.1".into(),
        local: "127.0.0.1".into(),
        transport: NatNetTransport::Unicast,
        // Nothing listens on port 9 (discard) of loopback: pings go nowhere.
        command_port: 9,
        up_axis: Some(StreamUpAxis::Y),
        bone_poses: Some(BonePoses::Local),
        ..NatNetConfig::default()
    };
    let mut s = NatNetSource::open(&cfg, &Default::default(), system_clock())
        .map_err(|e| format!("open:{}", kind(&e)))?;
    let mut frames = 0;
    for d in datagrams(b) {
        if let Some(f) = s.take_datagram(d, Duration::from_secs(1)) {
            frames += 1;
            check_smpl22(&f.joints);
        }
    }
    source_result(frames, &s.take_drops())
}

fn mxtp_source_on(b: &[u8]) -> Result<(), String> {
    let cfg = MxtpConfig {
        listen: "127.0.0.1:0".into(),
        position_unit: Some(LengthUnit::Cm),
        ..MxtpConfig::default()
    };
    let mut s = MxtpSource::open(&cfg, &Default::default(), system_clock())
        .map_err(|e| format!("open:{}", kind(&e)))?;
    let mut frames = 0;
    for d in datagrams(b) {
        if let Some(f) = s.take_datagram(d, Duration::from_secs(1)) {
            frames += 1;
            check_smpl22(&f.joints);
        }
    }
    source_result(frames, &s.take_drops())
}

/// A source's frame is SMPL-22 positions, every one finite.
fn check_smpl22(joints: &RawJoints) {
    match joints {
        RawJoints::Smpl22 { positions, .. } => {
            if !positions.iter().all(|p| p.is_finite()) {
                panic!("a non-finite position in {positions:?}");
            }
        }
        RawJoints::Named(_) => panic!("a named-joint frame from a motion-capture source"),
    }
}

/// `Ok` when a frame came out, else the kind of the last drop reported (or `no_frame`).
fn source_result(frames: usize, drops: &[DropReason]) -> Result<(), String> {
    if frames > 0 {
        Ok(())
    } else {
        Err(drops.last().map_or_else(|| "no_frame".into(), kind))
    }
}

fn mocap_targets() -> Vec<Target> {
    let n = natnet_seeds();
    let all: Vec<(usize, Vec<u8>)> =
        [n.server_info.clone(), n.models.clone(), n.frames.clone()].concat();
    let payloads = |v: &[(usize, Vec<u8>)]| -> Vec<Vec<u8>> {
        v.iter()
            .map(|(i, d)| versioned(*i, &natnet_payload(d)))
            .collect()
    };
    let frame_payloads = payloads(&n.frames);
    let descriptions = natnet_descriptions();
    // A source's stream per version: the ping reply, the definitions, two frames.
    let natnet_streams: Vec<Vec<u8>> = (0..NATNET_VERSIONS.len())
        .map(|i| {
            framed(&[
                n.server_info[i].1.clone(),
                n.models[i].1.clone(),
                n.frames[i].1.clone(),
                n.frames[i].1.clone(),
            ])
        })
        .collect();
    let mx = mxtp_seeds();
    let mxtp_streams = vec![
        framed(&mx[..1]),
        framed(&mx[1..4]),
        // Interleaved: the second character's two, around the first's three.
        framed(&[
            mx[4].clone(),
            mx[1].clone(),
            mx[2].clone(),
            mx[5].clone(),
            mx[3].clone(),
        ]),
        // Repeated and out of order.
        framed(&[mx[3].clone(), mx[1].clone(), mx[1].clone(), mx[2].clone()]),
    ];
    vec![
        target(
            "natnet.decode_server_message",
            all.iter().map(|(i, d)| versioned(*i, d)).collect(),
            &[],
            |b| {
                let (v, d) = with_version(b);
                let _ = split_message(d);
                decode_server_message(d, Some(v))
                    .map(drop)
                    .map_err(|e| e.kind().to_string())
            },
        ),
        target(
            "natnet.decode_server_info",
            n.server_info
                .iter()
                .map(|(_, d)| natnet_payload(d))
                .collect(),
            &[],
            |b| {
                decode_server_info(b)
                    .map(drop)
                    .map_err(|e| e.kind().to_string())
            },
        ),
        target("natnet.decode_frame", frame_payloads.clone(), &[], |b| {
            let (v, p) = with_version(b);
            let f = decode_frame(p, v).map_err(|e| e.kind().to_string())?;
            let _ = f.tracked_models_changed();
            Ok(())
        }),
        target(
            "natnet.decode_model_definitions",
            payloads(&n.models),
            &[],
            |b| {
                let (v, p) = with_version(b);
                decode_model_definitions(p, v)
                    .map(drop)
                    .map_err(|e| e.kind().to_string())
            },
        ),
        target("natnet.bone_positions", frame_payloads, &[], move |b| {
            // The seed frames' descriptions, the decoded frame's skeletons, both pose modes.
            let (v, p) = with_version(b);
            let f = decode_frame(p, v).map_err(|e| format!("frame:{}", e.kind()))?;
            let mut last = Err("no_skeleton".to_string());
            for pose in &f.skeletons {
                let Some(d) = descriptions.iter().find(|d| d.id == pose.id) else {
                    continue;
                };
                for (poses, tracked) in [(BonePoses::Global, true), (BonePoses::Local, false)] {
                    last = bone_positions(d, pose, poses, tracked)
                        .map(drop)
                        .map_err(|e| kind(&e));
                }
            }
            last
        }),
        target("natnet.NatNetSource", natnet_streams, &[], natnet_source_on),
        target("mxtp.decode_pose_items", mx, &[b"MXTP", b"MXTP02"], |b| {
            let (h, p) = decode_header(b).map_err(|e| e.kind().to_string())?;
            decode_pose_items(&h, p)
                .map(drop)
                .map_err(|e| e.kind().to_string())
        }),
        target(
            "mxtp.Reassembler",
            mxtp_streams.clone(),
            &[b"MXTP", b"MXTP02"],
            |b| {
                // Each datagram decoded and pushed; a completed sample's body positions.
                let mut r = Reassembler::default();
                let (mut samples, mut last) = (0, String::from("no_sample"));
                for d in datagrams(b) {
                    let pushed = decode_header(d)
                        .and_then(|(h, p)| Ok((h, decode_pose_items(&h, p)?)))
                        .and_then(|(h, items)| r.push(h, items));
                    match pushed {
                        Ok(done) => {
                            if let Some(s) = done.sample {
                                samples += 1;
                                if let Err(e) = s.body_positions() {
                                    last = format!("body_positions:{}", e.kind());
                                }
                            }
                        }
                        Err(e) => last = e.kind().to_string(),
                    }
                }
                if samples > 0 { Ok(()) } else { Err(last) }
            },
        ),
        target(
            "mxtp.MxtpSource",
            mxtp_streams,
            &[b"MXTP", b"MXTP02"],
            mxtp_source_on,
        ),
    ]
}

/// Each read of the bus waits this long: serial2 polls in whole milliseconds (rounded down),
/// and 1 ms is ample for bytes already written to the other end of the pseudo-terminal.
const READ_DEADLINE: Duration = Duration::from_millis(2);

/// The patched dynamixel2 reading status packets from a pseudo-terminal: the bytes are put on
/// the line, then read until the line is drained (a timeout) or a claimed length overflows the
/// buffer. A fresh port pair a case, so a finding replays from its input alone.
fn read_with_dynamixel2(b: &[u8]) -> Result<(), String> {
    use dynamixel2::{Bus, ReadError};
    let (device, host) =
        dynamixel2::serial2::SerialPort::pair().map_err(|e| format!("pty: {e}"))?;
    let mut bus =
        Bus::with_buffers(host, vec![0; 2048], vec![0; 2048]).map_err(|e| format!("bus: {e:?}"))?;
    device.write_all(b).map_err(|e| format!("pty write: {e}"))?;
    let mut result = Err("no reply".to_string());
    for _ in 0..b.len() + 2 {
        let r = bus
            .read_status_response_deadline(Instant::now() + READ_DEADLINE)
            .map(|s| s.parameters().len());
        match r {
            Ok(_) => result = Ok(()),
            Err(ReadError::Io(e)) if e.kind() == std::io::ErrorKind::TimedOut => break,
            Err(e @ ReadError::BufferFull(_)) => return Err(kind(&e)),
            Err(ReadError::InvalidMessage(m)) if result.is_err() => {
                result = Err(format!("InvalidMessage:{}", kind(&m)));
            }
            Err(e) if result.is_err() => result = Err(kind(&e)),
            Err(_) => {}
        }
    }
    result
}

/// A MIT motor group whose bus answers every sent frame with the next frame of the input.
fn mit_group_on_frames(b: &[u8]) -> Result<(), String> {
    let frames = frames_from(b);
    let mut k = 0;
    let transport = FakeCanTransport::new(Box::new(move |_: &CanFrame| {
        k += 1;
        frames
            .get(k % frames.len().max(1))
            .copied()
            .into_iter()
            .collect()
    }));
    let config = MitGroupConfig::new(vec![
        MitMotorConfig::new("hip", 1, mit::MitModel::Dm4310),
        MitMotorConfig::new("knee", 2, mit::MitModel::Dm8009),
    ]);
    let mut g = MitMotorGroup::new(config, transport)
        .map_err(|e| kind(&e))?
        .with_clock(Arc::new(ManualClock::new()));
    let targets = JointTargets::positions(vec![0.1, -0.2]);
    let r = g
        .connect()
        .and_then(|()| g.enable(&targets, &SoftStart::IMMEDIATE))
        .and_then(|()| g.send_targets(&targets))
        .and_then(|()| g.read_state())
        .map_err(|e| kind(&e));
    let _ = g.stop();
    let state = r?;
    if state
        .positions_rad
        .iter()
        .chain(&state.velocities_rad_s)
        .chain(&state.efforts_nm)
        .any(|v| !v.is_finite())
    {
        panic!("a non-finite state {state:?}");
    }
    Ok(())
}

#[derive(Debug, Serialize)]
struct Finding {
    detail: String,
    input_bytes: usize,
    input_hex: String,
}

#[derive(Debug, Default, Serialize)]
struct DecoderReport {
    cases: u64,
    cases_per_s: f64,
    ok: u64,
    errors: BTreeMap<String, u64>,
    panics: u64,
    panic_examples: Vec<Finding>,
    oversized_allocations: u64,
    oversized_examples: Vec<Finding>,
    largest_allocation_bytes: usize,
    max_input_bytes: usize,
    duration_s: f64,
}

#[derive(Debug, Serialize)]
struct Report {
    seed: u64,
    minutes_each: f64,
    build: &'static str,
    findings: u64,
    decoders: BTreeMap<&'static str, DecoderReport>,
}

thread_local! {
    static LAST_PANIC: RefCell<String> = const { RefCell::new(String::new()) };
}

fn finding(detail: String, input: &[u8]) -> Finding {
    Finding {
        detail,
        input_bytes: input.len(),
        input_hex: hex(&input[..input.len().min(EXAMPLE_HEX_BYTES)]),
    }
}

/// The next input: random bytes (one in four), else a seed edited 1 to 8 times.
fn next_input(rng: &mut Rng, t: &Target, max_len: usize) -> Vec<u8> {
    let mut b = if t.seeds.is_empty() || rng.below(4) == 0 {
        let n = rng.below(513.min(max_len.saturating_add(1)));
        (0..n).map(|_| rng.next_u64() as u8).collect()
    } else {
        let seed = &t.seeds[rng.below(t.seeds.len())];
        let edits: Vec<(u8, usize, u8)> = (0..1 + rng.below(8))
            .map(|_| {
                let r = rng.next_u64();
                (r as u8, (r >> 16) as usize, (r >> 8) as u8)
            })
            .collect();
        mutate(seed, &edits, t.tokens)
    };
    b.truncate(max_len);
    b
}

fn fuzz(t: &Target, duration: Duration, rng: &mut Rng, max_input_bytes: usize) -> DecoderReport {
    let mut r = DecoderReport::default();
    let max_len = max_input_bytes.min(t.max_input_bytes);
    let start = Instant::now();
    loop {
        let input = next_input(rng, t, max_len);
        alloc_probe::set_context(t.name, &input);
        let (outcome, largest) =
            alloc_probe::largest_allocation(|| catch_unwind(AssertUnwindSafe(|| (t.run)(&input))));
        r.cases += 1;
        r.max_input_bytes = r.max_input_bytes.max(input.len());
        r.largest_allocation_bytes = r.largest_allocation_bytes.max(largest);
        let allowed = match t.bytes_per_input_byte {
            None => alloc_probe::allowance(input.len()),
            Some(k) => k * input.len() + alloc_probe::ALLOWED_FLOOR_BYTES,
        };
        if largest > allowed {
            r.oversized_allocations += 1;
            if r.oversized_examples.len() < EXAMPLES_KEPT {
                let detail = format!("{largest} bytes at once, {allowed} allowed");
                r.oversized_examples.push(finding(detail, &input));
            }
        }
        match outcome {
            Ok(Ok(())) => r.ok += 1,
            Ok(Err(k)) => *r.errors.entry(k).or_default() += 1,
            Err(_) => {
                r.panics += 1;
                if r.panic_examples.len() < EXAMPLES_KEPT {
                    let message = LAST_PANIC.with(|p| p.borrow().clone());
                    r.panic_examples.push(finding(message, &input));
                }
            }
        }
        if start.elapsed() >= duration {
            break;
        }
    }
    r.duration_s = start.elapsed().as_secs_f64();
    r.cases_per_s = r.cases as f64 / r.duration_s.max(1e-9);
    r
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    let tmp = match tempfile::tempdir() {
        Ok(t) => t,
        Err(e) => return fail(&format!("a scratch folder: {e}")),
    };
    let all = match targets(tmp.path()) {
        Ok(t) => t,
        Err(e) => return fail(&e),
    };
    if args.list {
        let names: Vec<&str> = all.iter().map(|t| t.name).collect();
        let _ = writeln!(std::io::stdout(), "{}", names.join("\n"));
        return std::process::ExitCode::SUCCESS;
    }
    if let Some(unknown) = args
        .decoders
        .iter()
        .find(|d| !all.iter().any(|t| t.name == d.as_str()))
    {
        eprintln!("error: unknown decoder {unknown:?}; --list names them");
        return std::process::ExitCode::from(2);
    }
    let chosen: Vec<&Target> = all
        .iter()
        .filter(|t| args.decoders.is_empty() || args.decoders.iter().any(|d| d == t.name))
        .collect();
    let duration = Duration::from_secs_f64(args.minutes_each * 60.0);
    // Panics are findings, caught and reported: keep their message, not the default print.
    std::panic::set_hook(Box::new(|info| {
        LAST_PANIC.with(|p| *p.borrow_mut() = info.to_string());
    }));
    let mut rng = Rng::new(args.seed);
    let mut decoders = BTreeMap::new();
    for t in chosen {
        eprintln!(
            "fuzz_decoders: {} for {:.1} s",
            t.name,
            duration.as_secs_f64()
        );
        let r = fuzz(t, duration, &mut rng, args.max_input_bytes);
        eprintln!(
            "  {} cases ({:.0}/s), {} ok, {} errors, {} panics, {} oversized allocations",
            r.cases,
            r.cases_per_s,
            r.ok,
            r.errors.values().sum::<u64>(),
            r.panics,
            r.oversized_allocations
        );
        decoders.insert(t.name, r);
    }
    let _ = std::panic::take_hook();
    let findings = decoders
        .values()
        .map(|r| r.panics + r.oversized_allocations)
        .sum();
    let report = Report {
        seed: args.seed,
        minutes_each: args.minutes_each,
        build: if cfg!(debug_assertions) {
            "debug"
        } else {
            "release"
        },
        findings,
        decoders,
    };
    let json = match serde_json::to_string_pretty(&report) {
        Ok(j) => j,
        Err(e) => return fail(&format!("serialising the report: {e}")),
    };
    if let Err(e) = std::fs::write(&args.out, json + "\n") {
        return fail(&format!("writing {}: {e}", args.out.display()));
    }
    eprintln!(
        "fuzz_decoders: report in {}; {findings} findings",
        args.out.display()
    );
    if findings > 0 {
        std::process::ExitCode::FAILURE
    } else {
        std::process::ExitCode::SUCCESS
    }
}

fn fail(message: &str) -> std::process::ExitCode {
    eprintln!("fuzz_decoders: {message}");
    std::process::ExitCode::FAILURE
}
