//! MDD point caches (LightWave, also Blender's and Max's): big-endian,
//!
//! ```text
//! int32 frames, int32 points, float32 times[frames] (seconds), then frames x points x 3 float32.
//! ```
//!
//! Blender's exporter writes one more frame than the header counts: the mesh's rest pose, before
//! the first counted frame. The number of stored frames is therefore derived from the file size;
//! when it is the header's count plus one, the first stored frame is taken as that rest pose, kept
//! apart in [`MddRead::rest`] and left out of the animation, so the animation's frames line up with
//! the header's times. Any other disagreement between header and size is an error.
//! MDD has no faces; a mesh given with `--topology` supplies them.

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};
use crate::formats::binary::{encode_points, header_count, read_frames, read_head, read_points, spaced_frames, ByteReader, Endian};
use crate::formats::pc2::{count_i32, stem};
use crate::formats::{atomic, check_read, obj, DEFAULT_FPS};
use crate::model::MeshAnimation;

/// What an MDD file holds beyond the animation.
#[derive(Debug, Clone)]
pub struct MddRead {
    pub animation: MeshAnimation,
    /// The uncounted rest frame some exporters put before the first counted frame.
    pub rest: Option<Vec<[f32; 3]>>,
    /// True when the file's times were all equal and the rate came from `fallback_fps`.
    pub rate_assumed: bool,
    /// The header's frame count (the animation's, unless only some frames were read).
    pub file_frames: usize,
}

/// Reads an MDD cache; the frame rate comes from its times (30 fps if they are all equal).
pub fn read(path: &Path, topology: Option<&Path>) -> Result<MeshAnimation> {
    Ok(read_full(path, topology, DEFAULT_FPS)?.animation)
}

/// Reads an MDD cache and its rest frame, if any. The rate is derived from the times, which must
/// be evenly spaced; files whose times are all equal (some exporters write zeros) get `fallback_fps`.
pub fn read_full(path: &Path, topology: Option<&Path>, fallback_fps: f64) -> Result<MddRead> {
    read_frames_full(path, topology, fallback_fps, None)
}

/// `read_full` of the frames `spaced_frames(frames, most)` only (every frame with None): the
/// animation holds those frames, at the rate and start of the whole file.
pub fn read_frames_full(path: &Path, topology: Option<&Path>, fallback_fps: f64, most: Option<usize>) -> Result<MddRead> {
    // The header and the frame times first; the frames are then decoded straight from the file.
    let mut handle = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let file_bytes = handle.metadata().map_err(|e| Error::io(path, e))?.len();
    let counts = read_head(path, &mut handle, 8)?;
    let mut r = ByteReader::new(path, &counts, Endian::Big);
    let frames = header_count(path, r.i32("the frame count")?, 0, "the frame count")?;
    let points = header_count(path, r.i32("the point count")?, 4, "the point count")?;
    if points == 0 {
        return Err(Error::format(path, Some(4), "the header says the cache has 0 points"));
    }
    // Sizes from the header are compared with the file before anything is allocated for them.
    let file = file_bytes as u128;
    let times_end = 8 + 4 * frames as u128;
    let frame_bytes = 12 * points as u128;
    if times_end + frames as u128 * frame_bytes > file {
        let whole = file.saturating_sub(times_end) / frame_bytes;
        return Err(Error::format(
            path,
            Some(file_bytes),
            format!(
                "truncated or corrupt: the header claims {frames} frames of {points} points ({} bytes) but the file has {file} bytes, {whole} whole frames",
                times_end + frames as u128 * frame_bytes
            ),
        ));
    }
    // The times fit in the file (checked above); read them with their offsets in the file.
    let mut head = counts.clone();
    head.extend(read_head(path, &mut handle, 4 * frames)?);
    let mut r = ByteReader::new(path, &head, Endian::Big);
    r.take(8, "the header")?;
    let mut times = Vec::with_capacity(frames);
    for f in 0..frames {
        let at = r.position();
        let t = r.f32("a frame time")?;
        if !t.is_finite() {
            return Err(Error::format(path, Some(at), format!("corrupt: the time of frame {f} is {t}")));
        }
        times.push(t);
    }
    let data = file - times_end;
    let stored = data / frame_bytes;
    if !data.is_multiple_of(frame_bytes) {
        let starts = times_end + stored * frame_bytes;
        return Err(Error::format(
            path,
            Some(file_bytes),
            format!("truncated or corrupt: the file ends inside stored frame {stored}, which starts at byte {starts}"),
        ));
    }
    let has_rest = if stored == frames as u128 {
        false
    } else if stored == frames as u128 + 1 {
        true
    } else {
        let extra_at = times_end + (frames as u128 + 1) * frame_bytes;
        return Err(Error::format(
            path,
            Some(extra_at as u64),
            format!(
                "corrupt: the file stores {stored} frames for the header's {frames}, more than the one uncounted rest frame exporters add"
            ),
        ));
    };
    let rest = if has_rest { Some(read_points(path, &mut handle, points, Endian::Big)?) } else { None };
    let positions = match most {
        None => read_points(path, &mut handle, frames * points, Endian::Big)?,
        Some(most) => {
            let first = (times_end + if has_rest { frame_bytes } else { 0 }) as u64;
            read_frames(path, &mut handle, first, points, &spaced_frames(frames, most), Endian::Big)?
        }
    };

    let (fps, start_frame, rate_assumed) = rate_of_times(path, &times, fallback_fps)?;
    let topology = match topology {
        Some(mesh) => Some(obj::topology_for_cache(mesh, path, points)?),
        None => None,
    };
    let animation = MeshAnimation {
        topology,
        positions,
        vertex_count: points,
        fps,
        start_frame,
        up_axis: None,
        meters_per_unit: None,
        name: stem(path),
        ..MeshAnimation::default()
    };
    check_read(&animation, path)?;
    Ok(MddRead { animation, rest, rate_assumed, file_frames: frames })
}

/// Frame rate and start frame from sample times in seconds. The times are float32, so the rate is
/// snapped to a whole (or NTSC x/1.001) rate, and the start to a whole frame, when they are within
/// what float32 rounding of the times can explain.
fn rate_of_times(path: &Path, times: &[f32], fallback_fps: f64) -> Result<(f64, f64, bool)> {
    let n = times.len();
    if n < 2 || times.iter().all(|&t| t == times[0]) {
        return Ok((fallback_fps, 0.0, true));
    }
    let (t0, t1) = (times[0] as f64, times[n - 1] as f64);
    let span = t1 - t0;
    let step = span / (n - 1) as f64;
    let rounding = f64::from(f32::EPSILON) * (t0.abs().max(t1.abs()));
    for (f, &t) in times.iter().enumerate() {
        let ideal = t0 + step * f as f64;
        if step <= 0.0 || (t as f64 - ideal).abs() > 0.01 * step + rounding {
            return Err(Error::format(
                path,
                Some(8 + 4 * f as u64),
                format!("frame {f} is at {t} s, off the even spacing of {step} s the other times give (times must increase evenly)"),
            ));
        }
    }
    let mut fps = 1.0 / step;
    let relative = 2.0 * rounding / span;
    for candidate in [fps.round(), (fps * 1.001).round() * 1000.0 / 1001.0] {
        if candidate > 0.0 && ((fps - candidate) / candidate).abs() <= relative {
            fps = candidate;
            break;
        }
    }
    let mut start = t0 * fps;
    if (start - start.round()).abs() <= 2.0 * f64::from(f32::EPSILON) * t0.abs() * fps + 1e-9 {
        start = start.round();
    }
    Ok((fps, start, false))
}

/// Writes `anim` as MDD: times `time_code(f) / fps` seconds, no rest frame (the LightWave layout).
pub fn write(anim: &MeshAnimation, path: &Path) -> Result<()> {
    anim.check()?;
    let frames = count_i32(anim.frame_count(), "frames")?;
    let points = count_i32(anim.vertex_count, "points")?;
    atomic::write_file_atomic(path, |w| {
        let mut header = Vec::with_capacity(8 + 4 * anim.frame_count());
        header.extend_from_slice(&frames.to_be_bytes());
        header.extend_from_slice(&points.to_be_bytes());
        for f in 0..anim.frame_count() {
            header.extend_from_slice(&((anim.time_code(f) / anim.fps) as f32).to_be_bytes());
        }
        w.write_all(&header).map_err(|e| Error::io(path, e))?;
        let mut buffer = Vec::with_capacity(anim.vertex_count * 12);
        for frame in anim.frames() {
            buffer.clear();
            encode_points(frame, Endian::Big, &mut buffer);
            w.write_all(&buffer).map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}
