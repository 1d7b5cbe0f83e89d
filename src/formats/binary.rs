//! Bounds-checked reading of the binary point caches (PC2, MDD). Every failure names the file and
//! the byte offset, and no size taken from a header is trusted before it is compared with the file.

use std::path::Path;

use crate::error::{Error, Result};

/// Byte order of a cache format.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Endian {
    Little,
    Big,
}

/// A cursor over a whole file's bytes that reports where it ran out.
pub(crate) struct ByteReader<'a> {
    path: &'a Path,
    bytes: &'a [u8],
    pos: usize,
    endian: Endian,
}

impl<'a> ByteReader<'a> {
    pub(crate) fn new(path: &'a Path, bytes: &'a [u8], endian: Endian) -> Self {
        ByteReader { path, bytes, pos: 0, endian }
    }

    pub(crate) fn position(&self) -> u64 {
        self.pos as u64
    }

    /// The next `n` bytes; `what` says what they were meant to hold when the file is too short.
    pub(crate) fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        let left = self.bytes.len() - self.pos;
        if n > left {
            return Err(Error::format(
                self.path,
                Some(self.pos as u64),
                format!("truncated: {what} needs {n} bytes but the file ends after {left} more"),
            ));
        }
        let slice = &self.bytes[self.pos..self.pos + n];
        self.pos += n;
        Ok(slice)
    }

    fn word(&mut self, what: &str) -> Result<[u8; 4]> {
        let b = self.take(4, what)?;
        Ok([b[0], b[1], b[2], b[3]])
    }

    pub(crate) fn i32(&mut self, what: &str) -> Result<i32> {
        let w = self.word(what)?;
        Ok(match self.endian {
            Endian::Little => i32::from_le_bytes(w),
            Endian::Big => i32::from_be_bytes(w),
        })
    }

    pub(crate) fn f32(&mut self, what: &str) -> Result<f32> {
        let w = self.word(what)?;
        Ok(match self.endian {
            Endian::Little => f32::from_le_bytes(w),
            Endian::Big => f32::from_be_bytes(w),
        })
    }
}

/// The first `n` bytes of `file` (fewer when it is shorter): a header, read without the rest.
pub(crate) fn read_head(path: &Path, file: &mut std::fs::File, n: usize) -> Result<Vec<u8>> {
    use std::io::Read;
    let mut head = Vec::with_capacity(n);
    file.by_ref().take(n as u64).read_to_end(&mut head).map_err(|e| Error::io(path, e))?;
    Ok(head)
}

/// Reads `count` packed xyz float32 triples from `file`'s current position in chunks of a few
/// megabytes, decoding as it goes: the points are the only copy of the data in memory (reading the
/// whole file first held a production cache twice).
pub(crate) fn read_points(path: &Path, file: &mut std::fs::File, count: usize, endian: Endian) -> Result<Vec<[f32; 3]>> {
    use std::io::Read;
    const CHUNK_POINTS: usize = 1 << 20;
    let mut points = Vec::with_capacity(count);
    let mut buffer = vec![0u8; 12 * CHUNK_POINTS.min(count)];
    let mut left = count;
    while left > 0 {
        let n = left.min(CHUNK_POINTS);
        let offset = (count - left) as u64 * 12;
        file.read_exact(&mut buffer[..12 * n]).map_err(|e| Error::format(path, None, format!("reading the samples after {offset} bytes of them: {e}")))?;
        decode_points(&buffer[..12 * n], endian, &mut points);
        left -= n;
    }
    Ok(points)
}

/// Reads frames `frames` (increasing) of `points` packed xyz float32 triples each, the frames
/// stored one after the other from byte `start` of `file`: a few frames of a large cache without
/// reading the others.
pub(crate) fn read_frames(path: &Path, file: &mut std::fs::File, start: u64, points: usize, frames: &[usize], endian: Endian) -> Result<Vec<[f32; 3]>> {
    use std::io::{Seek, SeekFrom};
    let mut out = Vec::with_capacity(frames.len() * points);
    for &f in frames {
        file.seek(SeekFrom::Start(start + (f * points * 12) as u64)).map_err(|e| Error::io(path, e))?;
        let frame = read_points(path, file, points, endian)?;
        // Named by the file's frame here: the animation of the frames read numbers them from 0.
        if let Some(v) = frame.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            return Err(Error::invalid(path.display().to_string(), format!("frame {f}, vertex {v} has a non-finite position {:?}", frame[v])));
        }
        out.extend(frame);
    }
    Ok(out)
}

/// At most `most` (2 or more) of `count` frames, evenly spaced, the first and the last included
/// (all of them when there are no more than `most`).
pub(crate) fn spaced_frames(count: usize, most: usize) -> Vec<usize> {
    let most = most.max(2);
    if count <= most {
        return (0..count).collect();
    }
    let mut frames: Vec<usize> = (0..most).map(|i| i * (count - 1) / (most - 1)).collect();
    frames.dedup();
    frames
}

/// Decodes packed xyz float32 triples.
pub(crate) fn decode_points(bytes: &[u8], endian: Endian, out: &mut Vec<[f32; 3]>) {
    let word = |b: &[u8]| {
        let w = [b[0], b[1], b[2], b[3]];
        match endian {
            Endian::Little => f32::from_le_bytes(w),
            Endian::Big => f32::from_be_bytes(w),
        }
    };
    out.extend(bytes.chunks_exact(12).map(|p| [word(&p[0..4]), word(&p[4..8]), word(&p[8..12])]));
}

/// Encodes xyz triples as packed float32, appending to `out`.
pub(crate) fn encode_points(points: &[[f32; 3]], endian: Endian, out: &mut Vec<u8>) {
    out.reserve(points.len() * 12);
    for p in points {
        for c in p {
            out.extend_from_slice(&match endian {
                Endian::Little => c.to_le_bytes(),
                Endian::Big => c.to_be_bytes(),
            });
        }
    }
}

/// A count read from a header as a usize, refusing negative values.
pub(crate) fn header_count(path: &Path, value: i32, offset: u64, what: &str) -> Result<usize> {
    usize::try_from(value)
        .map_err(|_| Error::format(path, Some(offset), format!("corrupt header: {what} is {value}, a negative count")))
}
