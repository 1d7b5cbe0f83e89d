//! Soft-tissue jiggle: a damped spring per region, driven by the acceleration of the joint that
//! carries it (expressed in that joint's frame, so it is what the flesh feels), integrated over
//! time. The result is a rest-space offset added to the region before skinning.

use nalgebra::Vector3;

use crate::model::Transform;

#[derive(Debug, Clone)]
pub struct JiggleParams {
    /// Natural frequency of the spring, Hz.
    pub frequency: f64,
    /// Damping ratio (1 = critical).
    pub damping_ratio: f64,
    /// How strongly the joint's acceleration pushes the flesh (1 = a free mass on the spring).
    pub gain: f64,
    /// Offsets saturate smoothly towards this length (metres).
    pub max_offset: f64,
    pub substeps: usize,
}

impl Default for JiggleParams {
    fn default() -> Self {
        JiggleParams { frequency: 2.5, damping_ratio: 0.12, gain: 0.6, max_offset: 0.035, substeps: 8 }
    }
}

/// The rest-space offset of the region on every frame, from the world transforms of its driving
/// joint on every frame (`driver[f]`). Acceleration is a backward difference, so frame f depends
/// only on frames up to f.
pub fn offsets(driver: &[Transform], fps: f64, params: &JiggleParams) -> Vec<Vector3<f64>> {
    let omega = std::f64::consts::TAU * params.frequency;
    let (k, c) = (omega * omega, 2.0 * params.damping_ratio * omega);
    let h = 1.0 / (fps * params.substeps as f64);
    let origin = |t: &Transform| Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)]);
    let (mut u, mut v) = (Vector3::zeros(), Vector3::zeros());
    let mut out = Vec::with_capacity(driver.len());
    for f in 0..driver.len() {
        let accel_world = if f >= 2 {
            (origin(&driver[f]) - 2.0 * origin(&driver[f - 1]) + origin(&driver[f - 2])) * (fps * fps)
        } else {
            Vector3::zeros()
        };
        let rotation = driver[f].fixed_view::<3, 3>(0, 0).into_owned();
        let accel = rotation.transpose() * accel_world;
        if f > 0 {
            for _ in 0..params.substeps {
                // Semi-implicit Euler: stable for this stiffness at these steps.
                v += (-k * u - c * v - params.gain * accel) * h;
                u += v * h;
            }
        }
        let len = u.norm();
        out.push(if len > 1e-15 { u * (params.max_offset * (len / params.max_offset).tanh() / len) } else { u });
    }
    out
}
