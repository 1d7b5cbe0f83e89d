//! The skirt as position-based dynamics (Müller et al. 2007): explicit prediction under gravity
//! and damping, Gauss-Seidel projection of stretch, shear and bend distance constraints, the waist
//! ring pinned to the pelvis skin, and collision against the leg capsules. Its state carries over
//! from frame to frame, which is what makes the skirt depend on the motion's history.

use nalgebra::Vector3;

use crate::synth::body::SkirtGrid;

#[derive(Debug, Clone)]
pub struct ClothParams {
    pub substeps: usize,
    pub iterations: usize,
    pub gravity: f64,
    /// Fraction of the velocity lost per second (air drag and internal friction).
    pub damping_per_second: f64,
    pub shear_stiffness: f64,
    pub bend_stiffness: f64,
    /// Seconds simulated in the first frame's pose before frame 0, so the skirt starts at rest,
    /// and the (heavy) damping used meanwhile.
    pub settle_seconds: f64,
    pub settle_damping_per_second: f64,
    /// Gap kept between the cloth and a capsule.
    pub margin: f64,
    /// Fraction of a touching particle's velocity that contact friction removes per substep.
    pub friction: f64,
}

impl Default for ClothParams {
    fn default() -> Self {
        ClothParams {
            substeps: 8,
            iterations: 8,
            gravity: 9.81,
            damping_per_second: 0.8,
            shear_stiffness: 0.5,
            bend_stiffness: 0.1,
            settle_seconds: 4.0,
            settle_damping_per_second: 3.0,
            margin: 0.005,
            friction: 0.3,
        }
    }
}

/// A capsule in world space at one instant.
#[derive(Debug, Clone, Copy)]
pub struct WorldCapsule {
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    pub radius: f64,
}

/// Closest point to `p` on the segment `a`-`b`.
pub fn closest_on_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> Vector3<f64> {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let t = if len2 > 0.0 { ((p - a).dot(&ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    a + ab * t
}

/// What drives the cloth on one frame: where each waist vertex is pinned and where the legs are.
pub struct ClothFrame {
    pub pins: Vec<Vector3<f64>>,
    pub capsules: Vec<WorldCapsule>,
}

struct Constraint {
    i: usize,
    j: usize,
    length: f64,
    stiffness: f64,
}

fn constraints(grid: &SkirtGrid, rest: &[Vector3<f64>], params: &ClothParams) -> Vec<Constraint> {
    let (rings, segs) = (grid.rings, grid.segments);
    let local = |r: usize, s: usize| r * segs + s % segs;
    let mut out = Vec::new();
    let mut add = |i: usize, j: usize, stiffness: f64| {
        out.push(Constraint { i, j, length: (rest[i] - rest[j]).norm(), stiffness });
    };
    for r in 0..rings {
        for s in 0..segs {
            add(local(r, s), local(r, s + 1), 1.0);
            add(local(r, s), local(r, s + 2), params.bend_stiffness);
            if r + 1 < rings {
                add(local(r, s), local(r + 1, s), 1.0);
                add(local(r, s), local(r + 1, s + 1), params.shear_stiffness);
                add(local(r, s + 1), local(r + 1, s), params.shear_stiffness);
            }
            if r + 2 < rings {
                add(local(r, s), local(r + 2, s), params.bend_stiffness);
            }
        }
    }
    out
}

/// Pushes `p` out of every capsule; tells whether it touched one.
fn collide(p: &mut Vector3<f64>, capsules: &[WorldCapsule], margin: f64) -> bool {
    let mut touched = false;
    for c in capsules {
        // Most particles are nowhere near most capsules: a box test first.
        let reach = c.radius + margin;
        if (0..3).any(|k| p[k] < c.a[k].min(c.b[k]) - reach || p[k] > c.a[k].max(c.b[k]) + reach) {
            continue;
        }
        let q = closest_on_segment(p, &c.a, &c.b);
        let d = *p - q;
        let dist = d.norm();
        if dist < reach {
            // A point on the axis itself has no outward direction; push it sideways.
            let dir = if dist > 1e-12 { d / dist } else { Vector3::x() };
            *p = q + dir * reach;
            touched = true;
        }
    }
    touched
}

/// Simulates the skirt over `frames` and returns its positions on every frame. `rest` (the skirt
/// grid, waist ring first) gives the constraint lengths, `initial` the shape on frame 0 before it
/// settles. `on_frame` is called after each frame (progress).
pub fn simulate(
    grid: &SkirtGrid,
    rest: &[Vector3<f64>],
    initial: &[Vector3<f64>],
    frames: &[ClothFrame],
    fps: f64,
    params: &ClothParams,
    mut on_frame: impl FnMut(),
) -> Vec<Vec<Vector3<f64>>> {
    let n = grid.vertex_count();
    let pinned = grid.segments;
    let constraints = constraints(grid, rest, params);
    let h = 1.0 / (fps * params.substeps as f64);
    let keep_for = |damping: f64| (1.0 - damping * h).clamp(0.0, 1.0);
    let gravity = Vector3::new(0.0, -params.gravity, 0.0);

    let Some(first) = frames.first() else { return Vec::new() };
    let mut x: Vec<Vector3<f64>> = initial.to_vec();
    for (k, pin) in first.pins.iter().enumerate() {
        x[k] = *pin;
    }
    let mut v = vec![Vector3::zeros(); n];
    let mut p = x.clone();

    let mut step = |x: &mut Vec<Vector3<f64>>, v: &mut Vec<Vector3<f64>>, pins: &[Vector3<f64>], capsules: &[WorldCapsule], keep: f64| {
        for i in pinned..n {
            v[i] = (v[i] + gravity * h) * keep;
            p[i] = x[i] + v[i] * h;
        }
        p[..pinned].copy_from_slice(pins);
        for _ in 0..params.iterations {
            for c in &constraints {
                let (wi, wj) = (if c.i < pinned { 0.0 } else { 1.0 }, if c.j < pinned { 0.0 } else { 1.0 });
                if wi + wj == 0.0 {
                    continue;
                }
                let d = p[c.j] - p[c.i];
                let len = d.norm();
                if len < 1e-12 {
                    continue;
                }
                let correction = d * (c.stiffness * (len - c.length) / (len * (wi + wj)));
                p[c.i] += correction * wi;
                p[c.j] -= correction * wj;
            }
            for q in &mut p[pinned..] {
                collide(q, capsules, params.margin);
            }
        }
        let mut touching = vec![false; n];
        // A second pass settles points caught between two capsules; collision has the last word.
        for (q, t) in p[pinned..].iter_mut().zip(&mut touching[pinned..]) {
            *t = collide(q, capsules, params.margin) | collide(q, capsules, params.margin);
        }
        for i in 0..n {
            v[i] = (p[i] - x[i]) / h;
            if touching[i] {
                v[i] *= 1.0 - params.friction;
            }
            x[i] = p[i];
        }
        for vi in &mut v[..pinned] {
            *vi = Vector3::zeros();
        }
    };

    let settle_steps = (params.settle_seconds * fps).round() as usize * params.substeps;
    for _ in 0..settle_steps {
        step(&mut x, &mut v, &first.pins, &first.capsules, keep_for(params.settle_damping_per_second));
    }
    let mut out = Vec::with_capacity(frames.len());
    out.push(x.clone());
    on_frame();
    for f in 1..frames.len() {
        let (a, b) = (&frames[f - 1], &frames[f]);
        for s in 1..=params.substeps {
            // Drivers move linearly between frames; the last substep lands exactly on frame f.
            let t = s as f64 / params.substeps as f64;
            let pins: Vec<Vector3<f64>> = a.pins.iter().zip(&b.pins).map(|(p0, p1)| p0.lerp(p1, t)).collect();
            let capsules: Vec<WorldCapsule> = a
                .capsules
                .iter()
                .zip(&b.capsules)
                .map(|(c0, c1)| WorldCapsule { a: c0.a.lerp(&c1.a, t), b: c0.b.lerp(&c1.b, t), radius: c1.radius })
                .collect();
            step(&mut x, &mut v, &pins, &capsules, keep_for(params.damping_per_second));
        }
        out.push(x.clone());
        on_frame();
    }
    out
}
