//! The character's rest mesh: closed tubes for torso-with-head, arms and legs (quads, fan caps) and
//! an open conical skirt hanging from the waist, with smooth skin weights and the vertex regions.
//! Everything is in the bind (T-) pose of `skeleton`.

use nalgebra::Vector3;

use crate::model::{MeshPiece, SkinWeights, Topology};
use crate::synth::skeleton::*;

/// Maximum number of joints influencing one vertex.
pub const INFLUENCES: usize = 4;

/// A leg capsule: the segment between two joints, thickened by `radius`. The skirt collides with
/// these; they enclose the leg surface of the rest mesh.
#[derive(Debug, Clone, Copy)]
pub struct Capsule {
    pub from_joint: usize,
    pub to_joint: usize,
    pub radius: f64,
}

pub const LEG_CAPSULES: [Capsule; 4] = [
    Capsule { from_joint: L_HIP, to_joint: L_KNEE, radius: 0.085 },
    Capsule { from_joint: L_KNEE, to_joint: L_ANKLE, radius: 0.062 },
    Capsule { from_joint: R_HIP, to_joint: R_KNEE, radius: 0.085 },
    Capsule { from_joint: R_KNEE, to_joint: R_ANKLE, radius: 0.062 },
];

/// How finely the surfaces are tessellated: (rings, segments) per piece.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Resolution {
    pub torso: (usize, usize),
    pub leg: (usize, usize),
    pub arm: (usize, usize),
    pub skirt: (usize, usize),
}

impl Resolution {
    /// About 9,400 vertices.
    pub const FULL: Resolution = Resolution { torso: (70, 48), leg: (56, 24), arm: (44, 20), skirt: (24, 64) };
    /// About 530 vertices, for fixtures and fast tests.
    pub const SMALL: Resolution = Resolution { torso: (14, 12), leg: (10, 8), arm: (8, 6), skirt: (6, 16) };

    /// `FULL` with every tube's rings and segments scaled by the same factor, so that the mesh has
    /// about `vertices` vertices (the shape, weights and motion are the same functions of the rest
    /// position, so the ground truth holds at any size); at least `SMALL`'s.
    pub fn with_vertices(vertices: usize) -> Resolution {
        let factor = (vertices as f64 / Resolution::FULL.vertex_count() as f64).sqrt();
        let scale = |(rings, segments): (usize, usize), least: (usize, usize)| {
            (((rings as f64 * factor).round() as usize).max(least.0), ((segments as f64 * factor).round() as usize).max(least.1))
        };
        let (full, small) = (Resolution::FULL, Resolution::SMALL);
        Resolution {
            torso: scale(full.torso, small.torso),
            leg: scale(full.leg, small.leg),
            arm: scale(full.arm, small.arm),
            skirt: scale(full.skirt, small.skirt),
        }
    }

    /// The mesh's vertex count: each tube's rings x segments and its two poles, the skirt's grid.
    pub fn vertex_count(&self) -> usize {
        let tube = |(rings, segments): (usize, usize)| rings * segments + 2;
        tube(self.torso) + 2 * tube(self.leg) + 2 * tube(self.arm) + self.skirt.0 * self.skirt.1
    }
}

/// The skirt as a grid: `rings` rings of `segments` vertices, ring 0 at the waist (pinned).
#[derive(Debug, Clone, Copy)]
pub struct SkirtGrid {
    pub first_vertex: usize,
    pub rings: usize,
    pub segments: usize,
}

impl SkirtGrid {
    pub fn vertex(&self, ring: usize, segment: usize) -> usize {
        self.first_vertex + ring * self.segments + segment % self.segments
    }
    pub fn vertex_count(&self) -> usize {
        self.rings * self.segments
    }
}

pub struct Body {
    pub rest: Vec<Vector3<f64>>,
    pub topology: Topology,
    pub weights: SkinWeights,
    pub pieces: Vec<MeshPiece>,
    /// The skirt, if the body wears one.
    pub skirt: Option<SkirtGrid>,
    /// Jiggle strength of every vertex in [0, 1]; exactly 0 outside the belly.
    pub jiggle_mask: Vec<f64>,
}

/// Centre of the belly's front surface and the radius of its soft region.
const BELLY_CENTRE: [f64; 3] = [0.0, 1.16, 0.125];
const BELLY_RADIUS: f64 = 0.13;

pub(crate) fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// A compactly supported bump: 1 at the centre, 0 from distance 1 on, smooth in between.
pub(crate) fn bump(d: f64) -> f64 {
    if d >= 1.0 {
        0.0
    } else {
        (1.0 - d * d).powi(2)
    }
}

/// Radii of a cross-section (along the tube's `u` and `v` axes) at axial distance `s`,
/// interpolated smoothly between keys `(s, r_u, r_v)`.
fn profile(keys: &[(f64, f64, f64)], s: f64) -> (f64, f64) {
    if s <= keys[0].0 {
        return (keys[0].1, keys[0].2);
    }
    for w in keys.windows(2) {
        let (a, b) = (w[0], w[1]);
        if s <= b.0 {
            let t = smoothstep((s - a.0) / (b.0 - a.0));
            return (a.1 + (b.1 - a.1) * t, a.2 + (b.2 - a.2) * t);
        }
    }
    let last = keys[keys.len() - 1];
    (last.1, last.2)
}

/// Weights along a joint chain from the axial distance: the weight passes from one joint to the
/// next across each boundary `(s, half_width)` by a smoothstep. The cumulative products telescope,
/// so the weights are convex whatever the boundaries.
fn chain_weights(chain: &[usize], boundaries: &[(f64, f64)], s: f64) -> Vec<(usize, f64)> {
    let mut out = Vec::with_capacity(chain.len());
    let mut reached = 1.0;
    for (k, &joint) in chain.iter().enumerate() {
        let next = boundaries.get(k).map_or(0.0, |&(c, h)| smoothstep((s - (c - h)) / (2.0 * h)));
        out.push((joint, reached * (1.0 - next)));
        reached *= next;
    }
    out
}

/// A straight tube along `dir` from `origin`, with `u x v = dir` so quads face outwards.
pub(crate) struct Tube<'a> {
    pub name: &'a str,
    pub origin: Vector3<f64>,
    pub dir: Vector3<f64>,
    pub u: Vector3<f64>,
    pub v: Vector3<f64>,
    pub length: f64,
    /// Keys `(s, r_u, r_v)` of the cross-section radii along the tube.
    pub profile: &'a [(f64, f64, f64)],
    pub chain: &'a [usize],
    pub boundaries: &'a [(f64, f64)],
    /// Extra joints whose weight rises near a point: (joint, centre, radius, peak weight).
    pub blobs: &'a [(usize, Vector3<f64>, f64, f64)],
    pub rings: usize,
    pub segments: usize,
}

/// The mesh under construction: positions, per-vertex weights (unpacked), faces and pieces.
#[derive(Default)]
pub(crate) struct Builder {
    pub rest: Vec<Vector3<f64>>,
    pub weights: Vec<Vec<(usize, f64)>>,
    pub topology: Topology,
    pub pieces: Vec<MeshPiece>,
}

impl Builder {
    fn weights_at(tube: &Tube, s: f64, p: &Vector3<f64>) -> Vec<(usize, f64)> {
        let mut w = chain_weights(tube.chain, tube.boundaries, s);
        let blobs: Vec<(usize, f64)> =
            tube.blobs.iter().map(|(j, c, r, peak)| (*j, peak * bump((p - c).norm() / r))).collect();
        let blob_total: f64 = blobs.iter().map(|b| b.1).sum();
        for entry in &mut w {
            entry.1 *= 1.0 - blob_total;
        }
        w.extend(blobs);
        w
    }

    pub fn add_tube(&mut self, tube: &Tube) {
        let first = self.rest.len();
        let (rings, segments) = (tube.rings, tube.segments);
        // Pole, rings at the centres of `rings` equal slices, pole.
        let bottom = tube.origin;
        self.rest.push(bottom);
        self.weights.push(Self::weights_at(tube, 0.0, &bottom));
        for i in 0..rings {
            let s = tube.length * (i as f64 + 0.5) / rings as f64;
            let (ru, rv) = profile(tube.profile, s);
            for k in 0..segments {
                let theta = std::f64::consts::TAU * k as f64 / segments as f64;
                let p = tube.origin + tube.dir * s + tube.u * (ru * theta.cos()) + tube.v * (rv * theta.sin());
                self.rest.push(p);
                self.weights.push(Self::weights_at(tube, s, &p));
            }
        }
        let top = tube.origin + tube.dir * tube.length;
        self.rest.push(top);
        self.weights.push(Self::weights_at(tube, tube.length, &top));
        let ring = |i: usize, k: usize| (first + 1 + i * segments + k % segments) as u32;
        let (pole0, pole1) = (first as u32, (first + 1 + rings * segments) as u32);
        let mut faces = Topology::default();
        for k in 0..segments {
            faces.face_vertex_counts.push(3);
            faces.face_vertex_indices.extend([pole0, ring(0, k + 1), ring(0, k)]);
        }
        for i in 0..rings - 1 {
            for k in 0..segments {
                faces.face_vertex_counts.push(4);
                faces.face_vertex_indices.extend([ring(i, k), ring(i, k + 1), ring(i + 1, k + 1), ring(i + 1, k)]);
            }
        }
        for k in 0..segments {
            faces.face_vertex_counts.push(3);
            faces.face_vertex_indices.extend([ring(rings - 1, k), ring(rings - 1, k + 1), pole1]);
        }
        self.topology.append(&faces);
        self.pieces.push(MeshPiece { name: tube.name.to_string(), first_vertex: first, vertex_count: self.rest.len() - first });
    }
}

const TORSO_PROFILE: [(f64, f64, f64); 13] = [
    // (s from the crotch, depth along Z, half width along X)
    (0.00, 0.02, 0.04),
    (0.05, 0.10, 0.15),
    (0.15, 0.12, 0.17),
    (0.25, 0.115, 0.145),
    (0.36, 0.125, 0.14),
    (0.50, 0.12, 0.16),
    (0.62, 0.10, 0.17),
    (0.68, 0.05, 0.06),
    (0.75, 0.05, 0.05),
    (0.80, 0.09, 0.08),
    (0.88, 0.105, 0.09),
    (0.95, 0.08, 0.07),
    (1.00, 0.01, 0.01),
];
const TORSO_BOTTOM: f64 = 0.80;

const LEG_PROFILE: [(f64, f64, f64); 8] = [
    // (s down from the hip top, half width along X, depth along Z)
    (0.00, 0.03, 0.03),
    (0.04, 0.075, 0.08),
    (0.20, 0.07, 0.075),
    (0.45, 0.045, 0.05),
    (0.60, 0.05, 0.055),
    (0.86, 0.035, 0.04),
    (0.92, 0.045, 0.09),
    (0.97, 0.02, 0.03),
];

const ARM_PROFILE: [(f64, f64, f64); 6] = [
    // (s out from the shoulder, half height along Y, depth along Z)
    (0.00, 0.03, 0.03),
    (0.04, 0.055, 0.055),
    (0.30, 0.04, 0.04),
    (0.55, 0.03, 0.035),
    (0.62, 0.02, 0.045),
    (0.68, 0.01, 0.02),
];

/// Builds the rest mesh, weights and regions at `resolution`.
pub fn build(resolution: &Resolution) -> Body {
    let mut b = Builder::default();
    let (x, y, z) = (Vector3::x(), Vector3::y(), Vector3::z());
    let torso_blobs = [
        (L_SHOULDER, bind_position(L_SHOULDER), 0.12, 0.6),
        (R_SHOULDER, bind_position(R_SHOULDER), 0.12, 0.6),
        (L_HIP, bind_position(L_HIP), 0.12, 0.45),
        (R_HIP, bind_position(R_HIP), 0.12, 0.45),
    ];
    let torso_boundary = |y_world: f64, h: f64| (y_world - TORSO_BOTTOM, h);
    b.add_tube(&Tube {
        name: "torso",
        origin: Vector3::new(0.0, TORSO_BOTTOM, 0.0),
        dir: y,
        u: z,
        v: x,
        length: 1.0,
        profile: &TORSO_PROFILE,
        chain: &[PELVIS, SPINE, CHEST, NECK, HEAD],
        boundaries: &[torso_boundary(1.10, 0.06), torso_boundary(1.26, 0.06), torso_boundary(1.48, 0.045), torso_boundary(1.57, 0.04)],
        blobs: &torso_blobs,
        rings: resolution.torso.0,
        segments: resolution.torso.1,
    });
    for (name, side, hip, knee, ankle) in [("l_leg", 1.0, L_HIP, L_KNEE, L_ANKLE), ("r_leg", -1.0, R_HIP, R_KNEE, R_ANKLE)] {
        let top = 0.97;
        b.add_tube(&Tube {
            name,
            origin: Vector3::new(side * 0.09, top, 0.0),
            dir: -y,
            u: x,
            v: z,
            length: top,
            profile: &LEG_PROFILE,
            chain: &[PELVIS, hip, knee, ankle],
            boundaries: &[(0.02, 0.05), (top - bind_position(knee).y, 0.05), (top - bind_position(ankle).y, 0.05)],
            blobs: &[],
            rings: resolution.leg.0,
            segments: resolution.leg.1,
        });
    }
    let right_arm_profile: Vec<(f64, f64, f64)> = ARM_PROFILE.iter().map(|&(s, a, c)| (s, c, a)).collect();
    for (name, side, shoulder, elbow, wrist) in
        [("l_arm", 1.0, L_SHOULDER, L_ELBOW, L_WRIST), ("r_arm", -1.0, R_SHOULDER, R_ELBOW, R_WRIST)]
    {
        let start = 0.12;
        let along = |j: usize| bind_position(j).x.abs() - start;
        // u x v must be the direction: (y, z) for +X, (z, y) for -X, with the profile's columns swapped.
        let (u, v, profile): (Vector3<f64>, Vector3<f64>, &[(f64, f64, f64)]) =
            if side > 0.0 { (y, z, &ARM_PROFILE) } else { (z, y, &right_arm_profile) };
        b.add_tube(&Tube {
            name,
            origin: Vector3::new(side * start, bind_position(shoulder).y, 0.0),
            dir: x * side,
            u,
            v,
            length: 0.68,
            profile,
            chain: &[CHEST, shoulder, elbow, wrist],
            boundaries: &[(0.05, 0.05), (along(elbow), 0.05), (along(wrist), 0.05)],
            blobs: &[],
            rings: resolution.arm.0,
            segments: resolution.arm.1,
        });
    }
    let body_vertices = b.rest.len();
    let skirt = add_skirt(&mut b, resolution.skirt);

    let centre = Vector3::from(BELLY_CENTRE);
    let torso = &b.pieces[0];
    let jiggle_mask = (0..b.rest.len())
        .map(|v| {
            let in_torso = v >= torso.first_vertex && v < torso.first_vertex + torso.vertex_count;
            if in_torso { bump((b.rest[v] - centre).norm() / BELLY_RADIUS) } else { 0.0 }
        })
        .collect();
    debug_assert_eq!(skirt.first_vertex, body_vertices);
    Body { weights: pack_weights(&b.weights, JOINT_COUNT), rest: b.rest, topology: b.topology, pieces: b.pieces, skirt: Some(skirt), jiggle_mask }
}

/// A cone from just outside the waist down to above the knees, rigidly bound to the pelvis: its
/// motion beyond the pelvis is all cloth simulation, which is the residual the detail model learns.
fn add_skirt(b: &mut Builder, (rings, segments): (usize, usize)) -> SkirtGrid {
    let first = b.rest.len();
    let (top_y, hem_y, hem_radius, clearance) = (1.02, 0.50, 0.21, 0.015);
    let (depth, half_width) = profile(&TORSO_PROFILE, top_y - TORSO_BOTTOM);
    for i in 0..rings {
        let t = i as f64 / (rings - 1) as f64;
        let y = top_y + (hem_y - top_y) * t;
        let rx = half_width + clearance + (hem_radius - half_width - clearance) * t;
        let rz = depth + clearance + (hem_radius - depth - clearance) * t;
        for k in 0..segments {
            let theta = std::f64::consts::TAU * k as f64 / segments as f64;
            b.rest.push(Vector3::new(rx * theta.cos(), y, rz * theta.sin()));
            b.weights.push(vec![(PELVIS, 1.0)]);
        }
    }
    let grid = SkirtGrid { first_vertex: first, rings, segments };
    // Along -Y with u = X, v = Z (X x Z = -Y): the same winding as the tubes faces outwards.
    for i in 0..rings - 1 {
        for k in 0..segments {
            b.topology.face_vertex_counts.push(4);
            b.topology.face_vertex_indices.extend(
                [grid.vertex(i, k), grid.vertex(i, k + 1), grid.vertex(i + 1, k + 1), grid.vertex(i + 1, k)].map(|v| v as u32),
            );
        }
    }
    b.pieces.push(MeshPiece { name: "skirt".into(), first_vertex: first, vertex_count: rings * segments });
    grid
}

/// The largest `INFLUENCES` weights of each vertex (joints below `joints`), renormalised to sum to one.
pub(crate) fn pack_weights(per_vertex: &[Vec<(usize, f64)>], joints: usize) -> SkinWeights {
    let mut joint_indices = Vec::with_capacity(per_vertex.len() * INFLUENCES);
    let mut weights = Vec::with_capacity(per_vertex.len() * INFLUENCES);
    for w in per_vertex {
        let mut merged = vec![0.0f64; joints];
        for &(j, x) in w {
            merged[j] += x.max(0.0);
        }
        let mut order: Vec<usize> = (0..joints).filter(|&j| merged[j] > 1e-6).collect();
        order.sort_by(|&a, &b| merged[b].total_cmp(&merged[a]).then(a.cmp(&b)));
        order.truncate(INFLUENCES);
        let total: f64 = order.iter().map(|&j| merged[j]).sum();
        for k in 0..INFLUENCES {
            match order.get(k) {
                Some(&j) => {
                    joint_indices.push(j as u32);
                    weights.push((merged[j] / total) as f32);
                }
                None => {
                    joint_indices.push(0);
                    weights.push(0.0);
                }
            }
        }
    }
    SkinWeights { influences: INFLUENCES, joint_indices, weights }
}
