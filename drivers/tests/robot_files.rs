//! Every shipped robot driver file (`robots/*/driver.toml`) loads through the typed schema and
//! converts into driver configs with the MJCF's joint ranges; broken files are errors that name
//! the file, the key and its line.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use symoflow_drivers::RobotFileError;
use symoflow_drivers::robot_file::{BusKind, DriverFile};

fn robots_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .join("robots")
}

fn driver_files() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(robots_dir())
        .unwrap()
        .map(|e| e.unwrap().path().join("driver.toml"))
        .filter(|p| p.exists())
        .collect();
    files.sort();
    files
}

/// `name -> (min, max)` of every ranged `<joint>` in a robot's MJCF files. The daemon reads the
/// ranges through symoflow-retarget's MJCF parser; the drivers may not depend on it, so this
/// test scans the attributes (the robots' MJCF puts `name` and `range` on one `<joint .../>`).
fn mjcf_joint_ranges(robot_dir: &Path) -> HashMap<String, (f64, f64)> {
    let attr = |element: &str, name: &str| -> Option<String> {
        let start = element.find(&format!(" {name}=\""))? + name.len() + 3;
        let len = element[start..].find('"')?;
        Some(element[start..start + len].to_owned())
    };
    let mut ranges = HashMap::new();
    for entry in std::fs::read_dir(robot_dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_none_or(|e| e != "xml") {
            continue;
        }
        let text = std::fs::read_to_string(&path).unwrap();
        for element in text.split("<joint ").skip(1) {
            let element = format!(" {}", &element[..element.find('>').unwrap()]);
            if let (Some(name), Some(range)) = (attr(&element, "name"), attr(&element, "range")) {
                let v: Vec<f64> = range
                    .split_whitespace()
                    .map(|x| x.parse().unwrap())
                    .collect();
                ranges.insert(name, (v[0], v[1]));
            }
        }
    }
    ranges
}

#[test]
fn every_shipped_driver_file_loads_and_converts_with_the_mjcf_ranges() {
    let files = driver_files();
    assert!(files.len() >= 2, "{files:?}");
    let mut seen = Vec::new();
    for path in &files {
        let file = DriverFile::from_file(path).unwrap_or_else(|e| panic!("{e}"));
        let robot_dir = path.parent().unwrap();
        assert_eq!(
            file.robot(),
            robot_dir.file_name().unwrap().to_str().unwrap(),
            "{}: `robot` is the folder's name",
            path.display()
        );
        let ranges = mjcf_joint_ranges(robot_dir);
        let joints = file.joint_names();
        for j in &joints {
            assert!(
                ranges.contains_key(j),
                "{}: {j} not in the MJCF",
                path.display()
            );
        }
        match file.bus_kind() {
            BusKind::Dynamixel => {
                let cfg = file.to_dynamixel_config(&ranges).unwrap();
                let names: Vec<_> = cfg.joints.iter().map(|j| j.name.clone()).collect();
                assert_eq!(names, joints);
                for j in &cfg.joints {
                    assert_eq!(
                        (j.min_position_rad, j.max_position_rad),
                        ranges[&j.name],
                        "{}",
                        j.name
                    );
                }
            }
            BusKind::Can => {
                let groups = file.to_mit_group_configs(&ranges).unwrap();
                let mut names: Vec<_> = groups
                    .iter()
                    .flat_map(|(_, g)| g.motors.iter().map(|m| m.name.clone()))
                    .collect();
                let mut want = joints.clone();
                names.sort();
                want.sort();
                assert_eq!(names, want);
            }
        }
        seen.push((file.robot().to_owned(), joints.len()));
    }
    assert!(seen.contains(&("op3".into(), 20)), "{seen:?}");
    assert!(seen.contains(&("g1".into(), 29)), "{seen:?}");
}

#[test]
fn op3_is_one_dynamixel_bus_of_20_servos() {
    let file = DriverFile::from_file(robots_dir().join("op3/driver.toml")).unwrap();
    let DriverFile::Dynamixel(f) = &file else {
        panic!("op3 is a Dynamixel robot")
    };
    assert_eq!(f.servos.len(), 20);
    let ranges = mjcf_joint_ranges(&robots_dir().join("op3"));
    let cfg = file.to_dynamixel_config(&ranges).unwrap();
    assert_eq!(cfg.baud_rate, 2_000_000);
    assert_eq!(cfg.watchdog_ms, 100);
    // ids 1..=20 in file order; XM430-W350 is model 1020.
    let ids: Vec<u8> = cfg.joints.iter().map(|j| j.id).collect();
    assert_eq!(ids, (1..=20).collect::<Vec<u8>>());
    assert!(cfg.joints.iter().all(|j| j.model_number == 1020));
    // Every shipped servo has direction 1 and no offset: 0 rad is the centre tick.
    assert!(cfg.joints.iter().all(|j| j.rad_to_ticks(0.0) == 2048));
}

#[test]
fn g1_is_29_motors_over_4_buses() {
    let file = DriverFile::from_file(robots_dir().join("g1/driver.toml")).unwrap();
    let ranges = mjcf_joint_ranges(&robots_dir().join("g1"));
    let groups = file.to_mit_group_configs(&ranges).unwrap();
    let per_bus: Vec<(&str, usize)> = groups
        .iter()
        .map(|(b, g)| (b.as_str(), g.motors.len()))
        .collect();
    assert_eq!(
        per_bus,
        vec![("can0", 6), ("can1", 6), ("can2", 10), ("can3", 7)]
    );
    let (_, can3) = &groups[3];
    let elbow = can3
        .motors
        .iter()
        .find(|m| m.name == "right_elbow_joint")
        .unwrap();
    assert_eq!(elbow.motor_id, 4);
    assert_eq!((elbow.kp, elbow.kd), (60.0, 1.5));
    assert_eq!(
        (elbow.min_position_rad, elbow.max_position_rad),
        ranges["right_elbow_joint"]
    );
}

/// The op3 file with one line replaced (the line must exist).
fn op3_with(old: &str, new: &str) -> String {
    let text = std::fs::read_to_string(robots_dir().join("op3/driver.toml")).unwrap();
    assert!(text.contains(old), "{old}");
    text.replacen(old, new, 1)
}

fn g1_with(old: &str, new: &str) -> String {
    let text = std::fs::read_to_string(robots_dir().join("g1/driver.toml")).unwrap();
    assert!(text.contains(old), "{old}");
    text.replacen(old, new, 1)
}

/// Loads `text` as `robots/<robot>/broken.toml` and returns the error's (key, line, display).
fn broken(text: &str) -> (Option<String>, Option<usize>, String) {
    let path = Path::new("robots/test/broken.toml");
    match DriverFile::from_toml_str(text, path) {
        Err(e @ RobotFileError::Invalid { .. }) => {
            let shown = e.to_string();
            assert!(shown.starts_with("robots/test/broken.toml"), "{shown}");
            let RobotFileError::Invalid { key, line, .. } = e else {
                unreachable!()
            };
            (key, line, shown)
        }
        other => panic!("expected an Invalid error, got {other:?}"),
    }
}

/// 1-based line of the `nth` (0-based) occurrence of `needle`.
fn line_of(text: &str, needle: &str, nth: usize) -> usize {
    let at = text.match_indices(needle).nth(nth).unwrap().0;
    text[..at].lines().count() + usize::from(text[..at].ends_with('\n'))
}

#[test]
fn an_unknown_key_is_named_with_its_line() {
    let text = op3_with("joint = \"r_el\"\n", "joint = \"r_el\"\nspeed = 3\n");
    let (key, line, shown) = broken(&text);
    assert_eq!(key.as_deref(), Some("servo[4].speed"));
    assert_eq!(line, Some(line_of(&text, "speed = 3", 0)));
    assert!(shown.contains("unknown field `speed`"), "{shown}");

    let text = op3_with("operating_mode = 3\n", "operating_mode = 3\nwatchdog = 1\n");
    assert_eq!(broken(&text).0.as_deref(), Some("watchdog"));

    let text = g1_with("t_max_nm = 10.0\n", "t_max_nm = 10.0\nkt = 0.1\n");
    assert_eq!(broken(&text).0.as_deref(), Some("models.DM4310.kt"));
}

#[test]
fn bad_values_are_named_with_their_key() {
    // A direction that is not +-1: refused while parsing, at its line.
    let text = op3_with(
        "joint = \"l_el\"\nid = 6\ndirection = 1",
        "joint = \"l_el\"\nid = 6\ndirection = 2",
    );
    let (key, line, shown) = broken(&text);
    assert_eq!(key.as_deref(), Some("servo[5].direction"));
    assert_eq!(line, Some(line_of(&text, "direction = 2", 0)));
    assert!(shown.contains("1 or -1"), "{shown}");

    // Wrong type.
    let text = op3_with("baud_rate = 2000000", "baud_rate = \"fast\"");
    assert_eq!(broken(&text).0.as_deref(), Some("baud_rate"));
    // An id beyond a byte.
    let text = op3_with("id = 20\n", "id = 300\n");
    assert_eq!(broken(&text).0.as_deref(), Some("servo[19].id"));
    // Validation: a rate the servos cannot select, a mode the driver does not drive.
    let text = op3_with("baud_rate = 2000000", "baud_rate = 2000001");
    assert_eq!(broken(&text).0.as_deref(), Some("baud_rate"));
    let text = op3_with("operating_mode = 3", "operating_mode = 4");
    let (key, line, _) = broken(&text);
    assert_eq!(key.as_deref(), Some("operating_mode"));
    assert_eq!(line, Some(line_of(&text, "operating_mode = 4", 0)));
    let text = op3_with("servo_model = \"XM430-W350\"", "servo_model = \"XM999\"");
    assert_eq!(broken(&text).0.as_deref(), Some("servo_model"));
    // A zero offset that puts joint zero outside the servo's turn.
    let text = op3_with("zero_offset_rad = 0.0", "zero_offset_rad = 3.5");
    assert_eq!(broken(&text).0.as_deref(), Some("servo[0].zero_offset_rad"));
    // A missing key: named, at its table.
    let text = op3_with("joint = \"r_knee\"\nid = 13\n", "joint = \"r_knee\"\n");
    let (key, line, _) = broken(&text);
    assert_eq!(key.as_deref(), Some("servo[12].id"));
    assert_eq!(line, Some(line_of(&text, "[[servo]]", 12)));
    // No bus at all.
    let text = op3_with("bus = \"dynamixel\"\n", "");
    assert_eq!(broken(&text).0.as_deref(), Some("bus"));
    let text = op3_with("bus = \"dynamixel\"", "bus = \"rs485\"");
    assert_eq!(broken(&text).0.as_deref(), Some("bus"));
}

#[test]
fn a_duplicate_id_is_named() {
    let text = op3_with("id = 6\n", "id = 5\n");
    let (key, line, shown) = broken(&text);
    assert_eq!(key.as_deref(), Some("servo[5].id"));
    assert_eq!(line, Some(line_of(&text, "id = 5\n", 1)));
    assert!(
        shown.contains("servo[4]") && shown.contains("r_el"),
        "{shown}"
    );

    // On CAN, ids are per bus: the same id on another bus is fine, on the same bus it is not.
    let text = g1_with(
        "joint = \"left_hip_roll_joint\"\nbus = \"can0\"\nid = 2",
        "joint = \"left_hip_roll_joint\"\nbus = \"can0\"\nid = 1",
    );
    let (key, _, shown) = broken(&text);
    assert_eq!(key.as_deref(), Some("motor[1].id"));
    assert!(shown.contains("can0"), "{shown}");
}

#[test]
fn can_cross_references_are_checked() {
    let text = g1_with(
        "joint = \"waist_yaw_joint\"\nbus = \"can2\"",
        "joint = \"waist_yaw_joint\"\nbus = \"can7\"",
    );
    assert_eq!(broken(&text).0.as_deref(), Some("motor[12].bus"));
    let text = g1_with("model = \"DM4310\"", "model = \"DM4311\"");
    assert_eq!(broken(&text).0.as_deref(), Some("motor[19].model"));
    // Limits that disagree with the codec's table for the model.
    let text = g1_with("t_max_nm = 54.0", "t_max_nm = 50.0");
    let (key, line, _) = broken(&text);
    assert_eq!(key.as_deref(), Some("models.DM8009.t_max_nm"));
    assert_eq!(line, Some(line_of(&text, "t_max_nm = 50.0", 0)));
    // A model the codec does not know.
    let text = g1_with("[models.DM4310]", "[models.RS03]");
    assert_eq!(broken(&text).0.as_deref(), Some("models.RS03"));
    // An id the 4-bit reply cannot carry, gains beyond the encoding.
    let text = g1_with("id = 10\n", "id = 16\n");
    assert_eq!(broken(&text).0.as_deref(), Some("motor[21].id"));
    let text = g1_with("kp = 200.0", "kp = 600.0");
    assert_eq!(broken(&text).0.as_deref(), Some("motor[0].kp"));
    // A bus nobody uses.
    let text = g1_with(
        "can3 = \"right arm\"",
        "can3 = \"right arm\"\ncan9 = \"spare\"",
    );
    assert_eq!(broken(&text).0.as_deref(), Some("buses.can9"));
    // A joint driven twice.
    let text = g1_with(
        "joint = \"right_wrist_yaw_joint\"",
        "joint = \"right_wrist_pitch_joint\"",
    );
    assert_eq!(broken(&text).0.as_deref(), Some("motor[28].joint"));
}

#[test]
fn a_missing_file_names_the_path() {
    let err = DriverFile::from_file("robots/nobody/driver.toml").unwrap_err();
    assert!(matches!(err, RobotFileError::Read { .. }));
    assert!(
        err.to_string().contains("robots/nobody/driver.toml"),
        "{err}"
    );
}
