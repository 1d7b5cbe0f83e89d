//! The memory of the rig's pose and weight solves on a given skeleton of many joints (issue 33):
//! this binary counts every allocation, so its one test measures the peak bytes held while each
//! solve runs. Before, a skeleton of B joints held dense (12B)^2 and (4B)^2 matrices in the pose
//! solve (1.28 TB at 100,000 joints) and B^2 4 x 4 moments in the weight solve.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Matrix3x4, Rotation3, Vector3};
use skelcache::rig::pose::{PivotSkeleton, PoseSolver};
use skelcache::rig::weights::{pack, solve_weights, WeightOptions};
use skelcache::rig::Samples;

struct Counting;

static LIVE: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            let now = LIVE.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        unsafe { System.dealloc(p, layout) };
        LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, p: *mut u8, layout: Layout, size: usize) -> *mut u8 {
        let q = unsafe { System.realloc(p, layout, size) };
        if !q.is_null() {
            let now = LIVE.fetch_add(size, Ordering::Relaxed) + size;
            PEAK.fetch_max(now, Ordering::Relaxed);
            LIVE.fetch_sub(layout.size(), Ordering::Relaxed);
        }
        q
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Peak bytes allocated beyond those held when `f` started, while it ran.
fn peak_during<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let base = LIVE.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    let out = f();
    (out, PEAK.load(Ordering::Relaxed) - base)
}

/// Peak bytes the pose solve and the weight solve hold for a chain of `bones` joints, four
/// vertices around each bone blended with the next, and two frames of small bends, on `pool`.
fn solve_chain(bones: usize, pool: &rayon::ThreadPool) -> (usize, usize) {
    let pivots: Vec<Vector3<f64>> = (0..bones).map(|j| Vector3::new(0.0, 0.1 * j as f64, 0.0)).collect();
    let skeleton = PivotSkeleton::new((0..bones).map(|j| j.checked_sub(1)).collect(), pivots.clone());
    let mut rest = Vec::new();
    let mut per_vertex = Vec::new();
    for j in 0..bones {
        for i in 0..4 {
            let angle = i as f64 * 1.57 + j as f64 * 0.3;
            rest.push(Vector3::new(0.05 * angle.cos(), 0.1 * j as f64 + 0.025 * (i as f64 + 0.5), 0.05 * angle.sin()));
            let share = 0.2 * i as f32;
            per_vertex.push(if j + 1 < bones { vec![(j as u32, 1.0 - share), (j as u32 + 1, share)] } else { vec![(j as u32, 1.0)] });
        }
    }
    let weights = pack(&per_vertex, 2);
    let motions: Vec<Matrix3x4<f64>> = (0..2)
        .flat_map(|f| {
            (0..bones).map(move |j| {
                let s = Rotation3::from_euler_angles(0.01 * f as f64, 0.002 * j as f64, 0.0).into_inner();
                let mut a = Matrix3x4::zeros();
                a.fixed_view_mut::<3, 3>(0, 0).copy_from(&s);
                a
            })
        })
        .collect();
    let frames: Vec<Vec<[f32; 3]>> = (0..2)
        .map(|f| {
            (0..rest.len())
                .map(|v| {
                    let y: Vector3<f64> = weights.of_vertex(v).map(|(j, w)| motions[f * bones + j] * rest[v].push(1.0) * w as f64).sum();
                    [y.x as f32, y.y as f32, y.z as f32]
                })
                .collect()
        })
        .collect();
    let samples = Samples { rest: rest.clone(), frames: frames.iter().map(|f| &f[..]).collect() };
    let (_, pose) = peak_during(|| pool.install(|| PoseSolver::new(&rest, &weights, &skeleton).solve_frames(&samples.frames, &motions)));
    let candidates: Vec<Vec<u32>> = per_vertex.iter().map(|p| p.iter().map(|c| c.0).collect()).collect();
    let neighbours: Vec<Vec<u32>> = vec![Vec::new(); rest.len()];
    let (_, solve) = peak_during(|| pool.install(|| solve_weights(&samples, &motions, bones, &candidates, &neighbours, None, &WeightOptions::default())));
    (pose, solve)
}

/// 1,000 joints: both solves hold a few kilobytes a joint beyond what a 10-joint chain's do (the
/// matrix products' workspace, some 34 MB, is the same at any size). A single B x B matrix of
/// f64 is 8 MB at this size; the dense pose solve held 1.7 GB here, the weight solve's moments
/// 128 MB.
#[test]
fn the_solves_of_a_thousand_joint_chain_hold_memory_linear_in_its_joints() {
    // Two threads, whatever the machine: the weight solve's chunks hold memory per thread.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().expect("a pool");
    let (small_pose, small_weights) = solve_chain(10, &pool);
    let (pose, weights) = solve_chain(1000, &pool);
    let limit = 16 << 20;
    assert!(pose.saturating_sub(small_pose) < limit, "the pose solve held {} MB for 1,000 joints, {} MB for 10", pose >> 20, small_pose >> 20);
    assert!(weights.saturating_sub(small_weights) < limit, "the weight solve held {} MB for 1,000 joints, {} MB for 10", weights >> 20, small_weights >> 20);
}
