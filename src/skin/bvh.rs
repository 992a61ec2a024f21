//! BVH (Biovision hierarchy) motion capture: a skeleton and one clip.
//!
//! Reading:
//! - `HIERARCHY`, then one or more `ROOT` blocks holding nested `JOINT` and `End Site` blocks,
//!   then `MOTION`. Joints are numbered in order of appearance (depth first). A joint's name is
//!   the rest of its `ROOT`/`JOINT` line, trimmed (a trailing ` {` there opens the block);
//!   names must be unique and not empty. Keywords and channel names are matched ignoring case.
//! - Every joint and end site needs one `OFFSET x y z` (on one line); a joint may have one
//!   `CHANNELS n name…` line (n from 0 to 6, none repeated, in any order; a missing line means
//!   no channels). Both come before the joint's children. End sites are not joints: their
//!   offsets go to [`BvhReport::end_site_offsets`].
//! - Bind pose: local translation = OFFSET, rotation = identity (all channels zero).
//! - `MOTION`, `Frames: N`, `Frame Time: t` (t > 0), then N lines of numbers, the channels of
//!   every joint in joint order. Per frame, a joint's local rotation is the product of its
//!   rotation channels in the order listed (`Zrotation Yrotation Xrotation` gives
//!   `v' = Rz(z)·Ry(y)·Rx(x)·v`, degrees); its local translation is OFFSET plus its position channels
//!   (missing ones 0). A frame whose channels are all zero equals the bind pose exactly. With no
//!   channels at all, the N frames are bind poses and take no lines.
//! - Any whitespace separates values; CRLF, blank lines between frames and blank lines at the
//!   end are accepted; anything else after the last frame is an error. A UTF-8 BOM is skipped.
//! - Errors are [`Error::Parse`] at `line N` (the offending token's line) or `end of file`.
//!   At most 10 million frames and 2^26 frames × joints are read (checked before allocating).
//!
//! The clip's name is the file stem of `name`.

use std::collections::HashMap;
use std::path::Path;

use glam::{DQuat, DVec3};

use super::motion::Clip;
use super::skeleton::{Joint, Pose, Rigid, Skeleton};
use crate::error::{Error, Result};

/// The most frames a file may declare.
pub const MAX_FRAMES: u64 = 10_000_000;
/// The most joint poses (frames × joints) a clip may hold (about 3.8 GB of poses).
pub const MAX_JOINT_POSES: u64 = 1 << 26;
/// The most joints a skeleton may have.
const MAX_JOINTS: usize = u16::MAX as usize;

/// What a BVH file held.
#[derive(Clone, Debug, PartialEq)]
pub struct BvhReport {
    pub joints: usize,
    pub end_sites: usize,
    /// Channels per frame, all joints together.
    pub channels: usize,
    pub frames: usize,
    pub frame_time: f64,
    /// Joints other than roots that carry position channels (their translations then vary per frame).
    pub joints_with_position_channels: usize,
    /// End-site offsets: (joint index the end site hangs from, offset in that joint's frame) — used to give leaf bones a direction.
    pub end_site_offsets: Vec<(usize, DVec3)>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Channel {
    Position(usize),
    Rotation(usize),
}

const CHANNEL_NAMES: [(&str, Channel); 6] = [
    ("Xposition", Channel::Position(0)),
    ("Yposition", Channel::Position(1)),
    ("Zposition", Channel::Position(2)),
    ("Xrotation", Channel::Rotation(0)),
    ("Yrotation", Channel::Rotation(1)),
    ("Zrotation", Channel::Rotation(2)),
];

/// One joint's channels, in file order.
#[derive(Clone, Copy, Default)]
struct Channels {
    list: [Option<Channel>; 6],
    len: usize,
}

impl Channels {
    fn iter(&self) -> impl Iterator<Item = Channel> + '_ {
        self.list[..self.len].iter().flatten().copied()
    }
    fn has_position(&self) -> bool {
        self.iter().any(|c| matches!(c, Channel::Position(_)))
    }
    fn has_rotation(&self) -> bool {
        self.iter().any(|c| matches!(c, Channel::Rotation(_)))
    }
}

fn is_blank(c: char) -> bool {
    c.is_ascii_whitespace()
}

/// Tokens separated by ASCII whitespace, with their 1-based line numbers; a statement can take
/// the rest of its line.
struct Lexer<'a> {
    lines: std::iter::Enumerate<std::str::Split<'a, char>>,
    /// The line `rest` belongs to (1-based; 0 before the first line).
    line: usize,
    /// The unread part of that line.
    rest: &'a str,
}

impl<'a> Lexer<'a> {
    fn new(text: &'a str) -> Lexer<'a> {
        Lexer { lines: text.split('\n').enumerate(), line: 0, rest: "" }
    }

    /// The next token (its line is `self.line`), or None at the end of the text.
    fn token(&mut self) -> Option<&'a str> {
        loop {
            let t = self.rest.trim_start_matches(is_blank);
            if !t.is_empty() {
                let (tok, rest) = t.split_at(t.find(is_blank).unwrap_or(t.len()));
                self.rest = rest;
                return Some(tok);
            }
            let (i, line) = self.lines.next()?;
            self.line = i + 1;
            self.rest = line;
        }
    }

    /// The rest of the current line, trimmed (consumed).
    fn rest_of_line(&mut self) -> &'a str {
        std::mem::take(&mut self.rest).trim_matches(is_blank)
    }
}

fn keyword_is(tok: &str, keyword: &str) -> bool {
    tok.eq_ignore_ascii_case(keyword)
}

fn parse_finite(tok: &str) -> std::result::Result<f64, String> {
    let x: f64 = tok.parse().map_err(|_| format!("invalid number '{tok}'"))?;
    if x.is_finite() { Ok(x) } else { Err(format!("number '{tok}' is not finite (NaN or Inf)")) }
}

fn parse_offset(rest: &str, what: &str) -> std::result::Result<DVec3, String> {
    let mut v = [0.0; 3];
    let mut n = 0;
    for tok in rest.split_ascii_whitespace() {
        if n < 3 {
            v[n] = parse_finite(tok).map_err(|m| format!("OFFSET of {what}: {m}"))?;
        }
        n += 1;
    }
    if n != 3 {
        return Err(format!("OFFSET of {what} needs 3 numbers, found {n}"));
    }
    Ok(DVec3::from_array(v))
}

fn parse_channels(rest: &str, what: &str) -> std::result::Result<Channels, String> {
    let mut toks = rest.split_ascii_whitespace();
    let count_tok = toks.next().ok_or_else(|| format!("CHANNELS of {what} needs a count"))?;
    let count =
        count_tok.parse::<usize>().ok().filter(|&n| n <= 6).ok_or_else(|| {
            format!("CHANNELS count '{count_tok}' of {what} is not a whole number from 0 to 6")
        })?;
    let mut channels = Channels::default();
    let mut listed = 0;
    for tok in toks {
        let Some(&(canonical, channel)) = CHANNEL_NAMES.iter().find(|(n, _)| keyword_is(tok, n)) else {
            return Err(format!(
                "unknown channel '{tok}' in CHANNELS of {what} (expected Xposition, Yposition, Zposition, Xrotation, Yrotation or Zrotation)"
            ));
        };
        if channels.iter().any(|c| c == channel) {
            return Err(format!("channel {canonical} is listed twice in CHANNELS of {what}"));
        }
        if listed < 6 {
            channels.list[listed] = Some(channel);
        }
        listed += 1;
        channels.len = listed.min(6);
    }
    if listed != count {
        return Err(format!("CHANNELS of {what} says {count} channels but lists {listed}"));
    }
    Ok(channels)
}

/// A block being read.
enum Block {
    Joint { index: usize, offset: bool, channels: bool, children: bool },
    EndSite { line: usize, parent: usize, offset: Option<DVec3> },
}

/// The joint a block belongs to, for messages: `joint 'Name' (line N)`.
fn describe(names: &[(String, usize)], j: usize) -> String {
    format!("joint '{}' (line {})", names[j].0, names[j].1)
}

/// Reads a BVH file from memory. `name` is used as the path in error messages and gives the
/// clip's name (its file stem).
pub fn read_bvh(bytes: &[u8], name: &str) -> Result<(Skeleton, Clip, BvhReport)> {
    let perr = |location: String, message: String| Error::Parse { path: name.to_string(), location, message };
    let err = |line: usize, message: String| perr(format!("line {line}"), message);
    let eof = |message: String| perr("end of file".to_string(), message);

    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let at = e.valid_up_to();
        let line = bytes[..at].iter().filter(|&&b| b == b'\n').count() + 1;
        err(line, format!("the file is not valid UTF-8 text (byte {at})"))
    })?;
    let mut lex = Lexer::new(text);

    match lex.token() {
        Some(tok) if keyword_is(tok, "HIERARCHY") => {}
        Some(tok) => return Err(err(lex.line, format!("expected 'HIERARCHY', found '{tok}'"))),
        None => return Err(eof("the file is empty (expected 'HIERARCHY')".into())),
    }
    let hierarchy_line = lex.line;

    // Joint names with their lines, parents, offsets and channels, in order of appearance.
    let mut names: Vec<(String, usize)> = Vec::new();
    let mut parents: Vec<Option<usize>> = Vec::new();
    let mut offsets: Vec<DVec3> = Vec::new();
    let mut channels: Vec<Channels> = Vec::new();
    let mut seen: HashMap<&str, usize> = HashMap::new();
    let mut end_site_offsets: Vec<(usize, DVec3)> = Vec::new();
    let mut stack: Vec<Block> = Vec::new();

    loop {
        let Some(tok) = lex.token() else {
            return Err(eof(match stack.last() {
                Some(Block::Joint { index, .. }) => {
                    format!("{} is not closed: missing '}}'", describe(&names, *index))
                }
                Some(Block::EndSite { line, .. }) => {
                    format!("the End Site at line {line} is not closed: missing '}}'")
                }
                None if names.is_empty() => "no ROOT joint".to_string(),
                None => "missing MOTION section".to_string(),
            }));
        };
        let line = lex.line;
        let is_root = keyword_is(tok, "ROOT");
        let is_joint = keyword_is(tok, "JOINT");
        let is_end = keyword_is(tok, "End");
        if keyword_is(tok, "MOTION") {
            match stack.last() {
                None if names.is_empty() => return Err(err(line, "MOTION before any ROOT joint".into())),
                None => break,
                Some(Block::Joint { index, .. }) => {
                    let j = *index;
                    return Err(err(line, format!("MOTION inside {}: missing '}}'", describe(&names, j))));
                }
                Some(Block::EndSite { line: l, .. }) => {
                    return Err(err(line, format!("MOTION inside the End Site at line {l}: missing '}}'")));
                }
            }
        }

        // A new joint or end site: check the enclosing block, then read the name and '{'.
        if is_root || is_joint || is_end {
            let parent = match stack.last_mut() {
                None if !is_root => {
                    let what = if is_joint { "JOINT" } else { "End Site" };
                    return Err(err(line, format!("{what} outside a ROOT block")));
                }
                None => None,
                Some(Block::EndSite { line: l, .. }) => {
                    return Err(err(
                        line,
                        format!("'{tok}' inside the End Site at line {l} (an End Site has only an OFFSET)"),
                    ));
                }
                Some(Block::Joint { index, offset, children, .. }) => {
                    let j = *index;
                    if is_root {
                        return Err(err(
                            line,
                            format!("ROOT inside {} (a child joint is a JOINT)", describe(&names, j)),
                        ));
                    }
                    if !*offset {
                        return Err(err(
                            line,
                            format!("{} has no OFFSET before its children", describe(&names, j)),
                        ));
                    }
                    *children = true;
                    Some(j)
                }
            };
            let rest = lex.rest_of_line();
            let (label, open) = match rest.strip_suffix('{') {
                Some(r) if r.is_empty() || r.ends_with(is_blank) => (r.trim_end_matches(is_blank), true),
                _ => (rest, false),
            };
            let block = if is_end {
                if !keyword_is(label, "Site") {
                    return Err(err(line, format!("expected 'End Site', found 'End {label}'")));
                }
                Block::EndSite { line, parent: parent.unwrap_or(0), offset: None }
            } else {
                if label.is_empty() {
                    return Err(err(line, format!("{tok} needs a name")));
                }
                if let Some(first) = seen.insert(label, line) {
                    return Err(err(
                        line,
                        format!(
                            "joint name '{label}' is used twice (first at line {first}); names must be unique"
                        ),
                    ));
                }
                if names.len() >= MAX_JOINTS {
                    return Err(err(line, format!("more than {MAX_JOINTS} joints")));
                }
                names.push((label.to_string(), line));
                parents.push(parent);
                offsets.push(DVec3::ZERO);
                channels.push(Channels::default());
                Block::Joint { index: names.len() - 1, offset: false, channels: false, children: false }
            };
            if !open {
                let what = if is_end {
                    format!("End Site (line {line})")
                } else {
                    describe(&names, names.len() - 1)
                };
                match lex.token() {
                    Some("{") => {}
                    Some(t) => {
                        return Err(err(lex.line, format!("expected '{{' to open {what}, found '{t}'")));
                    }
                    None => return Err(eof(format!("expected '{{' to open {what}"))),
                }
            }
            stack.push(block);
            continue;
        }

        let Some(top) = stack.last_mut() else {
            return Err(err(
                line,
                match tok {
                    "}" => "unmatched '}'".to_string(),
                    "{" => "'{' without a ROOT".to_string(),
                    _ => format!("unexpected '{tok}' (expected ROOT or MOTION)"),
                },
            ));
        };
        match top {
            Block::Joint { index, offset, channels: has_channels, children } => {
                let j = *index;
                if tok == "}" {
                    if !*offset {
                        return Err(err(line, format!("{} has no OFFSET", describe(&names, j))));
                    }
                    stack.pop();
                } else if keyword_is(tok, "OFFSET") || keyword_is(tok, "CHANNELS") {
                    let is_offset = keyword_is(tok, "OFFSET");
                    let what = describe(&names, j);
                    let keyword = if is_offset { "OFFSET" } else { "CHANNELS" };
                    if *children {
                        return Err(err(line, format!("{keyword} of {what} comes after its children")));
                    }
                    let done = if is_offset { offset } else { has_channels };
                    if *done {
                        return Err(err(line, format!("{what} has a second {keyword}")));
                    }
                    *done = true;
                    let rest = lex.rest_of_line();
                    if is_offset {
                        offsets[j] = parse_offset(rest, &what).map_err(|m| err(line, m))?;
                    } else {
                        channels[j] = parse_channels(rest, &what).map_err(|m| err(line, m))?;
                    }
                } else {
                    return Err(err(line, format!("unexpected '{tok}' in {}", describe(&names, j))));
                }
            }
            Block::EndSite { line: l, parent, offset } => {
                let l = *l;
                if tok == "}" {
                    let Some(o) = *offset else {
                        return Err(err(line, format!("the End Site at line {l} has no OFFSET")));
                    };
                    end_site_offsets.push((*parent, o));
                    stack.pop();
                } else if keyword_is(tok, "OFFSET") {
                    if offset.is_some() {
                        return Err(err(line, format!("the End Site at line {l} has a second OFFSET")));
                    }
                    let what = format!("the End Site at line {l}");
                    *offset = Some(parse_offset(lex.rest_of_line(), &what).map_err(|m| err(line, m))?);
                } else {
                    return Err(err(
                        line,
                        format!(
                            "unexpected '{tok}' in the End Site at line {l} (an End Site has only an OFFSET)"
                        ),
                    ));
                }
            }
        }
    }
    let motion_line = lex.line;
    if !lex.rest_of_line().is_empty() {
        return Err(err(motion_line, "unexpected text after MOTION on its line".into()));
    }

    // Header: `Frames: N` and `Frame Time: t`, each number the rest of its line.
    let header_value = |lex: &mut Lexer<'_>, label: &str, words: &[&str]| -> Result<(usize, String)> {
        let mut tail = "";
        for (k, word) in words.iter().enumerate() {
            let Some(tok) = lex.token() else {
                return Err(eof(format!("missing '{label}' after MOTION")));
            };
            let last = k + 1 == words.len();
            let head = if last { tok.get(..word.len()).unwrap_or(tok) } else { tok };
            if !keyword_is(head, word) {
                return Err(err(lex.line, format!("expected '{label}', found '{tok}'")));
            }
            if last {
                tail = &tok[head.len()..];
            }
        }
        let rest = lex.rest_of_line();
        let value = if tail.is_empty() {
            rest
        } else if rest.is_empty() {
            tail
        } else {
            return Err(err(lex.line, format!("'{label}' needs one number, found '{tail} {rest}'")));
        };
        if value.is_empty() || value.contains(is_blank) {
            return Err(err(lex.line, format!("'{label}' needs one number, found '{value}'")));
        }
        Ok((lex.line, value.to_string()))
    };
    let (frames_line, value) = header_value(&mut lex, "Frames:", &["Frames:"])?;
    let frame_count = value
        .parse::<u64>()
        .map_err(|_| err(frames_line, format!("frame count '{value}' is not a whole number")))?;
    let n_joints = names.len();
    if frame_count > MAX_FRAMES {
        return Err(err(frames_line, format!("{frame_count} frames exceed the limit of {MAX_FRAMES}")));
    }
    if frame_count.saturating_mul(n_joints as u64) > MAX_JOINT_POSES {
        return Err(err(
            frames_line,
            format!(
                "{frame_count} frames of {n_joints} joints exceed the limit of {MAX_JOINT_POSES} joint poses"
            ),
        ));
    }
    let frame_count = frame_count as usize;
    let (time_line, value) = header_value(&mut lex, "Frame Time:", &["Frame", "Time:"])?;
    let frame_time =
        value.parse::<f64>().ok().filter(|t| t.is_finite() && *t > 0.0).ok_or_else(|| {
            err(time_line, format!("frame time '{value}' is not a positive number of seconds"))
        })?;

    // Column of each joint's first channel.
    let mut columns = Vec::with_capacity(n_joints);
    let mut n_channels = 0;
    for c in &channels {
        columns.push(n_channels);
        n_channels += c.len;
    }

    let bind_pose = Pose { rotations: vec![DQuat::IDENTITY; n_joints], translations: offsets.clone() };
    let pose_of = |values: &[f64]| -> Pose {
        let mut pose = bind_pose.clone();
        for (j, c) in channels.iter().enumerate() {
            if c.len == 0 {
                continue;
            }
            let vals = &values[columns[j]..columns[j] + c.len];
            let mut q = DQuat::IDENTITY;
            let mut t = offsets[j];
            for (channel, &v) in c.iter().zip(vals) {
                match channel {
                    Channel::Position(axis) => t[axis] += v,
                    Channel::Rotation(0) => q *= DQuat::from_rotation_x(v.to_radians()),
                    Channel::Rotation(1) => q *= DQuat::from_rotation_y(v.to_radians()),
                    Channel::Rotation(_) => q *= DQuat::from_rotation_z(v.to_radians()),
                }
            }
            if c.has_rotation() {
                pose.rotations[j] = q.normalize();
            }
            pose.translations[j] = t;
        }
        pose
    };

    let mut frames: Vec<Pose>;
    if n_channels == 0 {
        frames = vec![bind_pose.clone(); frame_count];
    } else {
        // Each frame takes at least 2 bytes per channel: never reserve more than the file holds.
        frames = Vec::with_capacity(frame_count.min(text.len() / (2 * n_channels) + 1));
        let mut values = vec![0.0; n_channels];
        for (i, line) in lex.lines.by_ref() {
            if frames.len() == frame_count {
                if let Some(tok) = line.split_ascii_whitespace().next() {
                    return Err(err(
                        i + 1,
                        format!("unexpected '{tok}' after the last frame ({frame_count} frames)"),
                    ));
                }
                continue;
            }
            let f = frames.len();
            let mut found = 0;
            for tok in line.split_ascii_whitespace() {
                if found < n_channels {
                    values[found] = parse_finite(tok).map_err(|m| err(i + 1, format!("frame {f}: {m}")))?;
                }
                found += 1;
            }
            if found == 0 {
                continue;
            }
            if found != n_channels {
                return Err(err(
                    i + 1,
                    format!("frame {f} has {found} numbers, expected {n_channels} (one per channel)"),
                ));
            }
            frames.push(pose_of(&values));
        }
        if frames.len() < frame_count {
            return Err(eof(format!(
                "the file declares {frame_count} frames but holds only {}",
                frames.len()
            )));
        }
    }
    // Blank lines left over (frames without channels take none).
    for (i, line) in lex.lines {
        if let Some(tok) = line.split_ascii_whitespace().next() {
            return Err(err(
                i + 1,
                format!("unexpected '{tok}' after the last frame ({frame_count} frames)"),
            ));
        }
    }

    let joints_with_position_channels =
        channels.iter().zip(&parents).filter(|(c, p)| p.is_some() && c.has_position()).count();
    let joints: Vec<Joint> = names
        .into_iter()
        .zip(parents)
        .zip(offsets)
        .map(|(((name, _), parent), offset)| Joint {
            name,
            parent,
            bind: Rigid::new(DQuat::IDENTITY, offset),
        })
        .collect();
    let skeleton = Skeleton::new(joints).map_err(|e| err(hierarchy_line, e.to_string()))?;
    let report = BvhReport {
        joints: n_joints,
        end_sites: end_site_offsets.len(),
        channels: n_channels,
        frames: frames.len(),
        frame_time,
        joints_with_position_channels,
        end_site_offsets,
    };
    let clip_name = Path::new(name).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Ok((skeleton, Clip { name: clip_name, frame_time, frames }, report))
}
