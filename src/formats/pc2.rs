//! PC2 point caches (3ds Max Point Cache 2, also Blender's and Houdini's): little-endian,
//!
//! ```text
//! char[12] "POINTCACHE2\0", int32 version (1), int32 points, float32 start frame,
//! float32 sample rate, int32 samples, then samples x points x 3 float32.
//! ```
//!
//! The "sample rate" is, as in 3ds Max and Blender, the step between samples in scene frames
//! (1.0 = one sample per frame, 0.5 = two). PC2 therefore stores no frames per second: the scene
//! rate is taken from `--fps` (30 by default) and the samples run at `scene fps / step`.
//! PC2 has no faces; a mesh given with `--topology` supplies them.

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};
use crate::formats::binary::{encode_points, header_count, read_frames, read_head, read_points, spaced_frames, ByteReader, Endian};
use crate::formats::{atomic, check_read, obj, DEFAULT_FPS};
use crate::model::MeshAnimation;

const SIGNATURE: &[u8; 12] = b"POINTCACHE2\0";
const HEADER_BYTES: usize = 32;

/// Reads a PC2 cache at the default scene rate (30 fps).
pub fn read(path: &Path, topology: Option<&Path>) -> Result<MeshAnimation> {
    read_at_rate(path, topology, DEFAULT_FPS)
}

/// Reads a PC2 cache whose frames are at `scene_fps`; the result's `fps` is the rate of the samples
/// (`scene_fps / step`) and its `start_frame` the first sample's time in those samples.
pub fn read_at_rate(path: &Path, topology: Option<&Path>, scene_fps: f64) -> Result<MeshAnimation> {
    Ok(read_frames_at_rate(path, topology, scene_fps, None)?.0)
}

/// `read_at_rate` of the samples `spaced_frames(samples, most)` only (every sample with None);
/// returns them as an animation of those samples, with the file's sample count.
pub fn read_frames_at_rate(path: &Path, topology: Option<&Path>, scene_fps: f64, most: Option<usize>) -> Result<(MeshAnimation, usize)> {
    // The header first; the samples are then decoded straight from the file.
    let mut handle = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let file_bytes = handle.metadata().map_err(|e| Error::io(path, e))?.len();
    let header = read_head(path, &mut handle, HEADER_BYTES)?;
    let mut r = ByteReader::new(path, &header, Endian::Little);
    let signature = r.take(12, "the PC2 signature")?;
    if signature != SIGNATURE {
        return Err(Error::format(
            path,
            Some(0),
            format!("not a PC2 file: it starts with {:?}, not \"POINTCACHE2\\0\"", String::from_utf8_lossy(signature)),
        ));
    }
    let version = r.i32("the version")?;
    if version != 1 {
        return Err(Error::format(path, Some(12), format!("unsupported PC2 version {version} (only version 1 exists)")));
    }
    let points = header_count(path, r.i32("the point count")?, 16, "the point count")?;
    let start = r.f32("the start frame")?;
    let step = r.f32("the sample rate")?;
    let samples = header_count(path, r.i32("the sample count")?, 28, "the sample count")?;
    if !start.is_finite() {
        return Err(Error::format(path, Some(20), format!("corrupt header: start frame is {start}")));
    }
    if !(step.is_finite() && step > 0.0) {
        return Err(Error::format(path, Some(24), format!("corrupt header: sample rate is {step}, not a positive step")));
    }
    if points == 0 {
        return Err(Error::format(path, Some(16), "the header says the cache has 0 points"));
    }
    // Compare the claimed size with the real one before allocating anything for it.
    let data = (samples as u128) * (points as u128) * 12;
    let file = file_bytes as u128;
    let expected = HEADER_BYTES as u128 + data;
    if expected > file {
        let sample_bytes = points as u128 * 12;
        let whole = (file - HEADER_BYTES as u128) / sample_bytes;
        return Err(Error::format(
            path,
            Some(file_bytes),
            format!(
                "truncated or corrupt: the header claims {samples} samples of {points} points ({expected} bytes) but the file has {file} bytes, {whole} whole samples"
            ),
        ));
    }
    if expected < file {
        return Err(Error::format(
            path,
            Some(expected as u64),
            format!("corrupt: {} bytes after the last of the header's {samples} samples", file - expected),
        ));
    }
    let positions = match most {
        None => read_points(path, &mut handle, samples * points, Endian::Little)?,
        Some(most) => read_frames(path, &mut handle, HEADER_BYTES as u64, points, &spaced_frames(samples, most), Endian::Little)?,
    };
    let topology = match topology {
        Some(mesh) => Some(obj::topology_for_cache(mesh, path, points)?),
        None => None,
    };
    let anim = MeshAnimation {
        topology,
        positions,
        vertex_count: points,
        fps: scene_fps / step as f64,
        start_frame: start as f64 / step as f64,
        up_axis: None,
        meters_per_unit: None,
        name: stem(path),
        ..MeshAnimation::default()
    };
    check_read(&anim, path)?;
    Ok((anim, samples))
}

/// Writes `anim` as PC2 with one sample per scene frame (step 1), so the scene rate a reader assumes
/// is the animation's own `fps`; the start frame is `anim.start_frame`.
pub fn write(anim: &MeshAnimation, path: &Path) -> Result<()> {
    anim.check()?;
    let points = count_i32(anim.vertex_count, "points")?;
    let samples = count_i32(anim.frame_count(), "samples")?;
    atomic::write_file_atomic(path, |w| {
        let mut header = Vec::with_capacity(HEADER_BYTES);
        header.extend_from_slice(SIGNATURE);
        header.extend_from_slice(&1i32.to_le_bytes());
        header.extend_from_slice(&points.to_le_bytes());
        header.extend_from_slice(&(anim.start_frame as f32).to_le_bytes());
        header.extend_from_slice(&1.0f32.to_le_bytes());
        header.extend_from_slice(&samples.to_le_bytes());
        w.write_all(&header).map_err(|e| Error::io(path, e))?;
        let mut buffer = Vec::with_capacity(anim.vertex_count * 12);
        for frame in anim.frames() {
            buffer.clear();
            encode_points(frame, Endian::Little, &mut buffer);
            w.write_all(&buffer).map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}

pub(crate) fn count_i32(n: usize, what: &str) -> Result<i32> {
    i32::try_from(n).map_err(|_| Error::usage(format!("{n} {what} do not fit the format's 32-bit count")))
}

pub(crate) fn stem(path: &Path) -> String {
    path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| path.display().to_string())
}
