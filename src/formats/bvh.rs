//! BVH (Biovision hierarchy): the skeleton of a motion-capture file. Joints and their hierarchy,
//! rest pose from the OFFSETs (BVH's rest pose has every channel at zero, so a joint's bind transform
//! is the sum of the offsets down to it, with no rotation). The MOTION section is not needed here.

use std::path::Path;

use nalgebra::{Matrix4, Vector3};

use crate::error::{Error, Result};
use crate::model::Skeleton;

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

pub fn read_skeleton(path: &Path) -> Result<Skeleton> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let text = String::from_utf8_lossy(&bytes);
    parse_skeleton(&text, path)
}

/// Parses the HIERARCHY section of BVH text; `path` names the file in errors.
pub fn parse_skeleton(text: &str, path: &Path) -> Result<Skeleton> {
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
                if let Some(Some(j)) = stack.last() {
                    world[*j] = parents[*j].map_or(offset, |p| world[p] + offset);
                }
                i += 4;
            }
            "CHANNELS" => {
                let n = toks
                    .get(i + 1)
                    .and_then(|t| t.1.parse::<usize>().ok())
                    .filter(|&n| n <= 6)
                    .ok_or_else(|| err(i + 1, "CHANNELS needs a count from 0 to 6".into()))?;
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
    Ok(skeleton)
}
