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

/// Reads a whole file; caches are read in one go because every point is needed anyway.
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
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
