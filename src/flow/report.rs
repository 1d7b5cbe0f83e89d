//! Report: a review page of a rig stage, for looking rather than reading. This flow computes every
//! figure (the per-frame and per-vertex errors with `math::metrics`, as `evaluate` does; the
//! positions as `bake` bakes them; the detail model's confidence) and the images (heat maps of the
//! per-vertex error, `math::raster`), and hands them to the Python package, which lays out the
//! one self-contained HTML file: plots (matplotlib), tables, and the three.js player with its
//! data inlined (python/skelcache/review/).

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use crate::error::{Error, Result};
use crate::flow::bake::{bake_stage, low_confidence, weights_outside, Baked, LowConfidence, StageFrames, WeightsOutside, LOW_CONFIDENCE};
use crate::flow::evaluate::Errors;
use crate::flow::InputSpec;
use crate::formats::{self, bridge};
use crate::math::decimate::decimate;
use crate::math::metrics::{compare, vertex_errors_pct};
use crate::math::raster::{render_heat_map, Side, COLOUR_MAP};
use crate::math::skinning::{skin_all_with_offsets, ResidualSpace};
use crate::model::{BlendShapeData, MeshAnimation, RigStage, UpAxis};
use crate::flow::joints::{joint_errors, joint_regions, JointErrors};

/// What the player's positions may take, before base64, when the vertex count is not given: the
/// page stays near 10 MB whatever the cache (2 bytes per coordinate).
pub const PLAYER_BYTES: usize = 6_000_000;
/// Heat maps (front and back) at this many of the worst frames.
const WORST_FRAMES: usize = 3;
const HEAT_MAP_SIZE: (usize, usize) = (180, 280);

/// A whole report: read the stage (and the input cache, the edit), bake them, write the page.
#[derive(Debug, Clone, Default)]
pub struct ReportRequest {
    /// The rig stage, as `convert` wrote it.
    pub stage: PathBuf,
    /// The point cache the rig was converted from: the errors are measured against it.
    pub input: Option<InputSpec>,
    /// An edit layer over the rig, baked and shown beside the unedited bake.
    pub edit: Option<PathBuf>,
    /// The HTML file to write.
    pub output: PathBuf,
    /// Also write the plots as PNG files into this folder.
    pub png: Option<PathBuf>,
    /// Vertices the player shows (default: as many as `PLAYER_BYTES` allows).
    pub player_vertices: Option<usize>,
}

/// What a report is made from: the stage baked, the input it is measured against, an edit baked.
pub struct ReportSources<'a> {
    pub stage: &'a Path,
    pub baked: &'a Baked,
    pub input: Option<&'a MeshAnimation>,
    pub edit: Option<(&'a Path, &'a Baked)>,
}

#[derive(Debug, Clone, Serialize)]
pub struct ReportSummary {
    pub output: String,
    pub bytes: u64,
    pub png: Vec<String>,
    pub player_vertices: usize,
    pub decimated: bool,
    pub worst_frames: Vec<f64>,
    pub seconds: f64,
}

#[derive(Serialize)]
struct JointNode {
    name: String,
    parent: Option<usize>,
    depth: usize,
    /// Vertices this joint moves most (its region).
    vertices: usize,
}

#[derive(Serialize)]
struct ModelSummary {
    kind: String,
    blend_shapes: usize,
    history: usize,
    rotation_feature: &'static str,
    residual_space: &'static str,
    training_range: (f64, f64),
    training_rmse_pct: f64,
    payload_bytes: usize,
}

#[derive(Serialize)]
struct HeatMap {
    /// Frame index and time code.
    frame: usize,
    time: f64,
    /// "coarse" or "hybrid".
    kind: &'static str,
    side: Side,
    rmse_pct: f64,
    max_pct: f64,
    /// The colour map's top, shared by the row.
    scale_pct: f64,
    width: usize,
    height: usize,
    /// Name of the RGBA blob.
    image: String,
}

#[derive(Serialize)]
struct Confidence {
    per_frame: Vec<f64>,
    low_frames: Vec<LowConfidence>,
    weights_outside: Vec<WeightsOutside>,
    threshold: f64,
}

#[derive(Serialize)]
struct EditSummary {
    stage: String,
    frames: usize,
    start_frame: f64,
    confidence: Option<Confidence>,
}

#[derive(Serialize)]
struct PlayerSequence {
    name: &'static str,
    label: String,
    frames: usize,
    start_frame: f64,
    /// Name of the u16 blob: frames x kept vertices x 3, dequantised as origin + q * step.
    blob: String,
}

#[derive(Serialize)]
struct Player {
    vertices: usize,
    of: usize,
    decimated: bool,
    triangles: usize,
    origin: [f64; 3],
    step: [f64; 3],
    sequences: Vec<PlayerSequence>,
    /// Colour scale of the per-vertex error in the player (% of the diagonal).
    error_scale_pct: f64,
    up_axis: &'static str,
}

#[derive(Serialize)]
struct Document {
    stage: String,
    input: Option<String>,
    edit: Option<EditSummary>,
    frames: usize,
    vertices: usize,
    fps: f64,
    start_frame: f64,
    diagonal: f64,
    bones: usize,
    depth: usize,
    roots: usize,
    influences: usize,
    method: String,
    skeleton: Vec<JointNode>,
    model: Option<ModelSummary>,
    coarse: Option<Errors>,
    hybrid: Option<Errors>,
    confidence: Option<Confidence>,
    joints: Vec<JointErrors>,
    heat_maps: Vec<HeatMap>,
    colour_map: Vec<[f32; 3]>,
    player: Player,
}

/// Refuses a report path that is not .html or that is one of the files the command reads or writes.
pub fn check_output(output: &Path, others: &[&Path]) -> Result<()> {
    if !matches!(formats::extension(output).as_str(), "html" | "htm") {
        return Err(Error::usage(format!("{}: the report is an HTML file (.html)", output.display())));
    }
    super::refuse_overwriting_inputs(output, others)
}

fn confidence_of(baked: &Baked) -> Option<Confidence> {
    let per_frame = baked.confidence.clone()?;
    Some(Confidence {
        low_frames: low_confidence(Some(&per_frame), &baked.stage.time_codes()),
        weights_outside: weights_outside(baked.shape_weights.as_deref(), &baked.stage.time_codes()),
        per_frame,
        threshold: LOW_CONFIDENCE,
    })
}

/// Up to `count` frames of the largest `per_frame`, at least `gap` frames apart, worst first.
fn worst_frames(per_frame: &[f64], count: usize, gap: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..per_frame.len()).collect();
    order.sort_by(|&a, &b| per_frame[b].total_cmp(&per_frame[a]).then(a.cmp(&b)));
    let mut chosen: Vec<usize> = Vec::new();
    for f in order {
        if chosen.len() == count {
            break;
        }
        if chosen.iter().all(|&c| c.abs_diff(f) >= gap) {
            chosen.push(f);
        }
    }
    chosen
}

/// Positions of `kept` vertices of every frame, as u16 on the grid (`origin`, `step`), little-endian.
fn quantised(anim: &MeshAnimation, kept: &[usize], origin: &[f64; 3], step: &[f64; 3]) -> Vec<u8> {
    let mut out = Vec::with_capacity(anim.frame_count() * kept.len() * 6);
    for frame in anim.frames() {
        for &v in kept {
            for k in 0..3 {
                let q = ((frame[v][k] as f64 - origin[k]) / step[k]).round().clamp(0.0, 65535.0) as u16;
                out.extend_from_slice(&q.to_le_bytes());
            }
        }
    }
    out
}

/// Heat maps of the per-vertex error of each of `approximations` at the `worst` frames, drawn on
/// the input's shape of the frame, one colour scale per approximation; the images go to `blobs`.
fn heat_maps(input: &MeshAnimation, approximations: &[(&'static str, &MeshAnimation)], worst: &[usize], triangles: &[[u32; 3]], stage: &RigStage, blobs: &mut Vec<(String, Vec<u8>)>) -> Vec<HeatMap> {
    let (width, height) = HEAT_MAP_SIZE;
    let mut maps = Vec::new();
    for &(kind, approx) in approximations {
        let errors: Vec<Vec<f64>> = worst.iter().map(|&f| vertex_errors_pct(input, approx, f)).collect();
        let scale = errors.iter().flatten().copied().fold(f64::MIN_POSITIVE, f64::max);
        for (&f, e) in worst.iter().zip(&errors) {
            let rmse_pct = (e.iter().map(|x| x * x).sum::<f64>() / e.len().max(1) as f64).sqrt();
            let max_pct = e.iter().copied().fold(0.0, f64::max);
            for side in [Side::Front, Side::Back] {
                let image = format!("heat/{kind}/{f}/{side:?}");
                blobs.push((image.clone(), render_heat_map(input.frame(f), triangles, e, scale, stage.up_axis, side, width, height)));
                maps.push(HeatMap { frame: f, time: stage.time_code(f), kind, side, rmse_pct, max_pct, scale_pct: scale, width, height, image });
            }
        }
    }
    maps
}

/// The player's data: every sequence on the same kept vertices (the rest mesh decimated to
/// `player_vertices`, or to what `PLAYER_BYTES` allows), quantised on one grid; arrays to `blobs`.
fn player(sequences: &[(&'static str, String, &MeshAnimation)], rest: &[[f32; 3]], triangles: &[[u32; 3]], player_vertices: Option<usize>, error_scale_pct: f64, up: Option<UpAxis>, blobs: &mut Vec<(String, Vec<u8>)>) -> Player {
    let total_frames: usize = sequences.iter().map(|s| s.2.frame_count()).sum();
    let budget = player_vertices.unwrap_or(PLAYER_BYTES / (6 * total_frames.max(1))).max(16);
    let decimation = decimate(rest, triangles, budget);
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for (_, _, a) in sequences {
        for frame in a.frames() {
            for &v in &decimation.kept {
                for k in 0..3 {
                    lo[k] = lo[k].min(frame[v][k] as f64);
                    hi[k] = hi[k].max(frame[v][k] as f64);
                }
            }
        }
    }
    let step: [f64; 3] = std::array::from_fn(|k| ((hi[k] - lo[k]) / 65535.0).max(1e-12));
    blobs.push(("player/vertex_ids".into(), decimation.kept.iter().flat_map(|&v| (v as u32).to_le_bytes()).collect()));
    blobs.push(("player/triangles".into(), decimation.triangles.iter().flatten().flat_map(|i| i.to_le_bytes()).collect()));
    let mut player_sequences = Vec::new();
    for (name, label, a) in sequences {
        let blob = format!("player/{name}");
        blobs.push((blob.clone(), quantised(a, &decimation.kept, &lo, &step)));
        player_sequences.push(PlayerSequence { name, label: label.clone(), frames: a.frame_count(), start_frame: a.start_frame, blob });
    }
    Player {
        vertices: decimation.kept.len(),
        of: rest.len(),
        decimated: decimation.kept.len() < rest.len(),
        triangles: decimation.triangles.len(),
        origin: lo,
        step,
        sequences: player_sequences,
        error_scale_pct,
        up_axis: if up == Some(UpAxis::Z) { "Z" } else { "Y" },
    }
}

/// Writes the report of `sources` to `output` (plots also as PNG into `png`).
pub fn write_report(sources: &ReportSources, output: &Path, png: Option<&Path>, player_vertices: Option<usize>) -> Result<ReportSummary> {
    let start = Instant::now();
    let bar = crate::progress::bar(3, "report");
    let baked = sources.baked;
    let stage = &baked.stage;
    let rig = &stage.rig;
    let anim = &baked.animation;
    let (frames, vertices) = (anim.frame_count(), anim.vertex_count);
    if let Some(input) = sources.input {
        if input.vertex_count != vertices || input.frame_count() != frames {
            return Err(Error::invalid(
                input.name.clone(),
                format!(
                    "the input has {} frames of {} vertices, the stage {} bakes {frames} frames of {vertices}: give the cache the rig was converted from",
                    input.frame_count(),
                    input.vertex_count,
                    sources.stage.display()
                ),
            ));
        }
    }
    if let Some((path, edit)) = sources.edit {
        if edit.animation.vertex_count != vertices {
            return Err(Error::invalid(path.display().to_string(), format!("the edit bakes {} vertices, the rig {vertices}", edit.animation.vertex_count)));
        }
    }
    let mut blobs: Vec<(String, Vec<u8>)> = Vec::new();

    // Errors against the input, every frame and vertex (never decimated), as evaluate measures them.
    let coarse_anim = sources
        .input
        .map(|_| MeshAnimation::from_flat(anim.name.clone(), None, skin_all_with_offsets(rig, None, ResidualSpace::Rest), vertices, anim.fps, anim.start_frame))
        .transpose()?;
    let measured = sources.input.zip(coarse_anim.as_ref());
    let figures = measured.map(|(input, coarse)| (compare(input, coarse, None), compare(input, anim, None)));
    let regions = joint_regions(rig);
    let depth = rig.skeleton.joint_depths();
    let skeleton = rig.skeleton.joint_names.iter().enumerate().map(|(j, name)| JointNode { name: name.clone(), parent: rig.skeleton.parents[j], depth: depth[j], vertices: regions[j].len() }).collect();
    let joints = measured.map_or_else(Vec::new, |(input, coarse)| joint_errors(&rig.skeleton.joint_names, &regions, input, coarse, anim, None));
    bar.inc(1);

    let triangles = stage.topology.triangles();
    let heat_maps = match (measured, figures.as_ref()) {
        (Some((input, coarse)), Some((_, hybrid))) => {
            let worst = worst_frames(&hybrid.per_frame_rmse_pct, WORST_FRAMES, (frames / 20).max(5));
            heat_maps(input, &[("hybrid", anim), ("coarse", coarse)], &worst, &triangles, stage, &mut blobs)
        }
        _ => Vec::new(),
    };
    bar.inc(1);

    let mut sequences: Vec<(&'static str, String, &MeshAnimation)> = Vec::new();
    if let Some(input) = sources.input {
        sequences.push(("input", format!("input ({})", input.name), input));
    }
    sequences.push(("bake", "bake (skinning + predicted detail)".to_string(), anim));
    if let Some((path, edit)) = sources.edit {
        sequences.push(("edit", format!("edit ({})", path.file_name().map_or_else(|| path.display().to_string(), |n| n.to_string_lossy().into_owned())), &edit.animation));
    }
    let error_scale = figures.as_ref().map_or(1.0, |(_, h)| h.max_pct.max(f64::MIN_POSITIVE));
    let player = player(&sequences, &rig.rest_positions, &triangles, player_vertices, error_scale, stage.up_axis, &mut blobs);
    let diagonal = sources.input.unwrap_or(anim).diagonal();
    let model = stage.detail.as_ref().filter(|d| !d.model_payload.is_empty()).map(|d| ModelSummary {
        kind: d.model_type.name().to_string(),
        blend_shapes: d.shape_count,
        history: d.history,
        rotation_feature: d.rotation_feature.usd_token(),
        residual_space: d.residual_space.name(),
        training_range: d.training_range,
        training_rmse_pct: d.training_rmse_pct,
        payload_bytes: d.model_payload.len(),
    });
    let worst: Vec<f64> = heat_maps.iter().filter(|h| h.kind == "hybrid" && h.side == Side::Front).map(|h| h.time).collect();
    let document = Document {
        stage: sources.stage.display().to_string(),
        input: sources.input.map(|i| i.name.clone()),
        edit: sources.edit.map(|(path, edit)| EditSummary {
            stage: path.display().to_string(),
            frames: edit.animation.frame_count(),
            start_frame: edit.stage.start_frame,
            confidence: confidence_of(edit),
        }),
        frames,
        vertices,
        fps: stage.fps,
        start_frame: stage.start_frame,
        diagonal,
        bones: rig.skeleton.joint_count(),
        depth: rig.skeleton.depth(),
        roots: rig.skeleton.parents.iter().filter(|p| p.is_none()).count(),
        influences: rig.weights.influences,
        method: format!("{:?}", rig.method),
        skeleton,
        model,
        coarse: figures.as_ref().map(|(c, _)| c.clone().into()),
        hybrid: figures.as_ref().map(|(_, h)| h.clone().into()),
        confidence: confidence_of(baked),
        joints,
        heat_maps,
        colour_map: COLOUR_MAP.to_vec(),
        player,
    };
    let json = serde_json::to_string(&document).map_err(|e| Error::usage(format!("cannot encode the report: {e}")))?;
    let png_files = bridge::get("report")?.write_report(output, png, sources.stage, &json, &blobs)?;
    bar.finish_and_clear();
    let bytes = std::fs::metadata(output).map_err(|e| Error::io(output, e))?.len();
    Ok(ReportSummary {
        output: output.display().to_string(),
        bytes,
        png: png_files.iter().map(|p| p.display().to_string()).collect(),
        player_vertices: document.player.vertices,
        decimated: document.player.decimated,
        worst_frames: worst,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// `skelcache report`: bakes the stage (and the edit), reads the input, writes the page.
pub fn report_file(request: &ReportRequest) -> Result<ReportSummary> {
    let mut reads: Vec<&Path> = vec![request.stage.as_path()];
    if let Some(input) = &request.input {
        reads.extend(input.files());
    }
    reads.extend(request.edit.as_deref());
    check_output(&request.output, &reads)?;
    // Said for the report, before the stage's bake would say it for itself.
    bridge::get("report")?;
    let input = request.input.as_ref().map(|i| formats::read(&i.path, &i.read)).transpose()?;
    let baked = bake_stage(&StageFrames { stage: request.stage.clone(), frames: None }, BlendShapeData::UnlessModelled, true)?;
    let edit = request.edit.as_ref().map(|e| bake_stage(&StageFrames { stage: e.clone(), frames: None }, BlendShapeData::UnlessModelled, true)).transpose()?;
    let sources = ReportSources { stage: &request.stage, baked: &baked, input: input.as_ref(), edit: request.edit.as_deref().zip(edit.as_ref()) };
    write_report(&sources, &request.output, request.png.as_deref(), request.player_vertices)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn worst_frames_are_the_largest_apart_from_each_other() {
        let per_frame = [1.0, 9.0, 8.5, 2.0, 3.0, 7.0, 0.5, 6.0];
        assert_eq!(worst_frames(&per_frame, 3, 2), vec![1, 5, 7]);
        assert_eq!(worst_frames(&per_frame, 3, 1), vec![1, 2, 5]);
        assert_eq!(worst_frames(&[], 3, 1), Vec::<usize>::new());
    }
}
