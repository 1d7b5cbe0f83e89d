//! `skelcache info`: what a point cache holds.

use clap::Args;
use crate::cli::terminal::println_shown;
use serde::Serialize;

use crate::cli::{print_json, InputArgs};
use crate::error::Result;
use crate::formats::{self, gltf, Format};

#[derive(Args, Debug)]
pub struct InfoArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Print JSON on stdout instead of text.
    #[arg(long)]
    pub json: bool,
    /// Bounds over every frame of a large PC2 / MDD cache too (by default, over 128 evenly spaced
    /// frames once its file exceeds 256 MiB, so that `info` answers in well under a second).
    #[arg(long)]
    pub all_frames: bool,
}

/// PC2 and MDD files larger than this get bounds over `SAMPLED_FRAMES` frames unless `--all-frames`.
const READ_EVERY_FRAME_UP_TO: u64 = 256 << 20;
const SAMPLED_FRAMES: usize = 128;

#[derive(Serialize)]
struct Bbox {
    min: [f32; 3],
    max: [f32; 3],
    diagonal: f64,
    /// How many frames the bounds are over: every frame, or evenly spaced ones (first and last
    /// included) of a large cache.
    frames: usize,
    sampled: bool,
}

#[derive(Serialize)]
struct Info {
    path: String,
    format: &'static str,
    frames: usize,
    vertices: usize,
    faces: usize,
    /// Time codes per second (USD's timeCodesPerSecond; the sampling rate where a format has no
    /// time codes).
    fps: f64,
    start_frame: f64,
    /// Playback frames per second, when the file states one apart from `fps`.
    #[serde(skip_serializing_if = "Option::is_none")]
    frames_per_second: Option<f64>,
    /// First and last sample's time codes.
    time_codes: (f64, f64),
    /// True when the samples are not one per time code (every 10 codes, sub-frame samples).
    own_sample_times: bool,
    /// The meshes the points concatenate (prim paths, glTF primitives), in order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    meshes: Vec<String>,
    /// What a conversion of this input will not carry.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    warnings: Vec<String>,
    /// Bounds over all frames (`bbox.sampled`: over `bbox.frames` evenly spaced ones); the
    /// diagonal is frame 0's, the scale of every error figure.
    bbox: Bbox,
    #[serde(skip_serializing_if = "Option::is_none")]
    clips: Option<Vec<gltf::GltfClip>>,
    #[serde(skip_serializing_if = "Option::is_none")]
    clip: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    joints: Option<Vec<String>>,
}

pub fn run(args: &InfoArgs) -> Result<i32> {
    let path = &args.input.input;
    let options = args.input.read_options();
    let format = Format::of_path(path)?;
    let large = matches!(format, Format::Pc2 | Format::Mdd) && std::fs::metadata(path).is_ok_and(|m| m.len() > READ_EVERY_FRAME_UP_TO);
    let (anim, clips, clip, joints, frames) = if format == Format::Gltf {
        let read = gltf::read(path, &options)?;
        read.animation.check()?;
        let joints = read.truth.as_ref().map(|rig| rig.skeleton.joint_names.clone());
        let frames = read.animation.frame_count();
        (read.animation, Some(read.clips), Some(read.clip), joints, frames)
    } else if large && !args.all_frames {
        let read = formats::read_spaced_frames(path, &options, SAMPLED_FRAMES)?;
        (read.animation, None, None, None, read.frame_count)
    } else {
        let anim = formats::read(path, &options)?;
        let frames = anim.frame_count();
        (anim, None, None, None, frames)
    };
    let (min, max) = anim.bounds();
    let info = Info {
        path: path.display().to_string(),
        format: format.name(),
        frames,
        vertices: anim.vertex_count,
        faces: anim.topology.as_ref().map_or(0, |t| t.face_count()),
        fps: anim.fps,
        start_frame: anim.start_frame,
        frames_per_second: anim.frames_per_second,
        time_codes: (anim.time_code(0), anim.time_code(anim.frame_count() - 1)),
        own_sample_times: anim.sample_times.is_some(),
        meshes: anim.pieces.iter().map(|p| p.name.clone()).collect(),
        warnings: anim.warnings.clone(),
        bbox: Bbox { min, max, diagonal: anim.diagonal(), frames: anim.frame_count(), sampled: anim.frame_count() < frames },
        clips,
        clip,
        joints,
    };
    if args.json {
        print_json(&info)?;
    } else {
        println_shown!("{}: {}", info.path, info.format);
        match (info.own_sample_times, info.frames_per_second.filter(|&f| f != info.fps)) {
            (false, None) => println_shown!("  frames    {} at {} fps (start {})", info.frames, info.fps, info.start_frame),
            (own, playback) => println_shown!(
                "  samples   {} at time codes {} to {}{} ({} time codes per second{})",
                info.frames,
                info.time_codes.0,
                info.time_codes.1,
                if own { ", their own times" } else { "" },
                info.fps,
                playback.map_or(String::new(), |f| format!(", {f} frames per second"))
            ),
        }
        if info.meshes.len() > 1 {
            println_shown!("  meshes    {} ({})", info.meshes.len(), info.meshes.join(", "));
        }
        for warning in &info.warnings {
            crate::cli::terminal::warning(warning);
        }
        println_shown!("  vertices  {}", info.vertices);
        println_shown!("  faces     {}", info.faces);
        println_shown!("  bbox      {:?} .. {:?} (diagonal {:.4})", info.bbox.min, info.bbox.max, info.bbox.diagonal);
        if info.bbox.sampled {
            println_shown!("            over {} evenly spaced of the {} frames (--all-frames reads every one)", info.bbox.frames, info.frames);
        }
        if let Some(clips) = &info.clips {
            let names: Vec<String> = clips.iter().map(|c| format!("{} ({:.2} s)", c.name, c.duration)).collect();
            println_shown!("  clips     {}", names.join(", "));
        }
        if let Some(joints) = &info.joints {
            println_shown!("  joints    {} ({})", joints.len(), joints.join(", "));
        }
    }
    Ok(0)
}
