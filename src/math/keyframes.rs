//! Keyframe tracks: a value (vector or rotation) sampled at any time from keys, with step, linear
//! (spherical for rotations) or cubic Hermite interpolation, as glTF 2.0 animation samplers define them.

/// How a track interpolates between its keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// The value of the key at or before the time.
    Step,
    /// Linear between keys; spherical linear for rotations.
    Linear,
    /// Cubic Hermite spline; every key holds (in-tangent, value, out-tangent).
    CubicSpline,
}

/// Keys of one animated value of `width` components (3 for a translation or scale, 4 for an
/// x, y, z, w rotation quaternion, the number of morph targets for weights).
#[derive(Debug, Clone)]
pub struct KeyTrack {
    times: Vec<f64>,
    /// `width` components per key, or `3 * width` (in-tangent, value, out-tangent) for cubic splines.
    values: Vec<f64>,
    width: usize,
    interpolation: Interpolation,
}

impl KeyTrack {
    /// A track from its key times (non-decreasing) and values; the message says what is wrong.
    pub fn new(times: Vec<f64>, values: Vec<f64>, width: usize, interpolation: Interpolation) -> Result<Self, String> {
        if times.is_empty() {
            return Err("the sampler has no keys".into());
        }
        if let Some(k) = times.iter().position(|t| !t.is_finite()) {
            return Err(format!("key {k} has a non-finite time"));
        }
        if let Some(k) = times.windows(2).position(|w| w[1] < w[0]) {
            return Err(format!("key times decrease at key {} ({} after {})", k + 1, times[k + 1], times[k]));
        }
        let per_key = if interpolation == Interpolation::CubicSpline { 3 * width } else { width };
        if width == 0 || values.len() != times.len() * per_key {
            return Err(format!(
                "{} keys need {} output values ({per_key} per key) but the output has {}",
                times.len(),
                times.len() * per_key,
                values.len()
            ));
        }
        if let Some(i) = values.iter().position(|v| !v.is_finite()) {
            return Err(format!("output value {i} is not finite"));
        }
        Ok(KeyTrack { times, values, width, interpolation })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn interpolation(&self) -> Interpolation {
        self.interpolation
    }

    pub fn first_time(&self) -> f64 {
        self.times[0]
    }

    pub fn last_time(&self) -> f64 {
        self.times[self.times.len() - 1]
    }

    pub fn times(&self) -> &[f64] {
        &self.times
    }

    /// The value of key `k` (for cubic splines, the value between its tangents).
    fn key_value(&self, k: usize) -> &[f64] {
        let w = self.width;
        match self.interpolation {
            Interpolation::CubicSpline => &self.values[3 * w * k + w..3 * w * k + 2 * w],
            _ => &self.values[w * k..w * (k + 1)],
        }
    }

    /// The segment holding `t` as (key before, key after, fraction), or the clamped key outside.
    fn locate(&self, t: f64) -> Locate {
        let n = self.times.len();
        if n == 1 || t <= self.times[0] {
            return Locate::Key(0);
        }
        if t >= self.times[n - 1] {
            return Locate::Key(n - 1);
        }
        // First key strictly after t; t lies in [times[k - 1], times[k]).
        let k = self.times.partition_point(|&x| x <= t);
        let (t0, t1) = (self.times[k - 1], self.times[k]);
        if t1 <= t0 {
            return Locate::Key(k);
        }
        Locate::Segment(k - 1, k, (t - t0) / (t1 - t0), t1 - t0)
    }

    /// The track at time `t` as a plain vector (translations, scales, morph weights); clamped to
    /// the first and last keys outside their range.
    pub fn sample(&self, t: f64, out: &mut [f64]) {
        let w = self.width;
        match self.locate(t) {
            Locate::Key(k) => out[..w].copy_from_slice(self.key_value(k)),
            Locate::Segment(a, b, s, dt) => match self.interpolation {
                Interpolation::Step => out[..w].copy_from_slice(self.key_value(a)),
                Interpolation::Linear => {
                    let (va, vb) = (self.key_value(a), self.key_value(b));
                    for i in 0..w {
                        out[i] = va[i] + s * (vb[i] - va[i]);
                    }
                }
                Interpolation::CubicSpline => self.hermite(a, b, s, dt, out),
            },
        }
    }

    /// The track at time `t` as a unit rotation quaternion (x, y, z, w): slerp between linear
    /// keys, a normalised Hermite spline between cubic ones.
    pub fn sample_rotation(&self, t: f64) -> [f64; 4] {
        let mut q = [0.0; 4];
        match (self.locate(t), self.interpolation) {
            (Locate::Segment(a, b, s, _), Interpolation::Linear) => {
                q = slerp(self.key_value(a), self.key_value(b), s);
            }
            _ => self.sample(t, &mut q),
        }
        normalize_quaternion(q)
    }

    fn hermite(&self, a: usize, b: usize, s: f64, dt: f64, out: &mut [f64]) {
        let w = self.width;
        let (s2, s3) = (s * s, s * s * s);
        let h00 = 2.0 * s3 - 3.0 * s2 + 1.0;
        let h10 = s3 - 2.0 * s2 + s;
        let h01 = -2.0 * s3 + 3.0 * s2;
        let h11 = s3 - s2;
        let va = &self.values[3 * w * a + w..3 * w * a + 2 * w];
        let out_tangent_a = &self.values[3 * w * a + 2 * w..3 * w * (a + 1)];
        let vb = &self.values[3 * w * b + w..3 * w * b + 2 * w];
        let in_tangent_b = &self.values[3 * w * b..3 * w * b + w];
        for i in 0..w {
            // glTF tangents are per second, hence the segment length.
            out[i] = h00 * va[i] + h10 * dt * out_tangent_a[i] + h01 * vb[i] + h11 * dt * in_tangent_b[i];
        }
    }
}

enum Locate {
    Key(usize),
    Segment(usize, usize, f64, f64),
}

/// Spherical linear interpolation of two quaternions along the shorter arc.
pub fn slerp(a: &[f64], b: &[f64], s: f64) -> [f64; 4] {
    let mut b = [b[0], b[1], b[2], b[3]];
    let mut dot: f64 = (0..4).map(|i| a[i] * b[i]).sum();
    if dot < 0.0 {
        // q and -q are the same rotation; take the shorter way round.
        b = b.map(|c| -c);
        dot = -dot;
    }
    let (wa, wb) = if dot > 1.0 - 1e-9 {
        // Nearly equal: the sine below vanishes, and linear is exact to rounding.
        (1.0 - s, s)
    } else {
        let theta = dot.min(1.0).acos();
        let sin = theta.sin();
        (((1.0 - s) * theta).sin() / sin, (s * theta).sin() / sin)
    };
    [0, 1, 2, 3].map(|i| wa * a[i] + wb * b[i])
}

/// The quaternion scaled to unit length; the identity when it has none.
pub fn normalize_quaternion(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
    if n > 1e-12 && n.is_finite() {
        q.map(|c| c / n)
    } else {
        [0.0, 0.0, 0.0, 1.0]
    }
}

/// The frame rate a clip was keyed at: one over the median interval between consecutive keys of
/// each track (robust to a trimmed last key or a few reduced keys), snapped to a whole rate within
/// 0.5% since exporters round key times. None when no track has two distinct key times.
pub fn key_rate(tracks: &[&[f64]]) -> Option<f64> {
    let mut intervals: Vec<f64> = Vec::new();
    for times in tracks {
        // Times are stored as f32: intervals below this are the same key written twice.
        let eps = 1e-5 * (1.0 + times.last().copied().unwrap_or(0.0).abs());
        intervals.extend(times.windows(2).map(|w| w[1] - w[0]).filter(|d| *d > eps));
    }
    if intervals.is_empty() {
        return None;
    }
    intervals.sort_by(f64::total_cmp);
    let dt = intervals[intervals.len() / 2];
    let rate = 1.0 / dt;
    let whole = rate.round();
    Some(if (rate - whole).abs() <= 5e-3 * rate { whole } else { (rate * 1000.0).round() / 1000.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_step_and_clamping_match_hand_values() {
        let track = KeyTrack::new(vec![1.0, 2.0, 4.0], vec![0.0, 10.0, 30.0], 1, Interpolation::Linear).unwrap();
        let mut v = [0.0];
        track.sample(1.5, &mut v);
        assert!((v[0] - 5.0).abs() < 1e-12);
        track.sample(3.0, &mut v);
        assert!((v[0] - 20.0).abs() < 1e-12);
        track.sample(0.0, &mut v);
        assert_eq!(v[0], 0.0);
        track.sample(9.0, &mut v);
        assert_eq!(v[0], 30.0);
        let step = KeyTrack::new(vec![1.0, 2.0, 4.0], vec![0.0, 10.0, 30.0], 1, Interpolation::Step).unwrap();
        step.sample(3.9, &mut v);
        assert_eq!(v[0], 10.0);
        step.sample(2.0, &mut v);
        assert_eq!(v[0], 10.0);
    }

    #[test]
    fn cubic_spline_reproduces_a_cubic() {
        // x(t) = t^3 on keys 0, 1, 3 with exact derivatives 3 t^2 as tangents: Hermite is exact.
        let keys = [0.0f64, 1.0, 3.0];
        let values: Vec<f64> = keys.iter().flat_map(|&t| [3.0 * t * t, t * t * t, 3.0 * t * t]).collect();
        let track = KeyTrack::new(keys.to_vec(), values, 1, Interpolation::CubicSpline).unwrap();
        let mut v = [0.0];
        for t in [0.25, 0.5, 1.7, 2.9] {
            track.sample(t, &mut v);
            assert!((v[0] - t * t * t).abs() < 1e-12, "t={t}: {} vs {}", v[0], t * t * t);
        }
    }

    #[test]
    fn slerp_follows_the_arc_at_constant_speed() {
        // Rotations about z by 0 and 120 degrees; a quarter of the way is 30 degrees.
        let half = |deg: f64| deg.to_radians() / 2.0;
        let a = [0.0, 0.0, 0.0, 1.0];
        let b = [0.0, 0.0, half(120.0).sin(), half(120.0).cos()];
        let track = KeyTrack::new(vec![0.0, 1.0], [a, b].concat(), 4, Interpolation::Linear).unwrap();
        let q = track.sample_rotation(0.25);
        assert!((q[2] - half(30.0).sin()).abs() < 1e-12 && (q[3] - half(30.0).cos()).abs() < 1e-12);
        // The opposite sign of the same key takes the same (short) way.
        let track = KeyTrack::new(vec![0.0, 1.0], [a, b.map(|c| -c)].concat(), 4, Interpolation::Linear).unwrap();
        let q = track.sample_rotation(0.25);
        assert!((q[2] - half(30.0).sin()).abs() < 1e-12);
    }

    #[test]
    fn bad_tracks_are_refused() {
        assert!(KeyTrack::new(vec![0.0, 1.0], vec![0.0; 3], 1, Interpolation::Linear).is_err());
        assert!(KeyTrack::new(vec![1.0, 0.0], vec![0.0; 2], 1, Interpolation::Linear).is_err());
        assert!(KeyTrack::new(vec![0.0, 1.0], vec![0.0; 2], 1, Interpolation::CubicSpline).is_err());
        assert!(KeyTrack::new(vec![], vec![], 1, Interpolation::Linear).is_err());
    }

    #[test]
    fn key_rate_is_the_median_interval() {
        // 1/24 s keys rounded to 4 decimals, with a trimmed last key: still 24 fps.
        let mut keys: Vec<f64> = (0..20).map(|k| (k as f64 / 24.0 * 1e4).round() / 1e4).collect();
        keys.push(keys[19] + 0.01);
        assert_eq!(key_rate(&[&keys]), Some(24.0));
        // 37.5 fps stays fractional; a lone key or repeated time gives no rate.
        let keys: Vec<f64> = (0..10).map(|k| k as f64 / 37.5).collect();
        assert_eq!(key_rate(&[&keys]), Some(37.5));
        assert_eq!(key_rate(&[&[0.5], &[1.0, 1.0]]), None);
    }
}
