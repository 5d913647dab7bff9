//! BVH text -> [`BvhFile`]: the hierarchy, channels and frame values exactly as the file states
//! them, and forward kinematics in the file's own units and axes.
//!
//! The kinematic rules are in the [`crate::bvh`] module documentation.

use std::collections::HashMap;

use glam::{DQuat, DVec3};

use crate::error::{MotionError, ReadErrorKind};

/// Deepest joint nesting accepted; deeper files are rejected rather than overflowing the stack.
const MAX_DEPTH: usize = 256;

/// One BVH channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    pub const ALL: [Channel; 6] = [
        Channel::Xposition,
        Channel::Yposition,
        Channel::Zposition,
        Channel::Xrotation,
        Channel::Yrotation,
        Channel::Zrotation,
    ];

    /// The name as BVH spells it.
    pub fn name(self) -> &'static str {
        match self {
            Channel::Xposition => "Xposition",
            Channel::Yposition => "Yposition",
            Channel::Zposition => "Zposition",
            Channel::Xrotation => "Xrotation",
            Channel::Yrotation => "Yrotation",
            Channel::Zrotation => "Zrotation",
        }
    }

    /// Channel by name, ignoring ASCII case (some exporters write `XPOSITION`).
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|c| c.name().eq_ignore_ascii_case(name))
    }

    pub fn is_rotation(self) -> bool {
        matches!(
            self,
            Channel::Xrotation | Channel::Yrotation | Channel::Zrotation
        )
    }

    /// Index of the axis (0 = x, 1 = y, 2 = z).
    pub fn axis(self) -> usize {
        match self {
            Channel::Xposition | Channel::Xrotation => 0,
            Channel::Yposition | Channel::Yrotation => 1,
            Channel::Zposition | Channel::Zrotation => 2,
        }
    }
}

impl std::fmt::Display for Channel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One joint of the hierarchy (End Sites are not joints; they are kept on their parent).
#[derive(Debug, Clone, PartialEq)]
pub struct BvhJoint {
    pub name: String,
    /// Index of the parent in [`BvhFile::joints`]; `None` for a `ROOT`.
    pub parent: Option<usize>,
    /// `OFFSET` from the parent, in file units.
    pub offset: DVec3,
    pub channels: Vec<Channel>,
    /// Column of this joint's first channel in a frame row.
    pub first_channel: usize,
    /// Offsets of this joint's End Sites (usually none or one).
    pub end_sites: Vec<DVec3>,
    /// Line of the `ROOT` / `JOINT` declaration (1-based).
    pub line: usize,
}

/// A parsed BVH file. Joints are in file order, so a parent always precedes its children.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhFile {
    joints: Vec<BvhJoint>,
    frame_time_s: f64,
    num_channels: usize,
    /// `num_frames * num_channels` values, row-major.
    values: Vec<f64>,
}

/// Global transforms of every joint of one frame, in file units and axes.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhPose {
    /// World position of each joint (index as in [`BvhFile::joints`]).
    pub positions: Vec<DVec3>,
    /// World rotation of each joint.
    pub rotations: Vec<DQuat>,
}

impl BvhFile {
    pub fn joints(&self) -> &[BvhJoint] {
        &self.joints
    }
    /// Index of the joint with exactly this name.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }
    /// `Frame Time` (s), positive.
    pub fn frame_time_s(&self) -> f64 {
        self.frame_time_s
    }
    /// Frames per second, `1 / frame_time_s`.
    pub fn fps(&self) -> f64 {
        1.0 / self.frame_time_s
    }
    /// Number of frames (at least 1).
    pub fn num_frames(&self) -> usize {
        self.values.len() / self.num_channels
    }
    /// Values per frame (at least 1).
    pub fn num_channels(&self) -> usize {
        self.num_channels
    }
    /// The channel values of one frame, in file order.
    pub fn frame(&self, frame: usize) -> Option<&[f64]> {
        let n = self.num_channels;
        self.values.get(frame * n..(frame + 1) * n)
    }
    /// Children of a joint, in file order.
    pub fn children(&self, joint: usize) -> impl Iterator<Item = usize> + '_ {
        (0..self.joints.len()).filter(move |&c| self.joints[c].parent == Some(joint))
    }

    /// The rest pose: offsets only, every rotation the identity.
    pub fn rest_pose(&self) -> BvhPose {
        self.pose_of(None)
    }

    /// Global transforms of a frame; `None` past the last frame.
    pub fn pose(&self, frame: usize) -> Option<BvhPose> {
        self.frame(frame).map(|v| self.pose_of(Some(v)))
    }

    fn pose_of(&self, values: Option<&[f64]>) -> BvhPose {
        let n = self.joints.len();
        let mut positions = vec![DVec3::ZERO; n];
        let mut rotations = vec![DQuat::IDENTITY; n];
        for (i, joint) in self.joints.iter().enumerate() {
            let mut translation = joint.offset;
            let mut local = DQuat::IDENTITY;
            if let Some(values) = values {
                for (k, &channel) in joint.channels.iter().enumerate() {
                    let v = values.get(joint.first_channel + k).copied().unwrap_or(0.0);
                    if channel.is_rotation() {
                        let axis = DVec3::AXES[channel.axis()];
                        local *= DQuat::from_axis_angle(axis, v.to_radians());
                    } else {
                        translation[channel.axis()] = v;
                    }
                }
            }
            match joint.parent {
                Some(p) => {
                    positions[i] = positions[p] + rotations[p] * translation;
                    rotations[i] = (rotations[p] * local).normalize();
                }
                None => {
                    positions[i] = translation;
                    rotations[i] = local.normalize();
                }
            }
        }
        BvhPose {
            positions,
            rotations,
        }
    }
}

/// Parse BVH text. Errors carry the 1-based line where the syntax went wrong.
pub fn parse_bvh(text: &str) -> Result<BvhFile, ReadErrorKind> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let lines: Vec<&str> = text.lines().collect();

    let mut tokens = Vec::new();
    let mut motion_line = None;
    for (i, line) in lines.iter().enumerate() {
        let mut words = line.split_whitespace().peekable();
        if words
            .peek()
            .is_some_and(|w| w.eq_ignore_ascii_case("MOTION"))
        {
            if let Some(extra) = words.nth(1) {
                return Err(parse_err(
                    i + 1,
                    format!("unexpected {extra:?} after MOTION"),
                ));
            }
            motion_line = Some(i);
            break;
        }
        for word in words {
            split_braces(word, |piece| {
                tokens.push(Token {
                    line: i + 1,
                    text: piece,
                })
            });
        }
    }

    let end_line = motion_line.map_or(lines.len().max(1), |m| m + 1);
    let mut hierarchy = Hierarchy {
        tokens,
        pos: 0,
        end_line,
        at_motion: motion_line.is_some(),
        joints: Vec::new(),
        names: HashMap::new(),
        num_channels: 0,
    };
    hierarchy.parse()?;
    let Some(motion_idx) = motion_line else {
        return Err(parse_err(end_line, "no MOTION section".into()));
    };
    if hierarchy.num_channels == 0 {
        return Err(parse_err(
            motion_idx + 1,
            "the hierarchy declares no CHANNELS".into(),
        ));
    }
    let num_channels = hierarchy.num_channels;

    let mut rest = lines
        .iter()
        .enumerate()
        .skip(motion_idx + 1)
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| (i + 1, *l));
    let (frames_line, frames_text) = rest
        .next()
        .ok_or_else(|| parse_err(motion_idx + 1, "MOTION section has no Frames line".into()))?;
    let frames_value = header_value(frames_text, "Frames").ok_or_else(|| {
        parse_err(
            frames_line,
            format!("expected Frames:, found {frames_text:?}"),
        )
    })?;
    let num_frames: usize = frames_value.parse().map_err(|_| {
        parse_err(
            frames_line,
            format!("Frames: {frames_value:?} is not a frame count"),
        )
    })?;
    if num_frames == 0 {
        return Err(ReadErrorKind::ZeroLength);
    }
    let (time_line, time_text) = rest
        .next()
        .ok_or_else(|| parse_err(frames_line, "MOTION section has no Frame Time line".into()))?;
    let time_value = header_value(time_text, "Frame Time").ok_or_else(|| {
        parse_err(
            time_line,
            format!("expected Frame Time:, found {time_text:?}"),
        )
    })?;
    let frame_time_s = time_value
        .parse::<f64>()
        .ok()
        .filter(|t| t.is_finite() && *t > 0.0)
        .ok_or_else(|| {
            parse_err(
                time_line,
                format!("Frame Time {time_value:?} is not a positive number of seconds"),
            )
        })?;

    let rows: Vec<(usize, &str)> = rest.collect();
    if rows.len() != num_frames {
        return Err(MotionError::WrongLength {
            what: "MOTION section",
            expected: num_frames,
            found: rows.len(),
        }
        .into());
    }
    let mut values = Vec::with_capacity(rows.len() * num_channels);
    for (frame, (line, row)) in rows.into_iter().enumerate() {
        let before = values.len();
        for (column, word) in row.split_whitespace().enumerate() {
            let v: f64 = word.parse().map_err(|_| {
                parse_err(
                    line,
                    format!("frame {frame}, column {column}: {word:?} is not a number"),
                )
            })?;
            if !v.is_finite() {
                return Err(ReadErrorKind::NonFinite { frame, column });
            }
            values.push(v);
        }
        let found = values.len() - before;
        if found != num_channels {
            return Err(parse_err(
                line,
                format!("frame {frame} has {found} values, expected {num_channels}"),
            ));
        }
    }

    Ok(BvhFile {
        joints: hierarchy.joints,
        frame_time_s,
        num_channels,
        values,
    })
}

fn parse_err(line: usize, message: String) -> ReadErrorKind {
    ReadErrorKind::Parse { line, message }
}

/// Split a word so that braces glued to names (`Hips{`) become tokens of their own.
fn split_braces<'a>(word: &'a str, mut push: impl FnMut(&'a str)) {
    let mut rest = word;
    while let Some(p) = rest.find(['{', '}']) {
        if p > 0 {
            push(&rest[..p]);
        }
        push(&rest[p..p + 1]);
        rest = &rest[p + 1..];
    }
    if !rest.is_empty() {
        push(rest);
    }
}

/// The value after a `Key:` header, the key matched ignoring case and inner whitespace width.
fn header_value<'a>(line: &'a str, key: &str) -> Option<&'a str> {
    let mut rest = line.trim();
    for word in key.split(' ') {
        let head = rest.get(..word.len())?;
        if !head.eq_ignore_ascii_case(word) {
            return None;
        }
        rest = rest[word.len()..].trim_start();
    }
    let value = rest.strip_prefix(':').unwrap_or(rest).trim();
    // "Frames:3" and "Frames: 3" are both seen; "Framesx 3" is not a header.
    (!value.is_empty() && !value.contains(char::is_whitespace)).then_some(value)
}

#[derive(Debug, Clone, Copy)]
struct Token<'a> {
    line: usize,
    text: &'a str,
}

impl Token<'_> {
    fn is(&self, keyword: &str) -> bool {
        self.text.eq_ignore_ascii_case(keyword)
    }
}

struct Hierarchy<'a> {
    tokens: Vec<Token<'a>>,
    pos: usize,
    /// Line reported when the tokens run out (the MOTION line, or the last line).
    end_line: usize,
    at_motion: bool,
    joints: Vec<BvhJoint>,
    names: HashMap<String, usize>,
    num_channels: usize,
}

impl<'a> Hierarchy<'a> {
    fn next(&mut self) -> Option<Token<'a>> {
        let t = self.tokens.get(self.pos).copied();
        self.pos += 1;
        t
    }

    fn peek(&self) -> Option<Token<'a>> {
        self.tokens.get(self.pos).copied()
    }

    fn ended(&self, what: &str) -> ReadErrorKind {
        let place = if self.at_motion {
            "MOTION"
        } else {
            "the end of the file"
        };
        parse_err(self.end_line, format!("{what} before {place}"))
    }

    fn parse(&mut self) -> Result<(), ReadErrorKind> {
        match self.next() {
            Some(t) if t.is("HIERARCHY") => {}
            Some(t) => {
                return Err(parse_err(
                    t.line,
                    format!("expected HIERARCHY, found {:?}", t.text),
                ));
            }
            None => {
                return Err(parse_err(
                    1,
                    "expected HIERARCHY, found an empty file".into(),
                ));
            }
        }
        while let Some(t) = self.peek() {
            if t.is("ROOT") {
                self.joint(None, 0)?;
            } else if t.text == "}" {
                return Err(parse_err(
                    t.line,
                    "unbalanced braces: '}' without a matching '{'".into(),
                ));
            } else {
                return Err(parse_err(
                    t.line,
                    format!("expected ROOT or MOTION, found {:?}", t.text),
                ));
            }
        }
        if self.joints.is_empty() {
            return Err(self.ended("no ROOT joint"));
        }
        Ok(())
    }

    /// A `ROOT` or `JOINT` block; the keyword is the next token.
    fn joint(&mut self, parent: Option<usize>, depth: usize) -> Result<(), ReadErrorKind> {
        let Some(keyword) = self.next() else {
            return Err(self.ended("expected a joint"));
        };
        if depth > MAX_DEPTH {
            return Err(parse_err(
                keyword.line,
                format!("joints nested deeper than {MAX_DEPTH}"),
            ));
        }
        // The name is the rest of the line: some exporters put spaces in names.
        let mut words = Vec::new();
        while let Some(t) = self.peek() {
            if t.line != keyword.line || t.text == "{" || t.text == "}" {
                break;
            }
            words.push(t.text);
            self.pos += 1;
        }
        if words.is_empty() {
            return Err(parse_err(
                keyword.line,
                format!("{} without a name", keyword.text),
            ));
        }
        let name = words.join(" ");
        if let Some(&first) = self.names.get(&name) {
            return Err(parse_err(
                keyword.line,
                format!(
                    "joint name {name:?} appears twice (first on line {})",
                    self.joints[first].line
                ),
            ));
        }
        self.expect_open(&name)?;
        let index = self.joints.len();
        self.names.insert(name.clone(), index);
        self.joints.push(BvhJoint {
            name: name.clone(),
            parent,
            offset: DVec3::ZERO,
            channels: Vec::new(),
            first_channel: self.num_channels,
            end_sites: Vec::new(),
            line: keyword.line,
        });
        let (mut has_offset, mut has_channels) = (false, false);
        loop {
            let Some(t) = self.peek() else {
                return Err(self.ended(&format!(
                    "unbalanced braces: joint {name:?} (line {}) is not closed",
                    keyword.line
                )));
            };
            if t.text == "}" {
                self.pos += 1;
                break;
            } else if t.is("OFFSET") {
                self.pos += 1;
                if has_offset {
                    return Err(parse_err(
                        t.line,
                        format!("second OFFSET in joint {name:?}"),
                    ));
                }
                has_offset = true;
                self.joints[index].offset = self.vec3("OFFSET")?;
            } else if t.is("CHANNELS") {
                self.pos += 1;
                if has_channels {
                    return Err(parse_err(
                        t.line,
                        format!("second CHANNELS in joint {name:?}"),
                    ));
                }
                has_channels = true;
                let channels = self.channels(t.line)?;
                self.joints[index].first_channel = self.num_channels;
                self.num_channels += channels.len();
                self.joints[index].channels = channels;
            } else if t.is("JOINT") {
                self.joint(Some(index), depth + 1)?;
            } else if t.is("End") {
                self.pos += 1;
                let site = self.end_site(t.line, &name)?;
                self.joints[index].end_sites.push(site);
            } else if t.is("ROOT") {
                return Err(parse_err(
                    t.line,
                    format!("unbalanced braces: ROOT inside joint {name:?}"),
                ));
            } else {
                return Err(parse_err(
                    t.line,
                    format!("unexpected {:?} in joint {name:?}", t.text),
                ));
            }
        }
        if !has_offset {
            return Err(parse_err(
                keyword.line,
                format!("joint {name:?} has no OFFSET"),
            ));
        }
        Ok(())
    }

    fn expect_open(&mut self, owner: &str) -> Result<(), ReadErrorKind> {
        match self.next() {
            Some(t) if t.text == "{" => Ok(()),
            Some(t) => Err(parse_err(
                t.line,
                format!("expected '{{' after {owner:?}, found {:?}", t.text),
            )),
            None => Err(self.ended(&format!("expected '{{' after {owner:?}"))),
        }
    }

    fn end_site(&mut self, line: usize, owner: &str) -> Result<DVec3, ReadErrorKind> {
        match self.next() {
            Some(t) if t.is("Site") => {}
            _ => return Err(parse_err(line, "expected \"End Site\"".into())),
        }
        let what = format!("End Site of {owner:?}");
        self.expect_open(&what)?;
        let offset = match self.next() {
            Some(t) if t.is("OFFSET") => self.vec3("End Site OFFSET")?,
            Some(t) => {
                return Err(parse_err(
                    t.line,
                    format!("expected OFFSET in the {what}, found {:?}", t.text),
                ));
            }
            None => return Err(self.ended(&format!("expected OFFSET in the {what}"))),
        };
        match self.next() {
            Some(t) if t.text == "}" => Ok(offset),
            Some(t) => Err(parse_err(
                t.line,
                format!(
                    "unbalanced braces: expected '}}' to close the {what}, found {:?}",
                    t.text
                ),
            )),
            None => Err(self.ended(&format!("unbalanced braces: the {what} is not closed"))),
        }
    }

    fn vec3(&mut self, what: &str) -> Result<DVec3, ReadErrorKind> {
        let mut v = [0.0; 3];
        for x in &mut v {
            let Some(t) = self.next() else {
                return Err(self.ended(&format!("{what} needs three numbers")));
            };
            let value: f64 = t.text.parse().map_err(|_| {
                parse_err(
                    t.line,
                    format!("{what} needs three numbers, found {:?}", t.text),
                )
            })?;
            if !value.is_finite() {
                return Err(parse_err(
                    t.line,
                    format!("non-finite {what} value {:?}", t.text),
                ));
            }
            *x = value;
        }
        Ok(DVec3::from_array(v))
    }

    fn channels(&mut self, line: usize) -> Result<Vec<Channel>, ReadErrorKind> {
        let count = match self.next() {
            Some(t) => t.text.parse::<usize>().map_err(|_| {
                parse_err(
                    t.line,
                    format!("CHANNELS count {:?} is not a number", t.text),
                )
            })?,
            None => return Err(self.ended("CHANNELS needs a count")),
        };
        let mut channels = Vec::with_capacity(count.min(16));
        for k in 0..count {
            let Some(t) = self.next() else {
                return Err(self.ended(&format!("CHANNELS {count} lists only {k} channels")));
            };
            match Channel::from_name(t.text) {
                Some(c) => channels.push(c),
                None => {
                    return Err(parse_err(
                        t.line,
                        format!(
                            "unknown channel {:?} (CHANNELS {count} on line {line} lists {k} \
                             before it; expected Xposition, Yposition, Zposition, Xrotation, \
                             Yrotation or Zrotation)",
                            t.text
                        ),
                    ));
                }
            }
        }
        Ok(channels)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    const TWO_JOINTS: &str = "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT b\n {\n  OFFSET 1 0 0\n  CHANNELS 3 Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 1 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.5\n0 0 0 0 0 0 0 0 0\n1 2 3 90 0 0 0 0 90\n";

    #[test]
    fn parses_structure_channels_and_rows() {
        let f = parse_bvh(TWO_JOINTS).unwrap();
        assert_eq!(f.joints().len(), 2);
        assert_eq!(f.joints()[1].parent, Some(0));
        assert_eq!(f.joints()[1].first_channel, 6);
        assert_eq!(f.joints()[1].end_sites, vec![DVec3::Y]);
        assert_eq!(f.num_channels(), 9);
        assert_eq!(f.num_frames(), 2);
        assert_eq!(f.fps(), 2.0);
        assert_eq!(f.frame(1).unwrap()[3], 90.0);
        assert!(f.frame(2).is_none());
        // Frame 1: root at (1,2,3) turned 90 degrees about z, so b's +x offset points +y.
        let p = f.pose(1).unwrap();
        assert!((p.positions[1] - DVec3::new(1.0, 3.0, 3.0)).length() < 1e-12);
    }

    #[test]
    fn braces_glued_to_words_and_crlf_are_accepted() {
        let text = TWO_JOINTS
            .replace("ROOT a\n{", "ROOT a{")
            .replace('\n', "\r\n");
        let f = parse_bvh(&text).unwrap();
        assert_eq!(f.joints()[0].name, "a");
        assert_eq!(f.num_frames(), 2);
    }

    #[test]
    fn names_with_spaces_are_kept_whole() {
        let f = parse_bvh(&TWO_JOINTS.replace("JOINT b", "JOINT Bip01 L Thigh")).unwrap();
        assert_eq!(f.joints()[1].name, "Bip01 L Thigh");
    }

    #[test]
    fn header_values() {
        assert_eq!(header_value("Frames: 12", "Frames"), Some("12"));
        assert_eq!(header_value("frames:12", "Frames"), Some("12"));
        assert_eq!(
            header_value("Frame Time:\t0.0333", "Frame Time"),
            Some("0.0333")
        );
        assert_eq!(header_value("FrameTime: 0.1", "Frame Time"), Some("0.1"));
        assert_eq!(header_value("Frame 0.1", "Frame Time"), None);
        assert_eq!(header_value("0 1 2", "Frames"), None);
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        let mut text = String::from("HIERARCHY\nROOT r\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n");
        for i in 0..400 {
            text.push_str(&format!("JOINT j{i}\n{{\nOFFSET 0 1 0\n"));
        }
        text.push_str("MOTION\nFrames: 1\nFrame Time: 1\n0\n");
        let err = parse_bvh(&text).unwrap_err();
        assert!(matches!(err, ReadErrorKind::Parse { .. }), "{err}");
    }
}
