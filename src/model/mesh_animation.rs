//! `MeshAnimation`: a point cache. Topology once, positions per frame, timing and units when known.

use crate::error::{Error, Result};
use crate::model::Topology;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum UpAxis {
    Y,
    Z,
}

/// A named run of vertices inside the concatenated animation (one mesh of a multi-mesh character,
/// one glTF primitive, one USD prim), so writers can split the points back into their sources.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshPiece {
    pub name: String,
    pub first_vertex: usize,
    pub vertex_count: usize,
}

/// The scene an animation was read from (a USD stage, a rig stage): the file and the prim its meshes
/// sit under, so that writers put the meshes back at their paths with everything that is not points.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SourceAsset {
    /// The composed stage (its root layer).
    pub file: std::path::PathBuf,
    /// Path of the asset's root prim: the meshes' positions are in its space.
    pub root: String,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct MeshAnimation {
    /// Faces as given; `None` for formats without topology (PC2, MDD) read without `--topology`.
    pub topology: Option<Topology>,
    /// Positions of every frame, frame after frame: `positions[f * vertex_count + v]`.
    pub positions: Vec<[f32; 3]>,
    pub vertex_count: usize,
    /// Frames per second of the samples.
    pub fps: f64,
    /// Time of the first sample, in frames (time codes at `fps`).
    pub start_frame: f64,
    pub up_axis: Option<UpAxis>,
    pub meters_per_unit: Option<f64>,
    /// The animation's name (file stem, clip name, prim name).
    pub name: String,
    /// The meshes that were concatenated into this one; empty when there was a single mesh.
    pub pieces: Vec<MeshPiece>,
    /// Time code of every frame, when the samples are not one per time code from `start_frame`
    /// (a stage sampled every 10 codes, sub-frame samples for motion blur); None otherwise.
    pub sample_times: Option<Vec<f64>>,
    /// Playback rate in frames per second, when the file states one apart from its time codes'
    /// rate `fps` (USD's framesPerSecond beside timeCodesPerSecond).
    pub frames_per_second: Option<f64>,
    /// The scene the meshes came from, when a writer can put them back into it.
    pub source: Option<SourceAsset>,
    /// What the reader could not carry (a dropped attribute, a prim it skipped), one line each.
    pub warnings: Vec<String>,
    /// UVs and materials per piece, for writers that carry them (.glb).
    pub render: Option<crate::model::RenderData>,
}

impl MeshAnimation {
    /// An animation from frames that each hold `vertex_count` positions; checks every invariant.
    pub fn new(
        name: impl Into<String>,
        topology: Option<Topology>,
        frames: Vec<Vec<[f32; 3]>>,
        fps: f64,
        start_frame: f64,
    ) -> Result<Self> {
        let name = name.into();
        let vertex_count = frames.first().map_or(0, |f| f.len());
        for (f, frame) in frames.iter().enumerate() {
            if frame.len() != vertex_count {
                return Err(Error::invalid(
                    &name,
                    format!("frame {f} has {} vertices but frame 0 has {vertex_count}", frame.len()),
                ));
            }
        }
        Self::from_flat(name, topology, frames.concat(), vertex_count, fps, start_frame)
    }

    /// An animation from `positions` holding its frames one after the other, `vertex_count` each;
    /// checks every invariant.
    pub fn from_flat(
        name: impl Into<String>,
        topology: Option<Topology>,
        positions: Vec<[f32; 3]>,
        vertex_count: usize,
        fps: f64,
        start_frame: f64,
    ) -> Result<Self> {
        let anim = MeshAnimation {
            topology,
            positions,
            vertex_count,
            fps,
            start_frame,
            up_axis: None,
            meters_per_unit: None,
            name: name.into(),
            ..MeshAnimation::default()
        };
        anim.check()?;
        Ok(anim)
    }

    pub fn frame_count(&self) -> usize {
        if self.vertex_count == 0 {
            0
        } else {
            self.positions.len() / self.vertex_count
        }
    }

    /// The time code of frame `f`.
    pub fn time_code(&self, f: usize) -> f64 {
        sample_time(self.sample_times.as_deref(), self.start_frame, f)
    }

    /// Every frame's time code.
    pub fn time_codes(&self) -> Vec<f64> {
        (0..self.frame_count()).map(|f| self.time_code(f)).collect()
    }

    pub fn frame(&self, f: usize) -> &[[f32; 3]] {
        &self.positions[f * self.vertex_count..(f + 1) * self.vertex_count]
    }

    pub fn frame_mut(&mut self, f: usize) -> &mut [[f32; 3]] {
        let v = self.vertex_count;
        &mut self.positions[f * v..(f + 1) * v]
    }

    pub fn frames(&self) -> impl ExactSizeIterator<Item = &[[f32; 3]]> {
        self.positions.chunks_exact(self.vertex_count.max(1))
    }

    /// Axis-aligned bounds of one frame: (min, max).
    pub fn frame_bounds(&self, f: usize) -> ([f32; 3], [f32; 3]) {
        bounds_of(self.frame(f))
    }

    /// Axis-aligned bounds over all frames.
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        bounds_of(&self.positions)
    }

    /// Diagonal of frame 0's bounding box: the scale every error figure is relative to.
    pub fn diagonal(&self) -> f64 {
        let (lo, hi) = self.frame_bounds(0);
        (0..3).map(|k| ((hi[k] - lo[k]) as f64).powi(2)).sum::<f64>().sqrt()
    }

    /// The checks every reader and writer runs: a frame at least, a vertex on every frame, no NaN
    /// or infinity (reported by frame and vertex), and a topology that fits the vertex count.
    pub fn check(&self) -> Result<()> {
        if self.vertex_count == 0 {
            return Err(Error::invalid(&self.name, "the animation has no vertices"));
        }
        if self.positions.len() % self.vertex_count != 0 {
            return Err(Error::invalid(&self.name, "positions are not a whole number of frames"));
        }
        if self.frame_count() == 0 {
            return Err(Error::invalid(&self.name, "the animation has no frames"));
        }
        if let Some(i) = self.positions.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
            let (f, v) = (i / self.vertex_count, i % self.vertex_count);
            return Err(Error::invalid(
                &self.name,
                format!("frame {f}, vertex {v} has a non-finite position {:?}", self.positions[i]),
            ));
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(Error::invalid(&self.name, format!("frame rate {} is not a positive number", self.fps)));
        }
        if let Some(topology) = &self.topology {
            topology.check(self.vertex_count, &self.name)?;
        }
        match &self.sample_times {
            Some(times) => check_sample_times(times, self.frame_count(), &self.name)?,
            // Time codes start, start + 1, ...: a double tells whole numbers apart up to 2^53.
            None if !(self.start_frame.abs() + self.frame_count() as f64 <= 2f64.powi(53)) => {
                return Err(Error::invalid(
                    &self.name,
                    format!("start frame {}: time codes this large cannot tell its {} frames apart", self.start_frame, self.frame_count()),
                ));
            }
            None => {}
        }
        Ok(())
    }

    /// Refuses an animation whose first frame has no extent (every point at one place): every
    /// error figure is a fraction of that frame's diagonal.
    pub fn check_extent(&self) -> Result<()> {
        if self.diagonal() > 0.0 {
            return Ok(());
        }
        Err(Error::invalid(&self.name, "degenerate mesh: frame 0's points all lie at one place: its bounding box, the scale of every error figure, has no size"))
    }
}

/// The time code of frame `f`: `times[f]` when the samples have their own times, else `start + f`.
pub fn sample_time(times: Option<&[f64]>, start: f64, f: usize) -> f64 {
    match times {
        Some(times) => times[f],
        None => start + f as f64,
    }
}

/// Sample times, or None when they are exactly one per time code from their first (the default).
pub fn irregular_times(times: &[f64]) -> Option<Vec<f64>> {
    let first = *times.first()?;
    let regular = times.iter().enumerate().all(|(f, &t)| (t - (first + f as f64)).abs() <= 1e-9 * t.abs().max(1.0));
    (!regular).then(|| times.to_vec())
}

/// Refuses sample times that are not one per frame, finite and increasing.
pub fn check_sample_times(times: &[f64], frames: usize, what: &str) -> Result<()> {
    if times.len() != frames {
        return Err(Error::invalid(what, format!("{} sample times for {frames} frames", times.len())));
    }
    if let Some(f) = times.iter().position(|t| !t.is_finite()) {
        return Err(Error::invalid(what, format!("frame {f}'s time code {} is not finite", times[f])));
    }
    if let Some(f) = times.windows(2).position(|w| w[1] <= w[0]) {
        return Err(Error::invalid(what, format!("time codes must increase: frame {} is at {} after {}", f + 1, times[f + 1], times[f])));
    }
    Ok(())
}

/// Axis-aligned bounds of `points`: (min, max).
pub fn bounds_of(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    // Plain comparisons rather than f32::min/max: they compile to vector min/max (f32::min's NaN
    // rule does not), and a NaN point is refused long before bounds are asked for.
    for p in points {
        for k in 0..3 {
            lo[k] = if p[k] < lo[k] { p[k] } else { lo[k] };
            hi[k] = if p[k] > hi[k] { p[k] } else { hi[k] };
        }
    }
    (lo, hi)
}

/// Refuses a frame list that names a frame beyond `count` or a frame twice, or is empty; `what`
/// names the animation or rig in the message. One check, one error kind (invalid data) for every
/// stage that takes frame lists.
pub fn check_frames(frames: &[usize], count: usize, what: &str) -> Result<()> {
    if frames.is_empty() {
        return Err(Error::invalid(what, "no frames given"));
    }
    if let Some(&f) = frames.iter().find(|&&f| f >= count) {
        return Err(Error::invalid(what, format!("frame {f} requested but there are {count} frames")));
    }
    let mut sorted = frames.to_vec();
    sorted.sort_unstable();
    if let Some(w) = sorted.windows(2).find(|w| w[0] == w[1]) {
        return Err(Error::invalid(what, format!("frame {} is listed twice", w[0])));
    }
    Ok(())
}
