//! The readers under test, each with its valid seed files and the mutations that know its
//! structure. Seeds are the shipped files (`fixtures/synth_small`, `../shared/data`) and files
//! made from them by skelcache's own writers, some cut to a few frames so that an input is cheap
//! and a mutation lands in the structure more often than in the bulk of the data.

use std::path::{Path, PathBuf};

use serde_json::Value;
use skelcache::detail::io::{model_file_of_payload, model_from_bytes, model_to_bytes, payload_of_model_file, read_model, BasisStorage};
use skelcache::detail::{fit_detail_model, DetailOptions, ModelChoice, ModelKind};
use skelcache::formats::{self, ReadOptions};
use skelcache::model::{MeshAnimation, Rig};
use skelcache::Error;

use super::{glb, EVALUATION_FACTOR, GLTF_JSON_FACTOR};
use super::mutate::{mutate_bytes, mutate_field, mutate_json, mutate_text, Endian, Field, FieldKind, JsonFormat, Log, EXTREME_INTS};
use super::rng::Rng;

/// One input: the files to write into an empty folder (a name ending in '/' is a folder), the
/// path handed to the reader, and the names of which an error message must contain one.
pub struct Case {
    pub files: Vec<(String, Vec<u8>)>,
    pub entry: String,
    pub names: Vec<String>,
    pub options: ReadOptions,
    pub log: Log,
}

impl Case {
    fn single(name: &str, bytes: Vec<u8>, log: Log) -> Case {
        Case { files: vec![(name.to_string(), bytes)], entry: name.to_string(), names: vec![name.to_string()], options: ReadOptions::default(), log }
    }

    pub fn input_bytes(&self) -> usize {
        self.files.iter().map(|(_, b)| b.len()).sum()
    }
}

pub struct Target {
    pub name: &'static str,
    /// Inputs of the fixed-seed run in `cargo test`.
    pub ci_inputs: usize,
    pub make: fn(&Corpus, &mut Rng) -> Case,
    pub read: fn(&Corpus, &Path, &Case) -> Result<(), Error>,
    /// What a reader may hold beyond `INPUT_FACTOR` times the input, for one input (glTF: its
    /// JSON parsed into the crate's structures, and the evaluation its clip asks for).
    pub extra_allowance: Option<fn(&Path, &Case) -> usize>,
}

/// Every reader of the project, in the order of the report.
pub fn targets() -> Vec<Target> {
    vec![
        Target { name: "pc2", ci_inputs: 8000, make: make_pc2, read: read_point_cache, extra_allowance: None },
        Target { name: "mdd", ci_inputs: 8000, make: make_mdd, read: read_point_cache, extra_allowance: None },
        Target { name: "obj", ci_inputs: 5000, make: make_obj, read: read_point_cache, extra_allowance: None },
        Target { name: "obj-sequence", ci_inputs: 2000, make: make_obj_sequence, read: read_point_cache, extra_allowance: None },
        Target { name: "obj-topology", ci_inputs: 2000, make: make_obj_topology, read: read_point_cache, extra_allowance: None },
        Target { name: "gltf", ci_inputs: 5000, make: make_gltf, read: read_gltf, extra_allowance: Some(gltf_allowance) },
        Target { name: "bvh", ci_inputs: 5000, make: make_bvh, read: read_skeleton, extra_allowance: None },
        Target { name: "rig-json", ci_inputs: 3000, make: make_rig_json, read: read_skeleton, extra_allowance: None },
        Target { name: "model", ci_inputs: 4000, make: make_model, read: read_model_file, extra_allowance: None },
        Target { name: "model-in-stage", ci_inputs: 2000, make: make_stage_model, read: read_stage_model, extra_allowance: None },
    ]
}

/// A glTF seed: the file's JSON parsed once, its BIN chunk (GLB), and its clips' names.
pub struct GltfSeed {
    name: &'static str,
    json: Value,
    bin: Option<Vec<u8>>,
    clips: Vec<String>,
}

/// A detail model file and the offsets of its payload words that look like counts or codes.
pub struct ModelSeed {
    bytes: Vec<u8>,
    count_offsets: Vec<usize>,
}

/// The valid files every input starts from.
pub struct Corpus {
    pc2: Vec<Vec<u8>>,
    mdd: Vec<Vec<u8>>,
    obj: Vec<u8>,
    obj_vertices: usize,
    sequence: Vec<(String, Vec<u8>)>,
    gltf: Vec<GltfSeed>,
    bvh: Vec<Vec<u8>>,
    rigs: Vec<Value>,
    models: Vec<ModelSeed>,
    stage_model: ModelSeed,
    stage_shapes: Vec<skelcache::model::BlendShape>,
    /// Every seed's bytes, for splices across formats.
    donors: Vec<Vec<u8>>,
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/synth_small").join(name)
}

/// A file of the shared test data (../shared/data beside the checkout, or two levels up for a
/// worktree under /work/wt/NAME).
pub fn shared(name: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let near = root.join("../shared/data").join(name);
    if near.exists() {
        near
    } else {
        root.join("../../shared/data").join(name)
    }
}

fn read_bytes(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("fuzz seed {}: {e}", path.display()))
}

/// The first `frames` frames of `anim`.
fn first_frames(anim: &MeshAnimation, frames: usize) -> MeshAnimation {
    let mut cut = anim.clone();
    cut.positions.truncate(frames * anim.vertex_count);
    cut
}

/// The bytes skelcache's own writer gives for `anim` in the format of `name`.
fn written(anim: &MeshAnimation, dir: &Path, name: &str) -> Vec<u8> {
    let path = dir.join(name);
    formats::write(anim, &path).unwrap_or_else(|e| panic!("fuzz seed {name}: {e}"));
    read_bytes(&path)
}

fn model_seed(bytes: Vec<u8>) -> ModelSeed {
    let payload = payload_of_model_file(&bytes).expect("a model file");
    // Little-endian words below ten million are the format's counts, sizes and codes.
    let count_offsets = (0..payload.len().saturating_sub(7))
        .filter(|&at| {
            let w = u64::from_le_bytes(payload[at..at + 8].try_into().unwrap());
            (1..10_000_000).contains(&w)
        })
        .collect();
    ModelSeed { bytes, count_offsets }
}

impl Corpus {
    pub fn load() -> Corpus {
        let scratch = tempfile::tempdir().expect("a scratch folder");
        let dir = scratch.path();
        let options = ReadOptions { topology: Some(fixture("character.obj")), ..Default::default() };
        let anim = formats::read(&fixture("character.pc2"), &options).expect("the fixture reads");
        let short = first_frames(&anim, 3);

        let pc2 = vec![written(&short, dir, "short.pc2"), read_bytes(&fixture("character.pc2"))];

        // MDD: as the writer lays it out, with the uncounted rest frame Blender adds, with all-zero times.
        let mdd_plain = written(&short, dir, "short.mdd");
        let times_end = 8 + 4 * 3;
        let frame_bytes = 12 * anim.vertex_count;
        let mut mdd_rest = mdd_plain.clone();
        mdd_rest.splice(times_end..times_end, mdd_plain[times_end..times_end + frame_bytes].to_vec());
        let mut mdd_zero_times = mdd_plain.clone();
        mdd_zero_times[8..times_end].iter_mut().for_each(|b| *b = 0);
        let mdd = vec![mdd_plain, mdd_rest, mdd_zero_times];

        let obj = read_bytes(&fixture("character.obj"));
        formats::write(&short, &dir.join("seq")).expect("an OBJ sequence");
        let mut sequence: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir.join("seq"))
            .expect("the sequence folder")
            .map(|e| {
                let path = e.expect("a sequence entry").path();
                (path.file_name().unwrap().to_string_lossy().into_owned(), read_bytes(&path))
            })
            .collect();
        sequence.sort();

        // Fox first: the seed of most glTF inputs (small, skinned, three clips).
        let gltf: Vec<GltfSeed> = ["Fox.glb", "RobotExpressive.glb", "CesiumMan.gltf"]
            .into_iter()
            .map(|name| {
                let bytes = read_bytes(&shared(&format!("gltf/{name}")));
                let (json, bin) = glb::split(&bytes).unwrap_or((bytes, None));
                let json: Value = serde_json::from_slice(&json).expect("glTF JSON");
                let clips = json["animations"].as_array().into_iter().flatten().filter_map(|a| a["name"].as_str().map(str::to_string)).collect();
                GltfSeed { name, json, bin, clips }
            })
            .collect();

        // BVH: the hierarchy with three frames of motion (the reader stops at MOTION), and whole files.
        let bvh_full: Vec<Vec<u8>> = ["bvh/test_mocapbank.bvh", "bvh/test_freebvh.bvh"].iter().map(|p| read_bytes(&shared(p))).collect();
        let mut bvh: Vec<Vec<u8>> = bvh_full
            .iter()
            .map(|full| {
                let text = String::from_utf8_lossy(full);
                let motion = text.find("MOTION").expect("a MOTION section");
                let lines: Vec<&str> = text[motion..].lines().take(6).collect();
                format!("{}{}\n", &text[..motion], lines.join("\n")).into_bytes()
            })
            .collect();
        bvh.extend(bvh_full);

        // Rig JSON: the fixture's truth with two frames of motion, and whole.
        let truth: Value = serde_json::from_slice(&read_bytes(&fixture("truth.json"))).expect("truth.json");
        let mut cut = truth.clone();
        cut["joint_world"].as_array_mut().expect("joint_world").truncate(2);
        let rigs = vec![cut, truth];

        // Detail models of every kind, trained on the fixture against its true rig.
        let rig: Rig = skelcache::formats::rig_json::read(&fixture("truth.json")).expect("the fixture's rig");
        let train: Vec<usize> = (0..anim.frame_count()).collect();
        let fitted: Vec<_> = [ModelKind::Sgplvm, ModelKind::Gp, ModelKind::Linear, ModelKind::None]
            .into_iter()
            .map(|kind| {
                let options = DetailOptions { model: ModelChoice::Fixed(kind), ..DetailOptions::default() };
                fit_detail_model(&anim, &rig, &train, &options).unwrap_or_else(|e| panic!("fuzz seed model {}: {e}", kind.name()))
            })
            .collect();
        let models: Vec<ModelSeed> = fitted.iter().map(|m| model_seed(model_to_bytes(m, BasisStorage::Inline))).collect();
        let stage_model = model_seed(model_to_bytes(&fitted[1], BasisStorage::BlendShapes));
        let stage_shapes = fitted[1].basis.shapes();

        let mut donors: Vec<Vec<u8>> = pc2.iter().chain(&mdd).chain(&bvh).cloned().collect();
        donors.push(obj.clone());
        donors.extend(models.iter().map(|m| m.bytes.clone()));
        donors.push(serde_json::to_vec(&rigs[0]).unwrap());
        donors.extend(gltf.iter().map(|g| serde_json::to_vec(&g.json).unwrap()));
        let obj_vertices = anim.vertex_count;
        Corpus { pc2, mdd, obj, obj_vertices, sequence, gltf, bvh, rigs, models, stage_model, stage_shapes, donors }
    }

    fn donors(&self) -> Vec<&[u8]> {
        self.donors.iter().map(Vec::as_slice).collect()
    }

    /// `n` rounds (1 to 3, mostly 1) of mutations.
    fn rounds(rng: &mut Rng) -> usize {
        *rng.pick(&[1, 1, 1, 2, 2, 3])
    }
}

/// A seed: the first one (the cut-down file) four times out of five.
fn seed_of<'a, T>(rng: &mut Rng, seeds: &'a [T]) -> &'a T {
    if seeds.len() == 1 || rng.chance(0.8) {
        &seeds[0]
    } else {
        &seeds[1 + rng.below(seeds.len() - 1)]
    }
}

/// Header fields by (name, byte offset, kind).
fn fields(table: &[(&'static str, usize, FieldKind)]) -> Vec<Field> {
    table.iter().map(|&(name, offset, kind)| Field { name, offset, kind }).collect()
}

fn pc2_fields() -> Vec<Field> {
    use FieldKind::{Float, Int};
    fields(&[("version", 12, Int), ("points", 16, Int), ("start frame", 20, Float), ("sample rate", 24, Float), ("samples", 28, Int)])
}

/// The counts and the times of the three frames of the seeds.
fn mdd_fields() -> Vec<Field> {
    use FieldKind::{Float, Int};
    fields(&[("frames", 0, Int), ("points", 4, Int), ("time of frame 0", 8, Float), ("time of frame 1", 12, Float), ("time of frame 2", 16, Float)])
}

fn mutate_binary(corpus: &Corpus, rng: &mut Rng, mut data: Vec<u8>, fields: &[Field], endian: Endian, log: &mut Log) -> Vec<u8> {
    for _ in 0..Corpus::rounds(rng) {
        if rng.chance(0.5) {
            let field = *rng.pick(fields);
            mutate_field(rng, &mut data, field, endian, log);
        } else {
            mutate_bytes(rng, &mut data, &corpus.donors(), endian, log);
        }
    }
    data
}

fn make_pc2(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let seed = seed_of(rng, &corpus.pc2).clone();
    let data = mutate_binary(corpus, rng, seed, &pc2_fields(), Endian::Little, &mut log);
    Case::single("input.pc2", data, log)
}

fn make_mdd(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let seed = corpus.mdd[rng.below(corpus.mdd.len())].clone();
    let data = mutate_binary(corpus, rng, seed, &mdd_fields(), Endian::Big, &mut log);
    Case::single("input.mdd", data, log)
}

/// Words of OBJ: its statements, face-corner forms, and indices at the edges of the mesh's vertices.
fn obj_words(vertices: usize) -> Vec<String> {
    let v = vertices as i64;
    let mut words: Vec<String> = ["v", "f", "vt", "vn", "#", "o", "g", "s", "1/2/3", "1//1", "//", "/1", "1/", "f1", "v1"].map(String::from).to_vec();
    words.extend([v, v + 1, -v, -v - 1, 0].map(|i| i.to_string()));
    words
}

const OBJ_LINES: &[&str] = &[
    "f 1 2",
    "f 0 0 0",
    "f 1 1 1",
    "v 1 2",
    "v nan nan nan",
    "v 1e39 0 0",
    "f -1 -2 -3",
    "f 1 2 4294967297",
    "f 1/1/1 2//2 3/3",
    "v 0 0 0 1 1 1 1",
    "vt 0 0",
    "\u{feff}v 0 0 0",
];

fn mutate_obj_text(corpus: &Corpus, rng: &mut Rng, mut data: Vec<u8>, log: &mut Log) -> Vec<u8> {
    let words = obj_words(corpus.obj_vertices);
    let lines: Vec<String> = OBJ_LINES.iter().map(|s| s.to_string()).collect();
    for _ in 0..Corpus::rounds(rng) {
        if rng.chance(0.6) {
            mutate_text(rng, &mut data, &words, &lines, log);
        } else {
            mutate_bytes(rng, &mut data, &corpus.donors(), Endian::Little, log);
        }
    }
    data
}

fn make_obj(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let data = mutate_obj_text(corpus, rng, corpus.obj.clone(), &mut log);
    Case::single("input.obj", data, log)
}

fn make_obj_sequence(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let mut files: Vec<(String, Vec<u8>)> = corpus.sequence.iter().map(|(n, b)| (format!("seq/{n}"), b.clone())).collect();
    let which = rng.below(files.len());
    if rng.chance(0.7) {
        log.push(format!("sequence: mutate {}", files[which].0));
        let data = std::mem::take(&mut files[which].1);
        files[which].1 = mutate_obj_text(corpus, rng, data, &mut log);
    } else {
        // The set of files: one missing, renamed without a number or to a number already taken
        // or too large for any integer, an empty or foreign file, a folder named like a frame.
        match rng.below(6) {
            0 => {
                log.push(format!("sequence: remove {}", files[which].0));
                files.remove(which);
            }
            1 => {
                let name = *rng.pick(&["seq/frame.obj", "seq/frame_0.obj", "seq/frame_99999999999999999999999.obj", "seq/frame_-1.obj"]);
                log.push(format!("sequence: rename {} to {name}", files[which].0));
                files[which].0 = name.to_string();
            }
            2 => {
                log.push("sequence: add an empty seq/frame_0100.obj".into());
                files.push(("seq/frame_0100.obj".into(), Vec::new()));
            }
            3 => {
                log.push("sequence: add seq/notes.txt".into());
                files.push(("seq/notes.txt".into(), b"not a frame".to_vec()));
            }
            4 => {
                log.push("sequence: add a folder seq/frame_0050.obj/".into());
                files.push(("seq/frame_0050.obj/".into(), Vec::new()));
            }
            _ => {
                log.push("sequence: keep only the first frame".into());
                files.truncate(1);
            }
        }
    }
    let mut names: Vec<String> = files.iter().filter_map(|(n, _)| n.trim_end_matches('/').rsplit('/').next().map(str::to_string)).collect();
    names.push("seq".into());
    let entry = if rng.chance(0.8) { "seq".to_string() } else { "seq/frame_*.obj".to_string() };
    Case { files, entry, names, options: ReadOptions::default(), log }
}

fn make_obj_topology(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let mesh = mutate_obj_text(corpus, rng, corpus.obj.clone(), &mut log);
    let files = vec![("cache.pc2".to_string(), corpus.pc2[0].clone()), ("mesh.obj".to_string(), mesh)];
    let options = ReadOptions { topology: Some(PathBuf::from("mesh.obj")), ..Default::default() };
    Case { files, entry: "cache.pc2".into(), names: vec!["cache.pc2".into(), "mesh.obj".into()], options, log }
}

fn read_point_cache(_: &Corpus, dir: &Path, case: &Case) -> Result<(), Error> {
    let mut options = case.options.clone();
    options.topology = options.topology.map(|t| dir.join(t));
    formats::read(&dir.join(&case.entry), &options).map(drop)
}

/// glTF keys whose value (or whose array's elements) index another array of the document.
fn gltf_is_index(key: Option<&str>) -> bool {
    matches!(
        key,
        Some(
            "scene" | "nodes" | "children" | "mesh" | "skin" | "camera" | "joints" | "skeleton" | "inverseBindMatrices" | "indices"
                | "material" | "sampler" | "node" | "input" | "output" | "bufferView" | "buffer" | "index" | "source" | "POSITION"
                | "NORMAL" | "TANGENT" | "TEXCOORD_0" | "TEXCOORD_1" | "COLOR_0" | "JOINTS_0" | "WEIGHTS_0" | "JOINTS_1" | "WEIGHTS_1"
        )
    )
}

/// The length of the top-level array a glTF index under `key` points into.
fn gltf_target_len(root: &Value, key: &str) -> Option<usize> {
    let array = match key {
        "scene" => "scenes",
        "nodes" | "children" | "joints" | "skeleton" | "node" => "nodes",
        "mesh" => "meshes",
        "skin" => "skins",
        "camera" => "cameras",
        "material" => "materials",
        "bufferView" => "bufferViews",
        "buffer" => "buffers",
        "index" => "textures",
        "source" => "images",
        "sampler" => return None,
        _ => "accessors",
    };
    root[array].as_array().map(Vec::len)
}

const GLTF_WORDS: &[&str] = &[
    "SCALAR", "VEC2", "VEC3", "VEC4", "MAT2", "MAT3", "MAT4", "LINEAR", "STEP", "CUBICSPLINE", "translation", "rotation", "scale",
    "weights", "", "2.0", "1.0", "data:application/octet-stream;base64,AAAA", "missing.bin", "http://example.com/a.bin",
];

fn make_gltf(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let seed = &corpus.gltf[if rng.chance(0.6) { 0 } else { 1 + rng.below(corpus.gltf.len() - 1) }];
    let mut json = seed.json.clone();
    let mut bin = seed.bin.clone();
    let format = JsonFormat { is_index: &gltf_is_index, target_len: &gltf_target_len, words: GLTF_WORDS };
    let rounds = Corpus::rounds(rng);
    let mut whole_file_rounds = 0;
    for _ in 0..rounds {
        match rng.below(10) {
            0..=5 => mutate_json(rng, &mut json, &format, &mut log),
            6 | 7 if bin.is_some() => {
                log.push("in the BIN chunk:".into());
                mutate_bytes(rng, bin.as_mut().unwrap(), &corpus.donors(), Endian::Little, &mut log);
            }
            _ => whole_file_rounds += 1,
        }
    }
    let text = serde_json::to_vec(&json).expect("JSON");
    let mut data = if bin.is_some() || seed.name.ends_with(".glb") { glb::join(&text, bin.as_deref()) } else { text };
    for _ in 0..whole_file_rounds {
        // (An earlier round may have cut the header.)
        let json_len = data.get(12..16).map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize);
        if let (true, Some(json_len)) = (seed.name.ends_with(".glb") && rng.chance(0.6), json_len) {
            use FieldKind::Int;
            let fields = fields(&[
                ("GLB version", 4, Int),
                ("GLB length", 8, Int),
                ("JSON chunk length", 12, Int),
                ("JSON chunk type", 16, Int),
                ("BIN chunk length", 20 + json_len, Int),
                ("BIN chunk type", 24 + json_len, Int),
            ]);
            let field = *rng.pick(&fields);
            mutate_field(rng, &mut data, field, Endian::Little, &mut log);
        } else {
            mutate_bytes(rng, &mut data, &corpus.donors(), Endian::Little, &mut log);
        }
    }
    let mut case = Case::single(seed.name, data, log);
    // Sometimes a clip by name (the file's or one it lacks), sometimes a rate of our own.
    match rng.below(5) {
        0 if !seed.clips.is_empty() => case.options.clip = Some(rng.pick(&seed.clips).clone()),
        1 => case.options.clip = Some("no such clip".into()),
        2 => case.options.fps = Some(*rng.pick(&[6.0, 60.0, 0.5])),
        _ => {}
    }
    case
}

fn read_gltf(_: &Corpus, dir: &Path, case: &Case) -> Result<(), Error> {
    formats::gltf::read(&dir.join(&case.entry), &case.options).map(drop)
}

/// A glTF input's JSON (the chunk of a .glb, or the whole .gltf), and what reading it evaluates
/// by the reader's own account (none when it is refused before).
fn gltf_allowance(dir: &Path, case: &Case) -> usize {
    let bytes = &case.files[0].1;
    let json = glb::split(bytes).map_or(bytes.len(), |(json, _)| json.len());
    let evaluation = formats::gltf::evaluation_bytes(&dir.join(&case.entry), &case.options).unwrap_or(0);
    GLTF_JSON_FACTOR * json + EVALUATION_FACTOR * evaluation
}

const BVH_WORDS: &[&str] = &[
    "HIERARCHY", "ROOT", "JOINT", "End", "Site", "{", "}", "OFFSET", "CHANNELS", "MOTION", "Frames:", "Frame", "Time:", "Xposition",
    "Yrotation", "6", "3", "0", "7", "-1", "1000000",
];

fn make_bvh(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let mut data = seed_of(rng, &corpus.bvh).clone();
    let words: Vec<String> = BVH_WORDS.iter().map(|s| s.to_string()).collect();
    let lines: Vec<String> =
        ["ROOT x {", "JOINT y {", "End Site {", "}", "{", "OFFSET 0 0", "CHANNELS 3 Xrotation Yrotation Zrotation", "OFFSET nan 0 0"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    for _ in 0..Corpus::rounds(rng) {
        if rng.chance(0.7) {
            mutate_text(rng, &mut data, &words, &lines, &mut log);
        } else {
            mutate_bytes(rng, &mut data, &corpus.donors(), Endian::Little, &mut log);
        }
    }
    Case::single("input.bvh", data, log)
}

fn rig_is_index(key: Option<&str>) -> bool {
    matches!(key, Some("parent" | "joint_indices" | "influences"))
}

fn rig_target_len(root: &Value, _: &str) -> Option<usize> {
    root["joints"].as_array().map(Vec::len)
}

const RIG_WORDS: &[&str] = &["Linear", "DualQuaternion", "skelcache.rig", "", "x"];

fn make_rig_json(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let mut json = seed_of(rng, &corpus.rigs).clone();
    let format = JsonFormat { is_index: &rig_is_index, target_len: &rig_target_len, words: RIG_WORDS };
    let mut byte_rounds = 0;
    for _ in 0..Corpus::rounds(rng) {
        if rng.chance(0.7) {
            mutate_json(rng, &mut json, &format, &mut log);
        } else {
            byte_rounds += 1;
        }
    }
    let mut data = serde_json::to_vec(&json).expect("JSON");
    for _ in 0..byte_rounds {
        mutate_bytes(rng, &mut data, &corpus.donors(), Endian::Little, &mut log);
    }
    Case::single("rig.json", data, log)
}

fn read_skeleton(_: &Corpus, dir: &Path, case: &Case) -> Result<(), Error> {
    skelcache::flow::read_given_skeleton(&dir.join(&case.entry)).map(drop)
}

/// A model file mutated inside its payload and sealed again (length and checksum right, so the
/// parser behind them is reached), or mutated as a file (the seal itself broken).
fn mutate_model(corpus: &Corpus, rng: &mut Rng, seed: &ModelSeed, log: &mut Log) -> Vec<u8> {
    if rng.chance(0.25) {
        let mut data = seed.bytes.clone();
        for _ in 0..Corpus::rounds(rng) {
            mutate_bytes(rng, &mut data, &corpus.donors(), Endian::Little, log);
        }
        return data;
    }
    let mut payload = payload_of_model_file(&seed.bytes).expect("a model file").to_vec();
    for _ in 0..Corpus::rounds(rng) {
        if rng.chance(0.6) && !seed.count_offsets.is_empty() {
            let at = *rng.pick(&seed.count_offsets);
            if at + 8 > payload.len() {
                continue;
            }
            let old = u64::from_le_bytes(payload[at..at + 8].try_into().unwrap());
            let extremes = [u64::MAX, i64::MAX as u64, 1 << 61, (1 << 61) + 1, 1 << 32, u32::MAX as u64];
            let new = match rng.below(3) {
                0 => *rng.pick(EXTREME_INTS) as u64,
                1 => *rng.pick(&extremes),
                _ => *rng.pick(&[old.wrapping_add(1), old.wrapping_sub(1), old.wrapping_mul(2), old / 2]),
            };
            payload[at..at + 8].copy_from_slice(&new.to_le_bytes());
            log.push(format!("model: payload word at {at} (was {old}) = {new}, sealed"));
        } else {
            mutate_bytes(rng, &mut payload, &corpus.donors(), Endian::Little, log);
            log.push("model: the payload above sealed again".into());
        }
    }
    model_file_of_payload(&payload)
}

fn make_model(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let seed = &corpus.models[rng.below(corpus.models.len())];
    let data = mutate_model(corpus, rng, seed, &mut log);
    Case::single("input.skdetail", data, log)
}

fn read_model_file(_: &Corpus, dir: &Path, case: &Case) -> Result<(), Error> {
    read_model(&dir.join(&case.entry)).map(drop)
}

fn make_stage_model(corpus: &Corpus, rng: &mut Rng) -> Case {
    let mut log = Log::new();
    let data = mutate_model(corpus, rng, &corpus.stage_model, &mut log);
    Case::single("payload.skdetail", data, log)
}

/// The payload of a rig stage's model prim, read with the stage's blend shapes.
fn read_stage_model(corpus: &Corpus, dir: &Path, case: &Case) -> Result<(), Error> {
    let path = dir.join(&case.entry);
    let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
    model_from_bytes(&bytes, &path, Some(&corpus.stage_shapes)).map(drop)
}
