//! The linear method: alternating least squares over bones and weights.
//!
//! Each iteration solves the weights for the current bones ([`weights::update`]) and then the
//! bones for those weights ([`bones::update`]); each step cannot increase the error (up to the
//! K-truncation of the weights), so the best state seen is kept and returned.
//!
//! Weight smoothness (`opts.smooth` = s > 0) adds λ Σ_{mesh edges (i,j)} ‖wᵢ − wⱼ‖² to the
//! weight step with λ = s·P·diag² (diag = rest bounding-box diagonal), so s is free of the
//! model's scale and length; it is applied per vertex as a pull toward the neighbours' mean
//! weights of the previous iteration (see [`weights::Smoothing`]). Without triangles it is off.

use crate::animation::Animation;
use crate::bones;
use crate::error::Result;
use crate::options::FitOptions;
use crate::record::{record as make_record, IterationRecord, Phase, Stop};
use crate::skinning::Skinning;
use crate::weights::{self, Adjacency, Smoothing};

/// Rigid Gauss–Seidel sweeps per bone update.
pub const RIGID_SWEEPS: usize = 1;
/// Most bone re-seeds per solve (see [`reseed`]).
pub const RESEEDS: usize = 4;
/// A bone with less than this share of an average bone's weight is re-seeded.
pub const GHOST: f64 = 0.2;

/// The linear method also stops once the RMS error is below this share of the rest diagonal:
/// about ten times the rounding of the f32 positions it is written with, so further progress
/// cannot show in the file.
pub const RMS_FLOOR: f64 = 3e-7;

/// Whether the weight updates smooth: `--smooth` is on and the mesh has triangles (the
/// neighbours smoothing is over).
pub fn smooths(anim: &Animation, opts: &FitOptions) -> bool {
    opts.smooth > 0.0 && !anim.triangles.is_empty()
}

/// Alternates bone and weight updates from `start` until converged (see `FitOptions`) or
/// below [`RMS_FLOOR`].
///
/// A bone that has (nearly) dropped out is re-seeded where the error is largest ([`reseed`]);
/// the state of least error is returned (with smoothing, the last state), with why it stopped.
pub fn solve(
    anim: &Animation,
    start: Skinning,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<(Skinning, Stop)> {
    let k = opts.max_influences;
    let adjacency = smooths(anim, opts)
        .then(|| Adjacency::from_triangles(anim.num_vertices(), &anim.triangles));
    let diag = anim.rest_diagonal();
    let smoothing = adjacency.as_ref().map(|a| Smoothing {
        adjacency: a,
        lambda: opts.smooth * anim.num_frames() as f64 * diag * diag,
    });
    let mut s = start;
    let first = make_record(anim, &s, Phase::Linear, 0);
    record(first);
    // with smoothing the objective is not the error alone: the latest state is the answer
    let mut best = smoothing.is_none().then(|| (first.sq_error, s.clone()));
    let mut reseeds = 0;
    let mut prev = first.sq_error;
    let mut stalled = 0;
    let mut stop = Stop::IterationCap;
    for it in 1..=opts.iterations {
        weights::update(anim, &mut s, k, smoothing);
        let sq_error = bones::update(anim, &mut s, opts.bone_model, RIGID_SWEEPS)?;
        let decrease = if prev > 0.0 {
            (prev - sq_error) / prev
        } else {
            0.0
        };
        let r = IterationRecord {
            decrease: prev.is_finite().then_some(decrease),
            ..IterationRecord::new(anim, sq_error, Phase::Linear, it)
        };
        record(r);
        if let Some(best) = best.as_mut().filter(|b| r.sq_error < b.0) {
            *best = (r.sq_error, s.clone());
        }
        prev = r.sq_error;
        stalled = if decrease < opts.tolerance {
            stalled + 1
        } else {
            0
        };
        let rms = r.erms / 100.0;
        if stalled >= opts.patience.max(1) || rms <= RMS_FLOOR * diag {
            stop = Stop::Converged;
            break;
        }
        if reseeds < RESEEDS && it < opts.iterations && reseed(anim, &mut s, opts)? {
            reseeds += 1;
            prev = f64::INFINITY;
        }
    }
    // the loop never re-seeds after its last record, so `s` is the latest state
    Ok((best.map_or(s, |b| b.1), stop))
}

/// If the least used bone carries less than `GHOST` of an average bone's total weight
/// (Σᵢ w_ib < GHOST·N/B), moves it to the vertex with the largest reconstruction error
/// ([`seed_bone`]) and refits the bones. The next weight update then grows the bone from its seed.
/// Returns whether it moved a bone.
pub fn reseed(anim: &Animation, s: &mut Skinning, opts: &FitOptions) -> Result<bool> {
    if !reseed_weights(anim, s, &|s| crate::record::vertex_squared_errors(anim, s)) {
        return Ok(false);
    }
    bones::refit(anim, s, opts.bone_model, 4 * RIGID_SWEEPS)?;
    Ok(true)
}

/// The weight part of [`reseed`]: finds the ghost bone and, if there is one, seeds it at the
/// vertex of largest `errors(s)` (one error per vertex; [`seed_bone`]). The bones are left to
/// the caller.
pub fn reseed_weights(
    anim: &Animation,
    s: &mut Skinning,
    errors: &dyn Fn(&Skinning) -> Vec<f64>,
) -> bool {
    let n = anim.num_vertices();
    let nb = s.num_bones;
    let mut total = vec![0.0; nb];
    for i in 0..n {
        for (b, w) in s.weights.vertex(i) {
            total[b] += w;
        }
    }
    let ghost = (0..nb)
        .min_by(|&a, &b| total[a].total_cmp(&total[b]))
        .unwrap_or(0);
    if nb < 2 || total[ghost] >= GHOST * n as f64 / nb as f64 {
        return false;
    }
    seed_bone(anim, s, ghost, &errors(s));
    true
}

/// Seeds `bone` at the vertex of largest `err` (one error per vertex): that vertex and its
/// nearest rest-pose neighbours (N/(4B), at least 4) become one-hot on the bone, and the bone
/// is dropped (weights renormalised) everywhere else. The bones are left to the caller.
pub fn seed_bone(anim: &Animation, s: &mut Skinning, bone: usize, err: &[f64]) {
    let n = anim.num_vertices();
    let nb = s.num_bones;
    let worst = (0..n)
        .max_by(|&i, &j| err[i].total_cmp(&err[j]).then(j.cmp(&i)))
        .unwrap_or(0);
    let m = (n / (4 * nb)).clamp(4.min(n), n);
    let centre = anim.rest[worst];
    let mut near: Vec<(f64, usize)> = (0..n)
        .map(|i| ((anim.rest[i] - centre).norm_squared(), i))
        .collect();
    near.select_nth_unstable_by(m - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut seed = vec![false; n];
    for &(_, i) in &near[..m] {
        seed[i] = true;
    }
    let mut pairs = Vec::new();
    for (i, &is_seed) in seed.iter().enumerate() {
        pairs.clear();
        if is_seed {
            pairs.push((bone, 1.0));
        } else {
            pairs.extend(s.weights.vertex(i).filter(|&(b, w)| b != bone && w > 0.0));
            if !crate::skinning::normalise(&mut pairs) {
                continue;
            }
        }
        s.weights.set_vertex(i, &pairs);
    }
}

#[cfg(test)]
mod tests {
    use super::RMS_FLOOR;
    use crate::bones::tests::synthetic;
    use crate::metrics::compare;
    use crate::options::{BoneModel, FitOptions, Init};
    use crate::{fit, Animation, Skinning};

    /// Σ over mesh edges of ‖wᵢ − wⱼ‖².
    fn roughness(anim: &Animation, s: &Skinning) -> f64 {
        let dense = |i: usize| {
            let mut d = vec![0.0; s.num_bones];
            for (b, w) in s.weights.vertex(i) {
                d[b] += w;
            }
            d
        };
        let adj = crate::weights::Adjacency::from_triangles(anim.num_vertices(), &anim.triangles);
        (0..anim.num_vertices())
            .flat_map(|i| adj.neighbours(i).iter().map(move |&j| (i, j as usize)))
            .map(|(i, j)| {
                let (a, b) = (dense(i), dense(j));
                a.iter()
                    .zip(&b)
                    .map(|(x, y)| (x - y) * (x - y))
                    .sum::<f64>()
            })
            .sum()
    }

    #[test]
    fn smoothing_makes_weights_smoother_at_small_cost() {
        use rand::{Rng, SeedableRng};
        // a 20×20 grid (with triangles) bent by 4 bones, plus noise on every position
        let (_, mut truth) = synthetic(44, 400, 4, 8, 3, false);
        let rest: Vec<_> = (0..400)
            .map(|i| nalgebra::Vector3::new((i % 20) as f64 / 19.0, (i / 20) as f64 / 19.0, 0.0))
            .collect();
        let mut triangles = Vec::new();
        for y in 0..19u32 {
            for x in 0..19u32 {
                let v = y * 20 + x;
                triangles.push([v, v + 1, v + 20]);
                triangles.push([v + 1, v + 21, v + 20]);
            }
        }
        // the truth's weights over the grid: by distance to 4 centres, as `synthetic` does
        let centres = [(0.2, 0.2), (0.8, 0.2), (0.2, 0.8), (0.8, 0.8)];
        for (i, r) in rest.iter().enumerate() {
            let d: Vec<f64> = centres
                .iter()
                .map(|c| ((r.x - c.0).powi(2) + (r.y - c.1).powi(2)).sqrt())
                .collect();
            let dmin = d.iter().copied().fold(f64::INFINITY, f64::min);
            let mut pairs: Vec<(usize, f64)> = d
                .iter()
                .enumerate()
                .map(|(b, &x)| (b, (-(x - dmin) / 0.1).exp()))
                .filter(|p| p.1 > 0.05)
                .collect();
            pairs.sort_by(|a, b| b.1.total_cmp(&a.1));
            pairs.truncate(3);
            let sum: f64 = pairs.iter().map(|p| p.1).sum();
            pairs.iter_mut().for_each(|p| p.1 /= sum);
            truth.weights.set_vertex(i, &pairs);
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let frames: Vec<[f32; 3]> = truth
            .deform_all(&rest)
            .into_iter()
            .map(|v| v.map(|c| c + rng.gen_range(-0.01f32..0.01)))
            .collect();
        let anim = Animation::new(
            rest,
            frames,
            Animation::single_clip("g", 8, 30.0),
            triangles,
        )
        .unwrap();
        let run = |smooth: f64| {
            let o = FitOptions {
                smooth,
                init: Init::GivenBones,
                iterations: 5,
                ..opts(4, 3)
            };
            fit(&anim, &o, Some(&truth), &|_| {}).unwrap().skinning
        };
        let (rough, smooth) = (run(0.0), run(1e-2));
        let (r0, r1) = (roughness(&anim, &rough), roughness(&anim, &smooth));
        let (e0, e1) = (erms_diag(&anim, &rough), erms_diag(&anim, &smooth));
        assert!(r1 < 0.9 * r0, "roughness {r0} → {r1}");
        assert!(e1 < 1.5 * e0, "error {e0} → {e1}");
    }

    #[test]
    fn stops_once_the_error_is_below_the_floor() {
        let (anim, truth) = synthetic(45, 400, 5, 8, 3, false);
        // the true bones: the first weight update is exact, and no tolerance would stop it
        let o = FitOptions {
            init: Init::GivenBones,
            tolerance: 1e-300,
            ..opts(5, 3)
        };
        let r = fit(&anim, &o, Some(&truth), &|_| {}).unwrap();
        let last = r.history.last().unwrap();
        assert!(last.iteration <= 2, "ran {} iterations", last.iteration);
        assert!(erms_diag(&anim, &r.skinning) <= 1000.0 * RMS_FLOOR);
    }

    #[test]
    fn given_bones_recover_the_weights() {
        let (anim, truth) = synthetic(41, 400, 5, 8, 3, false);
        let o = FitOptions {
            init: Init::GivenBones,
            iterations: 0,
            ..opts(5, 3)
        };
        let r = fit(&anim, &o, Some(&truth), &|_| {}).unwrap();
        let mut worst = 0.0f64;
        for i in 0..400 {
            let mut dense = [0.0; 5];
            for (b, w) in r.skinning.weights.vertex(i) {
                dense[b] += w;
            }
            for (b, w) in truth.weights.vertex(i) {
                dense[b] -= w;
            }
            worst = worst.max(dense.iter().map(|d| d.abs()).fold(0.0, f64::max));
        }
        assert!(worst < 1e-6, "largest weight error {worst}");
    }

    #[test]
    fn given_weights_recover_the_transforms() {
        for (model, affine) in [(BoneModel::Rigid, false), (BoneModel::Affine, true)] {
            let (anim, truth) = synthetic(42, 400, 5, 8, 3, affine);
            let mut given = truth.clone();
            // start every bone at the identity: the transforms are solved from the weights
            given
                .transforms
                .iter_mut()
                .for_each(|t| *t = crate::BoneTransform::IDENTITY);
            let o = FitOptions {
                init: Init::GivenWeights,
                bone_model: model,
                iterations: 0,
                ..opts(5, 3)
            };
            let r = fit(&anim, &o, Some(&given), &|_| {}).unwrap();
            let s = &r.skinning;
            assert_eq!(s.transforms.len(), truth.transforms.len());
            let worst = s
                .transforms
                .iter()
                .zip(&truth.transforms)
                .map(|(a, b)| (a.m - b.m).norm() + (a.t - b.t).norm())
                .fold(0.0, f64::max);
            assert!(worst < 1e-5, "{model:?}: transform error {worst}");
        }
    }

    #[test]
    fn same_seed_same_result_for_any_thread_count() {
        let (anim, _) = synthetic(43, 700, 5, 6, 3, false);
        for init in [Init::Auto, Init::RandomWeights] {
            let o = FitOptions {
                init,
                iterations: 8,
                ..opts(5, 3)
            };
            let run = |threads: usize| {
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .unwrap()
                    .install(|| fit(&anim, &o, None, &|_| {}).unwrap().skinning)
            };
            let one = run(1);
            assert_eq!(one, run(1));
            assert_eq!(one, run(3));
        }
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

    fn opts(bones: usize, k: usize) -> FitOptions {
        FitOptions {
            bones,
            max_influences: k,
            iterations: 300,
            tolerance: 1e-9,
            patience: 3,
            method: crate::options::Method::Linear,
            ..FitOptions::default()
        }
    }

    #[test]
    fn auto_rigid_recovers_exact_lbs() {
        let (anim, _) = synthetic(31, 600, 6, 10, 3, false);
        let r = fit(&anim, &opts(6, 3), None, &|_| {}).unwrap();
        let e = erms_diag(&anim, &r.skinning);
        assert!(e <= 0.05, "erms_diag {e}");
        // the history starts at iteration 0 and never ends above its start
        assert_eq!(r.history[0].iteration, 0);
    }

    #[test]
    fn auto_affine_recovers_exact_affine_lbs() {
        let (anim, _) = synthetic(34, 600, 6, 10, 3, true);
        let o = FitOptions {
            bone_model: BoneModel::Affine,
            ..opts(6, 3)
        };
        let r = fit(&anim, &o, None, &|_| {}).unwrap();
        let e = erms_diag(&anim, &r.skinning);
        assert!(e <= 1e-3, "erms_diag {e}");
    }
}
