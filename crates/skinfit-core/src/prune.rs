//! The pruning start (the default's first stage): cluster more bones than asked for, remove
//! the ones that cost least until B are left, then trade bones while a trade pays.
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
//!     remove the ⌈(B′ − B)/2⌉ bones of least cost(b)   (weights::removal_costs, bones fixed)
//!     solve the weights again on the bones left
//! ```
//!
//! cost(b) is the rise of the squared error when every vertex on b is solved again without
//! it: a bone whose motion its neighbours' blend reproduces costs nearly nothing, a bone of a
//! part of its own costs that part's error. Halving the excess each round takes
//! ⌈log₂(B′ − B)⌉ + 1 descents instead of B′ − B + 1, at the same error on the inputs measured.
//!
//! Then trades ([`FitOptions`]' `trades`, `trade_bones`, `trade_gain`): `trade_bones` bones
//! are added where the error is largest ([`crate::linear::seed_bone`]), the alternation
//! converges on B + `trade_bones`, the `trade_bones` cheapest are removed and it converges on
//! B again; the trade is kept if the error fell by more than `trade_gain`, and the next is
//! tried, up to `trades`. A trade is a relocation of several bones at once that lets the
//! others settle before it is judged.
//!
//! With [`FitOptions`]' `splits`, [`crate::split`] then splits the bone carrying the most
//! error while a split pays.
//!
//! With `restarts` = R > 1 all of this runs R times, from clusterings of R seeds (the first
//! `seed` itself, the others mixed from it: [`restart_seeds`]), in parallel on one sample and
//! one basis, and the run of least squared error on the sample goes on (docs/methods.md
//! measures it: where the start lands decides more than any later stage, and which start
//! lands well is the seed's luck).
//!
//! All of this runs on a strided sample of the animation (`prune_sample_vertices`,
//! `prune_sample_frames`: where bones go is decided on far fewer points than the fit needs), with
//! its own basis; the result is carried over to the whole animation (each vertex takes the
//! weights of the sample vertex nearest it at rest, each frame's bones are solved for those
//! weights starting from the nearest sampled frame's, then the weights once more) for the
//! final descent, the reduced method's (docs/methods.md, "Pruning start", measures it).

use crate::animation::{Animation, Sample};
use crate::basis::Basis;
use crate::error::Result;
use crate::nearest::Grid;
use crate::options::{FitOptions, Init, Method};
use crate::record::{IterationRecord, Phase, Stop};
use crate::skinning::{Skinning, Weights};
use crate::{init, pays, reduced, split, weights};
use rayon::prelude::*;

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

/// The stage: clusters `start` bones, prunes to `opts.bones` and trades (see the module), on
/// a sample of `anim`, then carries the model over to `anim` (`basis` its basis). Records its
/// iterations as [`Phase::Prune`], numbered on across its descents. Returns the model on B
/// bones, ready for the final descent.
pub fn solve(
    anim: &Animation,
    basis: &Basis,
    start: usize,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<(Skinning, Stop)> {
    let mut count = 0;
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
    let sample = anim.sample(opts.prune_sample_vertices, opts.prune_sample_frames);
    let whole =
        sample.vertices.len() == anim.num_vertices() && sample.frames.len() == anim.num_frames();
    if whole {
        log::info!("pruning start: {start} bones clustered on the whole animation");
        let s = best_of(anim, basis, start, opts, &mut relabel)?;
        return Ok((s, Stop::Converged));
    }
    let sample_basis = Basis::new(&sample.anim, opts.basis_tolerance, opts.seed);
    let b = start.min(sample.anim.num_vertices());
    log::info!(
        "pruning start: {b} bones clustered on a sample of {} vertices × {} frames (its \
         records' ERMS is the sample's)",
        sample.vertices.len(),
        sample.frames.len()
    );
    let s = best_of(&sample.anim, &sample_basis, b, opts, &mut relabel)?;
    let s = carry_over(anim, basis, &sample, &s, opts)?;
    log::info!(
        "pruning start: carried over to {} vertices × {} frames",
        anim.num_vertices(),
        anim.num_frames()
    );
    Ok((s, Stop::Converged))
}

/// `opts.restarts` runs of [`on`] (see the module) from clusterings of the seeds
/// [`restart_seeds`] derives, in parallel on the one `basis`; the model of least squared error
/// (the earlier run on a tie). Each run's records follow the previous run's.
fn best_of(
    anim: &Animation,
    basis: &Basis,
    start: usize,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Skinning> {
    let seeds = restart_seeds(opts.seed, opts.restarts);
    if seeds.len() == 1 {
        return Ok(on("", anim, basis, start, opts, record)?.0);
    }
    let runs: Vec<Result<(Skinning, f64, Vec<IterationRecord>)>> = seeds
        .par_iter()
        .enumerate()
        .map(|(j, &seed)| {
            let mut records = Vec::new();
            let label = format!("restart {}: ", j + 1);
            let run = FitOptions {
                seed,
                ..opts.clone()
            };
            let (s, e) = on(&label, anim, basis, start, &run, &mut |r| records.push(r))?;
            log::info!("{label}squared error {e:.6e} (seed {seed})");
            Ok((s, e, records))
        })
        .collect();
    let mut best: Option<(usize, Skinning, f64)> = None;
    for (j, run) in runs.into_iter().enumerate() {
        let (s, e, records) = run?;
        records.into_iter().for_each(&mut *record);
        if best.as_ref().is_none_or(|b| e < b.2) {
            best = Some((j, s, e));
        }
    }
    let (j, s, _) = best.expect("at least one restart");
    log::info!("restart {} goes on", j + 1);
    Ok(s)
}

/// The seeds of `restarts` runs: `seed` itself, then seeds mixed from it and the run's number
/// (SplitMix64's finaliser), so that two seeds' runs share no clustering.
pub fn restart_seeds(seed: u64, restarts: usize) -> Vec<u64> {
    (0..restarts.max(1) as u64)
        .map(|j| {
            if j == 0 {
                return seed;
            }
            let mut z = seed.wrapping_add(j.wrapping_mul(0x9e37_79b9_7f4a_7c15));
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        })
        .collect()
}

/// Cluster, prune, trade and split on `anim` (see the module), its stages logged after
/// `label`: the model and its squared error.
fn on(
    label: &str,
    anim: &Animation,
    basis: &Basis,
    start: usize,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<(Skinning, f64)> {
    let descent = descent_options(opts);
    let s = init::cluster(anim, start, opts.max_influences, opts.seed);
    let s = prune_to(label, anim, basis, s, opts, record)?;
    let first = reduced::solve(anim, basis, s, &descent, record)?;
    let (best, error) = pays::while_it_pays(
        label,
        "trade",
        first.skinning,
        first.sq_error,
        opts.trades,
        opts.trade_gain,
        &mut |best| {
            let grown = grow(anim, basis, best, opts.trade_bones, opts)?;
            let traded = prune_to(label, anim, basis, grown, opts, record)?;
            let traded = reduced::solve(anim, basis, traded, &descent, record)?;
            Ok(Some((traded.skinning, traded.sq_error)))
        },
    )?;
    pays::while_it_pays(
        label,
        "split",
        best,
        error,
        opts.splits,
        opts.trade_gain,
        &mut |best| split::attempt(label, anim, basis, best, &descent, record),
    )
}

/// The options of the stage's descents: the reduced method without relocation or swaps.
fn descent_options(opts: &FitOptions) -> FitOptions {
    FitOptions {
        relocations: 0,
        swap_stage: false,
        ..opts.clone()
    }
}

/// Descends and removes bones from `s`, half the excess a round, until `opts.bones` are left
/// (see the module); the weights are solved for the bones left, the bones are not. Each
/// round is logged after `label`.
fn prune_to(
    label: &str,
    anim: &Animation,
    basis: &Basis,
    mut s: Skinning,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Skinning> {
    let k = opts.max_influences;
    let descent = descent_options(opts);
    while s.num_bones > opts.bones {
        s = reduced::solve(anim, basis, s, &descent, record)?.skinning;
        let cost = weights::removal_costs(anim, basis, &s, k);
        let mut order: Vec<usize> = (0..s.num_bones).collect();
        order.sort_by(|&a, &b| cost[a].total_cmp(&cost[b]).then(a.cmp(&b)));
        let mut gone = order[..(s.num_bones - opts.bones).div_ceil(2)].to_vec();
        // from the highest index down, so that each removal leaves the others' numbers valid
        gone.sort_unstable_by(|a, b| b.cmp(a));
        log::info!(
            "{label}pruning: {} → {} bones (removed {gone:?}, the cheapest to lose)",
            s.num_bones,
            s.num_bones - gone.len()
        );
        for b in gone {
            s = without_bone(&s, b);
        }
        weights::update_reduced(anim, basis, &mut s, k, None, 0);
    }
    Ok(s)
}

/// `s` with `add` more bones, seeded at the vertices of largest error
/// ([`crate::linear::seed_bone`]; each seed's vertices then count as fitted, so the next bone
/// goes elsewhere), then the bones and weights solved once.
fn grow(
    anim: &Animation,
    basis: &Basis,
    s: &Skinning,
    add: usize,
    opts: &FitOptions,
) -> Result<Skinning> {
    let nb = s.num_bones;
    // the new bones start as copies of bone 0, to be fitted to their seeds
    let transforms = s
        .transforms
        .chunks_exact(nb)
        .flat_map(|frame| frame.iter().chain(std::iter::repeat_n(&frame[0], add)))
        .copied()
        .collect();
    let mut s = Skinning {
        num_bones: nb + add,
        transforms,
        weights: s.weights.clone(),
    };
    let mut err = crate::record::vertex_squared_errors(anim, &s);
    for b in nb..nb + add {
        crate::linear::seed_bone(anim, &mut s, b, &err);
        for (i, e) in err.iter_mut().enumerate() {
            if s.weights.vertex(i).any(|(c, w)| c == b && w > 0.0) {
                *e = 0.0;
            }
        }
    }
    reduced::bone_update(anim, basis, &mut s, opts.bone_model, 4 * reduced::SWEEPS)?;
    weights::update_reduced(anim, basis, &mut s, opts.max_influences, None, 0);
    Ok(s)
}

/// The model `s` fitted on `sample` carried over to the whole of `anim` (`basis` its basis):
/// each vertex takes the weights of the sample vertex nearest it at rest (a [`Grid`] search,
/// brute force's answer), each frame starts from the bones of the nearest sampled frame, then
/// the bones are solved for those weights and the weights for those bones.
fn carry_over(
    anim: &Animation,
    basis: &Basis,
    sample: &Sample,
    s: &Skinning,
    opts: &FitOptions,
) -> Result<Skinning> {
    let grid = Grid::new(&sample.anim.rest);
    let nearest: Vec<usize> = anim
        .rest
        .par_iter()
        .with_min_len(crate::CHUNK)
        .map(|v| grid.nearest(v))
        .collect();
    let mut w = Weights::zeros(anim.num_vertices(), s.weights.max_influences);
    let mut pairs = Vec::new();
    for (i, &j) in nearest.iter().enumerate() {
        pairs.clear();
        pairs.extend(s.weights.vertex(j).filter(|x| x.1 > 0.0));
        w.set_vertex(i, &pairs);
    }
    // sample frame q is frame `sample.frames[q]`: each frame takes the nearest one's bones
    let frames = &sample.frames;
    let transforms = (0..anim.num_frames())
        .flat_map(|p| {
            let q = frames.partition_point(|&f| f <= p).max(1) - 1;
            let q = match frames.get(q + 1) {
                Some(&next) if next - p < p - frames[q] => q + 1,
                _ => q,
            };
            s.frame_transforms(q).iter().copied()
        })
        .collect();
    let mut full = Skinning {
        num_bones: s.num_bones,
        transforms,
        weights: w,
    };
    reduced::bone_update(anim, basis, &mut full, opts.bone_model, 4 * reduced::SWEEPS)?;
    weights::update_reduced(anim, basis, &mut full, opts.max_influences, None, 0);
    Ok(full)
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
        if !crate::skinning::normalise(&mut pairs) {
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
    fn an_exact_rig_is_recovered_through_the_sample() {
        // 100 frames: the stage runs on every other one and carries its model over; the fit
        // still ends within 10⁻⁵ of the diagonal, with the stage's records and B bones
        for seed in [21, 22] {
            let (anim, _) = synthetic(seed, 1500, 12, 100, 3, false);
            let opts = FitOptions {
                bones: 12,
                max_influences: 3,
                ..FitOptions::default()
            };
            assert_eq!(start_bones(&anim, &opts), Some(16));
            let r = crate::fit(&anim, &opts, None, &|_| {}).unwrap();
            assert_eq!(r.skinning.num_bones, 12);
            assert_eq!(r.stops[0], (Phase::Prune, Stop::Converged));
            assert!(r.history.iter().any(|h| h.phase == Phase::Prune));
            let e = crate::metrics::measure_fit(&anim, &r.skinning)
                .metrics
                .erms_diag;
            assert!(e < 0.01, "seed {seed}: erms_diag {e}");
        }
    }

    #[test]
    fn the_trades_and_the_sample_are_the_options() {
        // 8 bones for a rig of 12 (no exact fit, so every descent iterates): `trades: 0` runs
        // no trade, so fewer descents of the stage, and a fit of B bones all the same; a sample
        // of every vertex and frame gives another fit than the default's
        let (anim, _) = synthetic(21, 1500, 12, 100, 3, false);
        let opts = FitOptions {
            bones: 8,
            max_influences: 3,
            ..FitOptions::default()
        };
        let run = |o: &FitOptions| {
            let r = crate::fit(&anim, o, None, &|_| {}).unwrap();
            assert_eq!(r.skinning.num_bones, 8);
            let e = crate::metrics::measure_fit(&anim, &r.skinning)
                .metrics
                .erms_diag;
            let stage = r.history.iter().filter(|h| h.phase == Phase::Prune).count();
            (r.skinning, stage, e)
        };
        let (default, traded, e) = run(&opts);
        let (_, untraded, e0) = run(&FitOptions {
            trades: 0,
            ..opts.clone()
        });
        assert!(
            untraded < traded,
            "{untraded} records without trades, {traded} with"
        );
        let (whole, _, e1) = run(&FitOptions {
            prune_sample_vertices: 1500,
            prune_sample_frames: 100,
            ..opts.clone()
        });
        assert_ne!(whole, default);
        for x in [e0, e1] {
            assert!(x < 1.5 * e, "erms_diag {x} against the default's {e}");
        }
    }

    #[test]
    fn carrying_over_from_every_other_frame_keeps_an_exact_model_exact() {
        // the true model fitted on the sample is carried over to all frames: the bones solved
        // for its weights are the true ones again
        let (anim, truth) = synthetic(9, 400, 5, 100, 2, false);
        let d = FitOptions::default();
        let sample = anim.sample(d.prune_sample_vertices, d.prune_sample_frames);
        assert_eq!(sample.frames.len(), 50);
        let on_sample = Skinning {
            num_bones: 5,
            transforms: sample
                .frames
                .iter()
                .flat_map(|&p| truth.frame_transforms(p).iter().copied())
                .collect(),
            weights: truth.weights.clone(),
        };
        let basis = Basis::new(&anim, 1e-9, 0);
        let opts = FitOptions {
            bones: 5,
            max_influences: 2,
            ..FitOptions::default()
        };
        let full = carry_over(&anim, &basis, &sample, &on_sample, &opts).unwrap();
        let e = crate::metrics::measure_fit(&anim, &full).metrics.erms_diag;
        assert!(e < 1e-4, "erms_diag {e}");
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

    #[test]
    fn restart_seeds_start_at_the_seed_and_share_none_between_seeds() {
        assert_eq!(restart_seeds(7, 1), vec![7]);
        let (a, b) = (restart_seeds(0, 8), restart_seeds(1, 8));
        assert_eq!((a[0], b[0]), (0, 1));
        let all: std::collections::BTreeSet<u64> = a.iter().chain(&b).copied().collect();
        assert_eq!(all.len(), 16, "{a:?} {b:?}");
    }

    #[test]
    fn restarts_keep_the_run_of_least_error() {
        // each of three restarts runs the whole stage from its own seed's clustering (their
        // records follow each other); the model kept is the run of least error, and one
        // restart is the plain stage bit for bit
        let (anim, _) = synthetic(31, 900, 8, 12, 3, false);
        let opts = FitOptions {
            bones: 8,
            max_influences: 3,
            restarts: 3,
            ..FitOptions::default()
        };
        let basis = Basis::new(&anim, opts.basis_tolerance, opts.seed);
        let start = start_bones(&anim, &opts).unwrap();
        let runs: Vec<(Skinning, f64)> = restart_seeds(opts.seed, 3)
            .into_iter()
            .map(|seed| {
                let run = FitOptions {
                    seed,
                    ..opts.clone()
                };
                on("", &anim, &basis, start, &run, &mut |_| {}).unwrap()
            })
            .collect();
        let errors: Vec<f64> = runs.iter().map(|r| r.1).collect();
        assert!(
            errors[1] != errors[0] || errors[2] != errors[0],
            "{errors:?}"
        );
        let least = (0..3)
            .min_by(|&a, &b| errors[a].total_cmp(&errors[b]))
            .unwrap();
        let (mut records, mut single) = (0, 0);
        let best = best_of(&anim, &basis, start, &opts, &mut |_| records += 1).unwrap();
        assert_eq!(best, runs[least].0, "{errors:?}");
        let one = FitOptions {
            restarts: 1,
            ..opts
        };
        let plain = best_of(&anim, &basis, start, &one, &mut |_| single += 1).unwrap();
        assert_eq!(plain, runs[0].0);
        assert!(records > 2 * single, "{records} records against {single}");
    }
}
