//! The rig's start: which free fit the constrained re-fit grows from.
//!
//! The free fit's later stages (the pruning start, relocation, the swap stage) choose bones
//! for free transforms; a rig wants bones that turn about joints. Neither start wins on every
//! input: at seed 0 the default fit's rig reaches E_RMS_r 0.047 on CesiumMan (B 19), where the
//! plain fixed point ([`seed_options`]: no pruning, relocation or swaps) misses some of the
//! model's own bones and its rig reaches 0.44, while on horse-gallop (B 20) the plain start's
//! rig is the better one, 2.23 against 2.47. Both are cheap next to the re-fit, so both run:
//! each gets its own skeleton ([`super::find`]) and `race_iterations` ([`RefitOptions`])
//! iterations of the alternation, and the one with the lower error goes on. The order in
//! which a rig's starts rank after a few iterations is the order they end in (horse-gallop,
//! seeds 0–4: the same ranking after 20 iterations as after 200 and L-BFGS).
//!
//! The race and the winner's descent run on a strided sample of `sample_vertices` vertices
//! and every frame (a rotation per frame is what the rig solves), to a test `sample_tolerance`
//! times finer; then every vertex's weights are solved for the sample's bones and the re-fit
//! goes on on the whole mesh to its own test. On horse-gallop (B 20, seed 0, before L-BFGS on
//! the rig) that is E_RMS_r 2.222 in 6.7 s against 2.257 in 8–11 s on the whole mesh
//! throughout (5 whole-mesh iterations at the end instead of 84); on horse-collapse 4.126
//! against 3.919 (the melt's long tail, which the sample's fixed point cuts short), in half
//! the time.

use super::refit::{self, Anchor, RefitOptions, Refitted};
use super::topology;
use super::Skeleton;
use crate::animation::{strided, Animation};
use crate::error::Result;
use crate::fit;
use crate::options::{FitOptions, Method};
use crate::record::{IterationRecord, Phase, Stop};
use crate::skinning::{Skinning, Weights};
use crate::weights;
use std::borrow::Cow;

/// `s` on the vertices `kept` only (its transforms, their weights).
fn restricted(s: &Skinning, kept: &[usize]) -> Skinning {
    let mut weights = Weights::zeros(kept.len(), s.weights.max_influences);
    for (j, &i) in kept.iter().enumerate() {
        let pairs: Vec<(usize, f64)> = s.weights.vertex(i).collect();
        weights.set_vertex(j, &pairs);
    }
    Skinning {
        weights,
        ..s.clone()
    }
}

/// `refit`'s iterations split at the race: each start's (`race_iterations`, at most
/// `iterations`) and the winner's, the iterations left (the sample's descent and the whole
/// mesh's each get them).
fn split(refit: &RefitOptions) -> (RefitOptions, RefitOptions) {
    let race = refit.race_iterations.min(refit.iterations);
    let with = |iterations| RefitOptions {
        iterations,
        ..*refit
    };
    (with(race), with(refit.iterations - race))
}

/// The options of the second start, the alternation's plain fixed point: `fit` without the
/// reduced method's swap stage, relocation and pruning start.
pub fn seed_options(fit: &FitOptions) -> FitOptions {
    FitOptions {
        swap_stage: false,
        relocations: 0,
        prune: 0.0,
        ..fit.clone()
    }
}

/// The rig of `anim` grown from the better of two starts: `free` (the fit of `opts`, as the
/// caller made it: a plain fit or a search's) and the plain fixed point of the same B (made
/// here, with `given` for a given-* start; for a method other than the reduced one, which
/// has none of the stages it leaves out, `free` alone). `record` sees every iteration: the plain fit's
/// and the race's as [`Phase::SkeletonStart`] (whose stop is the race's fixed
/// [`Stop::IterationCap`]). Then as [`refit::solve`].
pub fn rig(
    anim: &Animation,
    free: Skinning,
    opts: &FitOptions,
    given: Option<&Skinning>,
    refit: &RefitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Refitted> {
    refit.check()?;
    let plain_opts = FitOptions {
        bones: free.num_bones,
        ..seed_options(opts)
    };
    // the starts' records are the race's (the plain fit's own phases would count twice)
    let mut start_record = |r: IterationRecord| {
        record(IterationRecord {
            phase: Phase::SkeletonStart,
            ..r
        })
    };
    let mut starts = vec![free];
    // the three stages it leaves out are the reduced method's: for another method it would be
    // the free fit again
    if opts.method == Method::Reduced {
        let plain = fit::fit(anim, &plain_opts, given, &|_| {})?;
        plain.history.into_iter().for_each(&mut start_record);
        starts.push(plain.skinning);
    }
    // the race and the descent run on a vertex sample (every frame: the rotations are per
    // frame), then the whole mesh takes its weights for those bones and goes on; a sample of
    // every vertex is the mesh itself, borrowed (the alternation reads no triangles or clips)
    let vertices = strided(anim.num_vertices(), refit.sample_vertices);
    let whole = vertices.len() == anim.num_vertices();
    let sample: Cow<Animation> = if whole {
        Cow::Borrowed(anim)
    } else {
        Cow::Owned(anim.sample(refit.sample_vertices, anim.num_frames()).anim)
    };
    let (short, rest) = split(refit);
    let mut best: Option<(f64, Skinning, Skeleton, Anchor, Skinning, &str)> = None;
    let names = ["the free fit's", "the plain fixed point's"];
    for (start, name) in starts.into_iter().zip(names) {
        let (skeleton, balls) = topology::find_with_balls(anim, &start);
        let anchor = Anchor::with_balls(&start, &skeleton, balls);
        let sub = restricted(&start, &vertices);
        let (s, sk, e, _) = refit::alternate(
            &sample,
            sub,
            &skeleton,
            &anchor,
            opts,
            &short,
            &mut start_record,
        )?;
        log::info!(
            "rig race: {name} rig, squared error {e:.6e} after {} iterations",
            short.iterations
        );
        if best.as_ref().is_none_or(|b| e < b.0) {
            best = Some((e, s, sk, anchor, start, name));
        }
    }
    let (_, s, sk, anchor, start, winner) = best.expect("a start ran");
    log::info!("rig race: {winner} rig goes on");
    let (s, sk) = if whole {
        (s, sk)
    } else {
        let fine = RefitOptions {
            tolerance: rest.tolerance * refit.sample_tolerance,
            ..rest
        };
        let (on_sample, sk, _, _) =
            refit::alternate(&sample, s, &sk, &anchor, opts, &fine, &mut start_record)?;
        let mut s = Skinning {
            transforms: on_sample.transforms,
            ..start
        };
        weights::update_with_swaps(anim, &mut s, opts.max_influences);
        (s, sk)
    };
    let (s, sk, mut stops) = refit::solve_from(anim, s, sk, anchor, opts, &rest, record)?;
    stops.insert(0, (Phase::SkeletonStart, Stop::IterationCap));
    Ok((s, sk, stops))
}
