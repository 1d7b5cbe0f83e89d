//! The four-legged variant (`synth --quadruped`): a dog-sized body (torso, neck, head, tail and
//! four legs of three segments each) with its own skeleton and weights, a procedural gait that
//! goes from standing through walk and trot to a gallop and back, and its flesh and muscles.
//! Y up, metres, facing +Z, its left on +X; the bind pose stands square with straight legs.

use std::f64::consts::TAU;

use nalgebra::{Matrix4, Rotation3, Vector3};

use crate::model::Transform;
use crate::synth::body::{self, Body, Builder, Resolution, Tube};
use crate::synth::bulge::Bulge;
use crate::synth::flesh::{spring, SpringRegion};
use crate::synth::motion::{schedule, section_weights, MotionSection, SectionKind};
use crate::synth::random::SplitMix64;
use crate::synth::skeleton::{euler, translation, world_from_local, JointDef};

pub const HIPS: usize = 0;
pub const SPINE: usize = 1;
pub const CHEST: usize = 2;
pub const NECK: usize = 3;
pub const HEAD: usize = 4;
pub const TAIL: usize = 5;
pub const TAIL_TIP: usize = 6;
/// First joint of each leg (shoulder or hip; then elbow or knee, then wrist or hock), in the
/// order left front, right front, left hind, right hind.
pub const LEGS: [usize; 4] = [7, 10, 13, 16];
pub const JOINT_COUNT: usize = 19;

const FRONT_Y: [f64; 3] = [0.56, 0.34, 0.10];
const HIND_Y: [f64; 3] = [0.58, 0.36, 0.12];
const LEG_TOP: f64 = 0.60;

pub const JOINTS: [JointDef; JOINT_COUNT] = [
    ("hips", None, [0.0, 0.62, -0.30]),
    ("spine", Some(HIPS), [0.0, 0.64, 0.0]),
    ("chest", Some(SPINE), [0.0, 0.64, 0.26]),
    ("neck", Some(CHEST), [0.0, 0.70, 0.40]),
    ("head", Some(NECK), [0.0, 0.86, 0.56]),
    ("tail", Some(HIPS), [0.0, 0.64, -0.46]),
    ("tail_tip", Some(TAIL), [0.0, 0.58, -0.63]),
    ("lf_shoulder", Some(CHEST), [0.12, FRONT_Y[0], 0.30]),
    ("lf_elbow", Some(7), [0.12, FRONT_Y[1], 0.30]),
    ("lf_wrist", Some(8), [0.12, FRONT_Y[2], 0.30]),
    ("rf_shoulder", Some(CHEST), [-0.12, FRONT_Y[0], 0.30]),
    ("rf_elbow", Some(10), [-0.12, FRONT_Y[1], 0.30]),
    ("rf_wrist", Some(11), [-0.12, FRONT_Y[2], 0.30]),
    ("lh_hip", Some(HIPS), [0.11, HIND_Y[0], -0.32]),
    ("lh_knee", Some(13), [0.11, HIND_Y[1], -0.32]),
    ("lh_hock", Some(14), [0.11, HIND_Y[2], -0.32]),
    ("rh_hip", Some(HIPS), [-0.11, HIND_Y[0], -0.32]),
    ("rh_knee", Some(16), [-0.11, HIND_Y[1], -0.32]),
    ("rh_hock", Some(17), [-0.11, HIND_Y[2], -0.32]),
];

fn position(j: usize) -> Vector3<f64> {
    Vector3::from(JOINTS[j].2)
}

/// Tube axes `u`, `v` across a direction `dir` that is perpendicular to X, with `u x v = dir`.
fn across(dir: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    (Vector3::x(), dir.cross(&Vector3::x()))
}

const TORSO_PROFILE: [(f64, f64, f64); 7] =
    // (s from the rump, half width along X, half height along Y)
    [(0.0, 0.03, 0.03), (0.06, 0.12, 0.13), (0.2, 0.14, 0.15), (0.5, 0.125, 0.13), (0.75, 0.15, 0.17), (0.92, 0.12, 0.13), (1.0, 0.03, 0.03)];
const NECK_PROFILE: [(f64, f64, f64); 3] = [(0.0, 0.08, 0.09), (0.12, 0.065, 0.07), (0.3, 0.055, 0.06)];
const HEAD_PROFILE: [(f64, f64, f64); 5] = [(0.0, 0.02, 0.02), (0.05, 0.08, 0.08), (0.15, 0.07, 0.065), (0.27, 0.04, 0.035), (0.3, 0.01, 0.01)];
const TAIL_PROFILE: [(f64, f64, f64); 3] = [(0.0, 0.035, 0.035), (0.2, 0.03, 0.03), (0.45, 0.008, 0.008)];
const LEG_PROFILE: [(f64, f64, f64); 7] =
    // (s down from the leg's top, half width along X, depth along Z)
    [(0.0, 0.03, 0.03), (0.04, 0.06, 0.07), (0.2, 0.055, 0.06), (0.3, 0.04, 0.04), (0.48, 0.03, 0.03), (0.55, 0.035, 0.05), (0.6, 0.02, 0.03)];

/// The quadruped's vertex count at `resolution` (torso, legs; neck, head and tail use the arm's).
pub fn vertex_count(resolution: &Resolution) -> usize {
    let tube = |(rings, segments): (usize, usize)| rings * segments + 2;
    tube(resolution.torso) + 4 * tube(resolution.leg) + 3 * tube(resolution.arm)
}

/// Builds the rest mesh and weights at `resolution` (its skirt field unused).
pub fn build(resolution: &Resolution) -> Body {
    let mut b = Builder::default();
    let z = Vector3::z();
    let leg_tops: Vec<(usize, Vector3<f64>, f64, f64)> = LEGS.iter().map(|&j| (j, position(j), 0.11, 0.45)).collect();
    let rump = -0.5;
    let along_torso = |j: usize| position(j).z - rump;
    b.add_tube(&Tube {
        name: "torso",
        origin: Vector3::new(0.0, 0.62, rump),
        dir: z,
        u: Vector3::x(),
        v: Vector3::y(),
        length: 1.0,
        profile: &TORSO_PROFILE,
        chain: &[HIPS, SPINE, CHEST],
        boundaries: &[(0.5 * (along_torso(HIPS) + along_torso(SPINE)), 0.08), (0.5 * (along_torso(SPINE) + along_torso(CHEST)), 0.08)],
        blobs: &leg_tops,
        rings: resolution.torso.0,
        segments: resolution.torso.1,
    });
    let small = resolution.arm;
    let neck_origin = Vector3::new(0.0, 0.66, 0.36);
    let neck_dir = (position(HEAD) - neck_origin).normalize();
    let (u, v) = across(&neck_dir);
    let along = |origin: &Vector3<f64>, dir: &Vector3<f64>, j: usize| (position(j) - origin).dot(dir);
    b.add_tube(&Tube {
        name: "neck",
        origin: neck_origin,
        dir: neck_dir,
        u,
        v,
        length: 0.3,
        profile: &NECK_PROFILE,
        chain: &[CHEST, NECK, HEAD],
        boundaries: &[(along(&neck_origin, &neck_dir, NECK), 0.05), (along(&neck_origin, &neck_dir, HEAD) - 0.02, 0.04)],
        blobs: &[],
        rings: small.0,
        segments: small.1,
    });
    let head_origin = Vector3::new(0.0, 0.92, 0.48);
    let head_dir = Vector3::new(0.0, -0.25, 1.0).normalize();
    let (u, v) = across(&head_dir);
    b.add_tube(&Tube {
        name: "head",
        origin: head_origin,
        dir: head_dir,
        u,
        v,
        length: 0.3,
        profile: &HEAD_PROFILE,
        chain: &[HEAD],
        boundaries: &[],
        blobs: &[],
        rings: small.0,
        segments: small.1,
    });
    let tail_origin = Vector3::new(0.0, 0.64, -0.47);
    let tail_dir = Vector3::new(0.0, -0.35, -1.0).normalize();
    let (u, v) = across(&tail_dir);
    b.add_tube(&Tube {
        name: "tail",
        origin: tail_origin,
        dir: tail_dir,
        u,
        v,
        length: 0.45,
        profile: &TAIL_PROFILE,
        chain: &[HIPS, TAIL, TAIL_TIP],
        boundaries: &[(0.03, 0.03), (along(&tail_origin, &tail_dir, TAIL_TIP), 0.05)],
        blobs: &[],
        rings: small.0,
        segments: small.1,
    });
    for (k, name) in ["lf_leg", "rf_leg", "lh_leg", "rh_leg"].into_iter().enumerate() {
        let top = LEGS[k];
        let carrier = if k < 2 { CHEST } else { HIPS };
        let origin = Vector3::new(position(top).x, LEG_TOP, position(top).z);
        b.add_tube(&Tube {
            name,
            origin,
            dir: -Vector3::y(),
            u: Vector3::x(),
            v: Vector3::z(),
            length: LEG_TOP,
            profile: &LEG_PROFILE,
            chain: &[carrier, top, top + 1, top + 2],
            boundaries: &[(0.03, 0.03), (LEG_TOP - position(top + 1).y, 0.05), (LEG_TOP - position(top + 2).y, 0.04)],
            blobs: &[],
            rings: resolution.leg.0,
            segments: resolution.leg.1,
        });
    }
    let count = b.rest.len();
    Body {
        weights: body::pack_weights(&b.weights, JOINT_COUNT),
        rest: b.rest,
        topology: b.topology,
        pieces: b.pieces,
        skirt: None,
        jiggle_mask: vec![0.0; count],
    }
}

/// The quadruped's flesh: belly, haunches, shoulders, hind thighs and jowls.
pub fn flesh_regions() -> Vec<SpringRegion> {
    let mut out = vec![
        SpringRegion { name: "belly", joint: SPINE, centre: [0.0, 0.50, -0.02], radii: [0.15, 0.09, 0.24], pieces: &["torso"], params: spring(2.2, 0.12, 0.6, 0.03) },
        SpringRegion { name: "jowls", joint: HEAD, centre: [0.0, 0.82, 0.64], radii: [0.09, 0.06, 0.1], pieces: &["head"], params: spring(4.0, 0.15, 0.5, 0.015) },
    ];
    for side in [1.0, -1.0] {
        let (front, hind): (&'static [&'static str], &'static [&'static str]) = if side > 0.0 { (&["lf_leg"], &["lh_leg"]) } else { (&["rf_leg"], &["rh_leg"]) };
        let (shoulder, hip) = if side > 0.0 { (LEGS[0], LEGS[2]) } else { (LEGS[1], LEGS[3]) };
        out.push(SpringRegion { name: "haunch", joint: HIPS, centre: [side * 0.11, 0.64, -0.36], radii: [0.07, 0.13, 0.14], pieces: &["torso"], params: spring(3.5, 0.18, 0.5, 0.02) });
        out.push(SpringRegion { name: "shoulder", joint: CHEST, centre: [side * 0.13, 0.62, 0.26], radii: [0.06, 0.12, 0.12], pieces: &["torso"], params: spring(3.8, 0.18, 0.5, 0.02) });
        out.push(SpringRegion { name: "thigh", joint: hip, centre: [side * 0.11, 0.48, -0.33], radii: [0.08, 0.1, 0.08], pieces: hind, params: spring(4.5, 0.2, 0.5, 0.015) });
        out.push(SpringRegion { name: "upper_leg", joint: shoulder, centre: [side * 0.12, 0.47, 0.29], radii: [0.07, 0.09, 0.07], pieces: front, params: spring(4.5, 0.2, 0.5, 0.012) });
    }
    out
}

/// The quadruped's muscles: the forearm swells with the wrist's bend, the hind thigh with the knee's.
pub fn bulges() -> Vec<Bulge> {
    let mut out = Vec::new();
    for side in [1.0, -1.0] {
        let (front, hind): (&'static [&'static str], &'static [&'static str]) = if side > 0.0 { (&["lf_leg"], &["lh_leg"]) } else { (&["rf_leg"], &["rh_leg"]) };
        let (shoulder, hip) = if side > 0.0 { (LEGS[0], LEGS[2]) } else { (LEGS[1], LEGS[3]) };
        out.push(Bulge { name: "forearm", joint: shoulder + 2, aim: [0.0, -1.0, 0.0], centre: [side * 0.12, 0.24, 0.33], radii: [0.05, 0.09, 0.04], pieces: front, amplitude: 0.01 });
        out.push(Bulge { name: "hamstring", joint: hip + 1, aim: [0.0, -1.0, 0.0], centre: [side * 0.11, 0.46, -0.37], radii: [0.06, 0.1, 0.05], pieces: hind, amplitude: 0.012 });
    }
    out
}

/// Share of the motion each section takes.
const SECTIONS: [(SectionKind, f64); 7] = [
    (SectionKind::Stand, 0.08),
    (SectionKind::Walk, 0.18),
    (SectionKind::Trot, 0.18),
    (SectionKind::Gallop, 0.2),
    (SectionKind::Trot, 0.12),
    (SectionKind::Walk, 0.14),
    (SectionKind::Stand, 0.1),
];

/// A gait: speed (m/s), stride rate (Hz), each leg's phase offset (cycles), swing amplitude (rad).
struct Gait {
    speed: f64,
    rate: f64,
    offsets: [f64; 4],
    swing: f64,
    /// How much the back flexes and the body pitches with the stride (gallop).
    flex: f64,
}

fn gait(kind: SectionKind) -> Gait {
    match kind {
        SectionKind::Walk => Gait { speed: 0.9, rate: 1.1, offsets: [0.0, 0.5, 0.75, 0.25], swing: 0.35, flex: 0.0 },
        SectionKind::Trot => Gait { speed: 2.0, rate: 1.8, offsets: [0.0, 0.5, 0.5, 0.0], swing: 0.5, flex: 0.05 },
        SectionKind::Gallop => Gait { speed: 4.2, rate: 2.4, offsets: [0.0, 0.12, 0.55, 0.67], swing: 0.7, flex: 0.22 },
        _ => Gait { speed: 0.0, rate: 0.6, offsets: [0.0; 4], swing: 0.0, flex: 0.0 },
    }
}

/// One section's demand at time `t` and stride phase `phase` (cycles): local Euler angles of
/// every joint (see `skeleton::euler`), the body's lift, speed and turn rate.
fn demand(kind: SectionKind, t: f64, phase: f64, turn: f64) -> ([[f64; 3]; JOINT_COUNT], f64, f64, f64) {
    let g = gait(kind);
    let mut a = [[0.0; 3]; JOINT_COUNT];
    let w = TAU * phase;
    for (k, &top) in LEGS.iter().enumerate() {
        let p = w + TAU * g.offsets[k];
        let front = k < 2;
        // Negative X swings the foot forward; a leg folds in its swing (the half where sin > 0).
        a[top][0] = -g.swing * p.sin();
        let fold = p.cos().max(0.0).powi(2);
        a[top + 1][0] = if front { -0.9 * g.swing * fold } else { 1.1 * g.swing * fold + 0.05 };
        a[top + 2][0] = if front { 1.2 * g.swing * fold } else { -0.8 * g.swing * fold };
    }
    a[HIPS][0] = 0.5 * g.flex * w.sin();
    a[SPINE][0] = -g.flex * w.sin();
    a[CHEST][0] = -0.5 * g.flex * w.sin();
    a[NECK][0] = 0.08 * (2.0 * w).sin() - 0.6 * g.flex * w.cos();
    a[HEAD][0] = -0.05 * (2.0 * w).sin();
    // The tail wags at its own rhythm, the tip lagging.
    let wag = TAU * 1.3 * t;
    a[TAIL][1] = 0.35 * wag.sin();
    a[TAIL_TIP][1] = 0.45 * (wag - 0.9).sin();
    a[TAIL][0] = -0.2 - 0.3 * g.flex;
    let breath = 0.01 * (TAU * 0.4 * t).sin();
    a[CHEST][0] += breath;
    let lift = if g.speed > 0.0 { -0.01 + (0.015 + 0.05 * g.flex) * (2.0 * w).cos() } else { 0.0 };
    (a, lift, g.speed, if g.speed > 0.0 { turn } else { 0.0 })
}

/// The seeded gait schedule, one frame of world joint transforms per frame at `fps`.
///
/// Outputs: `frames x JOINT_COUNT` world transforms (frame-major) and the sections.
pub fn motion(frames: usize, fps: f64, seed: u64) -> (Vec<Transform>, Vec<MotionSection>) {
    let mut rng = SplitMix64::new(seed ^ 0x0CA7_0D06);
    let duration = (frames.max(2) - 1) as f64 / fps;
    let sections = schedule(&SECTIONS, duration, &mut rng);
    // Every gait turns one way or the other, so the run curves and stays within a few metres.
    let turns: Vec<f64> = sections.iter().map(|_| if rng.unit() < 0.5 { -1.0 } else { 1.0 } * rng.range(0.5, 1.0)).collect();
    let shortest = sections.iter().map(|s| s.end - s.start).fold(f64::INFINITY, f64::min);
    let ramp = (0.5 * shortest).min(0.8);
    let blend = |t: f64, phase: f64| {
        let weights = section_weights(&sections, t, ramp);
        let mut out = ([[0.0; 3]; JOINT_COUNT], 0.0, 0.0, 0.0, 0.0);
        for ((section, &w), &turn) in sections.iter().zip(&weights).zip(&turns) {
            if w == 0.0 {
                continue;
            }
            let (angles, lift, speed, yaw_rate) = demand(section.kind, t, phase, turn);
            for (sum, joint) in out.0.iter_mut().zip(&angles) {
                for (x, a) in sum.iter_mut().zip(joint) {
                    *x += w * a;
                }
            }
            out.1 += w * lift;
            out.2 += w * speed;
            out.3 += w * yaw_rate;
            out.4 += w * gait(section.kind).rate;
        }
        out
    };
    let substeps = 16;
    let h = 1.0 / (fps * substeps as f64);
    let (mut yaw, mut phase, mut travel) = (0.0f64, 0.0f64, Vector3::zeros());
    let mut world = Vec::with_capacity(frames * JOINT_COUNT);
    for f in 0..frames {
        if f > 0 {
            for k in 0..substeps {
                let t = ((f - 1) as f64 + (k as f64 + 0.5) / substeps as f64) / fps;
                let (_, _, speed, yaw_rate, rate) = blend(t, phase);
                yaw += yaw_rate * h;
                travel += Vector3::new(yaw.sin(), 0.0, yaw.cos()) * (speed * h);
                phase += rate * h;
            }
        }
        let (angles, lift, ..) = blend(f as f64 / fps, phase);
        let rotations: Vec<Matrix4<f64>> = angles.iter().map(|a| euler(*a).to_homogeneous()).collect();
        let heading = Rotation3::from_axis_angle(&Vector3::y_axis(), yaw).to_homogeneous();
        let root = translation(&(position(HIPS) + travel + Vector3::new(0.0, lift, 0.0))) * heading * rotations[HIPS];
        world.extend(world_from_local(&JOINTS, &root, &rotations));
    }
    (world, sections)
}
