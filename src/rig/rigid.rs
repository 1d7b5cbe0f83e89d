//! Weighted rigid fit (Kabsch / orthogonal Procrustes): the rotation and translation that carry one
//! point set onto another with the least weighted squared error.

use nalgebra::{Matrix3, Matrix3x4, Vector3};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigidMotion {
    pub rotation: Matrix3<f64>,
    pub translation: Vector3<f64>,
}

impl RigidMotion {
    pub fn identity() -> Self {
        RigidMotion { rotation: Matrix3::identity(), translation: Vector3::zeros() }
    }

    #[inline]
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }

    /// The 3x4 affine matrix [R | t].
    pub fn to_affine(&self) -> Matrix3x4<f64> {
        let mut a = Matrix3x4::zeros();
        a.fixed_view_mut::<3, 3>(0, 0).copy_from(&self.rotation);
        a.set_column(3, &self.translation);
        a
    }
}

/// Running sums of a weighted rigid fit, so callers can stream point pairs without collecting them.
/// Sums are taken about a reference point (the first source point) to limit cancellation.
#[derive(Debug, Clone, Default)]
pub struct RigidFitSums {
    weight: f64,
    origin: Option<(Vector3<f64>, Vector3<f64>)>,
    src: Vector3<f64>,
    dst: Vector3<f64>,
    /// Sum of w * dst * src^T (about the origins).
    cross: Matrix3<f64>,
}

impl RigidFitSums {
    pub fn new() -> Self {
        Self::default()
    }

    #[inline]
    pub fn add(&mut self, src: &Vector3<f64>, dst: &Vector3<f64>, w: f64) {
        let (os, od) = *self.origin.get_or_insert((*src, *dst));
        let (s, d) = (src - os, dst - od);
        self.weight += w;
        self.src += w * s;
        self.dst += w * d;
        // The outer product written out: nalgebra's w * d * s^T builds two temporaries, and this
        // is the innermost loop of the motion segmentation.
        for c in 0..3 {
            let ws = w * s[c];
            for r in 0..3 {
                self.cross[(r, c)] += d[r] * ws;
            }
        }
    }

    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// The best rigid motion, or None when no weight was added.
    pub fn solve(&self) -> Option<RigidMotion> {
        let (os, od) = self.origin?;
        if !(self.weight > 0.0) {
            return None;
        }
        let ms = self.src / self.weight;
        let md = self.dst / self.weight;
        let h = self.cross - self.weight * md * ms.transpose();
        let rotation = nearest_rotation(&h);
        // t = mean_dst - R mean_src, with the means put back in absolute coordinates.
        let translation = (md + od) - rotation * (ms + os);
        Some(RigidMotion { rotation, translation })
    }
}

/// The rotation R maximising trace(R^T m) (the polar factor of m with det +1): for m = sum d s^T this
/// is the rotation that best carries s onto d.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Matrix3::identity();
    };
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    u * d * v_t
}

/// Weighted rigid fit of `src` onto `dst` (weights default to one); None for empty input.
pub fn fit_rigid(src: &[Vector3<f64>], dst: &[Vector3<f64>], weights: Option<&[f64]>) -> Option<RigidMotion> {
    let mut sums = RigidFitSums::new();
    for (i, (s, d)) in src.iter().zip(dst).enumerate() {
        sums.add(s, d, weights.map_or(1.0, |w| w[i]));
    }
    sums.solve()
}
