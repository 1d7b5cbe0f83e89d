//! OBJ sequences: one Wavefront OBJ per frame, in a folder or matched by a glob.
//!
//! Frames are ordered by the last number in each file name (frame_2 before frame_10), and the
//! first frame's number is the animation's start frame. Faces come from the first frame; later
//! frames contribute only their `v` lines, and must have as many as the first. OBJ stores no frame
//! rate: 30 fps unless the caller says otherwise (`--fps`, applied by `formats::read`).

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::formats::{atomic, check_read, DEFAULT_FPS};
use crate::model::{MeshAnimation, Topology};

/// Reads the frames of a folder or glob, sorted by the number in the file name.
pub fn read_sequence(path: &Path) -> Result<MeshAnimation> {
    let files = sequence_files(path)?;
    let first = parse_obj(&files[0].1, true)?;
    let vertex_count = first.positions.len();
    // Later frames are independent files: parse them in parallel, report the first failure in frame order.
    let rest: Vec<Result<ParsedObj>> = files[1..].par_iter().map(|(_, file)| parse_obj(file, false)).collect();
    let mut positions = Vec::with_capacity(vertex_count * files.len());
    positions.extend_from_slice(&first.positions);
    let mut changed_faces = None;
    for ((_, file), frame) in files[1..].iter().zip(rest) {
        let frame = frame?;
        if changed_faces.is_none() && frame.face_hash != first.face_hash && parse_obj(file, true)?.topology != first.topology {
            changed_faces = Some(file.clone());
        }
        let frame = frame.positions;
        if frame.len() != vertex_count {
            return Err(Error::format(
                file,
                None,
                format!(
                    "has {} vertices but the first frame, {}, has {vertex_count}",
                    frame.len(),
                    files[0].1.display()
                ),
            ));
        }
        positions.extend_from_slice(&frame);
    }
    let warnings = changed_faces
        .map(|file| format!("{}: its faces differ from the first frame's ({}): the sequence is read with the first frame's faces (a topology that changes over time is not carried)", file.display(), files[0].1.display()))
        .into_iter()
        .collect();
    let anim = MeshAnimation {
        topology: first.topology,
        warnings,
        positions,
        vertex_count,
        fps: DEFAULT_FPS,
        start_frame: files[0].0 as f64,
        up_axis: None,
        meters_per_unit: None,
        name: sequence_name(path, &files[0].1),
        ..MeshAnimation::default()
    };
    check_read(&anim, path)?;
    Ok(anim)
}

/// Reads one OBJ file: positions and faces (an empty topology when it has no faces).
pub fn read_mesh(path: &Path) -> Result<(Vec<[f32; 3]>, Topology)> {
    let mesh = parse_obj(path, true)?;
    let topology = mesh.topology.unwrap_or_default();
    topology.check(mesh.positions.len(), &path.display().to_string())?;
    Ok((mesh.positions, topology))
}

/// The faces of the mesh `mesh`, given as `--topology` for the points-only cache `cache`, whose
/// frames hold `vertex_count` points.
pub fn topology_for_cache(mesh: &Path, cache: &Path, vertex_count: usize) -> Result<Topology> {
    let ext = crate::formats::extension(mesh);
    if ext != "obj" {
        return Err(Error::usage(format!("--topology {}: expected a Wavefront .obj mesh", mesh.display())));
    }
    let (positions, topology) = read_mesh(mesh)?;
    if positions.len() != vertex_count {
        return Err(Error::invalid(
            cache.display().to_string(),
            format!(
                "has {vertex_count} points per frame but the topology mesh {} has {} vertices",
                mesh.display(),
                positions.len()
            ),
        ));
    }
    if topology.face_count() == 0 {
        return Err(Error::invalid(mesh.display().to_string(), "the topology mesh has no faces"));
    }
    Ok(topology)
}

/// Writes one OBJ per frame into the folder `path`, named `frame_<number>.obj` with the numbers
/// zero-padded and counting from the start frame (from 0 when that is not a whole non-negative
/// number). Faces are kept as n-gons; coordinates are printed in the shortest form that reads back
/// to the same float32. An existing folder is replaced only if it holds nothing but files named as
/// this writer names its frames (an earlier bake's: `is_written_frame`); any other file there, an
/// OBJ of other name included, is refused by name before anything is written.
pub fn write_sequence(anim: &MeshAnimation, path: &Path) -> Result<()> {
    anim.check()?;
    let text = path.to_string_lossy();
    if text.contains('*') || text.contains('?') {
        return Err(Error::usage(format!("{}: an OBJ sequence is written to a folder, not a glob", path.display())));
    }
    if crate::formats::extension(path) == "obj" {
        return Err(Error::usage(format!(
            "{}: an OBJ sequence is written to a folder; give a folder name without .obj",
            path.display()
        )));
    }
    let first = if anim.start_frame >= 0.0 && anim.start_frame.fract() == 0.0 && anim.start_frame < 1e15 {
        anim.start_frame as u64
    } else {
        0
    };
    let frames = anim.frame_count();
    let last = first + frames as u64 - 1;
    let width = last.to_string().len().max(MIN_FRAME_DIGITS);
    let faces = face_block(anim.topology.as_ref());
    let bar = crate::progress::bar(frames as u64, "write obj");
    atomic::write_dir_atomic(path, &is_written_frame, |dir| {
        let written: Vec<Result<()>> = (0..frames)
            .into_par_iter()
            .map(|f| {
                let file = dir.join(format!("{FRAME_PREFIX}{:0width$}.obj", first + f as u64));
                let mut text = Vec::with_capacity(anim.vertex_count * 36 + faces.len() + 64);
                let _ = writeln!(text, "# skelcache: frame {} of {} ({} vertices)", f + 1, frames, anim.vertex_count);
                for p in anim.frame(f) {
                    // Display prints the shortest decimal that parses back to the same f32.
                    let _ = writeln!(text, "v {} {} {}", p[0], p[1], p[2]);
                }
                text.extend_from_slice(&faces);
                fs::write(&file, &text).map_err(|e| Error::io(&file, e))?;
                bar.inc(1);
                Ok(())
            })
            .collect();
        written.into_iter().collect::<Result<Vec<()>>>().map(|_| ())
    })?;
    bar.finish_and_clear();
    Ok(())
}

const FRAME_PREFIX: &str = "frame_";
const MIN_FRAME_DIGITS: usize = 4;

/// Whether `file` is named as `write_sequence` names a frame: `frame_`, at least four digits, `.obj`.
fn is_written_frame(file: &Path) -> bool {
    let Some(name) = file.file_name().and_then(|n| n.to_str()) else { return false };
    name.strip_prefix(FRAME_PREFIX)
        .and_then(|rest| rest.strip_suffix(".obj"))
        .is_some_and(|digits| digits.len() >= MIN_FRAME_DIGITS && digits.bytes().all(|b| b.is_ascii_digit()))
}

/// The `f` lines shared by every frame, 1-based as OBJ wants.
fn face_block(topology: Option<&Topology>) -> Vec<u8> {
    let mut text = Vec::new();
    if let Some(topology) = topology {
        for face in topology.faces() {
            text.push(b'f');
            for &i in face {
                let _ = write!(text, " {}", i as u64 + 1);
            }
            text.push(b'\n');
        }
    }
    text
}

fn is_obj(path: &Path) -> bool {
    crate::formats::extension(path) == "obj"
}

/// The files of a sequence with their frame numbers, in frame order.
fn sequence_files(path: &Path) -> Result<Vec<(i64, PathBuf)>> {
    let text = path.to_string_lossy().into_owned();
    let mut files: Vec<PathBuf> = Vec::new();
    if text.contains('*') || text.contains('?') {
        let matches = glob::glob(&text).map_err(|e| Error::usage(format!("{text}: bad glob pattern: {e}")))?;
        for entry in matches {
            let file = entry.map_err(|e| Error::io(e.path(), std::io::Error::other(e.to_string())))?;
            if file.is_file() && is_obj(&file) {
                files.push(file);
            }
        }
        if files.is_empty() {
            return Err(Error::usage(format!("{text}: no .obj files match this pattern")));
        }
    } else if path.is_dir() {
        for entry in fs::read_dir(path).map_err(|e| Error::io(path, e))? {
            let file = entry.map_err(|e| Error::io(path, e))?.path();
            if file.is_file() && is_obj(&file) {
                files.push(file);
            }
        }
        if files.is_empty() {
            return Err(Error::usage(format!("{}: the folder holds no .obj files", path.display())));
        }
    } else if path.is_file() {
        files.push(path.to_path_buf());
    } else {
        return Err(Error::io(path, std::io::Error::new(std::io::ErrorKind::NotFound, "no such file or folder")));
    }
    let mut numbered = Vec::with_capacity(files.len());
    for file in files {
        match frame_number(&file) {
            Some(n) => numbered.push((n, file)),
            None if numbered.is_empty() && file == path => numbered.push((0, file)),
            None => {
                return Err(Error::usage(format!(
                    "{}: no frame number in the file name, so its place in the sequence is unknown",
                    file.display()
                )))
            }
        }
    }
    numbered.sort();
    for pair in numbered.windows(2) {
        if pair[0].0 == pair[1].0 {
            return Err(Error::usage(format!(
                "{} and {} have the same frame number {}",
                pair[0].1.display(),
                pair[1].1.display(),
                pair[0].0
            )));
        }
    }
    // Frames are read one per time step: a gap would shift every later frame earlier in time.
    // A constant step (every other frame rendered) is a sequence; a changing one is a hole.
    if let [first, second, ..] = numbered.as_slice() {
        let step = second.0 - first.0;
        if let Some(pair) = numbered.windows(2).find(|p| p[1].0 - p[0].0 != step) {
            return Err(Error::usage(format!(
                "{}: the frame numbers step by {step} up to {} ({}), then by {} to {} ({}): a frame is missing, and every later frame would shift in time; fill the gap or read the parts separately",
                sequence_name(path, &first.1),
                pair[0].0,
                pair[0].1.display(),
                pair[1].0 - pair[0].0,
                pair[1].0,
                pair[1].1.display()
            )));
        }
    }
    Ok(numbered)
}

/// The last run of digits in the file's stem: `walk_v2_0010.obj` is frame 10. A '-' right before
/// the digits is a minus sign at the stem's start or after a separator (`f_-001.obj` is frame -1,
/// as Houdini names frames before 0) and a separator after a name (`walk-0010.obj` is frame 10).
fn frame_number(path: &Path) -> Option<i64> {
    let stem = path.file_stem()?.to_string_lossy();
    let bytes = stem.as_bytes();
    let end = bytes.iter().rposition(|b| b.is_ascii_digit())? + 1;
    let start = bytes[..end].iter().rposition(|b| !b.is_ascii_digit()).map_or(0, |i| i + 1);
    let value: i64 = stem[start..end].parse().ok()?;
    let signed = start >= 1 && bytes[start - 1] == b'-' && (start == 1 || matches!(bytes[start - 2], b'_' | b'.' | b'-'));
    Some(if signed { -value } else { value })
}

fn sequence_name(path: &Path, first: &Path) -> String {
    let folder = if path.is_dir() { Some(path) } else { first.parent() };
    folder
        .and_then(|d| d.file_name())
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "obj-sequence".to_string())
}

struct ParsedObj {
    positions: Vec<[f32; 3]>,
    topology: Option<Topology>,
    /// A hash of the f lines' bytes, in order (`hash_line`).
    face_hash: u64,
}

/// Parses `v` lines (x y z; a w or vertex colours after them are ignored) and, when `faces`, `f`
/// lines in the v, v/vt, v/vt/vn and v//vn forms with 1-based or negative (relative) indices.
/// Every other statement is ignored. Errors name the line and its byte offset.
fn parse_obj(path: &Path, faces: bool) -> Result<ParsedObj> {
    let bytes = fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut positions: Vec<[f32; 3]> = Vec::new();
    let mut counts: Vec<u32> = Vec::new();
    let mut indices: Vec<u32> = Vec::new();
    // Line of each face, to name it if it refers to a vertex defined nowhere in the file.
    let mut face_lines: Vec<(usize, u64)> = Vec::new();
    let mut offset = 0u64;
    let mut face_hash = 0u64;
    for (number, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line_start = offset;
        offset += raw.len() as u64 + 1;
        let line = trim(raw);
        let at = |message: String| Error::format(path, Some(line_start), format!("line {}: {message}", number + 1));
        if line.len() < 2 || !line[1].is_ascii_whitespace() {
            continue;
        }
        match line[0] {
            b'v' => {
                let mut tokens = line[2..].split(|b| b.is_ascii_whitespace()).filter(|t| !t.is_empty());
                let mut p = [0f32; 3];
                for (k, c) in p.iter_mut().enumerate() {
                    let token = tokens.next().ok_or_else(|| at(format!("vertex has {k} coordinates, 3 are needed")))?;
                    *c = parse_f32(token).ok_or_else(|| {
                        at(format!("vertex coordinate {:?} is not a number", String::from_utf8_lossy(token)))
                    })?;
                }
                positions.push(p);
            }
            // A frame read for its points only still says whether its faces are the first
            // frame's: the f lines' bytes are hashed, and parsed only if the hash differs.
            b'f' if !faces => face_hash = hash_line(face_hash, line),
            b'f' => {
                face_hash = hash_line(face_hash, line);
                let before = indices.len();
                for token in line[2..].split(|b| b.is_ascii_whitespace()).filter(|t| !t.is_empty()) {
                    let vertex = token.split(|&b| b == b'/').next().unwrap_or(token);
                    let value: i64 = std::str::from_utf8(vertex)
                        .ok()
                        .and_then(|s| s.parse().ok())
                        .ok_or_else(|| at(format!("face index {:?} is not an integer", String::from_utf8_lossy(token))))?;
                    let index = if value > 0 {
                        value - 1
                    } else if value < 0 {
                        // Relative to the vertices defined so far: -1 is the last one.
                        positions.len() as i64 + value
                    } else {
                        -1
                    };
                    if index < 0 || index > u32::MAX as i64 {
                        return Err(at(format!(
                            "face index {value} refers to no vertex ({} are defined above it)",
                            positions.len()
                        )));
                    }
                    indices.push(index as u32);
                }
                let n = indices.len() - before;
                if n < 3 {
                    return Err(at(format!("face has {n} vertices, a face needs at least 3")));
                }
                counts.push(n as u32);
                face_lines.push((number + 1, line_start));
            }
            _ => {}
        }
    }
    let topology = if counts.is_empty() {
        None
    } else {
        // Positive indices may point forward; check them against the whole file.
        let mut start = 0usize;
        for (face, &n) in counts.iter().enumerate() {
            let end = start + n as usize;
            if let Some(&i) = indices[start..end].iter().find(|&&i| i as usize >= positions.len()) {
                let (line, at) = face_lines[face];
                return Err(Error::format(
                    path,
                    Some(at),
                    format!("line {line}: face index {} refers to no vertex (the file has {})", i as u64 + 1, positions.len()),
                ));
            }
            start = end;
        }
        Some(Topology { face_vertex_counts: counts, face_vertex_indices: indices })
    };
    Ok(ParsedObj { positions, topology, face_hash })
}

/// `hash` extended by one line, eight bytes per multiply: cheap beside parsing the vertices.
fn hash_line(hash: u64, line: &[u8]) -> u64 {
    const K: u64 = 0x9e37_79b9_7f4a_7c15;
    let mut chunks = line.chunks_exact(8);
    let mut h = (hash ^ line.len() as u64).wrapping_mul(K);
    for chunk in &mut chunks {
        h = (h ^ u64::from_le_bytes(chunk.try_into().expect("8 bytes"))).wrapping_mul(K).rotate_left(29);
    }
    let mut tail = [0u8; 8];
    tail[..chunks.remainder().len()].copy_from_slice(chunks.remainder());
    (h ^ u64::from_le_bytes(tail)).wrapping_mul(K)
}

fn trim(line: &[u8]) -> &[u8] {
    let start = line.iter().position(|b| !b.is_ascii_whitespace()).unwrap_or(line.len());
    let end = line.iter().rposition(|b| !b.is_ascii_whitespace()).map_or(start, |i| i + 1);
    &line[start..end]
}

/// A float32 coordinate; "nan" and "inf" are parsed (and later reported by frame and vertex).
fn parse_f32(token: &[u8]) -> Option<f32> {
    std::str::from_utf8(token).ok()?.parse().ok()
}
