//! `RigStage`: what a rig stage in USD holds, in the core's terms: the rig (with its joint motion
//! over the stage's frames), the mesh topology, timing and units, and the detail layer (basis as
//! blend shapes, their weights per frame, the trained detail model).

// The detail layer names the detail model's kind, features and space by the detail module's own
// enums: the one place below `flow` where `model` looks up at `detail`.
use crate::detail::{ModelKind, ResidualSpace, RotationRepresentation};
use crate::model::{sample_time, BlendShape, MeshPiece, RenderData, Rig, SourceAsset, Topology, UpAxis};

#[derive(Debug, Clone, PartialEq)]
pub struct DetailLayer {
    /// How many detail blend shapes the mesh has (also when their data was not read).
    pub shape_count: usize,
    /// Rest-space blend shapes, each over the points it moves. Shape 0 is the mean detail (weight
    /// 1 on every frame); the others are the basis components, the detail model's basis.
    pub shape_offsets: Vec<BlendShape>,
    /// Blend-shape weights per frame, one `Vec` of `shape_count` weights per frame. Empty when
    /// the stage was read with `BlendShapeData::UnlessModelled` and holds a model.
    pub shape_weights: Vec<Vec<f32>>,
    /// The trained model as the exact bytes of a model file (detail::io), when there is one.
    pub model_payload: Vec<u8>,
    /// Descriptive attributes of the model (also inside the payload), for tools and validation.
    pub model_type: ModelKind,
    /// Per predicted shape: the model's coefficient is offset + scale * weight.
    pub weight_offset: Vec<f64>,
    pub weight_scale: Vec<f64>,
    pub rotation_feature: RotationRepresentation,
    pub history: usize,
    pub residual_space: ResidualSpace,
    pub training_range: (f64, f64),
    pub training_rmse_pct: f64,
}

/// What reading a rig stage fetches of its blend shapes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BlendShapeData {
    /// Offsets and per-frame weights.
    Read,
    /// The offsets (the detail model's basis), and the weights unless the stage holds a model: a
    /// bake predicts them, so reading them would only cost time.
    UnlessModelled,
    /// Their names only: a bake without detail.
    NamesOnly,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RigStage {
    pub rig: Rig,
    pub topology: Topology,
    pub fps: f64,
    /// Time code of the rig's frame 0.
    pub start_frame: f64,
    /// Leading frames read only as the detail model's look-back (a range read from a stage with a
    /// model starts that many frames early, so that its first frame is predicted from the frames
    /// before it); 0 otherwise.
    pub history_frames: usize,
    pub up_axis: Option<UpAxis>,
    pub meters_per_unit: Option<f64>,
    pub name: String,
    pub detail: Option<DetailLayer>,
    /// Time code of every frame when they are not `start_frame + f` (`MeshAnimation::sample_times`).
    pub sample_times: Option<Vec<f64>>,
    /// Playback rate when the stage states one apart from `fps` (`MeshAnimation::frames_per_second`).
    pub frames_per_second: Option<f64>,
    /// The meshes whose points the rig's rest positions concatenate, in order (empty: one mesh).
    pub pieces: Vec<MeshPiece>,
    /// The scene the meshes came from: the input asset when converting, the composed rig stage when
    /// it was read back.
    pub source: Option<SourceAsset>,
    /// UVs and materials of the meshes, from an input that states them without a source asset
    /// (glTF); written into the stage, not read back (the stage itself then carries them).
    pub render: Option<RenderData>,
}

impl RigStage {
    pub fn frame_count(&self) -> usize {
        self.rig.frame_count()
    }

    /// The time code of frame `f`.
    pub fn time_code(&self, f: usize) -> f64 {
        sample_time(self.sample_times.as_deref(), self.start_frame, f)
    }

    /// Every frame's time code.
    pub fn time_codes(&self) -> Vec<f64> {
        (0..self.frame_count()).map(|f| self.time_code(f)).collect()
    }
}

/// `name` as a USD identifier, exactly as pxr's TfMakeValidIdentifier spells it: bytes other than
/// ASCII letters, digits and '_' become '_' (so a two-byte UTF-8 letter gives "__"), and a leading
/// digit becomes '_'. Joint names go
/// through it before training so that the names stored in the detail model match the stage's.
pub fn usd_identifier(name: &str) -> String {
    if name.is_empty() {
        return "_".to_string();
    }
    name.bytes()
        .enumerate()
        .map(|(i, b)| if b.is_ascii_alphabetic() || b == b'_' || (i > 0 && b.is_ascii_digit()) { b as char } else { '_' })
        .collect()
}

/// Joint names made USD identifiers and unique across the whole skeleton (suffix _1, _2, ...),
/// the names the rig stage's joint paths are made of. Unique leaf names, not only unique paths:
/// Blender's importer keys vertex groups by a joint's leaf name and drops a repeated one.
pub fn usd_joint_names(names: &[String]) -> Vec<String> {
    let mut taken = std::collections::HashSet::new();
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let base = usd_identifier(name);
        let mut candidate = base.clone();
        let mut k = 1;
        while !taken.insert(candidate.clone()) {
            candidate = format!("{base}_{k}");
            k += 1;
        }
        out.push(candidate);
    }
    out
}

/// UsdSkel joint paths (the hierarchy spelled as paths: "root/spine/neck") of joints named
/// `names` (as `usd_joint_names` makes them) with `parents` (a parent before its children).
pub fn usd_joint_paths(names: &[String], parents: &[Option<usize>]) -> Vec<String> {
    let mut paths: Vec<String> = Vec::with_capacity(names.len());
    for (name, parent) in names.iter().zip(parents) {
        let path = match parent {
            Some(p) => format!("{}/{name}", paths[*p]),
            None => name.clone(),
        };
        paths.push(path);
    }
    paths
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identifiers_match_pxr() {
        // Values printed by pxr.Tf.MakeValidIdentifier (usd-core 26.11).
        for (name, pxr) in [("abc", "abc"), ("1abc", "_abc"), ("a-b c", "a_b_c"), ("mixamorig:Hips", "mixamorig_Hips"), ("é", "__"), ("", "_")] {
            assert_eq!(usd_identifier(name), pxr, "{name:?}");
        }
    }

    #[test]
    fn names_are_made_unique_across_the_skeleton() {
        let names: Vec<String> = ["root", "a b", "a-b", "a_b", "a_b_1"].iter().map(|s| s.to_string()).collect();
        let parents = [None, Some(0), Some(0), Some(1), Some(0)];
        let unique = usd_joint_names(&names);
        assert_eq!(unique, ["root", "a_b", "a_b_1", "a_b_2", "a_b_1_1"]);
        assert_eq!(usd_joint_paths(&unique, &parents), ["root", "root/a_b", "root/a_b_1", "root/a_b/a_b_2", "root/a_b_1_1"]);
    }
}
