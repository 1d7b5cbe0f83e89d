//! BVH (Biovision hierarchy): the skeleton of a motion-capture file. Joints and their hierarchy,
//! rest pose from the OFFSETs (BVH's rest pose has every channel at zero, so a joint's bind transform
//! is the sum of the offsets down to it, with no rotation). `read_skeleton` reads the HIERARCHY
//! only; `read_motion` also reads every joint's CHANNELS and the MOTION section's frames.

use std::path::Path;

use nalgebra::{Matrix4, Rotation3, Vector3};

use crate::error::{Error, Result};
use crate::model::{Skeleton, Transform};

/// Whitespace-separated tokens with their byte offsets, up to a line that starts with MOTION:
/// only the HIERARCHY is read, and a long capture's MOTION section is most of the file (its
/// tokens took 12 times its size).
fn tokens(text: &str) -> Vec<(usize, &str)> {
    let mut out = Vec::new();
    let mut start = None;
    // No token yet on the current line; whether the token being read began its line.
    let (mut at_line_start, mut token_starts_line) = (true, false);
    // A newline after the end closes the last token.
    for (i, c) in text.char_indices().chain(std::iter::once((text.len(), '\n'))) {
        if c.is_whitespace() {
            if let Some(s) = start.take() {
                out.push((s, &text[s..i]));
                if token_starts_line && &text[s..i] == "MOTION" {
                    break;
                }
            }
            if c == '\n' {
                at_line_start = true;
            }
        } else if start.is_none() {
            start = Some(i);
            token_starts_line = at_line_start;
            at_line_start = false;
        }
    }
    out
}

/// The file's text (invalid UTF-8 replaced: BVH is ASCII, a stray byte in a name must not refuse it).
fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    // Valid UTF-8 moves the buffer into the String; only a file with a stray byte is copied.
    Ok(String::from_utf8(bytes).unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned()))
}

pub fn read_skeleton(path: &Path) -> Result<Skeleton> {
    parse_skeleton(&read_text(path)?, path)
}

/// Parses the HIERARCHY section of BVH text; `path` names the file in errors.
pub fn parse_skeleton(text: &str, path: &Path) -> Result<Skeleton> {
    Ok(parse_hierarchy(text, path)?.skeleton)
}

/// What the HIERARCHY section holds beyond the skeleton.
struct Hierarchy {
    skeleton: Skeleton,
    /// Each joint's channel names, in file order, with the byte offset of its CHANNELS keyword.
    channels: Vec<(usize, Vec<String>)>,
    /// Each joint's offset from its parent (the root's from the origin).
    offsets: Vec<Vector3<f64>>,
    /// The offset of each joint's first End Site, if it has one.
    end_sites: Vec<Option<Vector3<f64>>>,
    /// Byte offset of the MOTION keyword, if the file has one.
    motion_at: Option<usize>,
}

fn parse_hierarchy(text: &str, path: &Path) -> Result<Hierarchy> {
    let toks = tokens(text);
    let err = |i: usize, msg: String| {
        let offset = toks.get(i).map(|t| t.0 as u64).or(Some(text.len() as u64));
        Error::format(path, offset, msg)
    };
    let mut i = 0;
    if toks.first().map(|t| t.1) != Some("HIERARCHY") {
        return Err(err(0, "not a BVH file: it does not start with HIERARCHY".into()));
    }
    i += 1;
    let mut names = Vec::new();
    let mut parents: Vec<Option<usize>> = Vec::new();
    let mut world: Vec<Vector3<f64>> = Vec::new();
    let mut offsets: Vec<Vector3<f64>> = Vec::new();
    let mut end_sites: Vec<Option<Vector3<f64>>> = Vec::new();
    let mut channels: Vec<(usize, Vec<String>)> = Vec::new();
    // Stack of open blocks: Some(joint) for a joint, None for an End Site.
    let mut stack: Vec<Option<usize>> = Vec::new();
    let number = |i: usize| -> Result<f64> {
        let (_, t) = toks.get(i).ok_or_else(|| err(i, "the file ends inside OFFSET".into()))?;
        t.parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| err(i, format!("expected a number, found {t:?}")))
    };
    loop {
        let Some(&(_, t)) = toks.get(i) else {
            return Err(err(i, "the file ends inside the HIERARCHY section".into()));
        };
        match t {
            "ROOT" | "JOINT" => {
                if t == "ROOT" && !stack.is_empty() {
                    return Err(err(i, "ROOT inside another joint".into()));
                }
                if t == "JOINT" && stack.last().copied().flatten().is_none() {
                    return Err(err(i, "JOINT outside a joint".into()));
                }
                let name = toks.get(i + 1).map(|t| t.1.to_string()).ok_or_else(|| err(i + 1, "joint without a name".into()))?;
                if toks.get(i + 2).map(|t| t.1) != Some("{") {
                    return Err(err(i + 2, format!("expected {{ after joint {name}")));
                }
                parents.push(stack.last().copied().flatten());
                names.push(name);
                world.push(Vector3::zeros());
                offsets.push(Vector3::zeros());
                end_sites.push(None);
                channels.push((toks[i].0, Vec::new()));
                stack.push(Some(names.len() - 1));
                i += 3;
            }
            "End" => {
                if toks.get(i + 1).map(|t| t.1) != Some("Site") || toks.get(i + 2).map(|t| t.1) != Some("{") {
                    return Err(err(i, "expected End Site {".into()));
                }
                stack.push(None);
                i += 3;
            }
            "OFFSET" => {
                let offset = Vector3::new(number(i + 1)?, number(i + 2)?, number(i + 3)?);
                match stack.last() {
                    Some(Some(j)) => {
                        world[*j] = parents[*j].map_or(offset, |p| world[p] + offset);
                        offsets[*j] = offset;
                    }
                    // An End Site: the offset of the joint that holds it.
                    Some(None) => {
                        if let Some(Some(j)) = stack.iter().rev().nth(1) {
                            end_sites[*j].get_or_insert(offset);
                        }
                    }
                    None => {}
                }
                i += 4;
            }
            "CHANNELS" => {
                let n = toks
                    .get(i + 1)
                    .and_then(|t| t.1.parse::<usize>().ok())
                    .filter(|&n| n <= 6)
                    .ok_or_else(|| err(i + 1, "CHANNELS needs a count from 0 to 6".into()))?;
                if let Some(Some(j)) = stack.last() {
                    channels[*j] = (toks[i].0, toks.iter().skip(i + 2).take(n).map(|t| t.1.to_string()).collect());
                }
                i += 2 + n;
            }
            "}" => {
                if stack.pop().is_none() {
                    return Err(err(i, "unbalanced }".into()));
                }
                i += 1;
                if stack.is_empty() {
                    match toks.get(i).map(|t| t.1) {
                        Some("ROOT") => continue,
                        _ => break,
                    }
                }
            }
            other => return Err(err(i, format!("unexpected {other:?} in the hierarchy"))),
        }
    }
    if names.is_empty() {
        return Err(err(i, "the hierarchy has no joints".into()));
    }
    let skeleton = Skeleton { joint_names: names, parents, bind_transforms: world.iter().map(Matrix4::new_translation).collect() };
    skeleton.check()?;
    let motion_at = toks.get(i).filter(|t| t.1 == "MOTION").map(|t| t.0);
    Ok(Hierarchy { skeleton, channels, offsets, end_sites, motion_at })
}

/// One animated degree of freedom of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    Position(usize),
    /// Rotation about axis 0, 1 or 2 (X, Y, Z), in degrees.
    Rotation(usize),
}

/// A whole BVH file: the skeleton, its channels and the sampled motion.
#[derive(Debug, Clone)]
pub struct BvhMotion {
    /// Joints, parents and rest pose (bind transforms are translations: BVH's rest has no rotation).
    pub skeleton: Skeleton,
    /// Offset of each joint from its parent (the root's from the origin), file units.
    pub offsets: Vec<Vector3<f64>>,
    /// Each joint's first End Site offset, if any.
    pub end_sites: Vec<Option<Vector3<f64>>>,
    /// Each joint's channels in file order.
    pub channels: Vec<Vec<Channel>>,
    /// Seconds between frames.
    pub frame_time: f64,
    /// `frames x channel_count` values, frame-major, joints in file order.
    pub values: Vec<f64>,
}

impl BvhMotion {
    pub fn channel_count(&self) -> usize {
        self.channels.iter().map(Vec::len).sum()
    }

    pub fn frame_count(&self) -> usize {
        self.values.len() / self.channel_count().max(1)
    }

    /// World transforms of every joint on frame `f` (file units): a joint's local transform is
    /// its offset plus its position channels, then its rotation channels applied in file order
    /// (R = R_first * R_second * R_third).
    pub fn world_transforms(&self, f: usize) -> Vec<Transform> {
        let count = self.channel_count();
        let mut values = self.values[f * count..(f + 1) * count].iter();
        let mut world: Vec<Transform> = Vec::with_capacity(self.channels.len());
        for (j, channels) in self.channels.iter().enumerate() {
            let mut position = self.offsets[j];
            let mut rotation = Rotation3::identity();
            for (channel, &value) in channels.iter().zip(&mut values) {
                match *channel {
                    Channel::Position(axis) => position[axis] += value,
                    Channel::Rotation(axis) => {
                        rotation *= Rotation3::from_axis_angle(&Vector3::ith_axis(axis), value.to_radians())
                    }
                }
            }
            let local = Matrix4::new_translation(&position) * rotation.to_homogeneous();
            world.push(match self.skeleton.parents[j] {
                Some(p) => world[p] * local,
                None => local,
            });
        }
        world
    }
}

pub fn read_motion(path: &Path) -> Result<BvhMotion> {
    parse_motion(&read_text(path)?, path)
}

/// Parses a whole BVH text, HIERARCHY and MOTION; `path` names the file in errors.
pub fn parse_motion(text: &str, path: &Path) -> Result<BvhMotion> {
    let hierarchy = parse_hierarchy(text, path)?;
    let mut channels = Vec::with_capacity(hierarchy.channels.len());
    for (j, (at, names)) in hierarchy.channels.iter().enumerate() {
        let parsed = names
            .iter()
            .map(|name| {
                let axis = match name.as_bytes().first() {
                    Some(b'X' | b'x') => 0,
                    Some(b'Y' | b'y') => 1,
                    Some(b'Z' | b'z') => 2,
                    _ => usize::MAX,
                };
                match (axis, name.get(1..).unwrap_or("").to_ascii_lowercase().as_str()) {
                    (0..=2, "position") => Ok(Channel::Position(axis)),
                    (0..=2, "rotation") => Ok(Channel::Rotation(axis)),
                    _ => Err(Error::format(
                        path,
                        Some(*at as u64),
                        format!("joint {}: unknown channel {name:?} (expected Xposition ... Zrotation)", hierarchy.skeleton.joint_names[j]),
                    )),
                }
            })
            .collect::<Result<Vec<_>>>()?;
        channels.push(parsed);
    }
    let motion_at = hierarchy.motion_at.ok_or_else(|| Error::format(path, Some(text.len() as u64), "the file has no MOTION section"))?;
    // The MOTION section: "Frames: N", "Frame Time: T", then N frames of every channel's value.
    let mut words = text[motion_at..]
        .split_ascii_whitespace()
        .map(|w| (w.as_ptr() as usize - text.as_ptr() as usize, w));
    words.next();
    let mut expect = |keys: &[&str]| -> Result<(usize, &str)> {
        for key in keys {
            match words.next() {
                Some((_, w)) if w == *key => {}
                other => {
                    let at = other.map_or(text.len(), |w| w.0);
                    return Err(Error::format(path, Some(at as u64), format!("expected \"{}\" after MOTION", keys.join(" "))));
                }
            }
        }
        words.next().ok_or_else(|| Error::format(path, Some(text.len() as u64), format!("the file ends after \"{}\"", keys.join(" "))))
    };
    let (at, frames) = expect(&["Frames:"])?;
    let frames: usize = frames.parse().map_err(|_| Error::format(path, Some(at as u64), format!("Frames: expects a count, found {frames:?}")))?;
    let (at, time) = expect(&["Frame", "Time:"])?;
    let frame_time: f64 = time
        .parse()
        .ok()
        .filter(|t: &f64| t.is_finite() && *t > 0.0)
        .ok_or_else(|| Error::format(path, Some(at as u64), format!("Frame Time: expects a positive number of seconds, found {time:?}")))?;
    let count: usize = channels.iter().map(Vec::len).sum();
    if count == 0 {
        return Err(Error::format(path, Some(motion_at as u64), "the hierarchy has no channels to animate"));
    }
    let mut values = Vec::with_capacity(frames.saturating_mul(count).min(1 << 26));
    for f in 0..frames {
        for _ in 0..count {
            let Some((at, w)) = words.next() else {
                return Err(Error::format(
                    path,
                    Some(text.len() as u64),
                    format!("the file ends in frame {f} of the {frames} its header announces ({count} values a frame)"),
                ));
            };
            let value = w
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| Error::format(path, Some(at as u64), format!("frame {f}: expected a number, found {w:?}")))?;
            values.push(value);
        }
    }
    // Values past the announced frames: a header edited or written wrong, or files joined. Which
    // count is right cannot be told from the file, and a clip cut at the header's count would be
    // converted without a word (issue 33), so the file is refused with both counts.
    if let Some((at, _)) = words.next() {
        let extra = 1 + words.count();
        let whole = if extra % count == 0 { format!("{} more frames", extra / count) } else { format!("{:.1} more frames", extra as f64 / count as f64) };
        return Err(Error::format(
            path,
            Some(at as u64),
            format!("the header says Frames: {frames} but the MOTION section holds {extra} more values ({whole} of {count} values); correct the header's count"),
        ));
    }
    Ok(BvhMotion { skeleton: hierarchy.skeleton, offsets: hierarchy.offsets, end_sites: hierarchy.end_sites, channels, frame_time, values })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A BVH of `joints` joints each nested in the previous one, with `frames` frames of zeros
    /// after a header announcing `announced`.
    pub(crate) fn nested(joints: usize, announced: usize, frames: usize) -> String {
        let mut text = String::from("HIERARCHY\nROOT j0\n{\nOFFSET 0 0 0\nCHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n");
        for j in 1..joints {
            text.push_str(&format!("JOINT j{j}\n{{\nOFFSET 0 1 0\nCHANNELS 3 Zrotation Xrotation Yrotation\n"));
        }
        text.push_str("End Site\n{\nOFFSET 0 1 0\n}\n");
        text.push_str(&"}\n".repeat(joints));
        text.push_str(&format!("MOTION\nFrames: {announced}\nFrame Time: 0.0333333\n"));
        let frame = vec!["0"; 6 + 3 * (joints - 1)].join(" ");
        for _ in 0..frames {
            text.push_str(&frame);
            text.push('\n');
        }
        text
    }

    /// A header that announces fewer frames than the file holds: the clip is not cut short at the
    /// header's count without a word; the error names the file and both counts.
    #[test]
    fn a_header_announcing_fewer_frames_than_held_is_refused_with_both_counts() {
        let path = Path::new("short_header.bvh");
        let text = nested(3, 2, 5);
        let err = parse_motion(&text, path).expect_err("three frames past the header's count").to_string();
        assert!(err.starts_with("short_header.bvh: ") && err.contains("Frames: 2") && err.contains("3 more frames"), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert_eq!(parse_motion(&nested(3, 5, 5), path).expect("the counts agree").frame_count(), 5);
        // Values past the last frame that are not a whole frame are refused too.
        let ragged = nested(3, 5, 5) + "1 2\n";
        assert!(parse_motion(&ragged, path).expect_err("two values more").to_string().contains("2 more values"));
    }

    /// 100,000 joints nested one in the other: the hierarchy is read with a stack of its own, not
    /// by recursion (no stack overflow); refusing so large a skeleton is the caller's
    /// (`Skeleton::check_size`).
    #[test]
    fn a_hundred_thousand_nested_joints_parse_without_recursion() {
        let text = nested(100_000, 1, 1);
        let skeleton = parse_skeleton(&text, Path::new("deep.bvh")).expect("parses");
        assert_eq!((skeleton.joint_count(), skeleton.depth()), (100_000, 100_000));
    }
}
