//! Clips: the animations, their key times and tracks.

use super::*;

pub(super) fn clip_name(animation: &gltf::Animation) -> String {
    match animation.name() {
        Some(name) if !name.is_empty() => name.to_string(),
        _ => format!("animation_{}", animation.index()),
    }
}

pub(super) fn read_times(path: &Path, buffers: &[Vec<u8>], channel: &gltf::animation::Channel) -> Result<Vec<f64>> {
    let input = channel.sampler().input();
    let what = format!("clip '{}' channel {} input", clip_name(&channel.animation()), channel.index());
    expect_accessor(path, &input, Dimensions::Scalar, &[DataType::F32], &what)?;
    let reader = channel.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
    Ok(reader.read_inputs().ok_or_else(|| missing(path, what))?.map(|t| t as f64).collect())
}

/// Every clip with its duration (first to last key over all its channels).
pub(super) fn clip_list(path: &Path, document: &gltf::Document, buffers: &[Vec<u8>]) -> Result<Vec<GltfClip>> {
    let mut clips = Vec::new();
    for animation in document.animations() {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for channel in animation.channels() {
            for t in read_times(path, buffers, &channel)? {
                lo = lo.min(t);
                hi = hi.max(t);
            }
        }
        let duration = if hi >= lo { hi - lo } else { 0.0 };
        clips.push(GltfClip { name: clip_name(&animation), duration });
    }
    Ok(clips)
}

/// The sampled tracks of one clip, by target node.
pub(super) struct ClipTracks {
    pub(super) translation: HashMap<usize, KeyTrack>,
    pub(super) rotation: HashMap<usize, KeyTrack>,
    pub(super) scale: HashMap<usize, KeyTrack>,
    pub(super) weights: HashMap<usize, KeyTrack>,
}

impl ClipTracks {
    pub(super) fn read(path: &Path, animation: &gltf::Animation, buffers: &[Vec<u8>]) -> Result<ClipTracks> {
        let mut tracks =
            ClipTracks { translation: HashMap::new(), rotation: HashMap::new(), scale: HashMap::new(), weights: HashMap::new() };
        let clip = clip_name(animation);
        for channel in animation.channels() {
            let what = format!("clip '{clip}' channel {}", channel.index());
            let node = channel.target().node();
            let times = read_times(path, buffers, &channel)?;
            let interpolation = match channel.sampler().interpolation() {
                gltf::animation::Interpolation::Step => Interpolation::Step,
                gltf::animation::Interpolation::Linear => Interpolation::Linear,
                gltf::animation::Interpolation::CubicSpline => Interpolation::CubicSpline,
            };
            let output = channel.sampler().output();
            let property = channel.target().property();
            let (dims, types): (Dimensions, &[DataType]) = match property {
                Property::Translation | Property::Scale => (Dimensions::Vec3, &[DataType::F32]),
                Property::Rotation => (Dimensions::Vec4, &[DataType::F32, DataType::I8, DataType::U8, DataType::I16, DataType::U16]),
                Property::MorphTargetWeights => {
                    (Dimensions::Scalar, &[DataType::F32, DataType::I8, DataType::U8, DataType::I16, DataType::U16])
                }
            };
            expect_accessor(path, &output, dims, types, &format!("{what} output"))?;
            let reader = channel.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
            let outputs = reader.read_outputs().ok_or_else(|| missing(path, format!("{what} output")))?;
            let (values, width): (Vec<f64>, usize) = match outputs {
                ReadOutputs::Translations(it) => (it.flatten().map(f64::from).collect(), 3),
                ReadOutputs::Scales(it) => (it.flatten().map(f64::from).collect(), 3),
                ReadOutputs::Rotations(it) => (it.into_f32().flatten().map(f64::from).collect(), 4),
                ReadOutputs::MorphTargetWeights(it) => {
                    let values: Vec<f64> = it.into_f32().map(f64::from).collect();
                    let per_key = if interpolation == Interpolation::CubicSpline { 3 } else { 1 };
                    let width = values.len() / (times.len() * per_key).max(1);
                    let Some(mesh) = node.mesh() else {
                        // Weights on a node without a mesh animate nothing.
                        continue;
                    };
                    let targets = mesh.primitives().map(|p| p.morph_targets().len()).max().unwrap_or(0);
                    if width != targets {
                        return Err(Error::format(
                            path,
                            None,
                            format!("{what}: animates {width} morph weights but node {}'s mesh has {targets} targets", node.index()),
                        ));
                    }
                    (values, width)
                }
            };
            let track =
                KeyTrack::new(times, values, width, interpolation).map_err(|m| Error::format(path, None, format!("{what}: {m}")))?;
            let map = match property {
                Property::Translation => &mut tracks.translation,
                Property::Rotation => &mut tracks.rotation,
                Property::Scale => &mut tracks.scale,
                Property::MorphTargetWeights => &mut tracks.weights,
            };
            map.insert(node.index(), track);
        }
        Ok(tracks)
    }

    pub(super) fn all(&self) -> impl Iterator<Item = &KeyTrack> {
        self.translation.values().chain(self.rotation.values()).chain(self.scale.values()).chain(self.weights.values())
    }

    /// First and last key time over every channel; (0, 0) for a clip without channels.
    pub(super) fn time_range(&self) -> (f64, f64) {
        let lo = self.all().map(|t| t.first_time()).fold(f64::INFINITY, f64::min);
        let hi = self.all().map(|t| t.last_time()).fold(f64::NEG_INFINITY, f64::max);
        if lo.is_finite() && hi.is_finite() {
            (lo, hi)
        } else {
            (0.0, 0.0)
        }
    }

    pub(super) fn animates_transform(&self, node: usize) -> bool {
        self.translation.contains_key(&node) || self.rotation.contains_key(&node) || self.scale.contains_key(&node)
    }
}
