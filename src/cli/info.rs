//! `skelcache info`: what a point cache holds.

use clap::Args;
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
}

#[derive(Serialize)]
struct Bbox {
    min: [f32; 3],
    max: [f32; 3],
    diagonal: f64,
}

#[derive(Serialize)]
struct Info {
    path: String,
    format: &'static str,
    frames: usize,
    vertices: usize,
    faces: usize,
    fps: f64,
    start_frame: f64,
    /// Bounds over all frames; the diagonal is frame 0's, the scale of every error figure.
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
    let (anim, clips, clip, joints) = if format == Format::Gltf {
        let read = gltf::read(path, &options)?;
        read.animation.check()?;
        let joints = read.truth.as_ref().map(|rig| rig.skeleton.joint_names.clone());
        (read.animation, Some(read.clips), Some(read.clip), joints)
    } else {
        (formats::read(path, &options)?, None, None, None)
    };
    let (min, max) = anim.bounds();
    let info = Info {
        path: path.display().to_string(),
        format: format.name(),
        frames: anim.frame_count(),
        vertices: anim.vertex_count,
        faces: anim.topology.as_ref().map_or(0, |t| t.face_count()),
        fps: anim.fps,
        start_frame: anim.start_frame,
        bbox: Bbox { min, max, diagonal: anim.diagonal() },
        clips,
        clip,
        joints,
    };
    if args.json {
        print_json(&info)?;
    } else {
        println!("{}: {}", info.path, info.format);
        println!("  frames    {} at {} fps (start {})", info.frames, info.fps, info.start_frame);
        println!("  vertices  {}", info.vertices);
        println!("  faces     {}", info.faces);
        println!("  bbox      {:?} .. {:?} (diagonal {:.4})", info.bbox.min, info.bbox.max, info.bbox.diagonal);
        if let Some(clips) = &info.clips {
            let names: Vec<String> = clips.iter().map(|c| format!("{} ({:.2} s)", c.name, c.duration)).collect();
            println!("  clips     {}", names.join(", "));
        }
        if let Some(joints) = &info.joints {
            println!("  joints    {} ({})", joints.len(), joints.join(", "));
        }
    }
    Ok(0)
}
