//! criterion benchmarks of the linear and the reduced (default) method: whole fits on the real
//! data sets, and the inner kernels on horse-gallop (initial clustering; one weight update and
//! one bone update of each method; the trajectory basis; the relocation's choice of bone) and
//! the 3×3 nearest rotation.
//!
//! The data sets are read from `../shared/data` beside the checkout (or `$SKINFIT_DATA`); a
//! missing one is skipped with a message. Sample sizes are kept small: 2 cores.
//! Run with `cargo bench --bench fit` (one group: `cargo bench --bench fit -- kernels`).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use skinfit_cli::io::meshseq::read_point_cache;
use skinfit_cli::io::ReadOptions;
use skinfit_core::basis::Basis;
use skinfit_core::{
    bones, init, linear, reduced, relocation, weights, Animation, BoneModel, FitOptions, Method,
};
use std::path::PathBuf;
use std::time::Duration;

/// (name, point cache under the data folder (its rest mesh beside it), bones)
const CASES: [(&str, &str, usize); 3] = [
    ("horse-gallop", "meshseq/horse-gallop.pc2", 20),
    ("dembones-bone", "meshseq/dembones-bone.pc2", 10),
    ("tree5k", "synthetic/tree5k.pc2", 20),
];

fn data_dir() -> PathBuf {
    std::env::var_os("SKINFIT_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data"))
}

/// The animation `skinfit compress NAME.pc2 --mesh NAME.obj` fits (read by the CLI's own
/// reader). None, with a message, when the files are absent.
fn load(rel: &str) -> Option<Animation> {
    let pc2 = data_dir().join(rel);
    let obj = pc2.with_extension("obj");
    if !pc2.is_file() || !obj.is_file() {
        eprintln!("skip: {} or its .obj is absent", pc2.display());
        return None;
    }
    let source = read_point_cache(&pc2, &obj, &ReadOptions::default()).unwrap();
    source.groups.into_iter().next().map(|g| g.animation)
}

fn options(bones: usize, method: Method) -> FitOptions {
    FitOptions {
        bones,
        max_influences: 4,
        method,
        ..FitOptions::default()
    }
}

/// Each method whole with its default options (clustering, then iterations to convergence).
fn fits(c: &mut Criterion) {
    for (group_name, method) in [
        ("linear-fit", Method::Linear),
        ("reduced-fit", Method::Reduced),
    ] {
        let mut group = c.benchmark_group(group_name);
        group.sample_size(10).warm_up_time(Duration::from_secs(1));
        group.measurement_time(Duration::from_secs(10));
        for (name, rel, b) in CASES {
            let Some(anim) = load(rel) else { continue };
            let opts = options(b, method);
            group.bench_function(name, |bench| {
                bench.iter(|| skinfit_core::fit(&anim, &opts, None, &|_| {}).unwrap())
            });
        }
        group.finish();
    }
}

/// One step of each kernel on horse-gallop (B = 20, K = 4), from the clustering's start.
fn kernels(c: &mut Criterion) {
    let Some(anim) = load(CASES[0].1) else { return };
    let opts = options(CASES[0].2, Method::Reduced);
    let start = init::initialise(&anim, &opts, None).unwrap();
    let mut group = c.benchmark_group("kernels");
    group.sample_size(10).warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(5));
    group.bench_function("init-cluster", |bench| {
        bench.iter(|| init::initialise(&anim, &opts, None).unwrap())
    });
    group.bench_function("weight-update", |bench| {
        bench.iter_batched(
            || start.clone(),
            |mut s| {
                weights::update(&anim, &mut s, opts.max_influences, None);
                s
            },
            BatchSize::SmallInput,
        )
    });
    group.bench_function("bone-update-rigid", |bench| {
        bench.iter_batched(
            || start.clone(),
            |mut s| {
                bones::update(&anim, &mut s, BoneModel::Rigid, linear::RIGID_SWEEPS).unwrap();
                s
            },
            BatchSize::SmallInput,
        )
    });
    let basis = Basis::new(&anim, opts.basis_tolerance, opts.seed);
    group.bench_function("basis", |bench| {
        bench.iter(|| Basis::new(&anim, opts.basis_tolerance, opts.seed))
    });
    for (name, swap) in [
        ("weight-update-reduced", false),
        ("weight-update-reduced-swaps", true),
    ] {
        group.bench_function(name, |bench| {
            bench.iter_batched(
                || start.clone(),
                |mut s| {
                    weights::update_reduced(&anim, &basis, &mut s, opts.max_influences, None, swap);
                    s
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.bench_function("bone-update-reduced", |bench| {
        bench.iter_batched(
            || start.clone(),
            |mut s| {
                reduced::update_rigid(&anim, &basis, &mut s, reduced::SWEEPS);
                s
            },
            BatchSize::SmallInput,
        )
    });
    // the relocation's choice of bone (merge costs of all pairs from the moments)
    group.bench_function("relocation-most-redundant-bone", |bench| {
        bench.iter(|| relocation::most_redundant_bone(&anim, &start))
    });
    group.finish();
}

/// The 3×3 nearest rotation the bone updates solve for every bone and frame: the Newton polar
/// iteration skinfit uses against nalgebra's SVD (its former routine), on 4096 matrices that
/// are scaled rotations plus 10 % noise, as those updates see them.
fn rotations(c: &mut Criterion) {
    use nalgebra::{Matrix3, Rotation3, Vector3};
    let mats: Vec<Matrix3<f64>> = (0..4096)
        .map(|i| {
            let x = i as f64;
            let axis = Vector3::new(x.sin(), (1.7 * x).cos(), (0.3 * x).sin() + 0.1);
            let noise = Matrix3::from_fn(|r, k| (x * (r + 1) as f64 + k as f64).sin());
            30.0 * (Rotation3::new(axis).into_inner() + 0.1 * noise)
        })
        .collect();
    let mut group = c.benchmark_group("rotations");
    group.sample_size(20).warm_up_time(Duration::from_secs(1));
    group.measurement_time(Duration::from_secs(3));
    group.bench_function("nearest-rotation-newton", |bench| {
        bench.iter(|| {
            mats.iter()
                .map(|m| skinfit_core::transform::nearest_rotation(m)[(0, 0)])
                .sum::<f64>()
        })
    });
    group.bench_function("nearest-rotation-svd", |bench| {
        bench.iter(|| {
            mats.iter()
                .map(|m| {
                    let svd = nalgebra::SVD::try_new_unordered(*m, true, true, 1e-15, 200).unwrap();
                    (svd.u.unwrap() * svd.v_t.unwrap())[(0, 0)]
                })
                .sum::<f64>()
        })
    });
    group.finish();
}

criterion_group!(benches, fits, kernels, rotations);
criterion_main!(benches);
