//! The `Bridge` the Python package registers (python/skelcache/bridge.py): rig stages and point
//! caches that go through pxr and alembic3d, seen from Rust. This file only converts `RigStage`
//! to and from the rig dict of python/skelcache/usd/__init__.py.

use std::path::{Path, PathBuf};

use numpy::ndarray::{Array2, Array3, Array4};
use numpy::IntoPyArray;
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyDict, PyList};

use super::{animation_dict, pieces_from, pieces_list, python_error, set_timing_and_source, timing_and_source_from, topology_from, transforms_array, with_array};
use crate::error::{Error, Result};
use crate::detail::{ModelKind, ResidualSpace, RotationRepresentation};
use crate::formats::bridge::{Bridge, StageBytes};
use crate::model::rig_stage::usd_joint_paths;
use crate::model::{BlendShape, BlendShapeData, DetailLayer, Material, MeshAnimation, MeshRender, RenderData, Rig, RigStage, SkinWeights, Skeleton, SkinningMethod, TextureImage, Transform, UpAxis};

pub(super) struct PyBridge(pub Py<PyAny>);

fn call<'py>(py: Python<'py>, bridge: &Py<PyAny>, method: &str, path: &Path, args: impl pyo3::call::PyCallArgs<'py>) -> Result<Bound<'py, PyAny>> {
    bridge.bind(py).call_method1(method, args).map_err(|e| python_error(py, &e, path))
}

fn shaped<'py, T: numpy::Element>(py: Python<'py>, shape: &[usize], data: Vec<T>) -> PyResult<Bound<'py, PyAny>> {
    let err = |e: numpy::ndarray::ShapeError| pyo3::exceptions::PyValueError::new_err(e.to_string());
    Ok(match *shape {
        [a, b] => Array2::from_shape_vec((a, b), data).map_err(err)?.into_pyarray(py).into_any(),
        [a, b, c] => Array3::from_shape_vec((a, b, c), data).map_err(err)?.into_pyarray(py).into_any(),
        [a, b, c, d] => Array4::from_shape_vec((a, b, c, d), data).map_err(err)?.into_pyarray(py).into_any(),
        _ => data.into_pyarray(py).into_any(),
    })
}

fn rig_stage_dict<'py>(py: Python<'py>, stage: &RigStage) -> PyResult<Bound<'py, PyDict>> {
    let rig = &stage.rig;
    let (j, v, k) = (rig.skeleton.joint_count(), rig.rest_positions.len(), rig.weights.influences);
    let d = PyDict::new(py);
    d.set_item("rest_positions", shaped(py, &[v, 3], rig.rest_positions.iter().flatten().copied().collect::<Vec<f32>>())?)?;
    d.set_item("face_vertex_counts", stage.topology.face_vertex_counts.iter().map(|&n| n as i32).collect::<Vec<i32>>().into_pyarray(py))?;
    d.set_item("face_vertex_indices", stage.topology.face_vertex_indices.iter().map(|&n| n as i32).collect::<Vec<i32>>().into_pyarray(py))?;
    d.set_item("joint_names", rig.skeleton.joint_names.clone())?;
    d.set_item("joint_paths", usd_joint_paths(&rig.skeleton.joint_names, &rig.skeleton.parents))?;
    d.set_item("parents", rig.skeleton.parents.iter().map(|p| p.map_or(-1, |p| p as i64)).collect::<Vec<i64>>())?;
    d.set_item("bind_transforms", shaped(py, &[j, 4, 4], transforms_array(&rig.skeleton.bind_transforms))?)?;
    d.set_item("joint_world", shaped(py, &[rig.frame_count(), j, 4, 4], transforms_array(&rig.joint_world))?)?;
    d.set_item("joint_indices", shaped(py, &[v, k], rig.weights.joint_indices.iter().map(|&i| i as i32).collect::<Vec<i32>>())?)?;
    d.set_item("joint_weights", shaped(py, &[v, k], rig.weights.weights.clone())?)?;
    d.set_item("fps", stage.fps)?;
    d.set_item("start_frame", stage.start_frame)?;
    d.set_item("up_axis", match stage.up_axis { Some(UpAxis::Z) => "Z", _ => "Y" })?;
    d.set_item("meters_per_unit", stage.meters_per_unit)?;
    d.set_item("skinning_method", match rig.method { SkinningMethod::DualQuaternion => "dualQuaternion", SkinningMethod::Linear => "linear" })?;
    d.set_item("name", &stage.name)?;
    d.set_item("pieces", pieces_list(py, &stage.pieces)?)?;
    set_timing_and_source(&d, stage.sample_times.as_deref(), stage.frames_per_second, stage.source.as_ref())?;
    if let Some(render) = &stage.render {
        d.set_item("render", render_dict(py, render)?)?;
    }
    if let Some(detail) = &stage.detail {
        let shapes = detail.shape_offsets.len();
        // Sparse, as the stage stores them: per shape the points it moves and their offsets.
        let offsets = PyList::empty(py);
        let points = PyList::empty(py);
        for shape in &detail.shape_offsets {
            offsets.append(shaped(py, &[shape.offsets.len(), 3], shape.offsets.as_flattened().to_vec())?)?;
            points.append(shape.points.iter().map(|&p| p as i32).collect::<Vec<i32>>().into_pyarray(py))?;
        }
        d.set_item("blend_shape_offsets", offsets)?;
        d.set_item("blend_shape_point_indices", points)?;
        d.set_item("blend_shape_weights", shaped(py, &[detail.shape_weights.len(), shapes], detail.shape_weights.iter().flatten().copied().collect::<Vec<f32>>())?)?;
        if !detail.model_payload.is_empty() {
            let m = PyDict::new(py);
            m.set_item("model_type", detail.model_type.name())?;
            m.set_item("vertex_count", v)?;
            m.set_item("basis_size", shapes)?;
            m.set_item("weight_offset", detail.weight_offset.clone())?;
            m.set_item("weight_scale", detail.weight_scale.clone())?;
            m.set_item("rotation_feature", detail.rotation_feature.usd_token())?;
            m.set_item("history", detail.history)?;
            m.set_item("residual_space", detail.residual_space.name())?;
            m.set_item("training_range", detail.training_range)?;
            m.set_item("training_rmse_pct", detail.training_rmse_pct)?;
            m.set_item("payload", PyBytes::new(py, &detail.model_payload))?;
            d.set_item("detail_model", m)?;
        }
    }
    Ok(d)
}

/// `RenderData` as the rig dict's "render": {"meshes": [{"uv": (V, 2) float32 or None, "material":
/// index or None}], "materials": [{"name", "base_color", "metallic", "roughness", "texture": {"name",
/// "mime_type", "bytes"} or None}]}.
fn render_dict<'py>(py: Python<'py>, render: &RenderData) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let meshes = PyList::empty(py);
    for mesh in &render.meshes {
        let m = PyDict::new(py);
        match &mesh.uv {
            Some(uv) => m.set_item("uv", shaped(py, &[uv.len(), 2], uv.as_flattened().to_vec())?)?,
            None => m.set_item("uv", py.None())?,
        }
        m.set_item("material", mesh.material)?;
        meshes.append(m)?;
    }
    d.set_item("meshes", meshes)?;
    let materials = PyList::empty(py);
    for material in &render.materials {
        let m = PyDict::new(py);
        m.set_item("name", &material.name)?;
        m.set_item("base_color", material.base_color.to_vec())?;
        m.set_item("metallic", material.metallic)?;
        m.set_item("roughness", material.roughness)?;
        match &material.base_color_texture {
            Some(t) => {
                let texture = PyDict::new(py);
                texture.set_item("name", &t.name)?;
                texture.set_item("mime_type", &t.mime_type)?;
                texture.set_item("bytes", PyBytes::new(py, &t.bytes))?;
                m.set_item("texture", texture)?;
            }
            None => m.set_item("texture", py.None())?,
        }
        materials.append(m)?;
    }
    d.set_item("materials", materials)?;
    Ok(d)
}

/// `render_dict`'s form read back (a rig stage's UVs and materials, for the .glb writers), checked
/// against the rig's number of `meshes`.
fn render_from_dict(value: &Bound<'_, PyAny>, meshes: usize, path: &Path) -> Result<RenderData> {
    let bad = |msg: String| Error::format(path, None, format!("render: {msg}"));
    fn get<'py>(d: &Bound<'py, PyAny>, key: &str) -> Option<Bound<'py, PyAny>> {
        d.get_item(key).ok().filter(|v| !v.is_none())
    }
    fn list<'py>(d: &Bound<'py, PyAny>, key: &str, path: &Path) -> Result<Vec<Bound<'py, PyAny>>> {
        match get(d, key) {
            Some(l) => l.try_iter().and_then(|i| i.collect::<PyResult<Vec<_>>>()).map_err(|_| Error::format(path, None, format!("render: {key} is not a list"))),
            None => Ok(Vec::new()),
        }
    }
    let mut render = RenderData::default();
    for (k, m) in list(value, "meshes", path)?.iter().enumerate() {
        let uv = match get(m, "uv") {
            Some(uv) => {
                let (flat, shape) = f32_array(&uv, &format!("render.meshes[{k}].uv"), path)?;
                expect_shape(&shape, &[None, Some(2)], &format!("render.meshes[{k}].uv"), path)?;
                Some(flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect::<Vec<_>>())
            }
            None => None,
        };
        let material = get(m, "material").map(|x| x.extract::<usize>()).transpose().map_err(|_| bad(format!("meshes[{k}].material is not an index")))?;
        render.meshes.push(MeshRender { uv, material });
    }
    for (k, m) in list(value, "materials", path)?.iter().enumerate() {
        let text = |key: &str| get(m, key).and_then(|x| x.extract::<String>().ok()).unwrap_or_default();
        let number = |key: &str, default: f32| get(m, key).and_then(|x| x.extract::<f32>().ok()).unwrap_or(default);
        let base_color: [f32; 4] = get(m, "base_color").and_then(|x| x.extract::<Vec<f32>>().ok()).and_then(|c| c.try_into().ok()).ok_or_else(|| bad(format!("materials[{k}].base_color is not 4 numbers")))?;
        let base_color_texture = match get(m, "texture") {
            Some(t) => Some(TextureImage {
                name: get(&t, "name").and_then(|x| x.extract().ok()).unwrap_or_default(),
                mime_type: get(&t, "mime_type").and_then(|x| x.extract().ok()).unwrap_or_default(),
                bytes: get(&t, "bytes").and_then(|b| b.downcast::<PyBytes>().ok().map(|b| b.as_bytes().to_vec())).ok_or_else(|| bad(format!("materials[{k}].texture.bytes is not bytes")))?,
            }),
            None => None,
        };
        render.materials.push(Material { name: text("name"), base_color, metallic: number("metallic", 1.0), roughness: number("roughness", 1.0), base_color_texture });
    }
    if render.meshes.len() != meshes {
        return Err(bad(format!("{} meshes' render data for {meshes} meshes", render.meshes.len())));
    }
    if let Some(k) = render.meshes.iter().position(|m| m.material.is_some_and(|i| i >= render.materials.len())) {
        return Err(bad(format!("meshes[{k}] names a material the stage does not have")));
    }
    Ok(render)
}

/// A numpy array (any dtype numpy converts to `dtype`, the name of `T`) as flat values with its shape.
fn number_array<T: numpy::Element + Copy>(obj: &Bound<'_, PyAny>, dtype: &str, what: &str, context: &Path) -> Result<(Vec<T>, Vec<usize>)> {
    with_array(obj, dtype, what, &context.display().to_string(), |flat: &[T], shape| Ok((flat.to_vec(), shape.to_vec())))
}

fn f64_array(obj: &Bound<'_, PyAny>, what: &str, context: &Path) -> Result<(Vec<f64>, Vec<usize>)> {
    number_array(obj, "float64", what, context)
}

/// Float32 data (points, offsets, weights) read as f32: no round trip through f64.
fn f32_array(obj: &Bound<'_, PyAny>, what: &str, context: &Path) -> Result<(Vec<f32>, Vec<usize>)> {
    number_array(obj, "float32", what, context)
}

fn expect_shape(shape: &[usize], expected: &[Option<usize>], what: &str, context: &Path) -> Result<()> {
    let ok = shape.len() == expected.len() && shape.iter().zip(expected).all(|(s, e)| e.is_none_or(|e| *s == e));
    if ok {
        Ok(())
    } else {
        Err(Error::format(context, None, format!("{what} has shape {shape:?}, expected {expected:?} (None = any)")))
    }
}

fn transforms(flat: &[f64]) -> Vec<Transform> {
    flat.chunks_exact(16).map(|m| Transform::from_row_slice(m)).collect()
}

/// The detail layer of a rig dict: the blend shapes (offsets, and weights unless a model predicts
/// them) and the model prim's attributes; None without detail blend shapes.
fn detail_from_dict(dict: &Bound<'_, PyDict>, v: usize, frames: usize, path: &Path) -> Result<Option<DetailLayer>> {
    let bad = |msg: String| Error::format(path, None, msg);
    let optional = |key: &str| dict.get_item(key).ok().flatten().filter(|v| !v.is_none());
    // Blend shapes come with their offsets and weights, or (read `unless-model` from a stage with
    // a model) with their offsets only.
    let names: Vec<String> = match optional("blend_shape_names") {
        Some(n) => n.extract().map_err(|_| bad("blend_shape_names is not a list of strings".into()))?,
        None => Vec::new(),
    };
    let shape_data = match optional("blend_shape_offsets") {
        Some(offsets) => {
            let offsets = blend_shapes_from(&offsets, optional("blend_shape_point_indices").as_ref(), v, path)?;
            let count = offsets.len();
            let weights = match optional("blend_shape_weights") {
                Some(weights) => {
                    let (weights, wshape) = f32_array(&weights, "blend_shape_weights", path)?;
                    expect_shape(&wshape, &[Some(frames), Some(count)], "blend_shape_weights", path)?;
                    weights.chunks_exact(count.max(1)).map(|w| w.to_vec()).collect()
                }
                None => Vec::new(),
            };
            Some((count, offsets, weights))
        }
        None if !names.is_empty() => Some((names.len(), Vec::new(), Vec::new())),
        None => None,
    };
    let detail = match shape_data {
        None => None,
        Some((shape_count, shape_offsets, shape_weights)) => {
            let model = optional("detail_model");
            let text = |key: &str| -> String { model.as_ref().and_then(|m| m.get_item(key).ok()).and_then(|x| x.extract().ok()).unwrap_or_default() };
            // The model prim's tokens, refused by name when skelcache does not write them; without
            // a model prim, the defaults of a stage whose detail is its authored weights.
            let (model_type, rotation_feature, residual_space) = match &model {
                Some(_) => (
                    known_token("model_type", &text("model_type"), ModelKind::from_name, path)?,
                    known_token("rotation_feature", &text("rotation_feature"), RotationRepresentation::from_usd_token, path)?,
                    known_token("residual_space", &text("residual_space"), ResidualSpace::from_name, path)?,
                ),
                None => (ModelKind::None, RotationRepresentation::default(), ResidualSpace::default()),
            };
            // Copied from the bytes' buffer: extracting a Vec<u8> would convert byte by byte.
            let payload: Vec<u8> = match model.as_ref().and_then(|m| m.get_item("payload").ok()) {
                None => Vec::new(),
                Some(p) => p.downcast::<PyBytes>().map_err(|_| bad("detail_model.payload is not bytes".into()))?.as_bytes().to_vec(),
            };
            let history = model.as_ref().and_then(|m| m.get_item("history").ok()).and_then(|x| x.extract::<usize>().ok()).unwrap_or(1);
            let range = model.as_ref().and_then(|m| m.get_item("training_range").ok()).and_then(|x| x.extract::<(f64, f64)>().ok()).unwrap_or((0.0, 0.0));
            let rmse = model.as_ref().and_then(|m| m.get_item("training_rmse_pct").ok()).and_then(|x| x.extract::<f64>().ok()).unwrap_or(0.0);
            let doubles = |key: &str| -> Vec<f64> {
                model.as_ref().and_then(|m| m.get_item(key).ok()).and_then(|x| x.extract::<Vec<f64>>().ok()).unwrap_or_default()
            };
            Some(DetailLayer {
                shape_count,
                shape_offsets,
                shape_weights,
                model_payload: payload,
                model_type,
                weight_offset: doubles("weight_offset"),
                weight_scale: doubles("weight_scale"),
                rotation_feature,
                history,
                residual_space,
                training_range: range,
                training_rmse_pct: rmse,
            })
        }
    };
    Ok(detail)
}

/// The blend shapes of a rig dict on a mesh of `v` points: sparse (`offsets` a list of `(n_k, 3)`
/// arrays, `points` the list of their point indices) or dense (`offsets` one `(B, V, 3)` array).
fn blend_shapes_from<'py>(offsets: &Bound<'py, PyAny>, points: Option<&Bound<'py, PyAny>>, v: usize, path: &Path) -> Result<Vec<BlendShape>> {
    let bad = |msg: String| Error::format(path, None, msg);
    let context = path.display().to_string();
    let Some(points) = points else {
        // Straight from numpy's buffer, a shape at a time.
        return with_array(offsets, "float32", "blend_shape_offsets", &context, |flat: &[f32], shape| {
            expect_shape(shape, &[None, Some(v), Some(3)], "blend_shape_offsets", path)?;
            Ok(flat.chunks_exact((v * 3).max(1)).map(|s| BlendShape::from_dense(s.as_chunks::<3>().0)).collect())
        });
    };
    let list = |x: &Bound<'py, PyAny>, what: &str| -> Result<Vec<Bound<'py, PyAny>>> {
        x.try_iter().and_then(|i| i.collect::<PyResult<Vec<_>>>()).map_err(|_| bad(format!("{what} is not a list of arrays")))
    };
    let (offsets, points) = (list(offsets, "blend_shape_offsets")?, list(points, "blend_shape_point_indices")?);
    if offsets.len() != points.len() {
        return Err(bad(format!("{} blend shapes' offsets but {} lists of point indices", offsets.len(), points.len())));
    }
    offsets
        .iter()
        .zip(&points)
        .enumerate()
        .map(|(k, (o, p))| {
            let (o, shape) = f32_array(o, &format!("blend_shape_offsets[{k}]"), path)?;
            let (p, _) = number_array::<i64>(p, "int64", &format!("blend_shape_point_indices[{k}]"), path)?;
            expect_shape(&shape, &[Some(p.len()), Some(3)], &format!("blend_shape_offsets[{k}]"), path)?;
            if let Some(&i) = p.iter().find(|&&i| i < 0 || i as usize >= v) {
                return Err(bad(format!("blend shape {k} moves point {i}, but the mesh has {v} points")));
            }
            let p: Vec<u32> = p.iter().map(|&i| i as u32).collect();
            let mut sorted = p.clone();
            sorted.sort_unstable();
            if sorted.windows(2).any(|w| w[0] == w[1]) {
                return Err(bad(format!("blend shape {k} lists a point index twice")));
            }
            Ok(BlendShape::from_points(&p, o.as_chunks::<3>().0))
        })
        .collect()
}

/// A token of the detail-model prim, refused by name when it is not one skelcache writes.
fn known_token<T>(key: &str, text: &str, parse: impl Fn(&str) -> Option<T>, path: &Path) -> Result<T> {
    parse(text).ok_or_else(|| Error::format(path, None, format!("the detail model prim's {key} is {text:?}, which this skelcache does not know")))
}

fn rig_stage_from_dict(value: &Bound<'_, PyAny>, path: &Path) -> Result<RigStage> {
    let bad = |msg: String| Error::format(path, None, msg);
    let dict = value.downcast::<PyDict>().map_err(|_| bad("the bridge did not return a dict".into()))?;
    let item = |key: &str| -> Result<Bound<'_, PyAny>> {
        dict.get_item(key).ok().flatten().filter(|v| !v.is_none()).ok_or_else(|| bad(format!("the rig has no {key:?}")))
    };
    let optional = |key: &str| dict.get_item(key).ok().flatten().filter(|v| !v.is_none());
    let (rest, rest_shape) = f64_array(&item("rest_positions")?, "rest_positions", path)?;
    expect_shape(&rest_shape, &[None, Some(3)], "rest_positions", path)?;
    let v = rest_shape[0];
    let names: Vec<String> = item("joint_names")?.extract().map_err(|_| bad("joint_names is not a list of strings".into()))?;
    let j = names.len();
    let parents_raw: Vec<i64> = item("parents")?.extract().map_err(|_| bad("parents is not a list of integers".into()))?;
    let parents = parents_raw.iter().map(|&p| if p < 0 { None } else { Some(p as usize) }).collect();
    let (bind, bind_shape) = f64_array(&item("bind_transforms")?, "bind_transforms", path)?;
    expect_shape(&bind_shape, &[Some(j), Some(4), Some(4)], "bind_transforms", path)?;
    let (world, world_shape) = f64_array(&item("joint_world")?, "joint_world", path)?;
    expect_shape(&world_shape, &[None, Some(j), Some(4), Some(4)], "joint_world", path)?;
    if let Some(k) = world.iter().position(|x| !x.is_finite()) {
        let (frame, joint) = (k / (16 * j.max(1)), (k / 16) % j.max(1));
        let start = optional("start_frame").and_then(|x| x.extract::<f64>().ok()).unwrap_or(0.0);
        return Err(bad(format!(
            "joint {} is not finite at time {} (a NaN or infinite rotation, translation or scale in the SkelAnimation, or in the joint's parents)",
            names.get(joint).map_or("?", |n| n.as_str()),
            start + frame as f64
        )));
    }
    // Integers stay integers: through float64 a -1 index would become joint 0.
    let (indices, indices_shape) = number_array::<i64>(&item("joint_indices")?, "int64", "joint_indices", path)?;
    expect_shape(&indices_shape, &[Some(v), None], "joint_indices", path)?;
    if let Some(k) = indices.iter().position(|&i| i < 0 || i as usize >= j) {
        return Err(bad(format!("vertex {} names joint {}, but the skeleton has {j} joints", k / indices_shape[1].max(1), indices[k])));
    }
    let (weights, weights_shape) = f32_array(&item("joint_weights")?, "joint_weights", path)?;
    expect_shape(&weights_shape, &indices_shape.iter().map(|&s| Some(s)).collect::<Vec<_>>(), "joint_weights", path)?;
    let skeleton = Skeleton { joint_names: names, parents, bind_transforms: transforms(&bind) };
    skeleton.check().map_err(|e| bad(e.to_string()))?;
    let method = match optional("skinning_method").and_then(|m| m.extract::<String>().ok()).as_deref() {
        Some("dualQuaternion") => SkinningMethod::DualQuaternion,
        _ => SkinningMethod::Linear,
    };
    let rig = Rig {
        skeleton,
        weights: SkinWeights {
            influences: indices_shape[1],
            joint_indices: indices.iter().map(|&i| i as u32).collect(),
            weights,
        },
        rest_positions: rest.chunks_exact(3).map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect(),
        joint_world: transforms(&world),
        method,
    };
    let topology = topology_from(optional("face_vertex_counts").as_ref(), optional("face_vertex_indices").as_ref(), &path.display().to_string())?
        .unwrap_or_default();
    let number = |key: &str| optional(key).and_then(|x| x.extract::<f64>().ok());
    let detail = detail_from_dict(dict, v, world_shape[0], path)?;
    let (sample_times, frames_per_second, source) = timing_and_source_from(dict, world_shape[0], path)?;
    let pieces = match optional("pieces") {
        Some(p) => pieces_from(&p, v, path)?,
        None => Vec::new(),
    };
    let render = match optional("render") {
        Some(r) => Some(render_from_dict(&r, pieces.len().max(1), path)?),
        None => None,
    };
    Ok(RigStage {
        sample_times,
        frames_per_second,
        pieces,
        source,
        render,
        rig,
        topology,
        fps: number("fps").filter(|f| f.is_finite() && *f > 0.0).ok_or_else(|| bad("the rig has no frame rate (fps > 0)".into()))?,
        start_frame: number("start_frame").filter(|f| f.is_finite()).ok_or_else(|| bad("the rig has no start_frame".into()))?,
        history_frames: optional("history_frames").and_then(|x| x.extract::<usize>().ok()).unwrap_or(0),
        up_axis: match optional("up_axis").and_then(|a| a.extract::<String>().ok()).as_deref() {
            Some("Z") | Some("z") => Some(UpAxis::Z),
            Some(_) => Some(UpAxis::Y),
            None => None,
        },
        meters_per_unit: number("meters_per_unit"),
        name: optional("name").and_then(|n| n.extract::<String>().ok()).unwrap_or_else(|| "Character".into()),
        detail,
    })
}

fn to_py(py: Python<'_>, path: &Path, e: PyErr) -> Error {
    python_error(py, &e, path)
}

impl Bridge for PyBridge {
    fn write_rig_stage(&self, stage: &RigStage, path: &Path) -> Result<StageBytes> {
        Python::attach(|py| {
            let d = rig_stage_dict(py, stage).map_err(|e| to_py(py, path, e))?;
            let parts = call(py, &self.0, "write_rig_stage", path, (path.display().to_string(), d))?;
            let part = |key: &str| -> Result<u64> {
                parts.get_item(key).and_then(|v| v.extract::<u64>()).map_err(|_| Error::format(path, None, format!("the stage writer did not report the bytes of {key}")))
            };
            Ok(StageBytes {
                stage: part("stage")?,
                skeleton_animation: part("skeleton_animation")?,
                mesh_weights: part("mesh_weights")?,
                blend_shapes: part("blend_shapes")?,
                model: part("model")?,
            })
        })
    }

    fn read_rig_stage(&self, path: &Path, frames: Option<(f64, f64)>, shapes: BlendShapeData) -> Result<RigStage> {
        Python::attach(|py| {
            let shapes = match shapes {
                BlendShapeData::Read => "always",
                BlendShapeData::UnlessModelled => "unless-model",
                BlendShapeData::NamesOnly => "names",
            };
            let value = call(py, &self.0, "read_rig_stage", path, (path.display().to_string(), frames, shapes))?;
            rig_stage_from_dict(&value, path)
        })
    }

    fn composed_files(&self, path: &Path) -> Result<Vec<PathBuf>> {
        Python::attach(|py| {
            let files = call(py, &self.0, "composed_files", path, (path.display().to_string(),))?;
            files.extract::<Vec<PathBuf>>().map_err(|_| Error::format(path, None, "the stage's layer list is not a list of paths"))
        })
    }

    fn write_point_cache(&self, anim: &MeshAnimation, path: &Path, confidence: Option<&[f64]>, over: bool) -> Result<()> {
        Python::attach(|py| {
            let d = animation_dict(py, anim).map_err(|e| to_py(py, path, e))?;
            let confidence = confidence.map(|c| c.to_vec());
            call(py, &self.0, "write_point_cache", path, (path.display().to_string(), d, confidence, over)).map(|_| ())
        })
    }

    fn write_shape_weights_layer(&self, rig: &Path, out: &Path, times: &[f64], weights: &[Vec<f32>]) -> Result<()> {
        Python::attach(|py| {
            let shapes = weights.first().map_or(0, |w| w.len());
            let w = shaped(py, &[weights.len(), shapes], weights.iter().flatten().copied().collect::<Vec<f32>>()).map_err(|e| to_py(py, out, e))?;
            call(py, &self.0, "write_shape_weights_layer", out, (rig.display().to_string(), out.display().to_string(), times.to_vec(), w)).map(|_| ())
        })
    }

    fn write_animation_layer(&self, rig: &Path, out: &Path, stage: &RigStage) -> Result<()> {
        Python::attach(|py| {
            let d = rig_stage_dict(py, stage).map_err(|e| to_py(py, out, e))?;
            call(py, &self.0, "write_animation_layer", out, (rig.display().to_string(), out.display().to_string(), d)).map(|_| ())
        })
    }

    fn batch(&self, manifest: &Path, request_json: &str) -> Result<i32> {
        Python::attach(|py| {
            let code = call(py, &self.0, "batch", manifest, (request_json,))?;
            code.extract::<i32>().map_err(|_| Error::usage("the batch runner did not return an exit code"))
        })
    }

    fn export_model(&self, path: &Path, out: &Path) -> Result<String> {
        Python::attach(|py| {
            let report = call(py, &self.0, "export_model", path, (path.display().to_string(), out.display().to_string()))?;
            report.extract::<String>().map_err(|_| Error::usage("the model export did not return its report"))
        })
    }

    fn write_report(&self, output: &Path, png: Option<&Path>, stage: &Path, document_json: &str, blobs: &[(String, Vec<u8>)]) -> Result<Vec<PathBuf>> {
        Python::attach(|py| {
            let named = PyDict::new(py);
            for (name, bytes) in blobs {
                named.set_item(name, PyBytes::new(py, bytes)).map_err(|e| to_py(py, output, e))?;
            }
            let args = (output.display().to_string(), png.map(|p| p.display().to_string()), stage.display().to_string(), document_json, named);
            let files = call(py, &self.0, "write_report", output, args)?;
            files.extract::<Vec<PathBuf>>().map_err(|_| Error::format(output, None, "the report writer did not return its PNG files"))
        })
    }

    fn validate(&self, path: &Path, json: bool) -> Result<i32> {
        Python::attach(|py| {
            let code = call(py, &self.0, "validate", path, (path.display().to_string(), json))?;
            code.extract::<i32>().map_err(|_| Error::usage("the validator did not return an exit code"))
        })
    }
}
