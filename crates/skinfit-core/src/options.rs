//! Solver parameters: one plain struct, shared by the library and the command line, and the
//! range of each numeric option, written once here: [`crate::fit`] checks library callers
//! against it and the command line's parsers call it.

use crate::skinning::{Skinning, MAX_INFLUENCES};

/// How the first bones and weights are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Init {
    /// Cluster the vertex trajectories into exactly B rigid parts (seeded, deterministic).
    #[default]
    Auto,
    /// Random K-sparse weights (seeded), as in the original study; bones are then solved.
    RandomWeights,
    /// The input's own bones (a skinned model's joints); weights are solved.
    GivenBones,
    /// The input's own weights; bones are solved.
    GivenWeights,
}

/// What a bone transform may be.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BoneModel {
    /// Rotation + translation: exactly writable as glTF joint TRS.
    #[default]
    Rigid,
    /// Any 3×4 affine map; the written file gets the closest TRS.
    Affine,
}

/// Which solver runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// Alternating least squares: bones for fixed weights, then weights for fixed bones.
    Linear,
    /// L-BFGS on weights and bones together, from the initialisation.
    Lbfgs,
    /// Linear to convergence, then L-BFGS to refine (lower error than linear on
    /// horse-gallop and dembones-bone, see docs/methods.md). With weight smoothness
    /// (`smooth` > 0) the L-BFGS phase is skipped: it has no smoothness term.
    Both,
    /// Alternating least squares against a reduced trajectory basis, to convergence (the
    /// default: see [`crate::reduced`]). With weight smoothness the linear method runs instead.
    #[default]
    Reduced,
}

/// Parameters of the non-linear (L-BFGS) method.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LbfgsOptions {
    /// Stop when (fᵏ − fᵏ⁺¹)/max(|fᵏ|, |fᵏ⁺¹|, 1) ≤ ftol.
    pub ftol: f64,
    /// λ, the weight of the affinity penalty λ Σᵢ (Σ_b ŵ_ib − 1)² on the raw weights ŵ = u²
    /// (default 100). The blend uses ŵ/Σŵ, so Σw = 1 whatever λ; the penalty only fixes the
    /// free scale of ŵ and does not move the optimum (any λ > 0 gives the same fit; λ = 0
    /// leaves that direction flat, which the preconditioner bounds).
    pub lambda: f64,
    /// Iteration cap.
    pub max_iterations: u64,
    /// Number of correction pairs L-BFGS keeps.
    pub memory: usize,
}

impl LbfgsOptions {
    /// The values of `ftol`.
    pub const FTOL_RANGE: RealRange = RealRange::Positive;
    /// The values of `lambda`.
    pub const LAMBDA_RANGE: RealRange = RealRange::NonNegative;
}

impl Default for LbfgsOptions {
    fn default() -> Self {
        Self {
            ftol: 1e-9,
            lambda: 100.0,
            max_iterations: 300,
            memory: 10,
        }
    }
}

/// Everything [`crate::fit`] needs to know besides the animation.
#[derive(Debug, Clone, PartialEq)]
pub struct FitOptions {
    /// B, the number of bones (default 16).
    pub bones: usize,
    /// K, the most bones that influence one vertex (default 4: what most engines read).
    pub max_influences: usize,
    /// Initialisation (default: clustering).
    pub init: Init,
    /// Rigid or affine bones (default rigid).
    pub bone_model: BoneModel,
    /// Solver (default reduced).
    pub method: Method,
    /// Most linear (ALS) iterations (default 30).
    pub iterations: usize,
    /// The linear method stops when the relative decrease of the squared error over one
    /// iteration stays below this for `patience` iterations in a row (default 1e-4).
    pub tolerance: f64,
    /// See `tolerance` (default 1).
    pub patience: usize,
    /// The reduced method stops when its error fell by less than this per iteration (relative,
    /// on average over [`crate::reduced::WINDOW`] iterations; default 1e-2).
    pub reduced_tolerance: f64,
    /// The reduced method's basis leaves out at most this share of the motion,
    /// ‖V − UC‖ ≤ ε ‖V − V̄‖ (default 1e-4; see [`crate::basis`]).
    pub basis_tolerance: f64,
    /// Whether the reduced method ends a converged run with its swap stage (default true; see
    /// [`crate::reduced`]). A fit that seeds a skeleton leaves it out
    /// ([`crate::skeleton::seed_options`], which says why).
    pub swap_stage: bool,
    /// Bone relocations the reduced method tries once it has converged (default 1; 0 = none):
    /// each moves the most redundant bone to where the error is largest, converges again and
    /// keeps the better fixed point (see [`crate::reduced`], [`crate::relocation`]). A fit that
    /// seeds a skeleton leaves it out ([`crate::skeleton::seed_options`]).
    pub relocations: usize,
    /// The pruning start ([`crate::prune`]): the reduced method from clustering first clusters
    /// ⌈(1 + prune)·B⌉ bones, then removes the cheapest one at a time until B are left
    /// (default 0.3; 0 = off: cluster B bones).
    pub prune: f64,
    /// Seed of every random choice (default 0).
    pub seed: u64,
    /// Weight smoothness: λ of a Laplacian term over mesh neighbours, 0 = off (default).
    pub smooth: f64,
    /// Parameters of the L-BFGS method.
    pub lbfgs: LbfgsOptions,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            bones: 16,
            max_influences: 4,
            init: Init::Auto,
            bone_model: BoneModel::Rigid,
            method: Method::Reduced,
            iterations: 30,
            tolerance: 1e-4,
            patience: 1,
            reduced_tolerance: 1e-2,
            basis_tolerance: 1e-4,
            swap_stage: true,
            relocations: 1,
            prune: 0.3,
            seed: 0,
            smooth: 0.0,
            lbfgs: LbfgsOptions::default(),
        }
    }
}

impl FitOptions {
    /// The values of `bones` (and of the number of bones of a given rig).
    pub const BONES_RANGE: CountRange = CountRange { min: 1, max: None };
    /// The values of `max_influences`.
    pub const MAX_INFLUENCES_RANGE: CountRange = CountRange {
        min: 1,
        max: Some(MAX_INFLUENCES),
    };
    /// The values of `tolerance`.
    pub const TOLERANCE_RANGE: RealRange = RealRange::Positive;
    /// The values of `reduced_tolerance`.
    pub const REDUCED_TOLERANCE_RANGE: RealRange = RealRange::Positive;
    /// The values of `basis_tolerance`.
    pub const BASIS_TOLERANCE_RANGE: RealRange = RealRange::NonNegative;
    /// The values of `prune` (besides the bound [`crate::prune::MAX_SHARE`]).
    pub const PRUNE_RANGE: RealRange = RealRange::NonNegative;
    /// The values of `smooth`.
    pub const SMOOTH_RANGE: RealRange = RealRange::NonNegative;
    /// The values of `relocations` (each costs about one more descent).
    pub const RELOCATIONS_RANGE: CountRange = CountRange {
        min: 0,
        max: Some(16),
    };

    /// The options a fit on the rig `given` runs with: with [`Init::GivenBones`] or
    /// [`Init::GivenWeights`] the rig fixes B, so K is at most the rig's joints (the caller
    /// chose K for a B it did not choose). Otherwise the options as they are.
    pub fn clamped_to_rig(&self, given: Option<&Skinning>) -> FitOptions {
        let mut o = self.clone();
        if let (Init::GivenBones | Init::GivenWeights, Some(r)) = (o.init, given) {
            o.max_influences = o.max_influences.min(r.num_bones);
        }
        o
    }
}

/// The whole numbers an option may take: `min..=max`, or `min..` when `max` is `None`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CountRange {
    pub min: usize,
    pub max: Option<usize>,
}

impl CountRange {
    /// Why `n` is outside the range ("must be at least 1", "9 is not in 1..=8"), if it is.
    pub fn check(self, n: usize) -> std::result::Result<(), String> {
        match self.max {
            Some(max) if !(self.min..=max).contains(&n) => {
                Err(format!("{n} is not in {}..={max}", self.min))
            }
            None if n < self.min => Err(format!("must be at least {}", self.min)),
            _ => Ok(()),
        }
    }
}

/// The real numbers an option may take; never NaN or infinite.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RealRange {
    /// x > 0.
    Positive,
    /// x ≥ 0.
    NonNegative,
}

impl RealRange {
    /// Why `x` is outside the range ("must be a positive number"), if it is.
    pub fn check(self, x: f64) -> std::result::Result<(), String> {
        let (inside, what) = match self {
            RealRange::Positive => (x > 0.0, "positive"),
            RealRange::NonNegative => (x >= 0.0, "non-negative"),
        };
        if x.is_finite() && inside {
            Ok(())
        } else {
            Err(format!("must be a {what} number"))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_accept_their_values_and_say_why_not() {
        let k = FitOptions::MAX_INFLUENCES_RANGE;
        assert!(k.check(1).is_ok() && k.check(MAX_INFLUENCES).is_ok());
        assert_eq!(k.check(0).unwrap_err(), "0 is not in 1..=8");
        assert_eq!(k.check(9).unwrap_err(), "9 is not in 1..=8");
        assert_eq!(
            FitOptions::BONES_RANGE.check(0).unwrap_err(),
            "must be at least 1"
        );
        assert!(FitOptions::BONES_RANGE.check(usize::MAX).is_ok());
        let (pos, nonneg) = (RealRange::Positive, RealRange::NonNegative);
        assert!(pos.check(1e-300).is_ok() && nonneg.check(0.0).is_ok());
        assert_eq!(pos.check(0.0).unwrap_err(), "must be a positive number");
        assert_eq!(
            nonneg.check(-1.0).unwrap_err(),
            "must be a non-negative number"
        );
        for bad in [f64::NAN, f64::INFINITY] {
            assert!(pos.check(bad).is_err() && nonneg.check(bad).is_err());
        }
    }
}
