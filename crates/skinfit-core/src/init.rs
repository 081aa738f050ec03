//! Initialisations: clustering (auto), random weights, given bones, given weights.

use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::options::{FitOptions, Init};
use crate::procrustes::RigidFit;
use crate::skinning::{Skinning, Weights};
use crate::transform::BoneTransform;
use crate::{bones, weights, CHUNK};
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Frames the clustering looks at (evenly spaced over the animation).
const CLUSTER_FRAMES: usize = 16;
/// Lloyd iterations of the trajectory k-means.
const KMEANS_ITERATIONS: usize = 8;
/// Most rounds of rigid k-means (fit a rigid bone per cluster, reassign vertices).
const RIGID_ROUNDS: usize = 10;
/// Rigid k-means has settled when fewer than 1/SETTLED of the vertices change bone.
const SETTLED: usize = 500;
/// Most swap moves (drop the cheapest cluster, re-seed one at the worst-fitted vertices).
const SWAP_ATTEMPTS: usize = 10;
/// Gauss–Seidel sweeps when rigid bones are solved from scratch.
const INIT_SWEEPS: usize = 10;

/// The starting model for `opts.init`; `given` (the input's rig) has the animation's vertices
/// and frames, as [`crate::fit`] checks.
pub fn initialise(
    anim: &Animation,
    opts: &FitOptions,
    given: Option<&Skinning>,
) -> Result<Skinning> {
    let n = anim.num_vertices();
    let pc = anim.num_frames();
    let k = opts.max_influences;
    let need_rig = || {
        given.ok_or_else(|| {
            Error::MissingRig("this initialisation needs the input's own rig".into())
        })
    };
    match opts.init {
        Init::Auto => Ok(cluster(anim, opts.bones, k, opts.seed)),
        Init::RandomWeights => {
            let mut s = Skinning {
                num_bones: opts.bones,
                transforms: vec![BoneTransform::IDENTITY; pc * opts.bones],
                weights: random_weights(n, opts.bones, k, opts.seed),
            };
            bones::refit(anim, &mut s, opts.bone_model, INIT_SWEEPS)?;
            Ok(s)
        }
        Init::GivenBones => {
            let g = need_rig()?;
            let mut s = Skinning {
                num_bones: g.num_bones,
                transforms: g.transforms.clone(),
                weights: Weights::zeros(n, k),
            };
            weights::update(anim, &mut s, k, None);
            Ok(s)
        }
        Init::GivenWeights => {
            let g = need_rig()?;
            let mut s = Skinning {
                num_bones: g.num_bones,
                transforms: g.transforms.clone(),
                weights: truncate_weights(&g.weights, k),
            };
            bones::refit(anim, &mut s, opts.bone_model, INIT_SWEEPS)?;
            Ok(s)
        }
    }
}

/// `w` with at most `k` slots per vertex: the k largest weights, renormalised to sum 1.
pub fn truncate_weights(w: &Weights, k: usize) -> Weights {
    let n = w.num_vertices();
    let mut out = Weights::zeros(n, k);
    let mut pairs = Vec::new();
    for i in 0..n {
        pairs.clear();
        pairs.extend(w.vertex(i).filter(|&(_, x)| x > 0.0));
        pairs.sort_by(crate::skinning::canonical_order);
        pairs.truncate(k);
        if !crate::skinning::normalise(&mut pairs) {
            pairs.clear();
            pairs.push((0, 1.0));
        }
        out.set_vertex(i, &pairs);
    }
    out
}

/// Seeded random weights: each vertex gets k distinct random bones with uniform random
/// weights, normalised to sum 1.
pub fn random_weights(n: usize, nb: usize, k: usize, seed: u64) -> Weights {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut w = Weights::zeros(n, k);
    let mut pairs: Vec<(usize, f64)> = Vec::with_capacity(k);
    for i in 0..n {
        pairs.clear();
        while pairs.len() < k.min(nb) {
            let b = rng.gen_range(0..nb);
            if pairs.iter().all(|p| p.0 != b) {
                pairs.push((b, rng.gen_range(0.01..1.0)));
            }
        }
        let sum: f64 = pairs.iter().map(|p| p.1).sum();
        pairs.iter_mut().for_each(|p| p.1 /= sum);
        w.set_vertex(i, &pairs);
    }
    w
}

/// Exactly `nb` rigid parts (for N ≥ B): k-means++ and Lloyd iterations on vertex
/// trajectories, then rigid k-means — fit each cluster's rigid motion per frame (Procrustes),
/// move every vertex to the bone that best reproduces its trajectory, repeat. A cluster left
/// empty takes the worst-fitted vertex of a cluster that has more than one, so no bone is
/// ever lost. One-hot weights and the fitted transforms.
pub fn cluster(anim: &Animation, nb: usize, k: usize, seed: u64) -> Skinning {
    let labels = trajectory_kmeans(anim, &cluster_frames(anim), nb, seed);
    cluster_from(anim, labels, nb, k)
}

/// The frames the clustering (and the search's bone split) compares trajectories on: at most
/// `CLUSTER_FRAMES`, evenly spaced.
pub(crate) fn cluster_frames(anim: &Animation) -> Vec<usize> {
    let pc = anim.num_frames();
    if pc <= CLUSTER_FRAMES {
        (0..pc).collect()
    } else {
        (0..CLUSTER_FRAMES)
            .map(|j| j * (pc - 1) / (CLUSTER_FRAMES - 1))
            .collect()
    }
}

/// [`cluster`] from a given labelling of the vertices into `nb` parts (labels < nb): rigid
/// k-means and swap moves, then one-hot weights and the fitted transforms. A warm start for a
/// clustering that is already close (see [`crate::search::grow`]).
pub fn cluster_from(anim: &Animation, labels: Vec<u32>, nb: usize, k: usize) -> Skinning {
    let pc = anim.num_frames();
    let sub = cluster_frames(anim);
    let mut best = rigid_kmeans(anim, labels, nb, &sub);

    for _ in 0..SWAP_ATTEMPTS.min(nb) {
        if nb < 2 {
            break;
        }
        let trial = rigid_kmeans(anim, swap_move(anim, &best, nb), nb, &sub);
        if trial.total < best.total * (1.0 - 1e-6) {
            best = trial;
        } else {
            break;
        }
    }
    let mut labels = best.labels;
    fill_empty(&mut labels, &best.err, nb);
    let all: Vec<usize> = (0..pc).collect();
    Skinning {
        num_bones: nb,
        transforms: fit_clusters(anim, &labels, nb, &all),
        weights: Weights::one_hot(&labels, k),
    }
}

/// k-means on trajectories x_i = (vᵢᴿ, vᵢᵖ for p in `sub`), seeded by k-means++ (D² sampling;
/// a distinct unused vertex when every distance is 0).
fn trajectory_kmeans(anim: &Animation, sub: &[usize], nb: usize, seed: u64) -> Vec<u32> {
    let n = anim.num_vertices();
    let dim = 3 * (sub.len() + 1);
    let mut x = vec![0.0f64; n * dim];
    x.par_chunks_mut(dim).enumerate().for_each(|(i, xi)| {
        xi[..3].copy_from_slice(anim.rest[i].as_slice());
        for (j, &p) in sub.iter().enumerate() {
            xi[3 + 3 * j..6 + 3 * j].copy_from_slice(&anim.position(p, i).as_slice()[..3]);
        }
    });
    let dist =
        |a: &[f64], b: &[f64]| -> f64 { a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum() };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut centres: Vec<f64> = Vec::with_capacity(nb * dim);
    let mut chosen = vec![false; n];
    let first = rng.gen_range(0..n);
    chosen[first] = true;
    centres.extend_from_slice(&x[first * dim..(first + 1) * dim]);
    let mut d2: Vec<f64> = (0..n)
        .map(|i| dist(&x[i * dim..(i + 1) * dim], &centres[..dim]))
        .collect();
    for _ in 1..nb {
        let total: f64 = d2.iter().sum();
        let pick = if total > 0.0 {
            let mut target = rng.gen_range(0.0..total);
            let mut pick = n - 1;
            for (i, &d) in d2.iter().enumerate() {
                if target < d {
                    pick = i;
                    break;
                }
                target -= d;
            }
            pick
        } else {
            let unused = chosen.iter().filter(|c| !**c).count();
            let nth = rng.gen_range(0..unused.max(1));
            (0..n).filter(|&i| !chosen[i]).nth(nth).unwrap_or(0)
        };
        chosen[pick] = true;
        let c = x[pick * dim..(pick + 1) * dim].to_vec();
        for (i, d) in d2.iter_mut().enumerate() {
            *d = d.min(dist(&x[i * dim..(i + 1) * dim], &c));
        }
        centres.extend_from_slice(&c);
    }
    let mut labels = vec![0u32; n];
    let mut err = vec![0.0; n];
    for it in 0..=KMEANS_ITERATIONS {
        // assignment: nearest centre (lowest index on ties)
        let res: Vec<(u32, f64)> = (0..n)
            .into_par_iter()
            .with_min_len(CHUNK)
            .map(|i| {
                let xi = &x[i * dim..(i + 1) * dim];
                let mut best = (0u32, f64::INFINITY);
                for b in 0..nb {
                    let d = dist(xi, &centres[b * dim..(b + 1) * dim]);
                    if d < best.1 {
                        best = (b as u32, d);
                    }
                }
                best
            })
            .collect();
        for (i, (l, e)) in res.into_iter().enumerate() {
            labels[i] = l;
            err[i] = e;
        }
        fill_empty(&mut labels, &err, nb);
        if it == KMEANS_ITERATIONS {
            break;
        }
        // update: centres = cluster means (sequential sums: deterministic)
        let mut count = vec![0usize; nb];
        centres.iter_mut().for_each(|c| *c = 0.0);
        for i in 0..n {
            let b = labels[i] as usize;
            count[b] += 1;
            for (c, v) in centres[b * dim..(b + 1) * dim]
                .iter_mut()
                .zip(&x[i * dim..(i + 1) * dim])
            {
                *c += v;
            }
        }
        for b in 0..nb {
            let inv = 1.0 / count[b].max(1) as f64;
            centres[b * dim..(b + 1) * dim]
                .iter_mut()
                .for_each(|c| *c *= inv);
        }
    }
    labels
}

/// A converged rigid k-means: labels, each vertex's error on its bone and on its second-best
/// bone (with that bone), and the total error.
struct Clustering {
    labels: Vec<u32>,
    err: Vec<f64>,
    second: Vec<(u32, f64)>,
    total: f64,
}

/// Rigid k-means from `labels` until it settles (at most `RIGID_ROUNDS`).
fn rigid_kmeans(anim: &Animation, mut labels: Vec<u32>, nb: usize, sub: &[usize]) -> Clustering {
    let mut err = vec![0.0; labels.len()];
    let mut out = None;
    for _ in 0..RIGID_ROUNDS {
        fill_empty(&mut labels, &err, nb);
        let tf = fit_clusters(anim, &labels, nb, sub);
        let (new, e, second) = assign(anim, &tf, nb, sub, &labels);
        let moved = new.iter().zip(&labels).filter(|(a, b)| a != b).count();
        let changed = moved * SETTLED > new.len();
        labels = new;
        err = e;
        out = Some(second);
        if !changed {
            break;
        }
    }
    let second = out.unwrap_or_default();
    let total = err.iter().sum();
    Clustering {
        labels,
        err,
        second,
        total,
    }
}

/// Moves the vertices of the cluster that is cheapest to lose (least Σ (second-best − own)
/// error) to their second-best bones, and gives that label to the worst-fitted vertex and
/// its nearest rest-pose neighbours (N/(4B) of them, at least 4), so a badly covered part
/// gets a bone of its own.
fn swap_move(anim: &Animation, c: &Clustering, nb: usize) -> Vec<u32> {
    let n = c.labels.len();
    let mut cost = vec![0.0; nb];
    for i in 0..n {
        cost[c.labels[i] as usize] += c.second[i].1 - c.err[i];
    }
    let drop = (0..nb)
        .min_by(|&a, &b| cost[a].total_cmp(&cost[b]))
        .unwrap_or(0) as u32;
    let mut labels = c.labels.clone();
    let mut err = c.err.clone();
    for i in 0..n {
        if labels[i] == drop {
            labels[i] = c.second[i].0;
            err[i] = c.second[i].1;
        }
    }
    let worst = (0..n)
        .max_by(|&i, &j| err[i].total_cmp(&err[j]).then(j.cmp(&i)))
        .unwrap_or(0);
    let m = (n / (4 * nb)).max(4).min(n);
    let centre = anim.rest[worst];
    let mut near: Vec<(f64, usize)> = (0..n)
        .map(|i| ((anim.rest[i] - centre).norm_squared(), i))
        .collect();
    near.select_nth_unstable_by(m - 1, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    for &(_, i) in &near[..m] {
        labels[i] = drop;
    }
    labels
}

/// Makes every one of the `nb` clusters non-empty (needs N ≥ nb): an empty cluster takes the
/// vertex with the largest `err` among clusters with at least two vertices.
fn fill_empty(labels: &mut [u32], err: &[f64], nb: usize) {
    if labels.len() < nb {
        return;
    }
    let mut count = vec![0usize; nb];
    for &l in labels.iter() {
        count[l as usize] += 1;
    }
    let mut taken = vec![false; labels.len()];
    for b in 0..nb {
        if count[b] > 0 {
            continue;
        }
        let worst = (0..labels.len())
            .filter(|&i| !taken[i] && count[labels[i] as usize] >= 2)
            .max_by(|&i, &j| err[i].total_cmp(&err[j]).then(j.cmp(&i)));
        if let Some(i) = worst {
            count[labels[i] as usize] -= 1;
            labels[i] = b as u32;
            count[b] = 1;
            taken[i] = true;
        }
    }
}

/// The best rigid motion of each cluster in each frame of `frames`: T_bᵖ minimises
/// Σ_{i ∈ b} ‖T vᵢᴿ − vᵢᵖ‖². Frame-major, |frames|·nb transforms; empty clusters get identity.
pub(crate) fn fit_clusters(
    anim: &Animation,
    labels: &[u32],
    nb: usize,
    frames: &[usize],
) -> Vec<BoneTransform> {
    let mut origin = vec![Vector3::zeros(); nb];
    let mut count = vec![0usize; nb];
    for (r, &l) in anim.rest.iter().zip(labels) {
        origin[l as usize] += r;
        count[l as usize] += 1;
    }
    for b in 0..nb {
        origin[b] /= count[b].max(1) as f64;
    }
    let per_frame: Vec<Vec<BoneTransform>> = frames
        .par_iter()
        .map(|&p| {
            let mut fits: Vec<RigidFit> = origin.iter().map(|o| RigidFit::new(*o)).collect();
            for (i, (r, &l)) in anim.rest.iter().zip(labels).enumerate() {
                fits[l as usize].add(r, &anim.position(p, i), 1.0);
            }
            fits.iter()
                .map(|f| {
                    f.solve(&Matrix3::identity())
                        .unwrap_or(BoneTransform::IDENTITY)
                })
                .collect()
        })
        .collect();
    per_frame.into_iter().flatten().collect()
}

/// Each vertex's best bone, argmin_b Σ_{p ∈ frames} ‖T_bᵖ vᵢᴿ − vᵢᵖ‖² (its bone in `prev`
/// wins ties and is tried first), that error, and the second-best bone with its error. `tf`
/// is frame-major over `frames`. Partial sums stop once they exceed the second best so far.
#[allow(clippy::type_complexity)]
fn assign(
    anim: &Animation,
    tf: &[BoneTransform],
    nb: usize,
    frames: &[usize],
    prev: &[u32],
) -> (Vec<u32>, Vec<f64>, Vec<(u32, f64)>) {
    let nf = frames.len();
    // bone-major copy: bone b's transforms over the frames are contiguous
    let by_bone: Vec<BoneTransform> = (0..nb * nf).map(|k| tf[(k % nf) * nb + k / nf]).collect();
    let res: Vec<((u32, f64), (u32, f64))> = (0..anim.num_vertices())
        .into_par_iter()
        .with_min_len(CHUNK)
        .map_init(
            || vec![Vector3::zeros(); nf],
            |x, i| {
                for (xj, &p) in x.iter_mut().zip(frames) {
                    *xj = anim.position(p, i);
                }
                let r = anim.rest[i];
                let first = prev[i] as usize;
                let mut best = (0u32, f64::INFINITY);
                let mut second = (0u32, f64::INFINITY);
                for b in std::iter::once(first).chain((0..nb).filter(|&b| b != first)) {
                    let mut e = 0.0;
                    for (t, xj) in by_bone[b * nf..(b + 1) * nf].iter().zip(x.iter()) {
                        e += (t.apply(&r) - xj).norm_squared();
                        if e >= second.1 {
                            break;
                        }
                    }
                    if e < best.1 {
                        second = best;
                        best = (b as u32, e);
                    } else if e < second.1 {
                        second = (b as u32, e);
                    }
                }
                if second.1 == f64::INFINITY {
                    second = best;
                }
                (best, second)
            },
        )
        .collect();
    let mut labels = Vec::with_capacity(res.len());
    let mut err = Vec::with_capacity(res.len());
    let mut second = Vec::with_capacity(res.len());
    for (b, s) in res {
        labels.push(b.0);
        err.push(b.1);
        second.push(s);
    }
    (labels, err, second)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bones::tests::synthetic;

    fn nonempty(s: &Skinning) -> usize {
        let mut used = vec![false; s.num_bones];
        for i in 0..s.weights.num_vertices() {
            for (b, w) in s.weights.vertex(i) {
                if w > 0.0 {
                    used[b] = true;
                }
            }
        }
        used.iter().filter(|u| **u).count()
    }

    #[test]
    fn auto_init_yields_exactly_b_bones_on_static_and_duplicate_vertices() {
        // 40 vertices at 5 distinct places, none moving: nothing to tell most bones apart
        let rest: Vec<Vector3<f64>> = (0..40)
            .map(|i| Vector3::new((i % 5) as f64, 0.0, 0.0))
            .collect();
        let frames: Vec<[f32; 3]> = (0..3)
            .flat_map(|_| rest.iter().map(|r| [r.x as f32, r.y as f32, r.z as f32]))
            .collect();
        let anim =
            Animation::new(rest, frames, Animation::single_clip("s", 3, 30.0), vec![]).unwrap();
        for nb in [1, 5, 10, 40] {
            let s = cluster(&anim, nb, 2, 3);
            assert_eq!(s.num_bones, nb);
            assert_eq!(nonempty(&s), nb, "{nb} bones");
        }
    }

    #[test]
    fn auto_init_separates_rigid_parts() {
        // truth with one bone per vertex (K = 1): clustering should nearly reproduce it
        let (anim, _) = synthetic(21, 400, 6, 8, 1, false);
        let s = cluster(&anim, 6, 1, 0);
        assert_eq!(nonempty(&s), 6);
        let e = crate::record::squared_error(&anim, &s);
        let rms = (e / (3 * 400 * 8) as f64).sqrt();
        assert!(rms < 1e-3, "rms {rms}");
    }

    #[test]
    fn truncation_keeps_the_largest_and_renormalises() {
        let mut w = Weights::zeros(1, 3);
        w.set_vertex(0, &[(0, 0.5), (1, 0.2), (2, 0.3)]);
        let t = truncate_weights(&w, 2);
        let v: Vec<_> = t.vertex(0).collect();
        assert_eq!(v[0].0, 0);
        assert_eq!(v[1].0, 2);
        assert!((v[0].1 - 0.625).abs() < 1e-12 && (v[1].1 - 0.375).abs() < 1e-12);
    }
}
