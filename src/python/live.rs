//! `skelcache._native.DetailPredictor`: `detail::live::LivePredictor` for Python, the live detail
//! of the Blender add-on (dcc/blender): a stage's detail model, called once per frame with the
//! joints' local transforms of that frame and the frames it looks back on.

use std::path::PathBuf;

use numpy::IntoPyArray;
use pyo3::prelude::*;

use super::{guarded, to_py_err, with_array};
use crate::detail::live::LivePredictor;
use crate::error::Error;
use crate::model::Transform;

#[pyclass(module = "skelcache._native", frozen)]
pub struct DetailPredictor {
    inner: LivePredictor,
    source: String,
}

#[pymethods]
impl DetailPredictor {
    /// `model`: a stage's `skelcache:payload` (model-file bytes); `parents`: each joint's parent
    /// index in the model's joint order (-1 for a root); `source` names the model in messages.
    #[new]
    fn new(model: &[u8], parents: Vec<i64>, source: PathBuf) -> PyResult<Self> {
        let parents: Vec<Option<usize>> = parents.iter().map(|&p| usize::try_from(p).ok()).collect();
        let inner = guarded(|| LivePredictor::from_payload(model, &parents, &source)).map_err(to_py_err)?;
        Ok(DetailPredictor { inner, source: source.display().to_string() })
    }

    /// The model's joints, in the order `predict` takes them.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.inner.model().joint_names.clone()
    }

    /// Frames per feature vector: frame t and the `history - 1` frames before it.
    #[getter]
    fn history(&self) -> usize {
        self.inner.model().features.history
    }

    /// Blend shapes of the model's basis, shape 0 (weight 1 on every frame) included.
    #[getter]
    fn shape_count(&self) -> usize {
        self.inner.model().basis.component_count() + 1
    }

    #[getter]
    fn vertex_count(&self) -> usize {
        self.inner.model().vertex_count
    }

    #[getter]
    fn model_type(&self) -> &'static str {
        self.inner.model().kind().name()
    }

    /// Weights of shapes 1..k (float64, shape_count - 1 of them) and the confidence of one frame,
    /// from `joint_local` (history, joints, 4, 4) float64: each joint's transform relative to its
    /// parent (a root's relative to the skeleton), row-major acting on column vectors, at frames
    /// t, t-1, ... (frame t first).
    fn predict<'py>(&self, py: Python<'py>, joint_local: Bound<'py, PyAny>) -> PyResult<(Bound<'py, PyAny>, f64)> {
        let joints = self.inner.skeleton().joint_count();
        let history = self.history();
        let local = with_array(&joint_local, "float64", "joint_local", &self.source, |flat: &[f64], shape| {
            if shape != [history, joints, 4, 4] {
                return Err(Error::invalid(&self.source, format!("joint_local must have shape ({history}, {joints}, 4, 4), got {shape:?}")));
            }
            Ok(flat.chunks_exact(16 * joints).map(|frame| frame.chunks_exact(16).map(Transform::from_row_slice).collect()).collect::<Vec<Vec<Transform>>>())
        })
        .map_err(to_py_err)?;
        let prediction = py.detach(|| guarded(|| self.inner.predict(&local))).map_err(to_py_err)?;
        Ok((prediction.weights.into_pyarray(py).into_any(), prediction.confidence))
    }
}
