//! The character on disk: one folder, written whole or not at all.
//!
//! - `character.pc2`: the point cache (skinning + cloth + jiggle);
//! - `skinning.pc2`: pure ground-truth skinning, same frames;
//! - `character.obj`: the rest mesh, the topology both caches pair with (`--topology`);
//! - `truth.json`: the ground-truth rig (see `formats::rig_json`);
//! - `regions.json`: vertex indices of the body, skirt and jiggle regions.

use std::io::Write;
use std::path::Path;

use crate::error::{Error, Result};
use crate::formats::{self, atomic, rig_json};
use crate::synth::SynthCharacter;

pub const CACHE_FILE: &str = "character.pc2";
pub const SKINNING_FILE: &str = "skinning.pc2";
pub const MESH_FILE: &str = "character.obj";
pub const TRUTH_FILE: &str = "truth.json";
pub const REGIONS_FILE: &str = "regions.json";

/// Writes every file of the character into the folder `dir` (replacing it once complete).
pub fn write_character(character: &SynthCharacter, dir: &Path) -> Result<()> {
    if dir.is_file() {
        return Err(Error::usage(format!("{}: --out must be a folder, not a file", dir.display())));
    }
    // Every file of an existing folder is replaced, as before issue 33 (`synth --out` names the
    // character's own folder); one holding a folder or a link is refused.
    atomic::write_dir_atomic(dir, &|_| true, |tmp| {
        write_rest_obj(character, &tmp.join(MESH_FILE))?;
        rig_json::write(&character.truth, &tmp.join(TRUTH_FILE))?;
        write_regions(character, &tmp.join(REGIONS_FILE))?;
        formats::write(&character.animation, &tmp.join(CACHE_FILE))?;
        formats::write(&character.skinning, &tmp.join(SKINNING_FILE))
    })
}

/// The rest mesh as OBJ: one `g` group per piece, positions in the bind pose, faces 1-based.
fn write_rest_obj(character: &SynthCharacter, path: &Path) -> Result<()> {
    let rig = &character.truth;
    let topology = character.animation.topology.as_ref().ok_or_else(|| Error::invalid("synth", "the character has no topology"))?;
    atomic::write_file_atomic(path, |w| {
        let io = |e| Error::io(path, e);
        writeln!(w, "# skelcache synthetic character: rest (bind) pose, Y up, metres").map_err(io)?;
        for p in &rig.rest_positions {
            writeln!(w, "v {} {} {}", p[0], p[1], p[2]).map_err(io)?;
        }
        let mut pieces = character.animation.pieces.iter().peekable();
        for face in topology.faces() {
            // A piece's group starts at its first face, found by its first vertex.
            while let Some(piece) = pieces.peek() {
                if face.iter().any(|&v| v as usize >= piece.first_vertex) {
                    writeln!(w, "g {}", piece.name).map_err(io)?;
                    pieces.next();
                } else {
                    break;
                }
            }
            write!(w, "f").map_err(io)?;
            for &v in face {
                write!(w, " {}", v + 1).map_err(io)?;
            }
            writeln!(w).map_err(io)?;
        }
        Ok(())
    })
}

fn write_regions(character: &SynthCharacter, path: &Path) -> Result<()> {
    let text = serde_json::to_string(&character.regions).map_err(|e| Error::invalid("regions", e.to_string()))?;
    atomic::write_file_atomic(path, |w| w.write_all(text.as_bytes()).map_err(|e| Error::io(path, e)))
}

/// Reads `regions.json` back.
pub fn read_regions(path: &Path) -> Result<crate::synth::Regions> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    serde_json::from_str(&text).map_err(|e| Error::format(path, None, format!("not a regions file: {e}")))
}
