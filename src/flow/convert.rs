//! Convert: a point cache to a rig stage. Fit the rig (coarse), learn the detail from the residual
//! (fine), and express the detail as UsdSkel blend shapes: shape 0 is the mean residual (weight 1
//! on every frame), shapes 1..k the PCA basis, weighted by the predicted coefficients.

use std::time::Instant;

use crate::detail::{fit_detail_model, io as model_io, DetailModel, DetailOptions, ResidualSpace, RotationRepresentation};
use crate::error::{Error, Result};
use crate::flow::{skin_with_rest_offsets, GivenSkeleton};
use crate::math::metrics::{compare, ErrorReport};
use crate::model::rig_stage::usd_joint_names;
use crate::model::{DetailLayer, MeshAnimation, Rig, RigStage};
use crate::rig::{fit_rig, FitOptions, SkeletonSource};

#[derive(Debug, Clone, Default)]
pub struct ConvertOptions {
    pub fit: FitOptions,
    pub detail: DetailOptions,
    /// With a given skeleton that has weights: keep them and solve the motion only.
    pub keep_weights: bool,
}

pub struct Conversion {
    pub stage: RigStage,
    /// Skinning alone against the input, every frame.
    pub coarse: ErrorReport,
    /// Skinning plus the predicted detail against the input, every frame.
    pub hybrid: ErrorReport,
    pub model: DetailModel,
    pub warnings: Vec<String>,
    pub seconds: f64,
}

pub fn rotation_token(r: RotationRepresentation) -> &'static str {
    match r {
        RotationRepresentation::ExpMap => "expMap",
        RotationRepresentation::Quaternion => "quaternion",
        RotationRepresentation::Euler => "euler",
    }
}

/// The skeleton source for `given` (None: auto), checking that a kept rig fits `anim`.
pub fn skeleton_source<'a>(given: Option<&'a GivenSkeleton>, keep_weights: bool, anim: &MeshAnimation) -> Result<SkeletonSource<'a>> {
    let rest = given.and_then(|g| g.rig.as_ref()).filter(|r| r.rest_positions.len() == anim.vertex_count);
    match given {
        None if keep_weights => Err(Error::usage("--keep-weights needs a --skeleton file with skin weights (a glTF skin)")),
        None => Ok(SkeletonSource::Auto),
        Some(g) if keep_weights => {
            let rig = rest.ok_or_else(|| Error::usage("--keep-weights: the skeleton file's mesh does not match the input's vertex count"))?;
            Ok(SkeletonSource::SkeletonAndWeights { skeleton: &g.skeleton, weights: &rig.weights, rest: Some(&rig.rest_positions) })
        }
        Some(g) => Ok(SkeletonSource::Skeleton { skeleton: &g.skeleton, rest: rest.map(|r| r.rest_positions.as_slice()) }),
    }
}

/// The detail's blend shapes: the basis mean first, then the basis components.
pub fn detail_shapes(model: &DetailModel) -> Vec<Vec<[f32; 3]>> {
    let basis = &model.basis;
    let mut shapes = vec![basis.mean.chunks_exact(3).map(|o| [o[0] as f32, o[1] as f32, o[2] as f32]).collect()];
    shapes.extend(basis.components.chunks_exact(basis.dimension.max(1)).map(|b| b.as_chunks::<3>().0.to_vec()));
    shapes
}

/// The blend-shape weights per frame for predicted basis coefficients: the mean always at 1.
pub fn detail_shape_weights(coefficients: &[Vec<f64>]) -> Vec<Vec<f32>> {
    coefficients.iter().map(|c| std::iter::once(1.0f32).chain(c.iter().map(|&x| x as f32)).collect()).collect()
}

pub fn convert(anim: &MeshAnimation, given: Option<&GivenSkeleton>, options: &ConvertOptions) -> Result<Conversion> {
    if options.detail.space != ResidualSpace::Rest {
        return Err(Error::usage("a rig stage stores the detail as rest-space blend shapes: convert needs --space rest"));
    }
    let start = Instant::now();
    let source = skeleton_source(given, options.keep_weights, anim)?;
    let fit = fit_rig(anim, None, &options.fit, source)?;
    let mut rig: Rig = fit.rig;
    // The stage spells joints as USD identifiers; the model must know them by the same names.
    rig.skeleton.joint_names = usd_joint_names(&rig.skeleton.joint_names, &rig.skeleton.parents);
    let frames: Vec<usize> = (0..anim.frame_count()).collect();
    let model = fit_detail_model(anim, &rig, &frames, &options.detail)?;
    let prediction = model.predict(&rig, &frames)?;
    let mut coarse_anim = anim.clone();
    let mut hybrid_anim = anim.clone();
    for (i, &f) in frames.iter().enumerate() {
        coarse_anim.frame_mut(f).copy_from_slice(&skin_with_rest_offsets(&rig, f, None));
        hybrid_anim.frame_mut(f).copy_from_slice(&skin_with_rest_offsets(&rig, f, Some(prediction.frame_offsets(i))));
    }
    let coarse = compare(anim, &coarse_anim, None);
    let hybrid = compare(anim, &hybrid_anim, None);
    let (shape_offsets, shape_weights) = (detail_shapes(&model), detail_shape_weights(&prediction.coefficients));
    let detail = DetailLayer {
        shape_count: shape_offsets.len(),
        shape_offsets,
        shape_weights,
        model_payload: model_io::model_to_bytes(&model),
        model_kind: model.kind().name().to_string(),
        rotation_feature: rotation_token(model.features.rotation).to_string(),
        history: model.features.history,
        residual_space: "rest".to_string(),
        training_range: (anim.start_frame, anim.start_frame + (anim.frame_count() - 1) as f64),
        training_rmse_pct: hybrid.rmse_pct,
    };
    let topology = anim.topology.clone().ok_or_else(|| {
        Error::usage(format!("{}: the point cache has no faces; give --topology MESH.obj so the rig has a mesh", anim.name))
    })?;
    let stage = RigStage {
        rig,
        topology,
        fps: anim.fps,
        start_frame: anim.start_frame,
        history_frames: 0,
        up_axis: anim.up_axis,
        meters_per_unit: anim.meters_per_unit,
        name: anim.name.clone(),
        detail: Some(detail),
    };
    Ok(Conversion { stage, coarse, hybrid, model, warnings: fit.warnings, seconds: start.elapsed().as_secs_f64() })
}
