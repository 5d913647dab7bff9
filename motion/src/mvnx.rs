//! Xsens MVNX recordings (`.mvnx`, MVN Analyze / Animate's XML export), mapped onto SMPL-22.
//!
//! The parts this reader uses:
//!
//! ```xml
//! <mvnx version="4" xmlns="http://www.xsens.com/mvn/mvnx">
//!   <mvn version="..." build="..."/>
//!   <comment>...</comment>
//!   <subject label="..." frameRate="60" segmentCount="23" recDate="..." ...>
//!     <comment>...</comment>
//!     <segments>
//!       <segment label="Pelvis" id="1"> <points>...</points> </segment>
//!       ... (23 body segments, then props if any)
//!     </segments>
//!     <sensors>...</sensors> <joints>...</joints> <ergonomicJointAngles>...</ergonomicJointAngles>
//!     <footContactDefinition>...</footContactDefinition>
//!     <frames segmentCount="23" ...>
//!       <frame time="0" index="" type="identity"> ... </frame>   (calibration: skipped)
//!       <frame time="0" index="" type="tpose"> ... </frame>      (calibration: skipped)
//!       <frame time="0" index="0" tc="..." ms="..." type="normal">
//!         <orientation>q0 q1 q2 q3 (w x y z) per segment</orientation>
//!         <position>x y z per segment</position>
//!         ...
//!       </frame>
//!     </frames>
//!   </subject>
//!   <securityCode code="..."/>
//! </mvnx>
//! ```
//!
//! Elements are found by name (namespace ignored), so their order and the ones this reader does
//! not use do not matter here; PyPI's `mvnx` 0.2 reader, which `motion/tests/mvnx.rs` checks
//! this one against, finds them by position in that order.
//!
//! - Units and axes: positions in metres in MVN's world frame, **Z up**; this reader turns them
//!   Y up with [`crate::frames::zup_to_yup`] (as the daemon's live MXTP stream does). A
//!   segment's position is its origin, the joint with its parent segment (the pelvis: midway
//!   between the hips).
//! - Segments: the values of a frame follow the order of `<segments>` (MVN lists them by `id`,
//!   1-based; an `id` out of that order is an error). The 23 labels of [`MVN_SEGMENTS`] and MVN
//!   props (`Prop1`, `Prop2`, ...) are accepted; any other label is an error. SMPL-22 joints come
//!   from [`MVN_TO_SMPL`], the same segment per joint as the daemon's `mvn` bone preset
//!   (`daemon/src/input/presets/mvn.toml`); `L5` and props are read and left out.
//! - Frames: `type="normal"` ones are the motion; `identity`, `tpose` and `tpose-isb` are
//!   calibration poses and skipped; a missing `type` is a normal frame (older exports). `time` is
//!   milliseconds since the start and must increase from one normal frame to the next.
//! - Frame rate: the subject's `frameRate`, else from the first two normal frames' times. The
//!   frames are taken as they come, a dropped frame is not resampled.
//! - Orientations are checked (count, finite) but not used: rotations are fitted from the
//!   positions ([`Motion::from_positions`]), as for the other position formats.
//!
//! Bad input is a typed [`ReadErrorKind`], never a panic: XML errors and header problems are
//! [`ReadErrorKind::Parse`] with the line (and, inside a frame, the frame); a frame's wrong value
//! count, a non-number, NaN or infinity, an absurd position or a non-increasing time is
//! [`ReadErrorKind::BadFrame`], naming the frame (0-based among the normal frames, the index
//! MVN writes in `index`), its line and the element. The whole file is held in memory (the
//! XML tree borrows its text): files over [`MAX_MVNX_FILE_BYTES`] are refused before reading;
//! the motion keeps only 22 joints a frame.

use std::path::Path;

use glam::Vec3;
use roxmltree::{Document, Node};

use crate::error::{ReadError, ReadErrorKind, read_io};
use crate::frames::zup_to_yup;
use crate::motion::Motion;
use crate::skeleton::{Joint, NUM_JOINTS};

/// MVN's 23 body segments, in the order (and with the 1-based ids) MVN writes them.
pub const MVN_SEGMENTS: [&str; 23] = [
    "Pelvis",
    "L5",
    "L3",
    "T12",
    "T8",
    "Neck",
    "Head",
    "RightShoulder",
    "RightUpperArm",
    "RightForeArm",
    "RightHand",
    "LeftShoulder",
    "LeftUpperArm",
    "LeftForeArm",
    "LeftHand",
    "RightUpperLeg",
    "RightLowerLeg",
    "RightFoot",
    "RightToe",
    "LeftUpperLeg",
    "LeftLowerLeg",
    "LeftFoot",
    "LeftToe",
];

/// SMPL-22 joint -> the MVN segment whose origin it is, in SMPL joint order. The same table as
/// the daemon's `mvn` bone preset (`daemon/src/input/presets/mvn.toml`, checked by
/// `motion/tests/mvnx.rs`). MVN has four spine segments where SMPL has three: `L5` (a few cm
/// above the hips) is left out.
pub const MVN_TO_SMPL: [(Joint, &str); NUM_JOINTS] = [
    (Joint::Pelvis, "Pelvis"),
    (Joint::LeftHip, "LeftUpperLeg"),
    (Joint::RightHip, "RightUpperLeg"),
    (Joint::Spine1, "L3"),
    (Joint::LeftKnee, "LeftLowerLeg"),
    (Joint::RightKnee, "RightLowerLeg"),
    (Joint::Spine2, "T12"),
    (Joint::LeftAnkle, "LeftFoot"),
    (Joint::RightAnkle, "RightFoot"),
    (Joint::Spine3, "T8"),
    (Joint::LeftFoot, "LeftToe"),
    (Joint::RightFoot, "RightToe"),
    (Joint::Neck, "Neck"),
    (Joint::LeftCollar, "LeftShoulder"),
    (Joint::RightCollar, "RightShoulder"),
    (Joint::Head, "Head"),
    (Joint::LeftShoulder, "LeftUpperArm"),
    (Joint::RightShoulder, "RightUpperArm"),
    (Joint::LeftElbow, "LeftForeArm"),
    (Joint::RightElbow, "RightForeArm"),
    (Joint::LeftWrist, "LeftHand"),
    (Joint::RightWrist, "RightHand"),
];

/// Larger files are refused: the reader holds the file and its XML tree in memory. A long take
/// with every element MVN can export may pass it; export fewer elements (positions are what
/// this reader needs) or split the take.
pub const MAX_MVNX_FILE_BYTES: u64 = 2 << 30;

/// Positions farther than this from the origin are corrupt data.
const MAX_POSITION_M: f32 = 1.0e4;

/// Frame types that are calibration poses, not motion.
const CALIBRATION_FRAME_TYPES: [&str; 3] = ["identity", "tpose", "tpose-isb"];

/// Read an MVNX recording from a file onto SMPL-22 (Y up, metres).
pub fn read_mvnx_file(path: &Path) -> Result<Motion, ReadError> {
    let len = read_io(path, std::fs::metadata(path))?.len();
    if len > MAX_MVNX_FILE_BYTES {
        return Err(ReadError::new(
            path,
            ReadErrorKind::Invalid(format!(
                "MVNX file of {len} bytes is larger than this reader takes ({MAX_MVNX_FILE_BYTES} bytes)"
            )),
        ));
    }
    let bytes = read_io(path, std::fs::read(path))?;
    let text = std::str::from_utf8(&bytes).map_err(|e| {
        ReadError::new(
            path,
            ReadErrorKind::Invalid(format!(
                "not UTF-8 text (byte {}): MVNX files are UTF-8 XML",
                e.valid_up_to()
            )),
        )
    })?;
    parse_mvnx(text).map_err(|kind| ReadError::new(path, kind))
}

/// Parse the text of an MVNX recording into an SMPL-22 [`Motion`].
pub fn parse_mvnx(text: &str) -> Result<Motion, ReadErrorKind> {
    // roxmltree refuses DTDs by default: no entity expansion.
    let doc = Document::parse(text).map_err(|e| xml_error(text, &e))?;
    let root = doc.root_element();
    if root.tag_name().name() != "mvnx" {
        return Err(parse_error(
            &doc,
            root,
            format!("root element is <{}>, not <mvnx>", root.tag_name().name()),
        ));
    }
    let subject = child(&doc, root, "subject")?;
    let segments = read_segments(&doc, child(&doc, subject, "segments")?)?;
    let joint_segment = smpl_segment_indices(&segments)?;
    let frames_node = child(&doc, subject, "frames")?;

    let mut positions: Vec<[Vec3; NUM_JOINTS]> = Vec::new();
    let mut times_ms: Vec<f64> = Vec::with_capacity(2);
    let mut last_time_ms = f64::NEG_INFINITY;
    let mut segment_positions = vec![Vec3::ZERO; segments.len()];
    for frame in frames_node.children().filter(|n| n.has_tag_name("frame")) {
        let kind = frame.attribute("type").unwrap_or("normal");
        if CALIBRATION_FRAME_TYPES.contains(&kind) {
            continue;
        }
        let index = positions.len();
        let bad = |node: Node<'_, '_>, element: &str, message: String| ReadErrorKind::BadFrame {
            frame: index,
            line: line_of(&doc, node),
            element: element.to_string(),
            message,
        };
        if kind != "normal" {
            return Err(bad(
                frame,
                "frame",
                format!(
                    "unknown frame type {kind:?} (expected normal, identity, tpose or tpose-isb)"
                ),
            ));
        }
        let time_ms = match frame.attribute("time").map(|t| t.trim().parse::<f64>()) {
            Some(Ok(t)) if t.is_finite() => t,
            Some(_) => {
                return Err(bad(
                    frame,
                    "frame",
                    "attribute time is not a finite number of milliseconds".to_string(),
                ));
            }
            None => return Err(bad(frame, "frame", "no time attribute".to_string())),
        };
        if time_ms <= last_time_ms {
            return Err(bad(
                frame,
                "frame",
                format!("time {time_ms} ms does not follow the previous frame's {last_time_ms} ms"),
            ));
        }
        last_time_ms = time_ms;
        if times_ms.len() < 2 {
            times_ms.push(time_ms);
        }

        let position = frame
            .children()
            .find(|n| n.has_tag_name("position"))
            .ok_or_else(|| bad(frame, "frame", "no <position> element".to_string()))?;
        read_values(position, &segments, 3, |s, v| {
            segment_positions[s] = Vec3::new(v[0], v[1], v[2]);
        })
        .map_err(|m| bad(position, "position", m))?;
        if let Some(s) = segment_positions
            .iter()
            .position(|p| p.abs().max_element() > MAX_POSITION_M)
        {
            return Err(bad(
                position,
                "position",
                format!(
                    "segment {} is {} m from the origin (a corrupt value?)",
                    segments[s].label,
                    segment_positions[s].length()
                ),
            ));
        }
        if let Some(orientation) = frame.children().find(|n| n.has_tag_name("orientation")) {
            read_values(orientation, &segments, 4, |_, _| {})
                .map_err(|m| bad(orientation, "orientation", m))?;
        }
        let mut joints = [Vec3::ZERO; NUM_JOINTS];
        for (j, &s) in joint_segment.iter().enumerate() {
            joints[j] = zup_to_yup(segment_positions[s]);
        }
        positions.push(joints);
    }
    if positions.is_empty() {
        return Err(ReadErrorKind::ZeroLength);
    }
    let fps = frame_rate(&doc, subject, &times_ms)?;
    Motion::from_positions(fps, positions).map_err(ReadErrorKind::Motion)
}

/// One `<segment>`.
#[derive(Debug, Clone)]
struct Segment<'a> {
    label: &'a str,
}

fn read_segments<'a, 'i>(
    doc: &Document<'i>,
    node: Node<'a, 'i>,
) -> Result<Vec<Segment<'a>>, ReadErrorKind> {
    let mut out: Vec<Segment<'a>> = Vec::new();
    for seg in node.children().filter(|n| n.has_tag_name("segment")) {
        let label = seg
            .attribute("label")
            .ok_or_else(|| parse_error(doc, seg, "<segment> without a label".to_string()))?;
        let known = MVN_SEGMENTS.contains(&label) || is_prop(label);
        if !known {
            return Err(parse_error(
                doc,
                seg,
                format!(
                    "<segment> label {label:?} is not an MVN body segment ({}) or a prop (Prop1, ...)",
                    MVN_SEGMENTS.join(", ")
                ),
            ));
        }
        if out.iter().any(|s| s.label == label) {
            return Err(parse_error(
                doc,
                seg,
                format!("<segment> {label:?} is listed twice"),
            ));
        }
        if let Some(id) = seg.attribute("id") {
            let want = out.len() + 1;
            if id.trim().parse::<usize>().ok() != Some(want) {
                return Err(parse_error(
                    doc,
                    seg,
                    format!(
                        "<segment> {label:?} has id {id:?} where the {want}th segment belongs (frames follow the segment order)"
                    ),
                ));
            }
        }
        out.push(Segment { label });
    }
    if out.is_empty() {
        return Err(parse_error(
            doc,
            node,
            "<segments> lists no segment".to_string(),
        ));
    }
    Ok(out)
}

fn is_prop(label: &str) -> bool {
    label
        .strip_prefix("Prop")
        .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit()))
}

/// For each SMPL joint, the index of its MVN segment in the file's segment list.
fn smpl_segment_indices(segments: &[Segment<'_>]) -> Result<[usize; NUM_JOINTS], ReadErrorKind> {
    let mut out = [0usize; NUM_JOINTS];
    for (joint, label) in MVN_TO_SMPL {
        out[joint as usize] =
            segments
                .iter()
                .position(|s| s.label == label)
                .ok_or(ReadErrorKind::MissingJoint {
                    joint: joint.name(),
                })?;
    }
    Ok(out)
}

/// Reads `width` numbers per segment from an element's text, each group handed to `put`.
fn read_values(
    node: Node<'_, '_>,
    segments: &[Segment<'_>],
    width: usize,
    mut put: impl FnMut(usize, &[f32]),
) -> Result<(), String> {
    let expected = segments.len() * width;
    let text = node.text().unwrap_or("");
    let mut group = [0.0f32; 4];
    let mut count = 0usize;
    for token in text.split_ascii_whitespace() {
        if count == expected {
            let found = count + 1 + text.split_ascii_whitespace().skip(count + 1).count();
            return Err(format!(
                "{found} values, expected {expected} ({width} for each of {} segments)",
                segments.len()
            ));
        }
        let segment = segments[count / width].label;
        let v: f32 = token
            .parse()
            .map_err(|_| format!("value {count} ({token:?}, segment {segment}) is not a number"))?;
        if !v.is_finite() {
            return Err(format!(
                "value {count} ({token}, segment {segment}) is not finite"
            ));
        }
        group[count % width] = v;
        count += 1;
        if count.is_multiple_of(width) {
            put(count / width - 1, &group[..width]);
        }
    }
    if count != expected {
        return Err(format!(
            "{count} values, expected {expected} ({width} for each of {} segments)",
            segments.len()
        ));
    }
    Ok(())
}

fn frame_rate(
    doc: &Document<'_>,
    subject: Node<'_, '_>,
    times_ms: &[f64],
) -> Result<f32, ReadErrorKind> {
    if let Some(rate) = subject.attribute("frameRate") {
        return match rate.trim().parse::<f32>() {
            Ok(fps) if fps.is_finite() && fps > 0.0 => Ok(fps),
            _ => Err(parse_error(
                doc,
                subject,
                format!("<subject> frameRate {rate:?} is not a positive number"),
            )),
        };
    }
    match times_ms {
        [a, b] => {
            let fps = (1000.0 / (b - a)) as f32;
            if fps.is_finite() && fps > 0.0 {
                Ok(fps)
            } else {
                Err(parse_error(
                    doc,
                    subject,
                    format!("no frameRate, and frame times {a} and {b} ms give no frame rate"),
                ))
            }
        }
        _ => Err(parse_error(
            doc,
            subject,
            "<subject> has no frameRate and one frame gives none".to_string(),
        )),
    }
}

fn child<'a, 'i>(
    doc: &Document<'i>,
    node: Node<'a, 'i>,
    name: &str,
) -> Result<Node<'a, 'i>, ReadErrorKind> {
    node.children()
        .find(|n| n.has_tag_name(name))
        .ok_or_else(|| {
            parse_error(
                doc,
                node,
                format!("<{}> has no <{name}>", node.tag_name().name()),
            )
        })
}

fn line_of(doc: &Document<'_>, node: Node<'_, '_>) -> u32 {
    doc.text_pos_at(node.range().start).row
}

fn parse_error(doc: &Document<'_>, node: Node<'_, '_>, message: String) -> ReadErrorKind {
    ReadErrorKind::Parse {
        line: line_of(doc, node) as usize,
        message,
    }
}

/// An XML syntax error, with the frame it is in when it is inside one. A file that ends too soon
/// (a truncated recording, which ends inside its last frame) is reported at its last line.
fn xml_error(text: &str, e: &roxmltree::Error) -> ReadErrorKind {
    let at_end = matches!(
        e,
        roxmltree::Error::UnclosedRootNode | roxmltree::Error::UnexpectedEndOfStream
    );
    let (line, offset) = if at_end {
        (text.lines().count().max(1), text.len())
    } else {
        let line = e.pos().row as usize;
        (line, end_of_line(text, line))
    };
    let frame = frame_before(&text[..offset.min(text.len())]);
    let message = match (at_end, frame) {
        (true, Some(index)) => {
            format!("the file ends too soon, in or after <frame index=\"{index}\"> ({e})")
        }
        (true, None) => format!("the file ends too soon ({e})"),
        (false, Some(index)) => format!("in <frame index=\"{index}\">: XML error: {e}"),
        (false, None) => format!("XML error: {e}"),
    };
    ReadErrorKind::Parse { line, message }
}

/// The byte offset where 1-based `line` ends (the text up to the error's line).
fn end_of_line(text: &str, line: usize) -> usize {
    let mut offset = 0;
    for (i, l) in text.split_inclusive('\n').enumerate() {
        offset += l.len();
        if i + 1 >= line {
            break;
        }
    }
    offset
}

/// The `index` of the last `<frame` tag opened in `text`, if that tag is complete enough.
fn frame_before(text: &str) -> Option<&str> {
    let start = text.rfind("<frame ")?;
    let tag = &text[start..];
    let tag = &tag[..tag.find('>').unwrap_or(tag.len())];
    let rest = &tag[tag.find(" index=\"")? + 8..];
    let index = &rest[..rest.find('"')?];
    (!index.is_empty()).then_some(index)
}
