//! Error figures relative to the bounding-box diagonal of frame 0 (docs/DESIGN.md, "Protocols").

use serde::Serialize;

use crate::model::MeshAnimation;

#[derive(Debug, Clone, Serialize)]
pub struct ErrorReport {
    /// 100 * RMS vertex error over all frames and vertices / diagonal.
    pub rmse_pct: f64,
    /// 100 * largest vertex error / diagonal.
    pub max_pct: f64,
    /// rmse_pct of each frame compared.
    pub per_frame_rmse_pct: Vec<f64>,
    /// max_pct of each frame compared.
    pub per_frame_max_pct: Vec<f64>,
}

/// Compares `approx` with `reference` on the frames listed (all frames when `frames` is None).
/// `approx` frames are indexed like `reference`'s.
pub fn compare(reference: &MeshAnimation, approx: &MeshAnimation, frames: Option<&[usize]>) -> ErrorReport {
    let all: Vec<usize> = (0..reference.vertex_count).collect();
    compare_vertices(reference, approx, frames, &all)
}

/// `compare` on `frames` against points made a chunk of frames at a time: `approx(range)` returns
/// the points of `frames[range]`, one Vec per frame, and at most `chunk` frames of them are held at
/// once (a production cache's size is not held twice); each chunk's frames are compared in parallel.
pub fn compare_in_chunks(
    reference: &MeshAnimation,
    frames: &[usize],
    chunk: usize,
    approx: impl Fn(std::ops::Range<usize>) -> Vec<Vec<[f32; 3]>>,
) -> ErrorReport {
    use rayon::prelude::*;
    let diagonal = reference.diagonal().max(f64::MIN_POSITIVE);
    let v = reference.vertex_count;
    let mut per_frame: Vec<(f64, f64)> = Vec::with_capacity(frames.len());
    for start in (0..frames.len()).step_by(chunk.max(1)) {
        let range = start..(start + chunk.max(1)).min(frames.len());
        let points = approx(range.clone());
        assert_eq!(points.len(), range.len(), "compare_in_chunks: {} frames made for a chunk of {}", points.len(), range.len());
        per_frame.par_extend(frames[range].par_iter().zip(points.par_iter()).map(|(&f, b)| {
            reference.frame(f).iter().zip(b).fold((0.0f64, 0.0f64), |(sum, max), (p, q)| {
                let d2: f64 = (0..3).map(|k| ((p[k] - q[k]) as f64).powi(2)).sum();
                (sum + d2, max.max(d2))
            })
        }));
    }
    let total: f64 = per_frame.iter().map(|p| p.0).sum();
    let max = per_frame.iter().map(|p| p.1).fold(0.0, f64::max).sqrt();
    let count = (frames.len() * v).max(1) as f64;
    ErrorReport {
        rmse_pct: 100.0 * (total / count).sqrt() / diagonal,
        max_pct: 100.0 * max / diagonal,
        per_frame_rmse_pct: per_frame.iter().map(|p| 100.0 * (p.0 / v.max(1) as f64).sqrt() / diagonal).collect(),
        per_frame_max_pct: per_frame.iter().map(|p| 100.0 * p.1.sqrt() / diagonal).collect(),
    }
}

/// `compare` restricted to the vertices listed (a body region: the skirt, the head...), on the
/// frames listed. The scale is still the whole mesh's frame-0 diagonal, so regions add up.
pub fn compare_vertices(reference: &MeshAnimation, approx: &MeshAnimation, frames: Option<&[usize]>, vertices: &[usize]) -> ErrorReport {
    let all: Vec<usize> = (0..reference.frame_count()).collect();
    let frames = frames.unwrap_or(&all);
    let diagonal = reference.diagonal().max(f64::MIN_POSITIVE);
    let mut total = 0.0f64;
    let mut max = 0.0f64;
    let mut per_frame = Vec::with_capacity(frames.len());
    let mut per_frame_max = Vec::with_capacity(frames.len());
    for &f in frames {
        let (a, b) = (reference.frame(f), approx.frame(f));
        let mut sum = 0.0f64;
        let mut frame_max = 0.0f64;
        for &v in vertices {
            let d2 = squared_distance(&a[v], &b[v]);
            sum += d2;
            frame_max = frame_max.max(d2.sqrt());
        }
        total += sum;
        max = max.max(frame_max);
        per_frame.push(100.0 * (sum / vertices.len().max(1) as f64).sqrt() / diagonal);
        per_frame_max.push(100.0 * frame_max / diagonal);
    }
    let count = (frames.len() * vertices.len()).max(1) as f64;
    ErrorReport {
        rmse_pct: 100.0 * (total / count).sqrt() / diagonal,
        max_pct: 100.0 * max / diagonal,
        per_frame_rmse_pct: per_frame,
        per_frame_max_pct: per_frame_max,
    }
}

fn squared_distance(a: &[f32; 3], b: &[f32; 3]) -> f64 {
    (0..3).map(|k| ((a[k] - b[k]) as f64).powi(2)).sum()
}

/// Each vertex's error at frame `frame` of `approx` against `reference`, in percent of the
/// diagonal: the per-vertex figures behind `compare`'s per-frame ones.
pub fn vertex_errors_pct(reference: &MeshAnimation, approx: &MeshAnimation, frame: usize) -> Vec<f64> {
    let diagonal = reference.diagonal().max(f64::MIN_POSITIVE);
    reference.frame(frame).iter().zip(approx.frame(frame)).map(|(a, b)| 100.0 * squared_distance(a, b).sqrt() / diagonal).collect()
}
