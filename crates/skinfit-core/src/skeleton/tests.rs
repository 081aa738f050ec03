//! A generated rig (chain or branching tree, tubes of vertices around its bones, smooth
//! weights, local rotations only below a translating root) is found again from its animation.

use super::*;
use crate::animation::Animation;
use crate::fit::{fit, Phase};
use crate::metrics::compare;
use crate::options::{FitOptions, Method};
use crate::skinning::Weights;
use nalgebra::Rotation3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A generated hierarchical LBS animation and its truth.
pub(crate) struct Rig {
    pub anim: Animation,
    pub parents: Vec<Option<usize>>,
    /// Joint (head) of each bone at rest.
    pub heads: Vec<Vector3<f64>>,
    /// The skinning that made the animation.
    pub truth: Skinning,
}

/// Bone b goes from heads[b] to tails[b]; `parents[b]`'s tail is b's head. `rings` rings of
/// 10 vertices per bone, weights ∝ exp(−(d − d_min)²/σ²) over the distances to the bone
/// segments (top `k`), local rotations a sum of two sinusoids per bone (zero at frame 0, the
/// rest pose), the root translating too.
pub(crate) fn rig(
    parents: &[Option<usize>],
    dirs: &[Vector3<f64>],
    frames: usize,
    k: usize,
    seed: u64,
) -> Rig {
    let nb = parents.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut heads = vec![Vector3::zeros(); nb];
    let mut tails = vec![Vector3::zeros(); nb];
    for b in 0..nb {
        heads[b] = parents[b].map_or(Vector3::zeros(), |p| tails[p]);
        tails[b] = heads[b] + dirs[b];
    }
    let (rings, per_ring, radius, sigma) = (12, 10, 0.25, 0.2);
    let mut rest = Vec::new();
    for b in 0..nb {
        let axis = dirs[b].normalize();
        let helper = if axis.z.abs() < 0.9 {
            Vector3::z()
        } else {
            Vector3::x()
        };
        let n1 = axis.cross(&helper).normalize();
        let n2 = axis.cross(&n1);
        for r in 0..rings {
            let c = heads[b] + dirs[b] * ((r as f64 + 0.5) / rings as f64);
            for q in 0..per_ring {
                let a = std::f64::consts::TAU * (q as f64 + 0.5 * (r % 2) as f64) / per_ring as f64;
                rest.push(c + radius * (a.cos() * n1 + a.sin() * n2));
            }
        }
    }
    let n = rest.len();
    let mut weights = Weights::zeros(n, k);
    for (i, v) in rest.iter().enumerate() {
        let d: Vec<f64> = (0..nb)
            .map(|b| {
                let ab = tails[b] - heads[b];
                let t = ((v - heads[b]).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
                (v - heads[b] - t * ab).norm()
            })
            .collect();
        let dmin = d.iter().copied().fold(f64::INFINITY, f64::min);
        let mut pairs: Vec<(usize, f64)> = d
            .iter()
            .enumerate()
            .map(|(b, &x)| (b, (-((x - dmin) / sigma).powi(2)).exp()))
            .collect();
        pairs.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        pairs.truncate(k);
        pairs.retain(|p| p.1 > 1e-3);
        let sum: f64 = pairs.iter().map(|p| p.1).sum();
        pairs.iter_mut().for_each(|p| p.1 /= sum);
        weights.set_vertex(i, &pairs);
    }
    // per bone two sinusoids of random axis, phase and frequency; zero at frame 0
    let waves: Vec<[(Vector3<f64>, f64, f64); 2]> = (0..nb)
        .map(|_| {
            [0, 1].map(|_| {
                let axis = Vector3::from_fn(|_, _| rng.gen_range(-1.0..1.0)).normalize() * 0.35;
                (
                    axis,
                    rng.gen_range(0.5..2.0),
                    rng.gen_range(0.0..std::f64::consts::TAU),
                )
            })
        })
        .collect();
    let drift = Vector3::from_fn(|_, _| rng.gen_range(-0.5..0.5));
    let order = Skeleton {
        parents: parents.to_vec(),
        joints: heads.clone(),
    }
    .order();
    let mut transforms = vec![BoneTransform::IDENTITY; frames * nb];
    for p in 0..frames {
        let t = std::f64::consts::TAU * p as f64 / frames as f64;
        let frame = &mut transforms[p * nb..(p + 1) * nb];
        for &b in &order {
            let rv: Vector3<f64> = waves[b]
                .iter()
                .map(|(axis, f, phase)| axis * ((f * t + phase).sin() - phase.sin()))
                .sum();
            let local = Rotation3::new(rv);
            // local about the head: x ↦ Q (x − h) + h, under the parent's transform
            let about = BoneTransform::new(*local.matrix(), heads[b] - local * heads[b]);
            frame[b] = match parents[b] {
                Some(q) => frame[q].compose(&about),
                None => {
                    let shift = drift * (t.sin());
                    BoneTransform::new(about.m, about.t + shift)
                }
            };
        }
    }
    let truth = Skinning {
        num_bones: nb,
        transforms,
        weights,
    };
    let positions = truth.deform_all(&rest);
    let anim = Animation::new(
        rest,
        positions,
        Animation::single_clip("rig", frames, 30.0),
        vec![],
    )
    .unwrap();
    Rig {
        anim,
        parents: parents.to_vec(),
        heads,
        truth,
    }
}

/// The undirected edges {b, π(b)} of a tree, sorted.
fn edges(parents: &[Option<usize>]) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = parents
        .iter()
        .enumerate()
        .filter_map(|(b, p)| p.map(|p| (b.min(p), b.max(p))))
        .collect();
    out.sort();
    out
}

/// A branching rig of six bones: a spine of three with two limbs from its top.
fn branching(seed: u64) -> Rig {
    let parents = [None, Some(0), Some(1), Some(2), Some(1), Some(4)];
    let dirs = [
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(0.1, 0.9, 0.0),
        Vector3::new(0.0, 0.8, 0.3),
        Vector3::new(0.1, 0.7, 0.5),
        Vector3::new(0.9, 0.2, 0.0),
        Vector3::new(0.8, -0.4, 0.1),
    ];
    rig(&parents, &dirs, 24, 3, seed)
}

/// Names each fitted bone by a true one: the bone whose tube holds most of its weight (the
/// generator makes the vertices tube by tube, the same number per bone).
fn match_bones(rig: &Rig, fitted: &Skinning) -> Vec<usize> {
    let nt = rig.parents.len();
    let per = rig.anim.num_vertices() / nt;
    let mut overlap = vec![0.0; fitted.num_bones * nt];
    for i in 0..rig.anim.num_vertices() {
        for (b, w) in fitted.weights.vertex(i) {
            overlap[b * nt + i / per] += w;
        }
    }
    (0..fitted.num_bones)
        .map(|b| {
            (0..nt)
                .max_by(|&x, &y| overlap[b * nt + x].total_cmp(&overlap[b * nt + y]))
                .unwrap()
        })
        .collect()
}

fn erms_diag(anim: &Animation, s: &Skinning) -> f64 {
    let approx = s.deform_all(&anim.rest);
    compare(
        &anim.frames,
        &approx,
        anim.num_vertices(),
        anim.rest_diagonal(),
    )
    .metrics
    .erms_diag
}

/// The free fit of `anim` with `opts`, the re-fit under the skeleton found on it (default
/// re-fit options) and its skeleton.
fn fit_and_refit(anim: &Animation, opts: &FitOptions) -> (Skinning, Skinning, Skeleton) {
    let free = fit(anim, opts, None, &|_| {}).unwrap().skinning;
    let found = find(anim, &free);
    let (s, sk, _) = solve(
        anim,
        free.clone(),
        &found,
        opts,
        &RefitOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    (free, s, sk)
}

#[test]
fn a_generated_hierarchy_is_found_again() {
    let truth = branching(3);
    let nb = truth.parents.len();
    let opts = FitOptions {
        bones: nb,
        max_influences: 3,
        method: Method::Both,
        iterations: 40,
        ..FitOptions::default()
    };
    let (free, s, sk) = fit_and_refit(&truth.anim, &opts);
    let name = match_bones(&truth, &s);
    let mut sorted = name.clone();
    sorted.sort();
    assert_eq!(
        sorted,
        (0..nb).collect::<Vec<_>>(),
        "bones ↔ truth: {name:?}"
    );
    let renamed: Vec<Option<usize>> = {
        let mut out = vec![None; nb];
        for b in 0..nb {
            out[name[b]] = sk.parents[b].map(|p| name[p]);
        }
        out
    };
    assert_eq!(edges(&renamed), edges(&truth.parents), "found {renamed:?}");
    let diag = truth.anim.rest_diagonal();
    for b in 0..nb {
        if let Some(p) = sk.parents[b] {
            // the joint of an edge is the head of its child in the truth
            let (tb, tp) = (name[b], name[p]);
            let child = if truth.parents[tb] == Some(tp) {
                tb
            } else {
                tp
            };
            let err = (sk.joints[b] - truth.heads[child]).norm() / diag;
            assert!(err < 0.01, "joint {b}: {err} of the diagonal");
        }
    }
    assert!(sk.violation(&s) < 1e-9 * diag, "{}", sk.violation(&s));
    let (e_free, e_tree) = (erms_diag(&truth.anim, &free), erms_diag(&truth.anim, &s));
    assert!(e_tree < 0.1, "constrained {e_tree} (free {e_free})");
}

#[test]
fn constrained_fit_keeps_local_translations_constant() {
    let truth = branching(5);
    let nb = truth.parents.len();
    let opts = FitOptions {
        bones: nb,
        max_influences: 3,
        method: Method::Linear,
        iterations: 10,
        ..FitOptions::default()
    };
    let (_, s, sk) = fit_and_refit(&truth.anim, &opts);
    assert_eq!(sk.parents.iter().filter(|p| p.is_none()).count(), 1);
    for b in 0..nb {
        let (_, t0) = sk.local(&s, 0, b);
        for p in 1..s.num_frames() {
            let (q, t) = sk.local(&s, p, b);
            assert!((q.determinant() - 1.0).abs() < 1e-9);
            if sk.parents[b].is_some() {
                assert_eq!(t, t0, "bone {b} frame {p}");
            }
        }
    }
    // the local transforms, chained from the root, give the bones back
    let order = sk.order();
    for p in 0..s.num_frames() {
        let mut world = vec![BoneTransform::IDENTITY; nb];
        for &b in &order {
            let (q, t) = sk.local(&s, p, b);
            let local = BoneTransform::new(q, t);
            world[b] = match sk.parents[b] {
                Some(parent) => world[parent].compose(&local),
                None => local,
            };
            // world · translate(−j_b) = T_b
            let tb = world[b].compose(&BoneTransform::new(Matrix3::identity(), -sk.joints[b]));
            let want = s.transform(p, b);
            assert!((tb.m - want.m).norm() < 1e-9 && (tb.t - want.t).norm() < 1e-9);
        }
    }
}

#[test]
fn a_chain_is_found_whatever_the_start() {
    let dirs: Vec<Vector3<f64>> = (0..5)
        .map(|b| Vector3::new(1.0, 0.15 * b as f64, 0.1 * (b % 2) as f64))
        .collect();
    let parents: Vec<Option<usize>> = (0..5usize).map(|b| b.checked_sub(1)).collect();
    let truth = rig(&parents, &dirs, 20, 2, 9);
    let opts = FitOptions {
        bones: 5,
        max_influences: 2,
        method: Method::Linear,
        iterations: 30,
        ..FitOptions::default()
    };
    let free = fit(&truth.anim, &opts, None, &|_| {}).unwrap().skinning;
    let sk = find(&truth.anim, &free);
    let name = match_bones(&truth, &free);
    let mut renamed = vec![None; 5];
    for b in 0..5 {
        renamed[name[b]] = sk.parents[b].map(|p| name[p]);
    }
    assert_eq!(edges(&renamed), edges(&parents));
    // the median of a chain of equal bones is its middle bone
    assert_eq!(name[sk.root()], 2);
}

#[test]
fn rotation_free_axis_turns_keep_unit_quaternions() {
    // a hinge under a hinge: every rotation stays a rotation through the re-fit
    let parents = [None, Some(0), Some(1)];
    let dirs = [
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(1.0, 0.0, 0.0),
    ];
    let truth = rig(&parents, &dirs, 12, 2, 4);
    let opts = FitOptions {
        bones: 3,
        max_influences: 2,
        method: Method::Linear,
        ..FitOptions::default()
    };
    let (_, s, _) = fit_and_refit(&truth.anim, &opts);
    for t in &s.transforms {
        assert!((t.m.transpose() * t.m - Matrix3::identity()).norm() < 1e-9);
    }
}

/// Largest |∇f − central difference| of the rig objective over its parameters from `from` on,
/// relative to ‖∇f‖∞, at `x`.
fn rig_gradient_error(obj: &rig::RigObjective, x: &[f64], from: usize) -> f64 {
    use crate::lbfgs::Smooth;
    let g = obj.evaluate(x).gradient;
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(gmax > 1e-3, "degenerate test: gradient {gmax}");
    let mut xp = x.to_vec();
    let mut worst = 0.0f64;
    for j in from..x.len() {
        let h = 1e-5 * x[j].abs().max(1.0);
        xp[j] = x[j] + h;
        let fp = obj.cost(&xp);
        xp[j] = x[j] - h;
        let fm = obj.cost(&xp);
        xp[j] = x[j];
        worst = worst.max((g[j] - (fp - fm) / (2.0 * h)).abs() / gmax);
    }
    worst
}

#[test]
fn the_refit_brings_a_joint_the_motion_fixes_back_to_the_true_one() {
    // a straight chain (ball joints): the joint between bones 1 and 2 found 3 % of the
    // diagonal off along the chain, the direction a nearly straight chain fixes least
    let parents = [None, Some(0), Some(1), Some(2)];
    let dirs = [Vector3::x(); 4];
    let truth = rig(&parents, &dirs, 24, 2, 3);
    let diag = truth.anim.rest_diagonal();
    let mut found = Skeleton {
        parents: parents.to_vec(),
        joints: truth.heads.clone(),
    };
    found.joints[2].x += 0.03 * diag;
    let opts = FitOptions {
        bones: 4,
        max_influences: 2,
        ..FitOptions::default()
    };
    // (the alternation alone leaves it 2.5·10⁻³ off: L-BFGS moves joints and rotations
    // together)
    let refit = RefitOptions::default();
    let (_, sk, _) = solve(
        &truth.anim,
        truth.truth.clone(),
        &found,
        &opts,
        &refit,
        &mut |_| {},
    )
    .unwrap();
    let off = (sk.joints[2] - truth.heads[2]).norm() / diag;
    // (with the hold of 10⁻³ in every direction it stays 2.8·10⁻³ off)
    assert!(
        off < 1e-3,
        "joint {} off by {off} of the diagonal",
        sk.joints[2]
    );
}

#[test]
fn rig_gradient_matches_central_differences() {
    use crate::lbfgs::Smooth;
    // a chain with a branch, a rough free fit projected onto its found tree
    let parents = [None, Some(0), Some(1), Some(1)];
    let dirs = [
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(0.2, 0.8, 0.0),
        Vector3::new(0.0, 0.6, 0.5),
        Vector3::new(0.7, 0.1, 0.0),
    ];
    let truth = rig(&parents, &dirs, 3, 2, 6);
    let opts = FitOptions {
        bones: 4,
        max_influences: 2,
        method: Method::Linear,
        iterations: 3,
        ..FitOptions::default()
    };
    let mut s = fit(&truth.anim, &opts, None, &|_| {}).unwrap().skinning;
    let skeleton = find(&truth.anim, &s);
    skeleton.constrain(&mut s);
    let mut anchor = super::refit::Anchor::new(&truth.anim, &s, &skeleton);
    anchor
        .joints
        .iter_mut()
        .for_each(|j| *j = j.add_scalar(0.1));
    let start = rig::Rig {
        skinning: s,
        skeleton,
        anchor,
    };
    let obj = rig::RigObjective::new(&truth.anim, &start, &opts).unwrap();
    let x0 = obj.start_params();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let x: Vec<f64> = x0.iter().map(|v| v + rng.gen_range(-0.3..0.3)).collect();
    // at the start (ω = 0) the rig's own parameters (the seeded weight slots are too stiff
    // there for a central difference; the weights' gradient is the free objective's), and
    // all of them at a random point
    let e0 = rig_gradient_error(&obj, &x0, obj.num_weight_params());
    let e1 = rig_gradient_error(&obj, &x, 0);
    assert!(e0 <= 1e-6 && e1 <= 1e-6, "gradient errors {e0:e}, {e1:e}");
    // every point is a rig: the joint constraint holds exactly
    let moved = obj.rig(&x, &start);
    assert!(moved.skeleton.violation(&moved.skinning) < 1e-9);
    assert_eq!(moved.skeleton.parents, start.skeleton.parents);
}

#[test]
fn lbfgs_on_the_rig_lowers_the_error_of_the_alternation() {
    let truth = branching(8);
    let opts = FitOptions {
        bones: truth.parents.len(),
        max_influences: 3,
        method: Method::Linear,
        iterations: 10,
        ..FitOptions::default()
    };
    let free = fit(&truth.anim, &opts, None, &|_| {}).unwrap().skinning;
    let found = find(&truth.anim, &free);
    let refit = RefitOptions {
        iterations: 5,
        ..RefitOptions::default()
    };
    let run = |lbfgs_iterations| {
        let refit = RefitOptions {
            lbfgs_iterations,
            ..refit
        };
        solve(
            &truth.anim,
            free.clone(),
            &found,
            &opts,
            &refit,
            &mut |_| {},
        )
        .unwrap()
    };
    let (alone, _, stops) = run(0);
    assert_eq!(stops.len(), 1);
    let (both, sk, stops) = run(200);
    assert_eq!(stops[1].0, Phase::SkeletonLbfgs);
    let (ea, eb) = (
        erms_diag(&truth.anim, &alone),
        erms_diag(&truth.anim, &both),
    );
    assert!(
        eb < 0.8 * ea,
        "E_RMS/diag {ea} after the alternation, {eb} after L-BFGS"
    );
    assert!(sk.violation(&both) < 1e-9 * truth.anim.rest_diagonal());
}

#[test]
fn the_rig_refit_is_the_same_on_one_or_two_threads() {
    let truth = branching(9);
    let opts = FitOptions {
        bones: truth.parents.len(),
        max_influences: 3,
        method: Method::Linear,
        iterations: 5,
        ..FitOptions::default()
    };
    let refit = RefitOptions {
        iterations: 3 + RefitOptions::default().race_iterations,
        lbfgs_iterations: 20,
        ..RefitOptions::default()
    };
    let run = |threads| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                // the whole rig: both starts, the race, the re-fit and L-BFGS
                let free = fit(&truth.anim, &opts, None, &|_| {}).unwrap().skinning;
                let mut history = Vec::new();
                let out = super::rig(&truth.anim, free, &opts, None, &refit, &mut |r| {
                    history.push(r)
                })
                .unwrap();
                (out, history)
            })
    };
    let (a, b) = (run(1), run(2));
    assert!(a.1.iter().any(|r| r.phase == Phase::SkeletonLbfgs));
    assert_eq!(a, b);
}

#[test]
fn the_race_is_as_long_as_its_option_and_its_options_are_checked() {
    let truth = branching(9);
    let opts = FitOptions {
        bones: truth.parents.len(),
        max_influences: 3,
        ..FitOptions::default()
    };
    let free = fit(&truth.anim, &opts, None, &|_| {}).unwrap().skinning;
    let run = |refit: &RefitOptions| {
        let mut starts = 0;
        let out = super::rig(&truth.anim, free.clone(), &opts, None, refit, &mut |r| {
            starts += usize::from(r.phase == Phase::SkeletonStart)
        });
        out.map(|_| starts)
    };
    let refit = RefitOptions {
        iterations: 10,
        lbfgs_iterations: 0,
        ..RefitOptions::default()
    };
    let five = run(&refit).unwrap();
    let none = run(&RefitOptions {
        race_iterations: 0,
        ..refit
    })
    .unwrap();
    assert!(
        none < five,
        "{none} start records with no race, {five} with 5"
    );
    for (bad, name) in [
        (
            RefitOptions {
                sample_vertices: 0,
                ..refit
            },
            "skeleton.sample_vertices",
        ),
        (
            RefitOptions {
                sample_tolerance: -1.0,
                ..refit
            },
            "skeleton.sample_tolerance",
        ),
    ] {
        match run(&bad) {
            Err(crate::Error::InvalidOption { name: n, .. }) => assert_eq!(n, name),
            other => panic!("{name}: {other:?}"),
        }
    }
}

#[test]
fn an_exact_rig_skips_lbfgs_at_the_error_floor() {
    // from the true rig the alternation is at the floor: L-BFGS's relative test could never be
    // met there, so the stage does not run (it ran to its cap of 300)
    let parents = [None, Some(0), Some(1), Some(2)];
    let dirs = [Vector3::x(); 4];
    let truth = rig(&parents, &dirs, 24, 2, 3);
    let found = Skeleton {
        parents: parents.to_vec(),
        joints: truth.heads.clone(),
    };
    let opts = FitOptions {
        bones: 4,
        max_influences: 2,
        ..FitOptions::default()
    };
    let (s, _, stops) = solve(
        &truth.anim,
        truth.truth.clone(),
        &found,
        &opts,
        &RefitOptions::default(),
        &mut |_| {},
    )
    .unwrap();
    assert!(erms_diag(&truth.anim, &s) < 1e-5);
    assert_eq!(stops.len(), 1, "{stops:?}");
}

#[test]
fn lever_moments_give_the_sums_over_the_vertices() {
    // the rotation and joint updates take their sums from LeverMoments: the same as a pass
    // over the vertices, on a rough fit projected onto its tree (not a fixed point)
    let truth = branching(4);
    let anim = &truth.anim;
    let opts = FitOptions {
        bones: truth.parents.len(),
        max_influences: 3,
        method: Method::Linear,
        iterations: 2,
        ..FitOptions::default()
    };
    let mut s = fit(anim, &opts, None, &|_| {}).unwrap().skinning;
    let sk = find(anim, &s);
    sk.constrain(&mut s);
    let sub = refit::subtree_weights(&s, &sk);
    let lm = refit::LeverMoments::new(anim, &s, &sk, &sub);
    let root = sk.root();
    let n = anim.num_vertices();
    let scale = anim.rest_diagonal().powi(2) * n as f64;
    for p in [0, 7, 23] {
        let tf = s.frame_transforms(p);
        let residual: Vec<Vector3<f64>> = (0..n)
            .map(|i| anim.position(p, i) - s.deform_vertex(p, i, &anim.rest[i]))
            .collect();
        let pos = tf[root].apply(&sk.joints[root]);
        let sums = lm.frame_sums(anim, p);
        for b in 0..s.num_bones {
            let direct: Matrix3<f64> = lm.lists[b]
                .iter()
                .map(|&(i, u, _)| u * (residual[i as usize] + tf[b].m * u).transpose())
                .sum();
            let h = lm.procrustes(b, &sums, &pos, tf);
            assert!((h - direct).norm() <= 1e-9 * scale, "bone {b}, frame {p}");
            if b != root {
                let direct: Vector3<f64> = sub
                    .iter()
                    .zip(&residual)
                    .flat_map(|(sums, r)| sums.iter().filter(|x| x.0 == b).map(move |x| x.1 * r))
                    .sum();
                let rho = lm.joint_residual(b, &sums, &pos, tf);
                assert!(
                    (rho - direct).norm() <= 1e-9 * scale,
                    "joint {b}, frame {p}"
                );
            }
        }
        let mean: Vector3<f64> = residual.iter().sum::<Vector3<f64>>() / n as f64;
        let at = lm.root_position(&sums, tf);
        assert!((at - (pos + mean)).norm() <= 1e-9 * anim.rest_diagonal());
    }
}
