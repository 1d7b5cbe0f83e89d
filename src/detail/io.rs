//! Detail-model files: a little-endian binary image that round-trips every number exactly.
//!
//!   "SKDETAIL" (8 bytes), u32 version, u64 payload length, payload, u64 checksum of the payload
//!
//! Inside a rig stage (the `skelcache:payload` of the model prim) the basis is not in the payload:
//! the stage's blend shapes are the basis, and the payload holds the rest (the regressor, the
//! feature normalisation, the map from coefficients to shape weights). A model file on its own
//! holds its basis inline (`BasisStorage`).
//! The checksum is FNV-1a over the payload's little-endian u64 words, then its last bytes one by
//! one: a stage's model is tens of MB, and a byte-wise hash was a tenth of a bake. Version 1
//! (f64 basis, byte-wise hash) is refused with the way out: convert again.
//!
//! Reading checks the magic, the version, the length, the checksum and then every size inside the
//! payload against the others, so a truncated, corrupt or inconsistent file is refused with the
//! byte offset of the problem instead of producing a model that panics later. A GP's K^-1 is not
//! stored (version 4): it is recomputed from the kernel, the noise and the points; version 3
//! (which stored it) is read. Version 5 adds the feature spec's history encoding and root motion
//! after the history (older files: the look-back frames as they are, no root motion).

use std::path::Path;

use faer::Mat;

use crate::detail::features::{FeatureNormalisation, FeatureSpec, HistoryEncoding, RotationRepresentation};
use crate::detail::gp::{posterior_covariance, GpRegression};
use crate::detail::kernel::{Linear, Rbf, RbfLinear};
use crate::detail::linear::Ridge;
use crate::detail::model::{DetailModel, ModelKind, Regressor, Validation};
use crate::detail::pca::PcaBasis;
use crate::detail::shapes::ShapeBasis;
use crate::detail::residuals::ResidualSpace;
use crate::detail::sgplvm::Sgplvm;
use crate::error::{Error, Result};
use crate::formats::atomic::write_file_atomic;
use crate::model::BlendShape;

const MAGIC: &[u8; 8] = b"SKDETAIL";
const VERSION: u32 = 5;
/// The last version without the history encoding and root motion in the feature spec.
const VERSION_WITHOUT_FEATURE_OPTIONS: u32 = 4;
/// Version 3 stored each GP's K^-1 (n^2 values, now recomputed on load): read, the matrix skipped.
const VERSION_WITH_COVARIANCE: u32 = 3;

/// Where a model's basis is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BasisStorage {
    /// In the payload (a model file of its own).
    Inline,
    /// In the rig stage's detail blend shapes, beside the payload.
    BlendShapes,
}
const HEADER: usize = 8 + 4 + 8;

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;
const FNV_PRIME: u64 = 0x0000_0100_0000_01b3;

fn checksum(bytes: &[u8]) -> u64 {
    let words = bytes.chunks_exact(8);
    let tail = words.remainder();
    let h = words.fold(FNV_OFFSET, |h, w| (h ^ u64::from_le_bytes([w[0], w[1], w[2], w[3], w[4], w[5], w[6], w[7]])).wrapping_mul(FNV_PRIME));
    tail.iter().fold(h, |h, &b| (h ^ b as u64).wrapping_mul(FNV_PRIME))
}

struct Writer(Vec<u8>);

impl Writer {
    fn u8(&mut self, v: u8) {
        self.0.push(v);
    }
    fn u64(&mut self, v: usize) {
        self.0.extend_from_slice(&(v as u64).to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        self.u64(v.len());
        self.0.extend(v.iter().flat_map(|x| x.to_le_bytes()));
    }
    /// `len` f32 values from `values`, as `Reader::f32s` reads them.
    fn f32s(&mut self, len: usize, values: impl Iterator<Item = f32>) {
        self.u64(len);
        self.0.extend(values.flat_map(|x| x.to_le_bytes()));
    }
    fn usizes(&mut self, v: &[usize]) {
        self.u64(v.len());
        v.iter().for_each(|&x| self.u64(x));
    }
    fn str(&mut self, s: &str) {
        self.u64(s.len());
        self.0.extend_from_slice(s.as_bytes());
    }
    fn mat(&mut self, m: &Mat<f64>) {
        self.u64(m.nrows());
        self.u64(m.ncols());
        for j in 0..m.ncols() {
            for i in 0..m.nrows() {
                self.f64(m[(i, j)]);
            }
        }
    }
    fn rbf(&mut self, k: &Rbf) {
        self.f64(k.log_variance);
        self.f64(k.log_lengthscale);
    }
    fn gp(&mut self, gp: &GpRegression) {
        self.rbf(&gp.kernel);
        self.f64(gp.log_noise);
        self.u64(gp.input_dim);
        self.f64s(&gp.inputs);
        self.f64s(&gp.output_mean);
        self.mat(&gp.alpha);
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    /// Offset of `bytes[0]` in the file, for messages.
    base: usize,
    path: &'a Path,
    version: u32,
}

impl<'a> Reader<'a> {
    fn fail<T>(&self, message: impl Into<String>) -> Result<T> {
        Err(Error::format(self.path, Some((self.base + self.at) as u64), message))
    }
    fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8]> {
        if self.bytes.len() - self.at < n {
            return self.fail(format!("file ends inside {what}"));
        }
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u8(&mut self, what: &str) -> Result<u8> {
        Ok(self.take(1, what)?[0])
    }
    fn u64(&mut self, what: &str) -> Result<usize> {
        let b = self.take(8, what)?;
        let v = u64::from_le_bytes(b.try_into().map_err(|_| Error::format(self.path, None, "short read"))?);
        usize::try_from(v).or_else(|_| self.fail(format!("{what} {v} is too large")))
    }
    /// A count of items of `size` bytes each, refused when the rest of the file cannot hold them.
    fn count(&mut self, size: usize, what: &str) -> Result<usize> {
        let n = self.u64(what)?;
        if n.checked_mul(size).is_none_or(|b| b > self.bytes.len() - self.at) {
            self.at -= 8;
            return self.fail(format!("{what}: {n} items do not fit in the rest of the file"));
        }
        Ok(n)
    }
    fn f64(&mut self, what: &str) -> Result<f64> {
        let b = self.take(8, what)?;
        Ok(f64::from_le_bytes(b.try_into().map_err(|_| Error::format(self.path, None, "short read"))?))
    }
    fn f64s(&mut self, what: &str) -> Result<Vec<f64>> {
        let n = self.count(8, what)?;
        let bytes = self.take(n * 8, what)?;
        Ok(bytes.chunks_exact(8).map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]])).collect())
    }
    fn f32s(&mut self, what: &str) -> Result<Vec<f32>> {
        let n = self.count(4, what)?;
        let bytes = self.take(n * 4, what)?;
        Ok(bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect())
    }
    fn usizes(&mut self, what: &str) -> Result<Vec<usize>> {
        let n = self.count(8, what)?;
        (0..n).map(|_| self.u64(what)).collect()
    }
    fn str(&mut self, what: &str) -> Result<String> {
        let n = self.count(1, what)?;
        let b = self.take(n, what)?;
        match std::str::from_utf8(b) {
            Ok(s) => Ok(s.to_string()),
            Err(_) => {
                self.at -= n;
                self.fail(format!("{what} is not UTF-8"))
            }
        }
    }
    fn mat(&mut self, what: &str) -> Result<Mat<f64>> {
        let rows = self.u64(what)?;
        let cols = self.u64(what)?;
        let rest = self.bytes.len() - self.at;
        // Each dimension on its own too: a 0 x 2^61 matrix holds no bytes, yet allocating it overflows.
        if rows.max(cols) > rest / 8 || rows.checked_mul(cols).and_then(|c| c.checked_mul(8)).is_none_or(|b| b > rest) {
            return self.fail(format!("{what}: a {rows} x {cols} matrix does not fit in the rest of the file"));
        }
        let data: Vec<f64> = (0..rows * cols).map(|_| self.f64(what)).collect::<Result<_>>()?;
        Ok(Mat::from_fn(rows, cols, |i, j| data[j * rows + i]))
    }
    fn rbf(&mut self, what: &str) -> Result<Rbf> {
        Ok(Rbf { log_variance: self.f64(what)?, log_lengthscale: self.f64(what)? })
    }
    /// Skips the K^-1 that version-3 files hold after a GP's weights.
    fn skip_stored_covariance(&mut self, what: &str) -> Result<()> {
        if self.version == VERSION_WITH_COVARIANCE {
            self.mat(what)?;
        }
        Ok(())
    }
    /// K^-1 of a GP over `points`, recomputed as training computed it.
    fn covariance(&self, kernel: &Rbf, points: &[f64], q: usize, log_noise: f64, what: &str) -> Result<Mat<f64>> {
        posterior_covariance(kernel, points, q, log_noise, what).map(|(_, inverse)| inverse).or_else(|e| self.fail(format!("{what}: {e}")))
    }
    fn gp(&mut self, what: &str) -> Result<GpRegression> {
        let start = self.at;
        let kernel = self.rbf(what)?;
        let log_noise = self.f64(what)?;
        let input_dim = self.u64(what)?;
        let inputs = self.f64s(what)?;
        let output_mean = self.f64s(what)?;
        let alpha = self.mat(what)?;
        self.skip_stored_covariance(what)?;
        let n = alpha.nrows();
        if input_dim == 0 || n < 1 || inputs.len() != n * input_dim || output_mean.len() != alpha.ncols() {
            self.at = start;
            return self.fail(format!("{what}: the sizes of the inputs and weights disagree"));
        }
        let k_inverse = self.covariance(&kernel, &inputs, input_dim, log_noise, what)?;
        Ok(GpRegression { kernel, log_noise, input_dim, inputs, output_mean, alpha, k_inverse })
    }
}

fn space_code(s: ResidualSpace) -> u8 {
    match s {
        ResidualSpace::Rest => 0,
        ResidualSpace::World => 1,
        ResidualSpace::Dif => 2,
    }
}

fn rotation_code(r: RotationRepresentation) -> u8 {
    match r {
        RotationRepresentation::ExpMap => 0,
        RotationRepresentation::Quaternion => 1,
        RotationRepresentation::Euler => 2,
    }
}

fn encoding_code(e: HistoryEncoding) -> u8 {
    match e {
        HistoryEncoding::Frames => 0,
        HistoryEncoding::Differences => 1,
    }
}

fn kind_code(k: ModelKind) -> u8 {
    match k {
        ModelKind::None => 0,
        ModelKind::Linear => 1,
        ModelKind::Gp => 2,
        ModelKind::Sgplvm => 3,
    }
}

fn kind_of_code(c: u8) -> Option<ModelKind> {
    [ModelKind::None, ModelKind::Linear, ModelKind::Gp, ModelKind::Sgplvm].get(c as usize).copied()
}

/// The model as the bytes of a model file, its basis kept as `storage` says.
pub fn model_to_bytes(model: &DetailModel, storage: BasisStorage) -> Vec<u8> {
    let mut w = Writer(Vec::new());
    w.u64(model.vertex_count);
    w.u64(model.joint_names.len());
    model.joint_names.iter().for_each(|n| w.str(n));
    w.u8(space_code(model.space));
    w.u8(rotation_code(model.features.rotation));
    w.u64(model.features.history);
    w.u8(encoding_code(model.features.encoding));
    w.u8(u8::from(model.features.root_motion));
    w.f64s(&model.normalisation.mean);
    w.f64s(&model.normalisation.scale);
    let b = &model.basis.basis;
    w.u64(b.dimension);
    w.f64s(&b.singular_values);
    w.f64(b.energy_kept);
    w.f64s(&model.basis.weight_offset);
    w.f64s(&model.basis.weight_scale);
    match storage {
        BasisStorage::Inline => {
            w.u8(1);
            w.f64s(&b.mean);
            // The file keeps its dense `k x dimension` layout, written a component at a time.
            let v = b.dimension / 3;
            w.f32s(b.components.len() * b.dimension, b.components.iter().flat_map(|c| c.dense(v).into_iter().flatten()));
        }
        BasisStorage::BlendShapes => w.u8(0),
    }
    w.usizes(&model.training_frames);
    w.u64(model.validation.len());
    for v in &model.validation {
        w.u8(kind_code(v.kind));
        w.f64(v.rms_error);
    }
    w.u8(kind_code(model.regressor.kind()));
    match &model.regressor {
        Regressor::None { components } => w.u64(*components),
        Regressor::Linear(r) => {
            w.f64s(&r.input_mean);
            w.f64s(&r.output_mean);
            w.mat(&r.weights);
            w.mat(&r.gram_inverse);
            w.f64(r.lambda);
            w.f64(r.max_training_leverage);
        }
        Regressor::Gp(gp) => w.gp(gp),
        Regressor::Sgplvm(s) => {
            w.u64(s.latent_dimension);
            w.f64s(&s.latent);
            w.rbf(&s.residual_kernel);
            w.f64(s.residual_log_noise);
            w.rbf(&s.feature_kernel);
            w.f64(s.feature_log_noise);
            w.rbf(&s.dynamics_kernel.rbf);
            w.f64(s.dynamics_kernel.linear.log_variance);
            w.f64(s.dynamics_log_noise);
            w.mat(&s.alpha);
            w.gp(&s.backmap);
            w.f64(s.objective_start);
            w.f64(s.objective_end);
        }
    }
    model_file_of_payload(&w.0)
}

/// The bytes of a model file holding `payload`: the magic, the version, the length, the payload
/// and its checksum.
pub fn model_file_of_payload(payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + HEADER + 8);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(payload);
    out.extend_from_slice(&checksum(payload).to_le_bytes());
    out
}

/// The payload of model-file bytes as laid out (after the header, before the checksum), unchecked;
/// None when the bytes are too short to hold a header and a checksum.
pub fn payload_of_model_file(bytes: &[u8]) -> Option<&[u8]> {
    bytes.get(HEADER..bytes.len().checked_sub(8)?)
}

/// The payload of model-file bytes and its version, after the magic, the version, the length and
/// the checksum are checked.
fn checked_payload<'a>(bytes: &'a [u8], path: &Path) -> Result<(&'a [u8], u32)> {
    if bytes.len() < HEADER + 8 || &bytes[..8] != MAGIC {
        return Err(Error::format(path, Some(0), "not a skelcache detail model (the file does not start with SKDETAIL)"));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    if version == 1 || version == 2 {
        return Err(Error::format(
            path,
            Some(8),
            format!("a version-{version} detail model (from skelcache before its basis became the stage's blend shapes, with weights in [0, 1]): convert the input again"),
        ));
    }
    if !(VERSION_WITH_COVARIANCE..=VERSION).contains(&version) {
        return Err(Error::format(path, Some(8), format!("detail model version {version}; this build reads versions {VERSION_WITH_COVARIANCE} to {VERSION}")));
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[12..20]);
    let length = u64::from_le_bytes(len);
    if length != (bytes.len() - HEADER - 8) as u64 {
        return Err(Error::format(
            path,
            Some(12),
            format!("the header announces a {length}-byte payload but the file holds {} (truncated or padded)", bytes.len() - HEADER - 8),
        ));
    }
    let payload = &bytes[HEADER..bytes.len() - 8];
    let mut sum = [0u8; 8];
    sum.copy_from_slice(&bytes[bytes.len() - 8..]);
    if checksum(payload) != u64::from_le_bytes(sum) {
        return Err(Error::format(path, Some((bytes.len() - 8) as u64), "checksum mismatch: the model file is corrupt"));
    }
    Ok((payload, version))
}

/// A basis as a payload holds it: inline, or kept in the rig stage's blend shapes (its sizes and
/// weight map only).
enum StoredBasis {
    Inline(ShapeBasis),
    InBlendShapes { dimension: usize, weight_offset: Vec<f64>, weight_scale: Vec<f64>, singular_values: Vec<f64>, energy_kept: f64 },
}

impl StoredBasis {
    fn component_count(&self) -> usize {
        match self {
            StoredBasis::Inline(basis) => basis.component_count(),
            StoredBasis::InBlendShapes { singular_values, .. } => singular_values.len(),
        }
    }

    /// The basis, its shapes from `shapes` (shape 0 first, as the stage orders them) when the
    /// payload keeps them in blend shapes.
    fn into_shape_basis(self, shapes: Option<&[BlendShape]>, vertex_count: usize, path: &Path) -> Result<ShapeBasis> {
        let (dimension, weight_offset, weight_scale, singular_values, energy_kept) = match self {
            StoredBasis::Inline(basis) => return Ok(basis),
            StoredBasis::InBlendShapes { dimension, weight_offset, weight_scale, singular_values, energy_kept } => (dimension, weight_offset, weight_scale, singular_values, energy_kept),
        };
        let shapes = shapes.ok_or_else(|| Error::format(path, None, "the model's basis is kept in a rig stage's blend shapes: read the model with its stage"))?;
        // `read_basis` has checked that the payload's dimension is 3 x vertex_count.
        debug_assert_eq!(dimension, 3 * vertex_count);
        ShapeBasis::from_shapes(shapes, vertex_count, weight_offset, weight_scale, singular_values, energy_kept).map_err(|e| Error::format(path, None, e.to_string()))
    }
}

/// The basis: its sizes and weight map from the payload, its shapes inline or left in the stage.
fn read_basis(r: &mut Reader<'_>, vertex_count: usize) -> Result<StoredBasis> {
    let at_basis = r.at;
    let dimension = r.u64("basis dimension")?;
    let singular_values = r.f64s("basis singular values")?;
    let energy_kept = r.f64("basis energy")?;
    let weight_offset = r.f64s("shape weight offsets")?;
    let weight_scale = r.f64s("shape weight scales")?;
    let k = singular_values.len();
    if dimension != 3 * vertex_count || weight_offset.len() != k || weight_scale.len() != k || weight_scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        r.at = at_basis;
        return r.fail(format!("basis sizes disagree with {vertex_count} vertices and {k} components, or a weight scale is not positive"));
    }
    let basis = match r.u8("basis storage")? {
        1 => {
            let at_inline = r.at;
            let mean = r.f64s("basis mean")?;
            let components = r.f32s("basis components")?;
            if mean.len() != dimension || components.len() != k * dimension {
                r.at = at_inline;
                return r.fail(format!("the inline basis does not hold {k} components of {vertex_count} vertices"));
            }
            let components = components.chunks_exact(dimension.max(1)).map(|c| BlendShape::from_dense(c.as_chunks::<3>().0)).collect();
            StoredBasis::Inline(ShapeBasis { basis: PcaBasis { dimension, mean, components, singular_values, energy_kept }, weight_offset, weight_scale })
        }
        0 => StoredBasis::InBlendShapes { dimension, weight_offset, weight_scale, singular_values, energy_kept },
        c => return r.fail(format!("unknown basis storage code {c}")),
    };
    Ok(basis)
}

/// The regressor, after its kind code.
fn read_regressor(r: &mut Reader<'_>) -> Result<Regressor> {
    let at_regressor = r.at;
    let regressor = match kind_of_code(r.u8("model kind")?) {
        Some(ModelKind::None) => Regressor::None { components: r.u64("component count")? },
        Some(ModelKind::Linear) => Regressor::Linear(Ridge {
            input_mean: r.f64s("ridge input mean")?,
            output_mean: r.f64s("ridge output mean")?,
            weights: r.mat("ridge weights")?,
            gram_inverse: r.mat("ridge Gram inverse")?,
            lambda: r.f64("ridge lambda")?,
            max_training_leverage: r.f64("ridge leverage")?,
        }),
        Some(ModelKind::Gp) => Regressor::Gp(r.gp("GP regression")?),
        Some(ModelKind::Sgplvm) => {
            let q = r.u64("latent dimension")?;
            let latent = r.f64s("latent points")?;
            let residual_kernel = r.rbf("residual kernel")?;
            let residual_log_noise = r.f64("residual noise")?;
            let feature_kernel = r.rbf("feature kernel")?;
            let feature_log_noise = r.f64("feature noise")?;
            let rbf = r.rbf("dynamics kernel")?;
            let linear = Linear { log_variance: r.f64("dynamics kernel")? };
            let dynamics_log_noise = r.f64("dynamics noise")?;
            let alpha = r.mat("sgplvm weights")?;
            r.skip_stored_covariance("sgplvm covariance")?;
            let backmap = r.gp("back-mapping")?;
            let objective_start = r.f64("objective")?;
            let objective_end = r.f64("objective")?;
            let n = alpha.nrows();
            if q == 0 || latent.len() != n * q || backmap.alpha.ncols() != q || backmap.point_count() != n {
                r.at = at_regressor;
                return r.fail("sgplvm: the sizes of the latent points, weights and back-mapping disagree");
            }
            let k_inverse = r.covariance(&residual_kernel, &latent, q, residual_log_noise, "sgplvm residual GP")?;
            Regressor::Sgplvm(Box::new(Sgplvm {
                latent_dimension: q,
                latent,
                residual_kernel,
                residual_log_noise,
                feature_kernel,
                feature_log_noise,
                dynamics_kernel: RbfLinear { rbf, linear },
                dynamics_log_noise,
                alpha,
                k_inverse,
                backmap,
                objective_start,
                objective_end,
            }))
        }
        _ => return r.fail("unknown model kind code"),
    };
    Ok(regressor)
}

/// What a model needs of the rig and the stage it is evaluated on, as its payload says: read by the
/// parser of `model_from_bytes`, without the basis shapes, so that a stage's payload is checked
/// (whole: checksum, every size) before its blend shapes are read.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelLayout {
    pub vertex_count: usize,
    pub joint_names: Vec<String>,
    pub kind: ModelKind,
    /// Frames of joint rotations per feature vector.
    pub history: usize,
    /// Detail blend shapes the model needs, shape 0 included.
    pub shape_count: usize,
    pub storage: BasisStorage,
}

/// A parsed model file: the model without its basis, and the basis as the file stores it.
struct StoredModel {
    model: DetailModel,
    basis: StoredBasis,
}

/// Parses model-file bytes; `path` only names the source in messages. A payload whose basis is
/// kept in blend shapes takes them from `shapes` (shape 0 first, as the stage orders them).
pub fn model_from_bytes(bytes: &[u8], path: &Path, shapes: Option<&[BlendShape]>) -> Result<DetailModel> {
    let StoredModel { mut model, basis } = parse_model(bytes, path)?;
    model.basis = basis.into_shape_basis(shapes, model.vertex_count, path)?;
    Ok(model)
}

/// Parses model-file bytes for predicting blend-shape weights only, in a client that holds the
/// basis as shapes of its own (a DCC's shape keys): the basis keeps its weight map, not its shapes.
pub fn weight_model_from_bytes(bytes: &[u8], path: &Path) -> Result<DetailModel> {
    let StoredModel { mut model, basis } = parse_model(bytes, path)?;
    model.basis = match basis {
        StoredBasis::Inline(basis) => basis,
        StoredBasis::InBlendShapes { dimension, weight_offset, weight_scale, singular_values, energy_kept } => {
            ShapeBasis { basis: PcaBasis { dimension, mean: Vec::new(), components: Vec::new(), singular_values, energy_kept }, weight_offset, weight_scale }
        }
    };
    Ok(model)
}

/// The layout of model-file bytes, refused as `model_from_bytes` refuses them short of the
/// blend shapes themselves.
pub fn model_layout(bytes: &[u8], path: &Path) -> Result<ModelLayout> {
    let StoredModel { model, basis } = parse_model(bytes, path)?;
    Ok(ModelLayout {
        vertex_count: model.vertex_count,
        kind: model.kind(),
        history: model.features.history,
        shape_count: basis.component_count() + 1,
        storage: match basis {
            StoredBasis::Inline(_) => BasisStorage::Inline,
            StoredBasis::InBlendShapes { .. } => BasisStorage::BlendShapes,
        },
        joint_names: model.joint_names,
    })
}

fn parse_model(bytes: &[u8], path: &Path) -> Result<StoredModel> {
    let (payload, version) = checked_payload(bytes, path)?;
    let mut r = Reader { bytes: payload, at: 0, base: HEADER, path, version };
    let vertex_count = r.u64("vertex count")?;
    let joints = r.count(8, "joint count")?;
    let joint_names = (0..joints).map(|_| r.str("joint name")).collect::<Result<Vec<_>>>()?;
    let space = match r.u8("residual space")? {
        0 => ResidualSpace::Rest,
        1 => ResidualSpace::World,
        2 => ResidualSpace::Dif,
        c => return r.fail(format!("unknown residual space code {c}")),
    };
    let rotation = match r.u8("rotation representation")? {
        0 => RotationRepresentation::ExpMap,
        1 => RotationRepresentation::Quaternion,
        2 => RotationRepresentation::Euler,
        c => return r.fail(format!("unknown rotation representation code {c}")),
    };
    let history = r.u64("feature history")?;
    let (encoding, root_motion) = if r.version > VERSION_WITHOUT_FEATURE_OPTIONS {
        let encoding = match r.u8("history encoding")? {
            0 => HistoryEncoding::Frames,
            1 => HistoryEncoding::Differences,
            c => return r.fail(format!("unknown history encoding code {c}")),
        };
        let root_motion = match r.u8("root motion flag")? {
            0 => false,
            1 => true,
            c => return r.fail(format!("root motion flag {c} is neither 0 nor 1")),
        };
        (encoding, root_motion)
    } else {
        (HistoryEncoding::Frames, false)
    };
    let at_features = r.at;
    let normalisation = FeatureNormalisation { mean: r.f64s("feature mean")?, scale: r.f64s("feature scale")? };
    let p = normalisation.mean.len();
    if normalisation.scale.len() != p || p == 0 || history == 0 {
        r.at = at_features;
        return r.fail("feature normalisation: mean and scale differ in length, or the feature spec is empty");
    }
    let basis = read_basis(&mut r, vertex_count)?;
    let k = basis.component_count();
    let training_frames = r.usizes("training frames")?;
    let candidates = r.count(9, "validation count")?;
    let mut validation = Vec::with_capacity(candidates);
    for _ in 0..candidates {
        let Some(kind) = kind_of_code(r.u8("validation model")?) else { return r.fail("unknown model code in the validation list") };
        validation.push(Validation { kind, rms_error: r.f64("validation error")? });
    }
    let at_regressor = r.at;
    let regressor = read_regressor(&mut r)?;
    // The regressor must read p features and give k coefficients.
    let (inputs, outputs) = match &regressor {
        Regressor::None { components } => (p, *components),
        Regressor::Linear(l) => {
            let ok = l.weights.nrows() == l.input_mean.len() && l.gram_inverse.nrows() == l.input_mean.len() && l.gram_inverse.ncols() == l.input_mean.len() && l.output_mean.len() == l.weights.ncols();
            (if ok { l.input_mean.len() } else { usize::MAX }, l.weights.ncols())
        }
        Regressor::Gp(g) => (g.input_dim, g.alpha.ncols()),
        Regressor::Sgplvm(s) => (s.backmap.input_dim, s.alpha.ncols()),
    };
    if inputs != p || outputs != k {
        r.at = at_regressor;
        return r.fail(format!("the regressor maps {inputs} features to {outputs} coefficients, but the model has {p} features and {k} basis vectors"));
    }
    if r.at != payload.len() {
        return r.fail(format!("{} unread bytes after the model", payload.len() - r.at));
    }
    let model = DetailModel {
        vertex_count,
        joint_names,
        space,
        // Empty until the caller sets it from `basis` (inline, or the stage's blend shapes).
        basis: ShapeBasis { basis: PcaBasis { dimension: 0, mean: Vec::new(), components: Vec::new(), singular_values: Vec::new(), energy_kept: 0.0 }, weight_offset: Vec::new(), weight_scale: Vec::new() },
        features: FeatureSpec { rotation, history, encoding, root_motion },
        normalisation,
        regressor,
        training_frames,
        validation,
    };
    Ok(StoredModel { model, basis })
}

/// Writes `model` to `path` atomically, its basis inline.
pub fn write_model(path: &Path, model: &DetailModel) -> Result<()> {
    let bytes = model_to_bytes(model, BasisStorage::Inline);
    write_file_atomic(path, |w| std::io::Write::write_all(w, &bytes).map_err(|e| Error::io(path, e)))
}

/// Reads a model file.
pub fn read_model(path: &Path) -> Result<DetailModel> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    model_from_bytes(&bytes, path, None)
}

/// Reads a model file and refuses it unless it was trained for `rig` (vertex count, joint list).
pub fn read_model_for_rig(path: &Path, rig: &crate::model::Rig) -> Result<DetailModel> {
    let model = read_model(path)?;
    model.check_rig(rig).map_err(|e| Error::format(path, None, e.to_string()))?;
    Ok(model)
}
