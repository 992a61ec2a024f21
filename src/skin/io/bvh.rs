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

use crate::error::{Error, Result};
use crate::skin::motion::Clip;
use crate::skin::skeleton::{Joint, Pose, Rigid, Skeleton};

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

/// Builds the errors of one file: at `line N` or at `end of file`, with the file's name as path.
#[derive(Clone, Copy)]
struct At<'n> {
    name: &'n str,
}

impl At<'_> {
    fn line(self, line: usize, message: String) -> Error {
        Error::Parse { path: self.name.to_string(), location: format!("line {line}"), message }
    }
    fn eof(self, message: String) -> Error {
        Error::Parse { path: self.name.to_string(), location: "end of file".to_string(), message }
    }
}

/// The `HIERARCHY` section as read so far: joint names with their lines, parents, offsets and
/// channels, in order of appearance, and the blocks still open.
#[derive(Default)]
struct Hierarchy<'a> {
    names: Vec<(String, usize)>,
    parents: Vec<Option<usize>>,
    offsets: Vec<DVec3>,
    channels: Vec<Channels>,
    seen: HashMap<&'a str, usize>,
    end_site_offsets: Vec<(usize, DVec3)>,
    stack: Vec<Block>,
}

impl<'a> Hierarchy<'a> {
    /// Reads the blocks after `HIERARCHY` up to and including the `MOTION` keyword.
    fn read(lex: &mut Lexer<'a>, at: At<'_>) -> Result<Hierarchy<'a>> {
        let mut h = Hierarchy::default();
        loop {
            let Some(tok) = lex.token() else {
                return Err(at.eof(h.unclosed()));
            };
            let line = lex.line;
            if keyword_is(tok, "MOTION") {
                match h.stack.last() {
                    None if h.names.is_empty() => {
                        return Err(at.line(line, "MOTION before any ROOT joint".into()));
                    }
                    None => return Ok(h),
                    Some(Block::Joint { index, .. }) => {
                        let j = *index;
                        return Err(
                            at.line(line, format!("MOTION inside {}: missing '}}'", describe(&h.names, j)))
                        );
                    }
                    Some(Block::EndSite { line: l, .. }) => {
                        return Err(
                            at.line(line, format!("MOTION inside the End Site at line {l}: missing '}}'"))
                        );
                    }
                }
            }
            if keyword_is(tok, "ROOT") || keyword_is(tok, "JOINT") || keyword_is(tok, "End") {
                h.open_block(lex, at, tok, line)?;
            } else {
                h.statement(lex, at, tok, line)?;
            }
        }
    }

    /// Why the file ended inside the hierarchy.
    fn unclosed(&self) -> String {
        match self.stack.last() {
            Some(Block::Joint { index, .. }) => {
                format!("{} is not closed: missing '}}'", describe(&self.names, *index))
            }
            Some(Block::EndSite { line, .. }) => {
                format!("the End Site at line {line} is not closed: missing '}}'")
            }
            None if self.names.is_empty() => "no ROOT joint".to_string(),
            None => "missing MOTION section".to_string(),
        }
    }

    /// A new joint or end site (`tok` is ROOT, JOINT or End): checks the enclosing block, then
    /// reads the name and '{'.
    fn open_block(&mut self, lex: &mut Lexer<'a>, at: At<'_>, tok: &str, line: usize) -> Result<()> {
        let err = |line: usize, message: String| at.line(line, message);
        let is_root = keyword_is(tok, "ROOT");
        let is_joint = keyword_is(tok, "JOINT");
        let is_end = keyword_is(tok, "End");
        let names = &mut self.names;
        let parent = match self.stack.last_mut() {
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
                        format!("ROOT inside {} (a child joint is a JOINT)", describe(names, j)),
                    ));
                }
                if !*offset {
                    return Err(err(
                        line,
                        format!("{} has no OFFSET before its children", describe(names, j)),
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
            if let Some(first) = self.seen.insert(label, line) {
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
            self.parents.push(parent);
            self.offsets.push(DVec3::ZERO);
            self.channels.push(Channels::default());
            Block::Joint { index: names.len() - 1, offset: false, channels: false, children: false }
        };
        if !open {
            let what =
                if is_end { format!("End Site (line {line})") } else { describe(names, names.len() - 1) };
            match lex.token() {
                Some("{") => {}
                Some(t) => {
                    return Err(err(lex.line, format!("expected '{{' to open {what}, found '{t}'")));
                }
                None => return Err(at.eof(format!("expected '{{' to open {what}"))),
            }
        }
        self.stack.push(block);
        Ok(())
    }

    /// A token inside the innermost open block: its OFFSET, its CHANNELS or its closing '}'.
    fn statement(&mut self, lex: &mut Lexer<'a>, at: At<'_>, tok: &str, line: usize) -> Result<()> {
        let err = |line: usize, message: String| at.line(line, message);
        let names = &self.names;
        let Some(top) = self.stack.last_mut() else {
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
                        return Err(err(line, format!("{} has no OFFSET", describe(names, j))));
                    }
                    self.stack.pop();
                } else if keyword_is(tok, "OFFSET") || keyword_is(tok, "CHANNELS") {
                    let is_offset = keyword_is(tok, "OFFSET");
                    let what = describe(names, j);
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
                        self.offsets[j] = parse_offset(rest, &what).map_err(|m| err(line, m))?;
                    } else {
                        self.channels[j] = parse_channels(rest, &what).map_err(|m| err(line, m))?;
                    }
                } else {
                    return Err(err(line, format!("unexpected '{tok}' in {}", describe(names, j))));
                }
            }
            Block::EndSite { line: l, parent, offset } => {
                let l = *l;
                if tok == "}" {
                    let Some(o) = *offset else {
                        return Err(err(line, format!("the End Site at line {l} has no OFFSET")));
                    };
                    self.end_site_offsets.push((*parent, o));
                    self.stack.pop();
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
        Ok(())
    }
}

/// One header line of the MOTION section (`Frames: N`, `Frame Time: t`): its line and its
/// number, the rest of the line (the number may also follow the last word without a blank).
fn header_value(lex: &mut Lexer<'_>, at: At<'_>, label: &str, words: &[&str]) -> Result<(usize, String)> {
    let mut tail = "";
    for (k, word) in words.iter().enumerate() {
        let Some(tok) = lex.token() else {
            return Err(at.eof(format!("missing '{label}' after MOTION")));
        };
        let last = k + 1 == words.len();
        let head = if last { tok.get(..word.len()).unwrap_or(tok) } else { tok };
        if !keyword_is(head, word) {
            return Err(at.line(lex.line, format!("expected '{label}', found '{tok}'")));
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
        return Err(at.line(lex.line, format!("'{label}' needs one number, found '{tail} {rest}'")));
    };
    if value.is_empty() || value.contains(is_blank) {
        return Err(at.line(lex.line, format!("'{label}' needs one number, found '{value}'")));
    }
    Ok((lex.line, value.to_string()))
}

/// The MOTION header: the frame count (checked against the limits before anything is
/// allocated for the frames) and the frame time.
fn read_motion_header(lex: &mut Lexer<'_>, at: At<'_>, n_joints: usize) -> Result<(usize, f64)> {
    let (frames_line, value) = header_value(lex, at, "Frames:", &["Frames:"])?;
    let frame_count = value
        .parse::<u64>()
        .map_err(|_| at.line(frames_line, format!("frame count '{value}' is not a whole number")))?;
    if frame_count > MAX_FRAMES {
        return Err(at.line(frames_line, format!("{frame_count} frames exceed the limit of {MAX_FRAMES}")));
    }
    if frame_count.saturating_mul(n_joints as u64) > MAX_JOINT_POSES {
        return Err(at.line(
            frames_line,
            format!(
                "{frame_count} frames of {n_joints} joints exceed the limit of {MAX_JOINT_POSES} joint poses"
            ),
        ));
    }
    let frame_count = frame_count as usize;
    let (time_line, value) = header_value(lex, at, "Frame Time:", &["Frame", "Time:"])?;
    let frame_time = value.parse::<f64>().ok().filter(|t| t.is_finite() && *t > 0.0).ok_or_else(|| {
        at.line(time_line, format!("frame time '{value}' is not a positive number of seconds"))
    })?;
    Ok((frame_count, frame_time))
}

/// The frame lines: `frame_count` poses, each from one line holding every joint's channels
/// in joint order. Returns the poses and the number of channels per frame.
fn read_frames(
    lex: &mut Lexer<'_>,
    at: At<'_>,
    text_len: usize,
    h: &Hierarchy<'_>,
    frame_count: usize,
) -> Result<(Vec<Pose>, usize)> {
    let err = |line: usize, message: String| at.line(line, message);
    let (channels, offsets) = (&h.channels, &h.offsets);
    let n_joints = h.names.len();
    // Column of each joint's first channel.
    let mut columns = Vec::with_capacity(n_joints);
    let mut n_channels = 0;
    for c in channels {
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
        frames = Vec::with_capacity(frame_count.min(text_len / (2 * n_channels) + 1));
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
            return Err(
                at.eof(format!("the file declares {frame_count} frames but holds only {}", frames.len()))
            );
        }
    }
    // Blank lines left over (frames without channels take none).
    for (i, line) in lex.lines.by_ref() {
        if let Some(tok) = line.split_ascii_whitespace().next() {
            return Err(err(
                i + 1,
                format!("unexpected '{tok}' after the last frame ({frame_count} frames)"),
            ));
        }
    }
    Ok((frames, n_channels))
}

/// Reads a BVH file from memory. `name` is used as the path in error messages and gives the
/// clip's name (its file stem).
pub fn read_bvh(bytes: &[u8], name: &str) -> Result<(Skeleton, Clip, BvhReport)> {
    let at = At { name };
    let bytes = bytes.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(bytes);
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let valid = e.valid_up_to();
        let line = bytes[..valid].iter().filter(|&&b| b == b'\n').count() + 1;
        at.line(line, format!("the file is not valid UTF-8 text (byte {valid})"))
    })?;
    let mut lex = Lexer::new(text);

    match lex.token() {
        Some(tok) if keyword_is(tok, "HIERARCHY") => {}
        Some(tok) => return Err(at.line(lex.line, format!("expected 'HIERARCHY', found '{tok}'"))),
        None => return Err(at.eof("the file is empty (expected 'HIERARCHY')".into())),
    }
    let hierarchy_line = lex.line;
    let h = Hierarchy::read(&mut lex, at)?;
    let motion_line = lex.line;
    if !lex.rest_of_line().is_empty() {
        return Err(at.line(motion_line, "unexpected text after MOTION on its line".into()));
    }
    let n_joints = h.names.len();
    let (frame_count, frame_time) = read_motion_header(&mut lex, at, n_joints)?;
    let (frames, n_channels) = read_frames(&mut lex, at, text.len(), &h, frame_count)?;

    let Hierarchy { names, parents, offsets, channels, end_site_offsets, .. } = h;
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
    let skeleton = Skeleton::new(joints).map_err(|e| at.line(hierarchy_line, e.to_string()))?;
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

#[cfg(test)]
mod tests {
    use std::time::Instant;

    use super::*;

    fn read(text: &str) -> Result<(Skeleton, Clip, BvhReport)> {
        read_bvh(text.as_bytes(), "dir/t.bvh")
    }

    fn parse_err(text: &str) -> (String, String) {
        match read(text) {
            Err(Error::Parse { path, location, message }) => {
                assert_eq!(path, "dir/t.bvh");
                (location, message)
            }
            other => panic!("expected a parse error, got {other:?}"),
        }
    }

    fn close(a: DVec3, b: DVec3) -> bool {
        (a - b).abs().max_element() < 1e-12
    }

    fn close_q(a: DQuat, b: DQuat) -> bool {
        (a - b).length() < 1e-12
    }

    const TINY: &str = "HIERARCHY
ROOT Root
{
\tOFFSET 1 2 3
\tCHANNELS 6 Yrotation Xposition Zrotation Yposition Xrotation Zposition
\tJOINT Child
\t{
\t\tOFFSET 0 2 0
\t\tCHANNELS 4 Xrotation Zrotation Yrotation Yposition
\t\tJOINT Tip
\t\t{
\t\t\tOFFSET 1 0 0
\t\t\tCHANNELS 0
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 0 0.5
\t\t\t}
\t\t}
\t}
}
ROOT Prop
{
\tOFFSET 0 0 -4
\tCHANNELS 1 Yrotation
}
MOTION
Frames: 2
Frame Time: 0.04
0 0 0 0 0 0  0 0 0 0  0
0 10 90 0 0 -1  90 90 0 3  45
";

    #[test]
    fn tiny_file_channels_in_any_order() {
        let (skel, clip, report) = read(TINY).unwrap();
        let names: Vec<&str> = skel.joints().iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["Root", "Child", "Tip", "Prop"]);
        let parents: Vec<Option<usize>> = skel.joints().iter().map(|j| j.parent).collect();
        assert_eq!(parents, [None, Some(0), Some(1), None]);
        let offsets =
            [DVec3::new(1.0, 2.0, 3.0), DVec3::new(0.0, 2.0, 0.0), DVec3::X, DVec3::new(0.0, 0.0, -4.0)];
        for (j, o) in skel.joints().iter().zip(offsets) {
            assert_eq!(j.bind, Rigid::new(DQuat::IDENTITY, o), "{}", j.name);
        }
        assert_eq!(
            report,
            BvhReport {
                joints: 4,
                end_sites: 1,
                channels: 11,
                frames: 2,
                frame_time: 0.04,
                joints_with_position_channels: 1,
                end_site_offsets: vec![(2, DVec3::new(0.0, 0.0, 0.5))],
            }
        );
        assert_eq!(clip.name, "t");
        assert_eq!(clip.frame_time, 0.04);
        assert_eq!(clip.frames.len(), 2);
        // All channels zero: bitwise the bind pose.
        assert_eq!(clip.frames[0], skel.bind_pose());

        let pose = &clip.frames[1];
        let s = std::f64::consts::FRAC_1_SQRT_2;
        // Root: Ry(0)·Rz(90)·Rx(0) = Rz(90) = (0, 0, sin 45°, cos 45°); translation
        // OFFSET + (Xposition, Yposition, Zposition) = (1, 2, 3) + (10, 0, -1).
        assert!(close_q(pose.rotations[0], DQuat::from_xyzw(0.0, 0.0, s, s)), "{:?}", pose.rotations[0]);
        assert_eq!(pose.translations[0], DVec3::new(11.0, 2.0, 2.0));
        // Child: Rx(90)·Rz(90)·Ry(0). qx = (s,0,0,s), qz = (0,0,s,s):
        // w = s·s − 0 = 1/2; v = s·(0,0,s) + s·(s,0,0) + (s,0,0)×(0,0,s) = (1/2, 0, 1/2) + (0, −1/2, 0)
        // → (x, y, z, w) = (1/2, −1/2, 1/2, 1/2). (The other order Rz·Rx would give y = +1/2.)
        assert!(close_q(pose.rotations[1], DQuat::from_xyzw(0.5, -0.5, 0.5, 0.5)), "{:?}", pose.rotations[1]);
        // Yposition 3 on a non-root joint: (0, 2, 0) + (0, 3, 0).
        assert_eq!(pose.translations[1], DVec3::new(0.0, 5.0, 0.0));
        assert_eq!(pose.rotations[2], DQuat::IDENTITY);
        assert_eq!(pose.translations[2], DVec3::X);
        // Prop: Ry(45) = (0, sin 22.5°, 0, cos 22.5°); no position channels: translation = OFFSET.
        let (s8, c8) = 22.5f64.to_radians().sin_cos();
        assert!(close_q(pose.rotations[3], DQuat::from_xyzw(0.0, s8, 0.0, c8)), "{:?}", pose.rotations[3]);
        assert_eq!(pose.translations[3], DVec3::new(0.0, 0.0, -4.0));

        // Forward kinematics. Rz(90) maps (x,y,z) → (−y,x,z); Rx(90) maps (x,y,z) → (x,−z,y).
        // Child = (11,2,2) + Rz(90)·(0,5,0) = (11,2,2) + (−5,0,0) = (6,2,2).
        // Tip = Child + Rz(90)·Rx(90)·Rz(90)·(1,0,0) = (6,2,2) + Rz(90)·Rx(90)·(0,1,0)
        //     = (6,2,2) + Rz(90)·(0,0,1) = (6,2,3).
        // End site = Tip + Rz(90)·Rx(90)·Rz(90)·(0,0,0.5) = (6,2,3) + Rz(90)·Rx(90)·(0,0,0.5)
        //          = (6,2,3) + Rz(90)·(0,−0.5,0) = (6,2,3) + (0.5,0,0) = (6.5,2,3).
        let world = skel.world(pose).unwrap();
        assert!(close(world[1].translation, DVec3::new(6.0, 2.0, 2.0)), "{:?}", world[1].translation);
        assert!(close(world[2].translation, DVec3::new(6.0, 2.0, 3.0)), "{:?}", world[2].translation);
        let (j, o) = report.end_site_offsets[0];
        assert!(close(world[j].apply(o), DVec3::new(6.5, 2.0, 3.0)), "{:?}", world[j].apply(o));
        clip.check(&skel).unwrap();
    }

    #[test]
    fn whitespace_variants_read_the_same() {
        let reference = read(TINY).unwrap();
        let frames_at = TINY.find("0 0 0 0").unwrap();
        let (head, tail) = TINY.split_at(frames_at);
        let tail = tail.replace("  ", "\t \t").replace('\n', " \n\n");
        let crlf =
            format!("\u{feff}{}{tail}\t\n \n\n", head.replace('\n', "\r\n").replace("{\r\n", "{ \t\r\n"));
        assert_eq!(read(&crlf).unwrap(), reference);
        // Lower-case keywords, `{` at the end of the JOINT line, `Frames:N` without a blank.
        let loose = TINY
            .replace("JOINT Child\n\t{", "joint Child {")
            .replace("End Site", "end site")
            .replace("Frames: 2", "Frames:2")
            .replace("Xrotation", "XROTATION");
        assert_eq!(read(&loose).unwrap(), reference);
    }

    #[test]
    fn no_frames_and_no_channels() {
        let empty = TINY.replace("Frames: 2", "Frames: 0");
        let cut = &empty[..empty.find("0 0 0 0").unwrap()];
        let (_, clip, report) = read(cut).unwrap();
        assert!(clip.frames.is_empty());
        assert_eq!(report.frames, 0);
        let (location, message) = parse_err(&empty);
        assert_eq!(location, "line 29");
        assert!(message.contains("unexpected '0' after the last frame (0 frames)"), "{message}");

        let text = "HIERARCHY\nROOT A\n{\nOFFSET 1 2 3\n}\nMOTION\nFrames: 3\nFrame Time: 1\n\n";
        let (skel, clip, report) = read(text).unwrap();
        assert_eq!(report.channels, 0);
        assert_eq!(clip.frames, vec![skel.bind_pose(); 3]);
    }

    /// A small valid file; the error cases edit it.
    const BASE: &str = "HIERARCHY
ROOT A
{
\tOFFSET 0 0 0
\tCHANNELS 3 Xposition Yposition Zposition
\tJOINT B
\t{
\t\tOFFSET 0 1 0
\t\tCHANNELS 1 Zrotation
\t\tEnd Site
\t\t{
\t\t\tOFFSET 0 1 0
\t\t}
\t}
}
MOTION
Frames: 2
Frame Time: 0.5
1 2 3 4
5 6 7 8
";

    /// BASE with line `n` (1-based) replaced by `new` (several lines allowed, or none).
    fn with_line(n: usize, new: &str) -> String {
        let mut lines: Vec<&str> = BASE.lines().collect();
        if new.is_empty() {
            lines.remove(n - 1);
        } else {
            lines[n - 1] = new;
        }
        lines.join("\n") + "\n"
    }

    #[test]
    fn malformed_files_name_the_line() {
        read(BASE).unwrap();
        let cases: Vec<(String, &str, &str)> = vec![
            (String::new(), "end of file", "the file is empty"),
            (with_line(1, "HIERARCH"), "line 1", "expected 'HIERARCHY', found 'HIERARCH'"),
            (with_line(3, ""), "line 3", "expected '{' to open joint 'A' (line 2), found 'OFFSET'"),
            (with_line(4, "\tOFFSET 0 0"), "line 4", "OFFSET of joint 'A' (line 2) needs 3 numbers, found 2"),
            (with_line(8, "\t\tOFFSET 0 1 0 7"), "line 8", "needs 3 numbers, found 4"),
            (with_line(8, "\t\tOFFSET 0 x 0"), "line 8", "invalid number 'x'"),
            (with_line(12, "\t\t\tOFFSET 0 inf 0"), "line 12", "number 'inf' is not finite"),
            (with_line(5, "\tCHANNELS 3 Xposition Yposition"), "line 5", "says 3 channels but lists 2"),
            (with_line(5, "\tCHANNELS 7 Xposition"), "line 5", "CHANNELS count '7' of joint 'A' (line 2)"),
            (with_line(9, "\t\tCHANNELS 1 Wrotation"), "line 9", "unknown channel 'Wrotation'"),
            (
                with_line(9, "\t\tCHANNELS 2 Zrotation zrotation"),
                "line 9",
                "channel Zrotation is listed twice",
            ),
            (with_line(8, ""), "line 9", "joint 'B' (line 6) has no OFFSET before its children"),
            (with_line(4, "\tBOGUS 1"), "line 4", "unexpected 'BOGUS' in joint 'A' (line 2)"),
            (with_line(10, "\t\tEnd Sight"), "line 10", "expected 'End Site', found 'End Sight'"),
            (
                with_line(11, "\t\t{ CHANNELS 0"),
                "line 11",
                "unexpected 'CHANNELS' in the End Site at line 10",
            ),
            (with_line(6, "\tJOINT A"), "line 6", "joint name 'A' is used twice (first at line 2)"),
            (with_line(6, "\tROOT B"), "line 6", "ROOT inside joint 'A' (line 2)"),
            (with_line(15, ""), "line 15", "MOTION inside joint 'A' (line 2): missing '}'"),
            (with_line(15, "}\n}"), "line 16", "unmatched '}'"),
            (BASE[..BASE.find("MOTION").unwrap()].to_string(), "end of file", "missing MOTION section"),
            (
                BASE[..BASE.find("\n\t}\n}").unwrap()].to_string(),
                "end of file",
                "joint 'B' (line 6) is not closed",
            ),
            (with_line(17, "Frames: 20000000"), "line 17", "20000000 frames exceed the limit of 10000000"),
            (with_line(17, "Frames: -1"), "line 17", "frame count '-1' is not a whole number"),
            (with_line(17, "Frame: 2"), "line 17", "expected 'Frames:', found 'Frame:'"),
            (with_line(18, "Frame Time: 0"), "line 18", "frame time '0' is not a positive number"),
            (with_line(18, "Frame Time: NaN"), "line 18", "frame time 'NaN' is not a positive number"),
            (with_line(18, ""), "line 18", "expected 'Frame Time:', found '1'"),
            (with_line(19, "1 2 3"), "line 19", "frame 0 has 3 numbers, expected 4 (one per channel)"),
            (with_line(20, "5 6 7 8 9"), "line 20", "frame 1 has 5 numbers, expected 4"),
            (with_line(20, "5 6 seven 8"), "line 20", "frame 1: invalid number 'seven'"),
            (with_line(19, "1 2 NaN 4"), "line 19", "frame 0: number 'NaN' is not finite"),
            (with_line(20, ""), "end of file", "the file declares 2 frames but holds only 1"),
            (
                with_line(20, "5 6 7 8\n\n9 10 11 12"),
                "line 22",
                "unexpected '9' after the last frame (2 frames)",
            ),
            (with_line(20, "5 6 7 8\n}"), "line 21", "unexpected '}' after the last frame"),
        ];
        for (text, location, fragment) in &cases {
            let (loc, message) = parse_err(text);
            assert_eq!((loc.as_str(), message.contains(fragment)), (*location, true), "{message}\n{text}");
        }
        // Non-UTF-8 bytes, on line 6.
        let mut bytes = BASE.as_bytes().to_vec();
        let at = BASE.find("JOINT B").unwrap() + 6;
        bytes[at] = 0xFF;
        match read_bvh(&bytes, "x.bvh") {
            Err(Error::Parse { location, message, .. }) => {
                assert_eq!(location, "line 6");
                assert!(message.contains("not valid UTF-8"), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }

    fn real_file() -> Option<Vec<u8>> {
        let dir = crate::mesh::io::test_data_dir()?;
        let path = dir.join("cmu_01_01.bvh");
        Some(std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
    }

    #[test]
    fn real_cmu_file() {
        let Some(bytes) = real_file() else { return };
        let mut times = Vec::new();
        let mut result = None;
        for _ in 0..5 {
            let start = Instant::now();
            result = Some(read_bvh(&bytes, "cmu_01_01.bvh").unwrap());
            times.push(start.elapsed());
        }
        times.sort();
        eprintln!("cmu_01_01.bvh: parse times {times:.2?}, median {:.2?}", times[2]);
        let (skel, clip, report) = result.unwrap();
        assert_eq!(report.joints, 31);
        assert_eq!(skel.len(), 31);
        assert_eq!(report.end_sites, 7);
        assert_eq!(report.channels, 96);
        assert_eq!(report.frames, 2752);
        assert_eq!(clip.frames.len(), 2752);
        assert_eq!(report.frame_time, 0.0083333);
        assert_eq!(report.joints_with_position_channels, 0);
        assert_eq!(clip.name, "cmu_01_01");
        assert_eq!(skel.joints()[0].name, "Hips");
        assert_eq!(skel.roots().collect::<Vec<_>>(), [0]);
        assert!(close(clip.frames[0].translations[0], DVec3::new(9.3722, 17.8693, -17.3198)));
        clip.check(&skel).unwrap();

        let ys: Vec<f64> = skel.bind_world().iter().map(|w| w.translation.y).collect();
        let height =
            ys.iter().copied().fold(f64::MIN, f64::max) - ys.iter().copied().fold(f64::MAX, f64::min);
        let with_ends = report.end_site_offsets.iter().map(|&(j, o)| skel.bind_world()[j].apply(o).y);
        let ys_all: Vec<f64> = ys.iter().copied().chain(with_ends).collect();
        let height_all =
            ys_all.iter().copied().fold(f64::MIN, f64::max) - ys_all.iter().copied().fold(f64::MAX, f64::min);
        let xs: Vec<f64> = skel.bind_world().iter().map(|w| w.translation.x).collect();
        let span = xs.iter().copied().fold(f64::MIN, f64::max) - xs.iter().copied().fold(f64::MAX, f64::min);
        eprintln!(
            "cmu_01_01.bvh: bind height {height:.4} (joints), {height_all:.4} (with end sites); joint x span {span:.4}"
        );
        // The README's 25.7-unit height counts the end sites (the top one is above the head
        // joint); the joints alone span 23.881.
        assert!((height_all - 25.7).abs() < 0.1, "bind height with end sites {height_all}");
        assert!((height - 23.881).abs() < 1e-3, "bind height of the joints {height}");
    }

    /// Truncating the real file anywhere fails cleanly, except inside the last number of the
    /// last frame (the frame is then complete, with a shorter last number).
    #[test]
    fn truncations_fail_without_panicking() {
        let Some(bytes) = real_file() else { return };
        let text = std::str::from_utf8(&bytes).unwrap();
        let body = text.trim_end();
        let last_token = body.rfind(is_blank).unwrap() + 1;
        let header_end = text.find("Frame Time").unwrap() + 40;
        let mut cuts: Vec<usize> = (0..header_end).step_by(7).collect();
        cuts.extend((0..200).map(|k| k * bytes.len() / 200));
        cuts.extend(last_token - 30..bytes.len());
        let mut ok = 0;
        for &cut in &cuts {
            let result = std::panic::catch_unwind(|| read_bvh(&bytes[..cut], "cut.bvh"));
            match result {
                Err(_) => panic!("panic when truncated at byte {cut}"),
                Ok(Ok(_)) => {
                    assert!(cut > last_token, "truncated at byte {cut} of {} parsed", bytes.len());
                    ok += 1;
                }
                Ok(Err(Error::Parse { .. })) => {}
                Ok(Err(e)) => panic!("truncated at byte {cut}: not a parse error: {e}"),
            }
        }
        assert!(ok >= 2, "the whole file and the file less its newline parse");
    }
}
