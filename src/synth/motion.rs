//! Procedural skeletal motion: idle, slow walk, walking turn, fast walk, standing arm swings, a
//! spin in place and a dance, blended smoothly one into the next. The seed varies durations,
//! speeds, turn directions and rhythms. Two facts the ground truth relies on: the walk has the
//! same poses at every speed (only its rate changes), and the spin holds the idle pose while the
//! body turns fast, so equal poses with different velocities exist for the history tests.

use std::f64::consts::{PI, TAU};

use nalgebra::{Rotation3, Vector3};

use crate::synth::random::SplitMix64;
use crate::synth::skeleton::*;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SectionKind {
    Idle,
    WalkSlow,
    WalkTurn,
    WalkFast,
    ArmSwings,
    Spin,
    Dance,
    /// A motion capture, retargeted (`synth --motion`).
    Capture,
    /// The quadruped's gaits.
    Stand,
    Walk,
    Trot,
    Gallop,
}

/// One section of the schedule, in seconds from the first frame.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MotionSection {
    pub kind: SectionKind,
    pub start: f64,
    pub end: f64,
}

/// The seeded parameters of every section.
#[derive(Debug, Clone)]
struct Style {
    slow_speed: f64,
    turn_speed: f64,
    fast_speed: f64,
    turn_rate: f64,
    spin_rate: f64,
    drift_rate: f64,
    swing_frequency: f64,
    swing_amplitude: f64,
    dance_frequency: f64,
    dance_phase: f64,
}

const BASE_DURATIONS: [(SectionKind, f64); 7] = [
    (SectionKind::Idle, 0.08),
    (SectionKind::WalkSlow, 0.17),
    (SectionKind::WalkTurn, 0.13),
    (SectionKind::WalkFast, 0.14),
    (SectionKind::ArmSwings, 0.14),
    (SectionKind::Spin, 0.12),
    (SectionKind::Dance, 0.22),
];

fn smoothstep(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    x * x * (3.0 - 2.0 * x)
}

/// A seeded schedule covering `duration` seconds: the sections of `base` (kind, share of the
/// duration) in order, each share jittered by 25 %.
pub(crate) fn schedule(base: &[(SectionKind, f64)], duration: f64, rng: &mut SplitMix64) -> Vec<MotionSection> {
    let lengths: Vec<f64> = base.iter().map(|(_, d)| rng.jitter(*d, 0.25)).collect();
    let total: f64 = lengths.iter().sum();
    let mut start = 0.0;
    base
        .iter()
        .zip(lengths)
        .map(|((kind, _), length)| {
            let end = start + duration * length / total;
            let section = MotionSection { kind: *kind, start, end };
            start = end;
            section
        })
        .collect()
}

/// Blend weight of every section at time `t`: smooth ramps of width `ramp` centred on the
/// boundaries, so neighbouring weights sum to one.
pub(crate) fn section_weights(sections: &[MotionSection], t: f64, ramp: f64) -> Vec<f64> {
    let last = sections.len() - 1;
    let mut w: Vec<f64> = sections
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let rise = if i == 0 { 1.0 } else { smoothstep((t - (s.start - ramp / 2.0)) / ramp) };
            let fall = if i == last { 1.0 } else { 1.0 - smoothstep((t - (s.end - ramp / 2.0)) / ramp) };
            rise * fall
        })
        .collect();
    let total: f64 = w.iter().sum();
    for x in &mut w {
        *x /= total.max(1e-12);
    }
    w
}

/// What one section asks of the body at a time: joint angles, root offsets and rates.
struct Demand {
    angles: [[f64; 3]; JOINT_COUNT],
    /// Pelvis height above its bind height.
    lift: f64,
    /// Sideways shift of the pelvis in the body's heading frame.
    sway: f64,
    speed: f64,
    yaw_rate: f64,
}

/// Standing with arms down and a slow breath: also the pose held during the spin.
fn idle(t: f64) -> Demand {
    let mut a = [[0.0; 3]; JOINT_COUNT];
    let breath = 0.015 * (TAU * 0.25 * t).sin();
    a[SPINE][0] = breath;
    a[CHEST][0] = breath;
    a[L_SHOULDER][2] = -1.25;
    a[R_SHOULDER][2] = 1.25;
    a[L_ELBOW][1] = -0.15;
    a[R_ELBOW][1] = 0.15;
    Demand { angles: a, lift: 0.0, sway: 0.0, speed: 0.0, yaw_rate: 0.0 }
}

/// The walk cycle at gait phase `phase`, the same at every speed.
fn walk(t: f64, phase: f64, speed: f64, yaw_rate: f64) -> Demand {
    let mut d = idle(t);
    let a = &mut d.angles;
    let (s, c) = (phase.sin(), phase.cos());
    // Hips flex forward with negative X; knees flex in swing (left swings for phase in (-pi/2, pi/2)).
    a[L_HIP][0] = -0.45 * s;
    a[R_HIP][0] = 0.45 * s;
    a[L_KNEE][0] = 0.1 + 0.9 * c.max(0.0).powi(2);
    a[R_KNEE][0] = 0.1 + 0.9 * (-c).max(0.0).powi(2);
    a[L_ANKLE][0] = -0.2 * s;
    a[R_ANKLE][0] = 0.2 * s;
    a[L_SHOULDER][0] = 0.35 * s;
    a[R_SHOULDER][0] = -0.35 * s;
    a[L_ELBOW][1] = -(0.3 + 0.15 * s);
    a[R_ELBOW][1] = 0.3 - 0.15 * s;
    a[PELVIS][1] = 0.08 * s;
    a[PELVIS][2] = 0.04 * c;
    a[SPINE][1] = -0.06 * s;
    a[SPINE][0] += 0.05;
    d.lift = -0.03 + 0.02 * (2.0 * phase).cos();
    d.speed = speed;
    d.yaw_rate = yaw_rate;
    d
}

fn arm_swings(t: f64, style: &Style) -> Demand {
    let mut d = idle(t);
    let w = TAU * style.swing_frequency * t;
    let a = &mut d.angles;
    let raise = 0.8 * (0.5 - 0.5 * (0.5 * w).cos());
    a[L_SHOULDER][0] = style.swing_amplitude * w.sin();
    a[R_SHOULDER][0] = -style.swing_amplitude * w.sin();
    a[L_SHOULDER][2] = -1.25 + raise;
    a[R_SHOULDER][2] = 1.25 - raise;
    a[SPINE][1] = 0.25 * w.sin();
    a[CHEST][1] = 0.1 * w.sin();
    a[PELVIS][1] = -0.06 * w.sin();
    let bounce = 0.15 * (0.5 - 0.5 * (2.0 * w).cos());
    a[L_KNEE][0] = bounce;
    a[R_KNEE][0] = bounce;
    a[L_HIP][0] = -0.5 * bounce;
    a[R_HIP][0] = -0.5 * bounce;
    d.lift = -0.02 * bounce / 0.15;
    d
}

fn spin(t: f64, style: &Style) -> Demand {
    let mut d = idle(t);
    d.yaw_rate = style.spin_rate;
    d
}

fn dance(t: f64, style: &Style) -> Demand {
    let mut d = idle(t);
    let w = TAU * style.dance_frequency * t + style.dance_phase;
    let a = &mut d.angles;
    let bounce = 0.5 - 0.5 * (2.0 * w).cos();
    a[PELVIS][2] = 0.12 * w.sin();
    a[PELVIS][1] = 0.15 * (0.5 * w).sin();
    a[L_KNEE][0] = 0.35 * bounce;
    a[R_KNEE][0] = 0.35 * bounce;
    a[L_HIP][0] = -0.18 * bounce - 0.1 * w.sin();
    a[R_HIP][0] = -0.18 * bounce + 0.1 * w.sin();
    a[L_HIP][2] = 0.08 * w.sin();
    a[R_HIP][2] = 0.08 * w.sin();
    a[SPINE][1] = 0.2 * (0.5 * w).sin();
    a[CHEST][2] = -0.1 * w.sin();
    a[NECK][0] = 0.1 * (2.0 * w).sin();
    a[L_SHOULDER][2] = -0.2 + 0.6 * w.sin();
    a[R_SHOULDER][2] = 0.2 + 0.6 * (w + PI / 2.0).sin();
    a[L_SHOULDER][0] = 0.3 * (w + 1.0).sin();
    a[R_SHOULDER][0] = 0.3 * (w + 2.0).sin();
    a[L_ELBOW][1] = -(0.8 + 0.4 * w.sin());
    a[R_ELBOW][1] = 0.8 + 0.4 * w.cos();
    d.lift = -0.045 * bounce;
    d.sway = 0.05 * w.sin();
    d.yaw_rate = 0.9 * (0.25 * w).sin();
    d
}

/// The whole seeded motion, one pose per frame at `fps`.
pub struct Motion {
    pub poses: Vec<Pose>,
    pub sections: Vec<MotionSection>,
}

pub fn generate(frames: usize, fps: f64, seed: u64) -> Motion {
    let mut rng = SplitMix64::new(seed);
    let duration = (frames.max(2) - 1) as f64 / fps;
    let sections = schedule(&BASE_DURATIONS, duration, &mut rng);
    let sign = |rng: &mut SplitMix64| if rng.unit() < 0.5 { -1.0 } else { 1.0 };
    let style = Style {
        slow_speed: rng.jitter(0.75, 0.15),
        turn_speed: rng.jitter(1.0, 0.15),
        fast_speed: rng.jitter(1.65, 0.1),
        turn_rate: sign(&mut rng) * rng.jitter(1.1, 0.2),
        spin_rate: sign(&mut rng) * rng.jitter(3.2, 0.15),
        drift_rate: rng.range(-0.12, 0.12),
        swing_frequency: rng.jitter(0.7, 0.2),
        swing_amplitude: rng.jitter(1.0, 0.2),
        dance_frequency: rng.jitter(1.0, 0.2),
        dance_phase: rng.range(0.0, TAU),
    };
    let shortest = sections.iter().map(|s| s.end - s.start).fold(f64::INFINITY, f64::min);
    let ramp = (0.4 * shortest).min(0.6);

    // Heading, travel and gait phase are integrated finely so speed changes stay smooth.
    let substeps = 16;
    let h = 1.0 / (fps * substeps as f64);
    let (mut yaw, mut phase, mut travel) = (0.0f64, 0.0f64, Vector3::zeros());
    let mut poses = Vec::with_capacity(frames);
    for f in 0..frames {
        if f > 0 {
            for k in 0..substeps {
                let t = ((f - 1) as f64 + (k as f64 + 0.5) / substeps as f64) / fps;
                let d = blend(&sections, &style, t, phase, ramp);
                yaw += d.yaw_rate * h;
                let forward = Vector3::new(yaw.sin(), 0.0, yaw.cos());
                travel += forward * (d.speed * h);
                // A cycle is two steps; longer steps at speed, so the rate grows slower than speed.
                phase += TAU * (0.55 + 0.35 * d.speed) * h;
            }
        }
        let t = f as f64 / fps;
        let d = blend(&sections, &style, t, phase, ramp);
        let heading = Rotation3::from_axis_angle(&Vector3::y_axis(), yaw);
        let root_position = bind_position(PELVIS) + travel + Vector3::new(0.0, d.lift, 0.0) + heading * Vector3::new(d.sway, 0.0, 0.0);
        poses.push(Pose { root_position, root_yaw: yaw, angles: d.angles });
    }
    Motion { poses, sections }
}

fn blend(sections: &[MotionSection], style: &Style, t: f64, phase: f64, ramp: f64) -> Demand {
    let weights = section_weights(sections, t, ramp);
    let mut out = Demand { angles: [[0.0; 3]; JOINT_COUNT], lift: 0.0, sway: 0.0, speed: 0.0, yaw_rate: 0.0 };
    for (section, &w) in sections.iter().zip(&weights) {
        if w == 0.0 {
            continue;
        }
        let d = match section.kind {
            SectionKind::Idle => idle(t),
            SectionKind::WalkSlow => walk(t, phase, style.slow_speed, style.drift_rate),
            SectionKind::WalkTurn => walk(t, phase, style.turn_speed, style.turn_rate),
            SectionKind::WalkFast => walk(t, phase, style.fast_speed, -style.drift_rate),
            SectionKind::ArmSwings => arm_swings(t, style),
            SectionKind::Spin => spin(t, style),
            SectionKind::Dance => dance(t, style),
            // Not in the humanoid's schedule.
            SectionKind::Capture | SectionKind::Stand | SectionKind::Walk | SectionKind::Trot | SectionKind::Gallop => idle(t),
        };
        for j in 0..JOINT_COUNT {
            for k in 0..3 {
                out.angles[j][k] += w * d.angles[j][k];
            }
        }
        out.lift += w * d.lift;
        out.sway += w * d.sway;
        out.speed += w * d.speed;
        out.yaw_rate += w * d.yaw_rate;
    }
    out
}
