//! Benchmark of the sgplvm detail model on a residual matrix.
//!
//!   cargo run --release --example bench_detail -- MATRIX.npy [--features F.npy] [--iterations 100]
//!       [--latent 4] [--predict-vertices 10000] [--predict-frames 4000]
//!
//! MATRIX.npy: N x D residuals (float32 or float64, C order). F.npy: N x P joint features of the
//! same frames; without it the features are the first 8 PCA coefficients of the matrix (timing is
//! dominated by the O(N^3) iterations either way). Prints `key=value` lines that
//! bench/detail_vs_gpy.py reads.

use std::path::{Path, PathBuf};
use std::time::Instant;

use faer::Mat;
use rayon::prelude::*;

use skelcache::detail::features::FeatureNormalisation;
use skelcache::detail::gp_likelihood::GramTargets;
use skelcache::detail::pca::{fit_pca, BasisSize, PcaBasis};
use skelcache::detail::sgplvm::{Sgplvm, SgplvmOptions};
use skelcache::error::{Error, Result};

/// Reads a 2-D little-endian float32/float64 C-order .npy file.
fn read_npy(path: &Path) -> Result<Mat<f64>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(Error::format(path, Some(0), "not a .npy file"));
    }
    let (header_len, start) = match bytes[6] {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        _ if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        _ => return Err(Error::format(path, Some(6), "truncated .npy header")),
    };
    let header = bytes
        .get(start..start + header_len)
        .and_then(|h| std::str::from_utf8(h).ok())
        .ok_or_else(|| Error::format(path, Some(start as u64), "unreadable .npy header"))?;
    let width = if header.contains("'<f4'") {
        4
    } else if header.contains("'<f8'") {
        8
    } else {
        return Err(Error::format(path, Some(start as u64), format!("only little-endian float32/float64 are read; header: {header}")));
    };
    if header.contains("'fortran_order': True") {
        return Err(Error::format(path, Some(start as u64), "Fortran-order arrays are not read"));
    }
    let shape = header
        .split("'shape':")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .map(|s| s.trim().trim_start_matches('(').split(',').filter_map(|v| v.trim().parse::<usize>().ok()).collect::<Vec<_>>())
        .filter(|s| s.len() == 2)
        .ok_or_else(|| Error::format(path, Some(start as u64), "the array is not 2-D"))?;
    let (n, d) = (shape[0], shape[1]);
    let data = &bytes[start + header_len..];
    if data.len() != n * d * width {
        return Err(Error::format(path, Some((start + header_len) as u64), format!("{} data bytes for a {n} x {d} array", data.len())));
    }
    Ok(Mat::from_fn(n, d, |i, j| {
        let at = (i * d + j) * width;
        if width == 4 {
            f32::from_le_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]]) as f64
        } else {
            let mut b = [0u8; 8];
            b.copy_from_slice(&data[at..at + 8]);
            f64::from_le_bytes(b)
        }
    }))
}

struct Args {
    matrix: PathBuf,
    features: Option<PathBuf>,
    iterations: usize,
    latent: usize,
    predict_vertices: usize,
    predict_frames: usize,
}

fn parse() -> Result<Args> {
    let mut args = std::env::args().skip(1);
    let mut out = Args { matrix: PathBuf::new(), features: None, iterations: 100, latent: 4, predict_vertices: 10_000, predict_frames: 4000 };
    let number = |v: Option<String>, flag: &str| -> Result<usize> {
        v.and_then(|s| s.parse().ok()).ok_or_else(|| Error::usage(format!("{flag} needs a whole number")))
    };
    while let Some(a) = args.next() {
        match a.as_str() {
            "--features" => out.features = Some(args.next().ok_or_else(|| Error::usage("--features needs a path"))?.into()),
            "--iterations" => out.iterations = number(args.next(), "--iterations")?,
            "--latent" => out.latent = number(args.next(), "--latent")?,
            "--predict-vertices" => out.predict_vertices = number(args.next(), "--predict-vertices")?,
            "--predict-frames" => out.predict_frames = number(args.next(), "--predict-frames")?,
            _ if out.matrix.as_os_str().is_empty() => out.matrix = a.into(),
            other => return Err(Error::usage(format!("unexpected argument {other}"))),
        }
    }
    if out.matrix.as_os_str().is_empty() {
        return Err(Error::usage("usage: bench_detail MATRIX.npy [--features F.npy] [--iterations N] [--latent Q]"));
    }
    Ok(out)
}

fn run() -> Result<()> {
    let args = parse()?;
    let y = read_npy(&args.matrix)?;
    let (n, d) = (y.nrows(), y.ncols());
    println!("matrix={n}x{d}");

    let start = Instant::now();
    let pca = fit_pca(y.as_ref(), BasisSize::Energy(0.999))?;
    let pca_seconds = start.elapsed().as_secs_f64();

    let (features, p, source) = match &args.features {
        Some(path) => {
            let f = read_npy(path)?;
            if f.nrows() != n {
                return Err(Error::invalid(path.display().to_string(), format!("{} feature rows for {n} residual rows", f.nrows())));
            }
            let p = f.ncols();
            ((0..n).flat_map(|i| (0..p).map(move |k| (i, k))).map(|(i, k)| f[(i, k)]).collect::<Vec<f64>>(), p, "file")
        }
        None => {
            let p = pca.gram_factor.ncols().min(8);
            ((0..n).flat_map(|i| (0..p).map(move |k| (i, k))).map(|(i, k)| pca.gram_factor[(i, k)]).collect(), p, "pca")
        }
    };
    let normalisation = FeatureNormalisation::fit(&features, p);
    let mut z = features;
    normalisation.apply(&mut z);
    let z_mat = Mat::from_fn(n, p, |i, k| z[i * p + k]);
    println!("features={p} ({source})");
    println!("components={} energy={:.5}", pca.basis.component_count(), pca.basis.energy_kept);

    let frames: Vec<usize> = (0..n).collect();
    let options = SgplvmOptions { latent_dimension: args.latent, iterations: args.iterations, ..SgplvmOptions::default() };
    let targets = GramTargets { factor: pca.gram_factor.clone(), dimension: d as f64 };
    let start = Instant::now();
    let model = Sgplvm::train(&z_mat, &targets, &pca.coefficients, &frames, &options)?;
    let sgplvm_seconds = start.elapsed().as_secs_f64();
    println!("pca_seconds={pca_seconds:.4}");
    println!("sgplvm_seconds={sgplvm_seconds:.4}");
    println!("train_seconds={:.4}", pca_seconds + sgplvm_seconds);
    println!("objective_start={:.6e} objective_end={:.6e}", model.objective_start, model.objective_end);
    // Fit quality on the training frames (reconstruction through features -> latent -> coefficients).
    let (mut err, mut total) = (0.0, 0.0);
    for i in 0..n {
        let (c, _) = model.predict(&z[i * p..(i + 1) * p]);
        for (k, ck) in c.iter().enumerate() {
            err += (ck - pca.coefficients[(i, k)]).powi(2);
            total += pca.coefficients[(i, k)].powi(2);
        }
    }
    println!("train_relative_error={:.4}", (err / total.max(1e-300)).sqrt());

    // Prediction throughput at a given vertex count: features -> latent -> coefficients -> offsets
    // through a basis of 3 x predict_vertices values per component (the path DetailModel::predict takes).
    let k = pca.basis.component_count();
    let dim = 3 * args.predict_vertices;
    let basis = if pca.basis.dimension == dim {
        pca.basis.clone()
    } else {
        PcaBasis {
            dimension: dim,
            mean: vec![0.0; dim],
            components: (0..k)
                .map(|c| {
                    let row: Vec<[f32; 3]> = (0..args.predict_vertices).map(|v| [0, 1, 2].map(|a| ((((c * dim + 3 * v + a) as f64) * 0.618).sin() / (dim as f64).sqrt()) as f32)).collect();
                    skelcache::model::BlendShape::from_dense(&row)
                })
                .collect(),
            singular_values: pca.basis.singular_values.clone(),
            energy_kept: pca.basis.energy_kept,
        }
    };
    let queries: Vec<Vec<f64>> = (0..args.predict_frames)
        .map(|t| {
            let (a, b) = ((t % n) * p, ((t + 1) % n) * p);
            (0..p).map(|j| 0.5 * (z[a + j] + z[b + j])).collect()
        })
        .collect();
    // As DetailModel::predict does: the coefficients of every frame, then one matrix product.
    let start = Instant::now();
    let coefficients: Vec<Vec<f64>> = queries.par_iter().map(|q| model.predict(q).0).collect();
    let mut offsets = vec![[0.0f32; 3]; queries.len() * args.predict_vertices];
    basis.reconstruct_all_into(&coefficients, offsets.as_flattened_mut());
    let seconds = start.elapsed().as_secs_f64();
    let frames = queries.len();
    let checksum: f64 = (0..frames).map(|f| offsets[f * args.predict_vertices][0] as f64).sum();
    println!("predict_vertices={} predict_frames={frames} predict_seconds={seconds:.4} (checksum {checksum:.3e})", args.predict_vertices);
    println!("predict_fps={:.1}", frames as f64 / seconds);
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("bench_detail: {e}");
        std::process::exit(1);
    }
}
