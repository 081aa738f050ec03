//! The whole fit: initialise, then run the chosen method(s).

use crate::animation::Animation;
use crate::basis::Basis;
use crate::error::{Error, Result};
use crate::options::{BoneModel, FitOptions, Init, LbfgsOptions, Method};
use crate::skinning::Skinning;
use crate::{init, lbfgs, linear, reduced};
use std::sync::OnceLock;

/// Which solver produced an iteration record.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Linear,
    Lbfgs,
    /// The constrained re-fit under a joint hierarchy ([`crate::skeleton::solve`]).
    Skeleton,
    /// L-BFGS on the rig after it ([`crate::skeleton::rig`]).
    SkeletonLbfgs,
    /// The alternation against a reduced trajectory basis ([`crate::reduced`]).
    Reduced,
}

/// The state after one solver iteration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationRecord {
    pub phase: Phase,
    /// Iteration number within its phase (0 = the starting point).
    pub iteration: usize,
    /// Σ_p Σ_i ‖v'ᵢᵖ − vᵢᵖ‖², the squared reconstruction error.
    pub sq_error: f64,
    /// ERMS = 100·√(sq_error / 3NP).
    pub erms: f64,
    /// L-BFGS iterations: the objective f (the squared error plus the λ penalty).
    pub objective: Option<f64>,
    /// The relative decrease the phase's stopping test looks at: linear (Eᵏ⁻¹ − Eᵏ)/Eᵏ⁻¹,
    /// L-BFGS (fᵏ⁻¹ − fᵏ)/max(|fᵏ⁻¹|, |fᵏ|, 1) (for a slot swap, of the squared error). None
    /// for a phase's starting point.
    pub decrease: Option<f64>,
}

/// Why a solver phase stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    /// By its own test: linear, the relative decrease below `tolerance` for `patience`
    /// iterations (or the error at [`crate::linear::RMS_FLOOR`]); L-BFGS, the ftol test of a
    /// round followed by a swap that gains no more than ftol (or a vanishing gradient);
    /// reduced, see [`crate::reduced`].
    Converged,
    /// At the iteration cap (`iterations`, `lbfgs.max_iterations`).
    IterationCap,
    /// L-BFGS only: the line search found no lower point, even after restarts.
    NoProgress,
}

/// A fitted model and how the solvers got there.
#[derive(Debug, Clone)]
pub struct FitResult {
    pub skinning: Skinning,
    /// One record per iteration, in order.
    pub history: Vec<IterationRecord>,
    /// How each phase that ran stopped, in order.
    pub stops: Vec<(Phase, Stop)>,
}

/// Fits an LBS model to `anim`.
///
/// `given` is the input's own rig (a skinned model's joints and weights), required by
/// [`Init::GivenBones`] and [`Init::GivenWeights`]. `observe` sees every iteration as it ends.
pub fn fit(
    anim: &Animation,
    opts: &FitOptions,
    given: Option<&Skinning>,
    observe: &(dyn Fn(&IterationRecord) + Sync),
) -> Result<FitResult> {
    let opts = &opts.clamped_to_rig(given);
    let start = start_clamped(anim, opts, given)?;
    fit_from(anim, opts, start, observe)
}

/// The model [`fit`] starts from: the options checked against `anim` (and `given`), then
/// `opts.init`. [`fit`] is this, then [`fit_from`] (with the options [`FitOptions::clamped_to_rig`]).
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
    if let Err(why) = FitOptions::PATIENCE_RANGE.check(opts.patience) {
        return bad("patience", why);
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

/// Σ_p Σ_i ‖v'ᵢᵖ − vᵢᵖ‖² of `s` against `anim`, in parallel and independent of thread count.
pub fn squared_error(anim: &Animation, s: &Skinning) -> f64 {
    use rayon::prelude::*;
    let n = anim.num_vertices();
    let partial: Vec<f64> = (0..anim.num_frames())
        .into_par_iter()
        .map(|p| (0..n).map(|i| point_error(anim, s, p, i)).sum::<f64>())
        .collect();
    partial.iter().sum()
}

/// Per vertex, Σ_p ‖v'ᵢᵖ − vᵢᵖ‖² of `s` against `anim` (in parallel, independent of thread count).
pub fn vertex_squared_errors(anim: &Animation, s: &Skinning) -> Vec<f64> {
    use rayon::prelude::*;
    (0..anim.num_vertices())
        .into_par_iter()
        .with_min_len(crate::CHUNK)
        .map(|i| {
            (0..anim.num_frames())
                .map(|p| point_error(anim, s, p, i))
                .sum()
        })
        .collect()
}

/// ‖v'ᵢᵖ − vᵢᵖ‖², the squared error of vertex i in frame p (the term both sums above add up,
/// each in its own order).
fn point_error(anim: &Animation, s: &Skinning, p: usize, i: usize) -> f64 {
    (s.deform_vertex(p, i, &anim.rest[i]) - anim.position(p, i)).norm_squared()
}

/// A record for the state `s` reached at `iteration` of `phase`.
pub fn record(anim: &Animation, s: &Skinning, phase: Phase, iteration: usize) -> IterationRecord {
    IterationRecord::new(anim, squared_error(anim, s), phase, iteration)
}

impl IterationRecord {
    /// The record of a state whose squared error on `anim` is `sq_error`.
    pub fn new(anim: &Animation, sq_error: f64, phase: Phase, iteration: usize) -> Self {
        let count = (3 * anim.num_vertices() * anim.num_frames()) as f64;
        Self {
            phase,
            iteration,
            sq_error,
            erms: 100.0 * (sq_error / count).sqrt(),
            objective: None,
            decrease: None,
        }
    }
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
