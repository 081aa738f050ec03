//! The pruning start (the default's first stage): cluster more bones than asked for, then
//! remove the one that costs least, one at a time, until B are left.
//!
//! Clustering B rigid parts is a guess at where the bones go, and the alternation that
//! follows only moves a bone as far as its own basin allows: a part left without a bone of
//! its own stays a blend of its neighbours. Starting with B′ = ⌈(1 + `prune`)·B⌉ bones covers
//! such parts, and the removals decide which bones the motion can do without, with the
//! weights solved again each time:
//!
//! ```text
//! repeat while B′ > B:
//!     converge the reduced alternation on B′ bones (no relocation, no swap stage)
//!     b* = argmin_b cost(b)        (cost: weights::removal_costs, every bone fixed)
//!     remove b*; solve the weights of the vertices it influenced on the other bones
//! ```
//!
//! cost(b) is the rise of the squared error when every vertex on b is solved again without
//! it; a bone whose motion its neighbours' blend reproduces costs nearly nothing, a bone of
//! its own part costs its part's error. Each removal is followed by a short descent (the
//! others are warm), so the stage costs about 2 × a plain descent on horse-gallop B20; the
//! final descent on B bones is the reduced method's, with its relocation and swap stage
//! (docs/methods.md, "Pruning start", measures it).

use crate::animation::Animation;
use crate::basis::Basis;
use crate::error::Result;
use crate::options::{FitOptions, Init, Method};
use crate::record::{IterationRecord, Phase, Stop};
use crate::skinning::{Skinning, Weights};
use crate::{init, reduced, weights};

/// The most `prune` may be: the start clusters at most (1 + this)·B bones.
pub const MAX_SHARE: f64 = 4.0;

/// The bones the start clusters for `opts` on `anim` (at most one a vertex), when the pruning
/// start applies: the reduced method from clustering, `prune` > 0, and more than B to start
/// from. `None` otherwise (the start is the plain initialisation).
pub fn start_bones(anim: &Animation, opts: &FitOptions) -> Option<usize> {
    let applies = opts.method == Method::Reduced
        && opts.init == Init::Auto
        && opts.prune > 0.0
        && !crate::linear::smooths(anim, opts);
    let b = opts.bones;
    let start = ((1.0 + opts.prune) * b as f64).ceil() as usize;
    let start = start.min(anim.num_vertices());
    (applies && start > b).then_some(start)
}

/// The stage: clusters `start` bones, then descends and removes bones until `opts.bones` are
/// left (see the module). Records its iterations as [`Phase::Prune`], numbered on across the
/// descents. Returns the model on B bones, its weights solved, ready for the final descent.
pub fn solve(
    anim: &Animation,
    basis: &Basis,
    start: usize,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<(Skinning, Stop)> {
    let k = opts.max_influences;
    let descent = FitOptions {
        relocations: 0,
        swap_stage: false,
        ..opts.clone()
    };
    let mut s = init::cluster(anim, start, k, opts.seed);
    let mut count = 0;
    while s.num_bones > opts.bones {
        let mut relabel = |r: IterationRecord| {
            // each descent's records go on from the last one's
            if r.iteration > 0 || count == 0 {
                record(IterationRecord {
                    phase: Phase::Prune,
                    iteration: count,
                    ..r
                });
                count += 1;
            }
        };
        s = reduced::solve(anim, basis, s, &descent, &mut relabel)?.skinning;
        let cost = weights::removal_costs(anim, basis, &s, k);
        let cheapest = (0..s.num_bones)
            .min_by(|&a, &b| cost[a].total_cmp(&cost[b]).then(a.cmp(&b)))
            .unwrap_or(0);
        s = without_bone(&s, cheapest);
        weights::update_reduced(anim, basis, &mut s, k, None, false);
    }
    Ok((s, Stop::Converged))
}

/// `s` without bone `b`: its transforms dropped, the bones after it renumbered, and each
/// vertex's other weights scaled back to sum 1 (a vertex on b alone goes to bone 0 until the
/// weights are solved again).
fn without_bone(s: &Skinning, b: usize) -> Skinning {
    let nb = s.num_bones;
    let transforms = s
        .transforms
        .chunks_exact(nb)
        .flat_map(|frame| frame.iter().enumerate().filter(|&(c, _)| c != b))
        .map(|(_, t)| *t)
        .collect();
    let n = s.weights.num_vertices();
    let mut w = Weights::zeros(n, s.weights.max_influences);
    let mut pairs = Vec::new();
    for i in 0..n {
        pairs.clear();
        pairs.extend(
            s.weights
                .vertex(i)
                .filter(|&(c, x)| c != b && x > 0.0)
                .map(|(c, x)| (if c > b { c - 1 } else { c }, x)),
        );
        let sum: f64 = pairs.iter().map(|p| p.1).sum();
        if sum > 0.0 {
            pairs.iter_mut().for_each(|p| p.1 /= sum);
        } else {
            pairs.clear();
            pairs.push((0, 1.0));
        }
        w.set_vertex(i, &pairs);
    }
    Skinning {
        num_bones: nb - 1,
        transforms,
        weights: w,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bones::tests::synthetic;

    #[test]
    fn removing_a_bone_keeps_the_others_as_they_were() {
        let (_, truth) = synthetic(3, 200, 5, 4, 2, false);
        let s = without_bone(&truth, 2);
        assert_eq!(s.num_bones, 4);
        for p in 0..truth.num_frames() {
            let kept: Vec<_> = [0, 1, 3, 4]
                .iter()
                .map(|&c| *truth.transform(p, c))
                .collect();
            assert_eq!(s.frame_transforms(p), &kept[..]);
        }
        for i in 0..200 {
            let sum: f64 = s.weights.vertex(i).map(|x| x.1).sum();
            assert!((sum - 1.0).abs() < 1e-12);
            assert!(s.weights.vertex(i).all(|(c, x)| c < 4 || x == 0.0));
        }
    }

    #[test]
    fn a_duplicated_bone_costs_nothing_to_remove() {
        // exact LBS on 5 bones plus a sixth that copies bone 1 and takes half of each of its
        // vertices' weight: removing either copy costs nothing, every true bone costs motion
        let (anim, truth) = synthetic(5, 400, 5, 6, 2, false);
        let mut s = Skinning {
            num_bones: 6,
            transforms: Vec::new(),
            weights: Weights::zeros(400, 3),
        };
        for p in 0..truth.num_frames() {
            s.transforms.extend_from_slice(truth.frame_transforms(p));
            s.transforms.push(*truth.transform(p, 1));
        }
        for i in 0..400 {
            let mut pairs: Vec<(usize, f64)> = truth.weights.vertex(i).collect();
            if let Some(j) = pairs.iter().position(|x| x.0 == 1) {
                let w = pairs[j].1 / 2.0;
                pairs[j].1 = w;
                pairs.push((5, w));
            }
            s.weights.set_vertex(i, &pairs);
        }
        let basis = Basis::new(&anim, 1e-9, 0);
        let cost = weights::removal_costs(&anim, &basis, &s, 3);
        let spread = basis.spread;
        assert!(
            cost[1] < 1e-9 * spread && cost[5] < 1e-9 * spread,
            "{cost:?}"
        );
        for b in [0, 2, 3, 4] {
            assert!(cost[b] > 1e-4 * spread, "bone {b}: {cost:?}");
        }
    }
}
