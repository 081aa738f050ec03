//! The whole fit: initialise, then run the chosen method(s).

use crate::animation::Animation;
use crate::basis::Basis;
use crate::error::{Error, Result};
use crate::options::{BoneModel, FitOptions, Init, LbfgsOptions, Method};
pub use crate::record::{
    record, squared_error, vertex_squared_errors, IterationRecord, Phase, Stop,
};
use crate::skinning::Skinning;
use crate::{init, lbfgs, linear, prune, reduced};
use std::sync::OnceLock;

/// A fitted model and how the solvers got there.
#[derive(Debug, Clone)]
pub struct FitResult {
    pub skinning: Skinning,
    /// One record per iteration, in order.
    pub history: Vec<IterationRecord>,
    /// How each phase that ran stopped, in order.
    pub stops: Vec<(Phase, Stop)>,
}

/// Fits an LBS model to `anim`, in stages:
///
/// 1. the start: `opts.init` ([`init`]); for the reduced method from clustering, the pruning
///    start ([`prune`]: more bones clustered on a sample, the cheapest removed half the excess
///    a round down to B, then trades of bones and, with `opts.splits`, splits ([`crate::split`]); the
///    final descent then runs no relocation);
/// 2. the method ([`fit_shared`]): the reduced alternation with its relocation and swap stage
///    ([`reduced`]), handing over to the linear method at the basis' floor; or the linear
///    method; then L-BFGS for `both` and `lbfgs` ([`lbfgs`]).
///
/// `given` is the input's own rig (a skinned model's joints and weights), required by
/// [`Init::GivenBones`] and [`Init::GivenWeights`]. `observe` sees every iteration as it ends.
pub fn fit(
    anim: &Animation,
    opts: &FitOptions,
    given: Option<&Skinning>,
    observe: &(dyn Fn(&IterationRecord) + Sync),
) -> Result<FitResult> {
    fit_with(anim, opts, given, &Shared::default(), observe)
}

/// [`fit`] with the shared work of `shared` (the result is the same).
pub fn fit_with(
    anim: &Animation,
    opts: &FitOptions,
    given: Option<&Skinning>,
    shared: &Shared,
    observe: &(dyn Fn(&IterationRecord) + Sync),
) -> Result<FitResult> {
    let opts = &opts.clamped_to_rig(given);
    check_options(anim, opts, given)?;
    let Some(bones) = prune::start_bones(anim, opts) else {
        let start = init::initialise(anim, opts, given)?;
        return fit_shared(anim, opts, start, shared, observe);
    };
    let mut history = Vec::new();
    let basis = shared.basis(anim, opts)?;
    let (start, stop) = prune::solve(anim, basis, bones, opts, &mut |r| {
        observe(&r);
        history.push(r);
    })?;
    // the pruning start's trades take the place of the final descent's relocation
    let last = FitOptions {
        relocations: 0,
        ..opts.clone()
    };
    let mut rest = fit_shared(anim, &last, start, shared, observe)?;
    history.append(&mut rest.history);
    rest.history = history;
    rest.stops.insert(0, (Phase::Prune, stop));
    Ok(rest)
}

/// The plain start of a fit of B bones: the options checked against `anim` (and `given`),
/// then `opts.init`, without the pruning start ([`crate::search`]'s quick fits start here).
pub fn start(anim: &Animation, opts: &FitOptions, given: Option<&Skinning>) -> Result<Skinning> {
    start_clamped(anim, &opts.clamped_to_rig(given), given)
}

/// [`start`] with options already [`FitOptions::clamped_to_rig`].
fn start_clamped(
    anim: &Animation,
    opts: &FitOptions,
    given: Option<&Skinning>,
) -> Result<Skinning> {
    check_options(anim, opts, given)?;
    init::initialise(anim, opts, given)
}

/// Runs `opts.method` from the model `start` (B and K as `start` has them; `opts.bones` and
/// `opts.init` are not used): a warm start, as [`crate::search`] uses when it grows bones.
pub fn fit_from(
    anim: &Animation,
    opts: &FitOptions,
    start: Skinning,
    observe: &(dyn Fn(&IterationRecord) + Sync),
) -> Result<FitResult> {
    fit_shared(anim, opts, start, &Shared::default(), observe)
}

/// What fits of one animation share whatever their B: the reduced method's trajectory basis,
/// which depends only on the animation, `basis_tolerance` and `seed` ([`crate::basis`]). Made
/// on first use; a search ([`crate::search`]) keeps one for all its fits.
#[derive(Debug, Default)]
pub struct Shared {
    basis: OnceLock<(f64, u64, Basis)>,
}

impl Shared {
    /// The basis of `anim` for `opts` (made now if this is the first use). Every use of one
    /// `Shared` must be on the same animation with the same `basis_tolerance` and `seed`: a
    /// use with other basis options is an [`Error::InvalidOption`].
    pub fn basis(&self, anim: &Animation, opts: &FitOptions) -> Result<&Basis> {
        let (tol, seed, basis) = self.basis.get_or_init(|| {
            (
                opts.basis_tolerance,
                opts.seed,
                Basis::new(anim, opts.basis_tolerance, opts.seed),
            )
        });
        if *tol != opts.basis_tolerance || *seed != opts.seed {
            return Err(Error::InvalidOption {
                name: "basis-tolerance",
                reason: format!(
                    "a shared basis made with tolerance {tol} and seed {seed} reused with \
                     tolerance {} and seed {}",
                    opts.basis_tolerance, opts.seed
                ),
            });
        }
        Ok(basis)
    }
}

/// [`fit_from`] with the shared work of `shared` (the result is the same: `shared` only saves
/// making it again).
pub fn fit_shared(
    anim: &Animation,
    opts: &FitOptions,
    start: Skinning,
    shared: &Shared,
    observe: &(dyn Fn(&IterationRecord) + Sync),
) -> Result<FitResult> {
    let mut history = Vec::new();
    let mut record = |r: IterationRecord| {
        observe(&r);
        history.push(r);
    };
    let smooths = linear::smooths(anim, opts);
    let run_lbfgs = match opts.method {
        Method::Linear | Method::Reduced => false,
        Method::Lbfgs => true,
        // L-BFGS has no smoothness term and would undo it: when smoothing, linear alone
        Method::Both => !smooths,
    };
    let mut stops = Vec::new();
    let mut skinning = start;
    if opts.method == Method::Reduced && !smooths {
        let basis = shared.basis(anim, opts)?;
        let out = reduced::solve(anim, basis, skinning, opts, &mut record)?;
        stops.push((Phase::Reduced, out.stop));
        skinning = out.skinning;
        // at the basis' floor (a near-exact LBS input, e.g. a skinned model re-fitted) the rest
        // of the way is the linear method's, against the frames themselves, to its own test
        if out.at_basis_floor {
            log::info!(
                "reduced: at the basis' floor; the linear method goes on against the frames"
            );
            let (s, stop) = linear::solve(anim, skinning, opts, &mut record)?;
            stops.push((Phase::Linear, stop));
            skinning = s;
        }
    } else if opts.method != Method::Lbfgs {
        let (s, stop) = linear::solve(anim, skinning, opts, &mut record)?;
        stops.push((Phase::Linear, stop));
        skinning = s;
    }
    if run_lbfgs {
        let (s, stop) = lbfgs::solve(anim, skinning, opts, &mut record)?;
        stops.push((Phase::Lbfgs, stop));
        skinning = s;
    }
    Ok(FitResult {
        skinning,
        history,
        stops,
    })
}

/// Bytes a fit of `vertices` × `frames` holds at its peak, from its sizes, to refuse a job
/// before it allocates: the input frames (f32), the per-frame bone transforms (f64, 12
/// numbers a bone, two copies), the solvers' per-vertex state (about 64 bytes a vertex and
/// bone for Gram matrices and weights) and, for L-BFGS, its history: 2·m vectors of the
/// N·K + 6·P·B parameters (12 for affine bones), plus 4 more (x, ∇f, the search direction,
/// the best model); for the reduced method, its trajectory basis: U (3P × r) and C (N × r) in
/// f64, twice each while they are built, with r = min(3P, N, 8B + 16) (exact LBS has rank at
/// most 4B; the basis grows 16 columns at a time).
pub fn estimated_bytes(vertices: usize, frames: usize, opts: &FitOptions) -> u64 {
    let (n, p, b, k) = (
        vertices as u64,
        frames as u64,
        opts.bones as u64,
        opts.max_influences as u64,
    );
    let input = n * p * 12;
    let bones = p * b * 96 * 2;
    let per_vertex = n * (b * 64 + k * 16 + 64);
    let extra = match opts.method {
        Method::Linear => 0,
        Method::Reduced => {
            let rank = (3 * p).min(n).min(8 * b + 16);
            16 * rank * (3 * p + n)
        }
        Method::Lbfgs | Method::Both => {
            let dof = match opts.bone_model {
                BoneModel::Rigid => 6,
                BoneModel::Affine => 12,
            };
            (2 * opts.lbfgs.memory as u64 + 4) * (n * k + p * b * dof) * 8
        }
    };
    input + bones + per_vertex + extra
}

/// Rejects options that cannot work on this animation, naming the option.
fn check_options(anim: &Animation, opts: &FitOptions, given: Option<&Skinning>) -> Result<()> {
    let n = anim.num_vertices();
    let bad = |name, reason: String| Err(Error::InvalidOption { name, reason });
    let bones = match (opts.init, given) {
        (Init::GivenBones | Init::GivenWeights, None) => {
            return Err(Error::NoRig { init: opts.init })
        }
        (Init::GivenBones | Init::GivenWeights, Some(g)) => g.num_bones,
        _ => opts.bones,
    };
    if let Err(why) = FitOptions::BONES_RANGE.check(bones) {
        return bad("bones", why);
    }
    if bones > n {
        return bad(
            "bones",
            format!("{bones} bones for {n} vertices: at most one bone per vertex"),
        );
    }
    if let Err(why) = FitOptions::MAX_INFLUENCES_RANGE.check(opts.max_influences) {
        return bad("max_influences", why);
    }
    if let Err(why) = FitOptions::RELOCATIONS_RANGE.check(opts.relocations) {
        return bad("relocations", why);
    }
    for (name, range, n) in [
        ("patience", FitOptions::PATIENCE_RANGE, opts.patience),
        (
            "prune_sample_vertices",
            FitOptions::PRUNE_SAMPLE_RANGE,
            opts.prune_sample_vertices,
        ),
        (
            "prune_sample_frames",
            FitOptions::PRUNE_SAMPLE_RANGE,
            opts.prune_sample_frames,
        ),
        ("trades", FitOptions::TRADES_RANGE, opts.trades),
        ("splits", FitOptions::SPLITS_RANGE, opts.splits),
        ("restarts", FitOptions::RESTARTS_RANGE, opts.restarts),
        (
            "trade_bones",
            FitOptions::TRADE_BONES_RANGE,
            opts.trade_bones,
        ),
    ] {
        if let Err(why) = range.check(n) {
            return bad(name, why);
        }
    }
    if opts.max_influences > bones {
        return bad(
            "max_influences",
            format!("{} influences but only {bones} bones", opts.max_influences),
        );
    }
    for (name, range, x) in [
        ("tolerance", FitOptions::TOLERANCE_RANGE, opts.tolerance),
        (
            "reduced_tolerance",
            FitOptions::REDUCED_TOLERANCE_RANGE,
            opts.reduced_tolerance,
        ),
        (
            "basis_tolerance",
            FitOptions::BASIS_TOLERANCE_RANGE,
            opts.basis_tolerance,
        ),
        ("lbfgs.ftol", LbfgsOptions::FTOL_RANGE, opts.lbfgs.ftol),
        (
            "lbfgs.lambda",
            LbfgsOptions::LAMBDA_RANGE,
            opts.lbfgs.lambda,
        ),
        ("smooth", FitOptions::SMOOTH_RANGE, opts.smooth),
        ("prune", FitOptions::PRUNE_RANGE, opts.prune),
        ("trade_gain", FitOptions::TRADE_GAIN_RANGE, opts.trade_gain),
    ] {
        if let Err(why) = range.check(x) {
            return bad(name, format!("{x} {why}"));
        }
    }
    if let Some(g) = given {
        if g.weights.num_vertices() != n || g.num_frames() != anim.num_frames() {
            return Err(Error::MissingRig(format!(
                "the given rig has {} vertices and {} frames, the animation {n} and {}",
                g.weights.num_vertices(),
                g.num_frames(),
                anim.num_frames()
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bones::tests::synthetic;

    #[test]
    fn a_shared_basis_gives_the_fits_of_independent_runs() {
        // one `Shared` for fits of several B, in any order: each is the plain fit at its B
        let (anim, _) = synthetic(7, 600, 5, 12, 2, false);
        let shared = Shared::default();
        for b in [2, 5, 3] {
            let opts = FitOptions {
                bones: b,
                max_influences: 2,
                prune: 0.0,
                ..FitOptions::default()
            };
            let plain = fit(&anim, &opts, None, &|_| {}).unwrap();
            let from = start(&anim, &opts, None).unwrap();
            let s = fit_shared(&anim, &opts, from, &shared, &|_| {}).unwrap();
            assert_eq!(plain.skinning, s.skinning, "B {b}");
            assert_eq!(plain.history, s.history, "B {b}");
        }
    }
}
