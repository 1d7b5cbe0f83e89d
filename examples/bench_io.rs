//! Read and write throughput of the native point caches against a plain `std::fs::read` of the
//! same bytes: a 10,000-vertex (100 x 100 quad grid), 400-frame animation as PC2 and as an OBJ
//! sequence. Each figure is the best of three runs; files are in the page cache, so this measures
//! the encoding and decoding, not the disk.
//!
//!     cargo run --release --example bench_io

use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use skelcache::formats::{self, ReadOptions};
use skelcache::model::{MeshAnimation, Topology};

const SIDE: usize = 100;
const FRAMES: usize = 400;
const RUNS: usize = 3;

fn grid_animation() -> MeshAnimation {
    let mut indices = Vec::new();
    for r in 0..SIDE - 1 {
        for c in 0..SIDE - 1 {
            let v = (r * SIDE + c) as u32;
            indices.extend([v, v + 1, v + 1 + SIDE as u32, v + SIDE as u32]);
        }
    }
    let topology = Topology { face_vertex_counts: vec![4; (SIDE - 1) * (SIDE - 1)], face_vertex_indices: indices };
    let frames = (0..FRAMES)
        .map(|f| {
            let t = f as f32 / 30.0;
            (0..SIDE * SIDE)
                .map(|v| {
                    let (x, z) = ((v % SIDE) as f32 * 0.01, (v / SIDE) as f32 * 0.01);
                    [x, 0.1 * (6.0 * x + 2.0 * t).sin() * (4.0 * z - t).cos(), z]
                })
                .collect()
        })
        .collect();
    MeshAnimation::new("grid", Some(topology), frames, 30.0, 0.0).expect("the bench animation is valid")
}

fn best<F: FnMut()>(mut run: F) -> Duration {
    (0..RUNS)
        .map(|_| {
            let start = Instant::now();
            run();
            start.elapsed()
        })
        .min()
        .unwrap_or_default()
}

fn files_of(path: &Path) -> Vec<PathBuf> {
    if path.is_dir() {
        let mut files: Vec<PathBuf> = fs::read_dir(path).expect("bench folder").map(|e| e.expect("entry").path()).collect();
        files.sort();
        files
    } else {
        vec![path.to_path_buf()]
    }
}

fn plain_read(files: &[PathBuf]) -> usize {
    files.iter().map(|f| fs::read(f).expect("bench file").len()).sum()
}

fn row(case: &str, bytes: usize, time: Duration, plain: Duration) {
    let seconds = time.as_secs_f64();
    let mb = bytes as f64 / 1e6;
    println!(
        "{case:<24} {mb:>9.1} {:>9.3} {:>10.1} {:>10.0} {:>14.1} {:>8.1}x",
        seconds,
        mb / seconds,
        FRAMES as f64 / seconds,
        mb / plain.as_secs_f64(),
        seconds / plain.as_secs_f64()
    );
}

fn main() {
    skelcache::progress::set_quiet(true);
    let dir = tempfile::tempdir().expect("temporary folder");
    let anim = grid_animation();
    println!(
        "{} vertices, {} frames, best of {RUNS} runs, threads {}",
        anim.vertex_count,
        anim.frame_count(),
        rayon::current_num_threads()
    );
    println!(
        "{:<24} {:>9} {:>9} {:>10} {:>10} {:>14} {:>9}",
        "case", "MB", "seconds", "MB/s", "frames/s", "plain MB/s", "vs plain"
    );
    for (label, target) in [("pc2", dir.path().join("bench.pc2")), ("obj sequence", dir.path().join("bench_seq"))] {
        let write_time = best(|| formats::write(&anim, &target).expect("bench write"));
        let files = files_of(&target);
        let bytes = plain_read(&files);
        let plain = best(|| {
            std::hint::black_box(plain_read(&files));
        });
        let read_time = best(|| {
            let back = formats::read(&target, &ReadOptions::default()).expect("bench read");
            assert_eq!(back.positions.len(), anim.positions.len());
        });
        row(&format!("{label} write"), bytes, write_time, plain);
        row(&format!("{label} read"), bytes, read_time, plain);
        row(&format!("{label} plain read"), bytes, plain, plain);
    }
}
