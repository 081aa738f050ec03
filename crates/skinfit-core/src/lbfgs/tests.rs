use super::*;
use crate::animation::Animation;
use crate::options::{BoneModel, LbfgsOptions};
use crate::skinning::Weights;
use crate::transform::BoneTransform;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn vec3(rng: &mut ChaCha8Rng, r: f64) -> Vector3<f64> {
    Vector3::new(
        rng.gen_range(-r..r),
        rng.gen_range(-r..r),
        rng.gen_range(-r..r),
    )
}

/// An exact LBS animation (rest off the origin) and the model that made it.
fn exact_lbs(
    n: usize,
    frames: usize,
    bones: usize,
    k: usize,
    model: BoneModel,
    seed: u64,
) -> (Animation, Skinning) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let offset = Vector3::new(0.4, 1.0, -0.2);
    let rest: Vec<Vector3<f64>> = (0..n).map(|_| offset + vec3(&mut rng, 1.0)).collect();
    let mut transforms = Vec::new();
    for _ in 0..frames * bones {
        let mut m = Rotation3::new(vec3(&mut rng, 0.8)).into_inner();
        if model == BoneModel::Affine {
            m += Matrix3::from_fn(|_, _| rng.gen_range(-0.1..0.1));
        }
        transforms.push(BoneTransform::new(m, vec3(&mut rng, 0.3)));
    }
    let mut weights = Weights::zeros(n, k);
    for i in 0..n {
        let mut pairs: Vec<(usize, f64)> = Vec::new();
        while pairs.len() < k {
            let b = rng.gen_range(0..bones);
            if pairs.iter().all(|p| p.0 != b) {
                pairs.push((b, rng.gen_range(0.1..1.0)));
            }
        }
        let total: f64 = pairs.iter().map(|p| p.1).sum();
        pairs.iter_mut().for_each(|p| p.1 /= total);
        weights.set_vertex(i, &pairs);
    }
    let truth = Skinning {
        num_bones: bones,
        transforms,
        weights,
    };
    let positions = truth.deform_all(&rest);
    let anim = Animation::new(
        rest,
        positions,
        Animation::single_clip("all", frames, 30.0),
        vec![],
    )
    .unwrap();
    (anim, truth)
}

/// `truth` with noisy weights (renormalised; every `drop_every`-th vertex loses its smallest
/// weight) and bones (rotation/translation noise of size `noise`).
fn perturbed(truth: &Skinning, noise: f64, drop_every: usize, seed: u64) -> Skinning {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut s = truth.clone();
    for t in &mut s.transforms {
        t.m = Rotation3::new(vec3(&mut rng, noise)).into_inner() * t.m;
        t.t += vec3(&mut rng, noise);
    }
    let n = s.weights.num_vertices();
    for i in 0..n {
        let mut pairs: Vec<(usize, f64)> = truth
            .weights
            .vertex(i)
            .map(|(b, w)| (b, w * (1.0 + rng.gen_range(-noise..noise) * 4.0)))
            .collect();
        if (i + 1) % drop_every == 0 {
            pairs.pop();
        }
        let total: f64 = pairs.iter().map(|p| p.1).sum();
        pairs.iter_mut().for_each(|p| p.1 /= total);
        s.weights.set_vertex(i, &pairs);
    }
    s
}

fn options(model: BoneModel, bones: usize, k: usize) -> FitOptions {
    FitOptions {
        bones,
        max_influences: k,
        bone_model: model,
        method: crate::options::Method::Lbfgs,
        lbfgs: LbfgsOptions {
            ftol: 1e-12,
            max_iterations: 300,
            ..LbfgsOptions::default()
        },
        ..FitOptions::default()
    }
}

/// Largest |∇f − central difference| over all parameters, relative to ‖∇f‖∞.
fn gradient_error(obj: &Objective, x: &[f64]) -> f64 {
    let (_, g) = obj.cost_and_gradient(x);
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(gmax > 1e-3, "degenerate test: gradient {gmax}");
    let mut worst = 0.0f64;
    let mut xp = x.to_vec();
    for j in 0..x.len() {
        let h = 1e-5 * x[j].abs().max(1.0);
        xp[j] = x[j] + h;
        let fp = obj.cost(&xp);
        xp[j] = x[j] - h;
        let fm = obj.cost(&xp);
        xp[j] = x[j];
        let fd = (fp - fm) / (2.0 * h);
        worst = worst.max((g[j] - fd).abs() / gmax);
    }
    worst
}

fn check_gradient(model: BoneModel) {
    let (anim, truth) = exact_lbs(40, 4, 5, 3, model, 7);
    let start = perturbed(&truth, 0.1, 3, 8);
    let obj = Objective::new(&anim, &start, &options(model, 5, 3)).unwrap();
    // at the start (ω = 0: the series branch of J) and at a random point away from it
    let x0 = obj.start_params();
    let e0 = gradient_error(&obj, &x0);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let x: Vec<f64> = x0.iter().map(|v| v + rng.gen_range(-0.3..0.3)).collect();
    let e1 = gradient_error(&obj, &x);
    assert!(
        e0 <= 1e-6 && e1 <= 1e-6,
        "{model:?}: gradient errors {e0:e}, {e1:e}"
    );
}

#[test]
fn gradient_matches_central_differences_rigid() {
    check_gradient(BoneModel::Rigid);
}

#[test]
fn gradient_matches_central_differences_affine() {
    check_gradient(BoneModel::Affine);
}

fn check_descent(model: BoneModel) {
    let (anim, truth) = exact_lbs(150, 6, 6, 3, model, 11);
    let start = perturbed(&truth, 0.05, usize::MAX, 12);
    let mut history = Vec::new();
    let (s, stop) = solve(&anim, start, &options(model, 6, 3), &mut |r| {
        history.push(r)
    })
    .unwrap();
    // an exact LBS problem converges well within the cap of 300
    assert_eq!(
        stop,
        Stop::Converged,
        "{model:?} after {} records",
        history.len()
    );
    let first = history[0];
    let end = crate::record::record(&anim, &s, Phase::Lbfgs, 0);
    assert!(
        history.len() > 2,
        "{model:?}: only {} records",
        history.len()
    );
    assert!(history
        .iter()
        .enumerate()
        .all(|(i, r)| r.iteration == i && r.phase == Phase::Lbfgs));
    // "substantially": at least 20× lower ERMS than the perturbed start
    assert!(
        end.erms < first.erms / 20.0,
        "{model:?}: ERMS {} → {}",
        first.erms,
        end.erms
    );
    let best = history
        .iter()
        .map(|r| r.sq_error)
        .fold(f64::INFINITY, f64::min);
    // the records carry f's data term, the returned model is re-measured: equal to rounding
    assert!(
        (end.sq_error - best).abs() <= 1e-9 * best,
        "the best iterate is returned: {} against {best}",
        end.sq_error
    );
    // every L-BFGS record after the start says f and the relative decrease
    assert!(history[1..].iter().all(|r| r.decrease.is_some()));
    assert!(history
        .iter()
        .any(|r| r.objective.is_some_and(|f| f >= r.sq_error)));
    for i in 0..anim.num_vertices() {
        let w: Vec<f64> = s.weights.vertex(i).map(|p| p.1).collect();
        assert!(w.iter().all(|&v| v >= 0.0), "vertex {i}: {w:?}");
        assert!(
            (w.iter().sum::<f64>() - 1.0).abs() <= 1e-12,
            "vertex {i}: {w:?}"
        );
    }
    if model == BoneModel::Rigid {
        for t in &s.transforms {
            assert!((t.m.transpose() * t.m - Matrix3::identity()).norm() < 1e-9);
            assert!((t.m.determinant() - 1.0).abs() < 1e-9);
        }
    }
}

#[test]
fn lbfgs_recovers_perturbed_exact_lbs_rigid() {
    check_descent(BoneModel::Rigid);
}

#[test]
fn lbfgs_recovers_perturbed_exact_lbs_affine() {
    check_descent(BoneModel::Affine);
}

#[test]
fn same_result_with_one_or_two_threads() {
    let (anim, truth) = exact_lbs(700, 3, 5, 3, BoneModel::Rigid, 21);
    let start = perturbed(&truth, 0.05, 3, 22);
    let mut opts = options(BoneModel::Rigid, 5, 3);
    opts.lbfgs.max_iterations = 15;
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let obj = Objective::new(&anim, &start, &opts).unwrap();
                let cg = obj.cost_and_gradient(&obj.start_params());
                let mut history = Vec::new();
                let (s, _) = solve(&anim, start.clone(), &opts, &mut |r| history.push(r)).unwrap();
                (cg, s, history)
            })
    };
    let (a, b) = (run(1), run(2));
    assert_eq!(a.0 .0.to_bits(), b.0 .0.to_bits());
    assert!(a
        .0
         .1
        .iter()
        .zip(&b.0 .1)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    assert_eq!(a.1, b.1);
    assert_eq!(a.2, b.2);
}

#[test]
fn start_of_the_wrong_size_is_an_error() {
    let (anim, truth) = exact_lbs(20, 3, 4, 2, BoneModel::Rigid, 31);
    let (other, _) = exact_lbs(21, 3, 4, 2, BoneModel::Rigid, 31);
    let opts = options(BoneModel::Rigid, 4, 2);
    assert!(Objective::new(&other, &truth, &opts).is_err());
    assert!(solve(&anim, truth, &opts, &mut |_| {}).is_ok());
}

#[test]
fn both_refines_with_lbfgs_unless_smoothing() {
    let (points, truth) = exact_lbs(60, 4, 4, 2, BoneModel::Rigid, 41);
    let mut mesh = points.clone();
    mesh.triangles = (0..20).map(|t| [3 * t, 3 * t + 1, 3 * t + 2]).collect();
    let phases = |anim: &Animation, smooth: f64| {
        let o = FitOptions {
            init: crate::options::Init::GivenWeights,
            method: crate::options::Method::Both,
            iterations: 2,
            smooth,
            lbfgs: LbfgsOptions {
                max_iterations: 5,
                ..LbfgsOptions::default()
            },
            ..options(BoneModel::Rigid, 4, 2)
        };
        let r = crate::fit(anim, &o, Some(&perturbed(&truth, 0.05, 3, 42)), &|_| {}).unwrap();
        let lbfgs = r.history.iter().filter(|h| h.phase == Phase::Lbfgs).count();
        // each phase that ran says how it stopped; 5 L-BFGS iterations cannot meet ftol 1e-9
        let expected: Vec<Phase> = if lbfgs > 0 {
            vec![Phase::Linear, Phase::Lbfgs]
        } else {
            vec![Phase::Linear]
        };
        assert_eq!(r.stops.iter().map(|s| s.0).collect::<Vec<_>>(), expected);
        if lbfgs > 0 {
            assert_eq!(r.stops[1].1, Stop::IterationCap);
        }
        lbfgs
    };
    assert!(
        phases(&mesh, 0.0) > 1,
        "both runs L-BFGS after the linear method"
    );
    assert_eq!(
        phases(&mesh, 0.1),
        0,
        "L-BFGS has no smoothness term: skipped"
    );
    // without triangles there are no neighbours to smooth over: L-BFGS runs
    assert!(
        phases(&points, 0.1) > 1,
        "nothing smoothed, L-BFGS not skipped"
    );
}
