//! One evaluation of the L-BFGS objective and its analytic gradient on horse-gallop, against a
//! central finite-difference gradient of the same objective (timed on a subset of the
//! parameters and extrapolated to all of them).
//!
//! Needs /work/shared/data/meshseq/horse-gallop.pc2 (or SKINFIT_HORSE=path); skips without it.

use criterion::{black_box, Criterion};
use nalgebra::{Matrix3, Vector3};
use skinfit_cli::io::meshseq::read_pc2;
use skinfit_core::lbfgs::Objective;
use skinfit_core::{Animation, BoneTransform, FitOptions, Skinning, Weights};
use std::path::Path;
use std::time::Instant;

const DEFAULT_PATH: &str = "/work/shared/data/meshseq/horse-gallop.pc2";
/// Parameters whose finite differences are timed.
const FD_SUBSET: usize = 64;

/// The PC2 cache at `path` (the crate's reader) as an animation whose rest pose is frame 0.
fn read_animation(path: &str) -> Result<Animation, String> {
    let cache = read_pc2(Path::new(path), None).map_err(|e| e.to_string())?;
    let (n, p) = (cache.points, cache.samples());
    let rest = cache.frames[..n]
        .iter()
        .map(|v| Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64))
        .collect();
    Animation::new(
        rest,
        cache.frames,
        Animation::single_clip("all", p, 30.0),
        vec![],
    )
    .map_err(|e| format!("{path}: {e}"))
}

/// A plausible start for timing: B evenly spaced vertices as bone centres, each vertex on its
/// K nearest centres (inverse-distance weights), bones translating with their centre.
fn simple_start(anim: &Animation, bones: usize, k: usize) -> Skinning {
    let n = anim.num_vertices();
    let centres: Vec<usize> = (0..bones).map(|b| b * n / bones).collect();
    let mut weights = Weights::zeros(n, k);
    for i in 0..n {
        let mut d: Vec<(f64, usize)> = centres
            .iter()
            .enumerate()
            .map(|(b, &c)| ((anim.rest[i] - anim.rest[c]).norm() + 1e-3, b))
            .collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        let pairs: Vec<(usize, f64)> = d[..k].iter().map(|&(e, b)| (b, 1.0 / e)).collect();
        let total: f64 = pairs.iter().map(|p| p.1).sum();
        let pairs: Vec<(usize, f64)> = pairs.iter().map(|&(b, w)| (b, w / total)).collect();
        weights.set_vertex(i, &pairs);
    }
    let mut transforms = Vec::new();
    for p in 0..anim.num_frames() {
        for &c in &centres {
            let t = anim.position(p, c) - anim.rest[c];
            transforms.push(BoneTransform::new(Matrix3::identity(), t));
        }
    }
    Skinning {
        num_bones: bones,
        transforms,
        weights,
    }
}

/// Central differences of f at the parameters `idx`.
fn fd_gradient(obj: &Objective, x: &[f64], idx: &[usize]) -> Vec<f64> {
    let mut xp = x.to_vec();
    idx.iter()
        .map(|&j| {
            let h = 1e-6 * x[j].abs().max(1.0);
            xp[j] = x[j] + h;
            let fp = obj.cost(&xp);
            xp[j] = x[j] - h;
            let fm = obj.cost(&xp);
            xp[j] = x[j];
            (fp - fm) / (2.0 * h)
        })
        .collect()
}

/// Median seconds of `runs` calls of `f`.
fn median_secs(runs: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..runs)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[runs / 2]
}

fn main() {
    let path = std::env::var("SKINFIT_HORSE").unwrap_or_else(|_| DEFAULT_PATH.into());
    if !Path::new(&path).exists() {
        eprintln!("objective bench: {path} not found, skipping");
        return;
    }
    let anim = match read_animation(&path) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("objective bench: {e}, skipping");
            return;
        }
    };
    let opts = FitOptions {
        bones: 20,
        max_influences: 4,
        ..FitOptions::default()
    };
    let start = simple_start(&anim, opts.bones, opts.max_influences);
    let obj = Objective::new(&anim, &start, &opts).expect("objective");
    let x = obj.start_params();
    let np = obj.num_params();
    let idx: Vec<usize> = (0..FD_SUBSET).map(|j| j * np / FD_SUBSET).collect();

    let mut c = Criterion::default().configure_from_args();
    c.bench_function("horse-gallop objective+gradient", |b| {
        b.iter(|| black_box(obj.cost_and_gradient(black_box(&x))))
    });
    let mut group = c.benchmark_group("horse-gallop finite differences");
    group.sample_size(10);
    group.bench_function(format!("{FD_SUBSET} of {np} parameters"), |b| {
        b.iter(|| black_box(fd_gradient(&obj, black_box(&x), &idx)))
    });
    group.finish();

    let analytic = median_secs(9, || {
        black_box(obj.cost_and_gradient(&x));
    });
    let subset = median_secs(3, || {
        black_box(fd_gradient(&obj, &x, &idx));
    });
    let full = subset * np as f64 / FD_SUBSET as f64;
    let g = obj.gradient(&x);
    let fd = fd_gradient(&obj, &x, &idx);
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let err = idx
        .iter()
        .zip(&fd)
        .map(|(&j, d)| (g[j] - d).abs() / gmax)
        .fold(0.0, f64::max);
    println!(
        "horse-gallop N={} P={} B={} K={}: {np} parameters; objective+gradient {:.2} ms; \
         finite differences {:.1} s for all (extrapolated from {FD_SUBSET}); speed-up {:.0}×; \
         max |analytic − FD| / ‖∇f‖∞ on the subset {err:.1e}",
        anim.num_vertices(),
        anim.num_frames(),
        opts.bones,
        opts.max_influences,
        analytic * 1e3,
        full,
        full / analytic
    );
}
