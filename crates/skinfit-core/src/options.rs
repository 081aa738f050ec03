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
    /// The values of `ftol` (a relative decrease: 1 or more would stop at the first step).
    pub const FTOL_RANGE: RealRange = RealRange::OpenUnit;
    /// The values of `max_iterations` (0 = no L-BFGS step).
    pub const MAX_ITERATIONS_RANGE: CountRange = CountRange { min: 0, max: None };
    /// The values of `lambda`.
    pub const LAMBDA_RANGE: RealRange = RealRange::NonNegative;
}

impl Init {
    /// The name of this initialisation as the command line spells it (`given-bones`): what
    /// messages and reports call it.
    pub fn name(self) -> &'static str {
        match self {
            Init::Auto => "auto",
            Init::RandomWeights => "random-weights",
            Init::GivenBones => "given-bones",
            Init::GivenWeights => "given-weights",
        }
    }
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
    /// Whether the reduced method's weight updates add the swap search, in every iteration
    /// and in the swap stage that ends a converged run (default true; see
    /// [`crate::reduced`]). The pruning start's descents and the rig's second start leave it out
    /// ([`crate::skeleton::seed_options`]; [`crate::skeleton::race`] says why).
    pub swap_stage: bool,
    /// Bone relocations the reduced method tries once it has converged (default 1; 0 = none):
    /// each moves the most redundant bone to where the error is largest, converges again and
    /// keeps the better fixed point (see [`crate::reduced`], [`crate::relocation`]). The rig's
    /// second start leaves it out ([`crate::skeleton::seed_options`]).
    pub relocations: usize,
    /// The pruning start ([`crate::prune`]): the reduced method from clustering first clusters
    /// ⌈(1 + prune)·B⌉ bones, then removes the cheapest one at a time until B are left
    /// (default 0.3; 0 = off: cluster B bones).
    pub prune: f64,
    /// The pruning start runs on a strided sample of about this many vertices, all when fewer
    /// ([`crate::animation::Animation::sample`]; default 2048) …
    pub prune_sample_vertices: usize,
    /// … and of about this many frames (default 40).
    pub prune_sample_frames: usize,
    /// Most trades the pruning start tries after pruning (default 3; 0 = none).
    pub trades: usize,
    /// Bones one trade adds where the error is largest and then removes (default 2).
    pub trade_bones: usize,
    /// A trade is kept if it lowers the squared error by more than this share (default 1e-3);
    /// so is a split.
    pub trade_gain: f64,
    /// Most splits the pruning start tries after its trades ([`crate::split`]: the bone with
    /// the most error gives half its vertices to the most redundant bone; default 0 = none).
    pub splits: usize,
    /// Runs of the pruning start from clusterings of different seeds, on one shared sample and
    /// basis, the one of least error going on (default 1; [`crate::prune`]). The first run's
    /// seed is `seed`, the others are derived from it.
    pub restarts: usize,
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
            prune_sample_vertices: 2048,
            prune_sample_frames: 40,
            trades: 3,
            trade_bones: 2,
            trade_gain: 1e-3,
            splits: 0,
            restarts: 1,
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
    /// The values of `iterations` (0 = the initialisation alone).
    pub const ITERATIONS_RANGE: CountRange = CountRange { min: 0, max: None };
    /// The values of `patience`.
    pub const PATIENCE_RANGE: CountRange = CountRange { min: 1, max: None };
    /// The values of `tolerance` (a relative decrease, so a share: 1 or more would stop
    /// after the first iteration).
    pub const TOLERANCE_RANGE: RealRange = RealRange::OpenUnit;
    /// The values of `reduced_tolerance` (a share, as `tolerance`).
    pub const REDUCED_TOLERANCE_RANGE: RealRange = RealRange::OpenUnit;
    /// The values of `basis_tolerance`: a share of the motion; at 1 or more the basis would
    /// be empty and the fit would hand over to the linear method at once.
    pub const BASIS_TOLERANCE_RANGE: RealRange = RealRange::OpenUnit;
    /// The values of `seed` (any).
    pub const SEED_RANGE: CountRange = CountRange { min: 0, max: None };
    /// The values of `prune`: the start clusters at most 5·B bones.
    pub const PRUNE_RANGE: RealRange = RealRange::Between(0, 4);
    /// The values of `prune_sample_vertices` and `prune_sample_frames`.
    pub const PRUNE_SAMPLE_RANGE: CountRange = CountRange { min: 1, max: None };
    /// The values of `trades` (each costs about two more descents).
    pub const TRADES_RANGE: CountRange = CountRange {
        min: 0,
        max: Some(16),
    };
    /// The values of `splits` (each costs a descent).
    pub const SPLITS_RANGE: CountRange = CountRange {
        min: 0,
        max: Some(16),
    };
    /// The values of `restarts` (each costs about one more pruning start).
    pub const RESTARTS_RANGE: CountRange = CountRange {
        min: 1,
        max: Some(32),
    };
    /// The values of `trade_bones`.
    pub const TRADE_BONES_RANGE: CountRange = CountRange { min: 1, max: None };
    /// The values of `trade_gain` (a share of the squared error).
    pub const TRADE_GAIN_RANGE: RealRange = RealRange::Between(0, 1);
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
/// Displayed as the command line's help states it (`1 ≤ n ≤ 8`, `n ≥ 1`).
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

impl std::fmt::Display for CountRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.max {
            Some(max) => write!(f, "{} ≤ n ≤ {max}", self.min),
            None => write!(f, "n ≥ {}", self.min),
        }
    }
}

/// The real numbers an option may take; never NaN or infinite. Displayed as the command
/// line's help states it (`x > 0`, `0 < x < 1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RealRange {
    /// x > 0.
    Positive,
    /// x ≥ 0.
    NonNegative,
    /// 0 < x < 1: a share or a relative decrease.
    OpenUnit,
    /// min ≤ x ≤ max.
    Between(u32, u32),
}

impl std::fmt::Display for RealRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            RealRange::Positive => "x > 0",
            RealRange::NonNegative => "x ≥ 0",
            RealRange::OpenUnit => "0 < x < 1",
            RealRange::Between(a, b) => return write!(f, "{a} ≤ x ≤ {b}"),
        })
    }
}

impl RealRange {
    /// Why `x` is outside the range ("must be a positive number"), if it is.
    pub fn check(self, x: f64) -> std::result::Result<(), String> {
        let (inside, what) = match self {
            RealRange::Positive => (x > 0.0, "a positive number"),
            RealRange::NonNegative => (x >= 0.0, "a non-negative number"),
            RealRange::OpenUnit => (x > 0.0 && x < 1.0, "a number between 0 and 1 (0 < x < 1)"),
            RealRange::Between(a, b) => {
                let (a, b) = (f64::from(a), f64::from(b));
                let what = format!("a number from {a} to {b}");
                return if x.is_finite() && (a..=b).contains(&x) {
                    Ok(())
                } else {
                    Err(format!("must be {what}"))
                };
            }
        };
        if x.is_finite() && inside {
            Ok(())
        } else {
            Err(format!("must be {what}"))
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
        let share = RealRange::OpenUnit;
        assert!(share.check(1e-300).is_ok() && share.check(0.999).is_ok());
        for bad in [0.0, 1.0, 2.0, -0.5, f64::NAN, f64::INFINITY] {
            assert_eq!(
                share.check(bad).unwrap_err(),
                "must be a number between 0 and 1 (0 < x < 1)",
                "{bad}"
            );
        }
    }

    /// The shares are shares: a basis tolerance of 2 (which would leave the basis empty and
    /// hand the fit to the linear method) and a stopping tolerance of 1 are refused.
    #[test]
    fn shares_lie_between_0_and_1() {
        assert!(FitOptions::BASIS_TOLERANCE_RANGE.check(2.0).is_err());
        assert!(FitOptions::BASIS_TOLERANCE_RANGE.check(0.0).is_err());
        assert!(FitOptions::TOLERANCE_RANGE.check(1.0).is_err());
        assert!(FitOptions::REDUCED_TOLERANCE_RANGE.check(1.5).is_err());
        assert!(LbfgsOptions::FTOL_RANGE.check(1.0).is_err());
        let d = FitOptions::default();
        for (range, x) in [
            (FitOptions::TOLERANCE_RANGE, d.tolerance),
            (FitOptions::REDUCED_TOLERANCE_RANGE, d.reduced_tolerance),
            (FitOptions::BASIS_TOLERANCE_RANGE, d.basis_tolerance),
            (LbfgsOptions::FTOL_RANGE, d.lbfgs.ftol),
            (LbfgsOptions::LAMBDA_RANGE, d.lbfgs.lambda),
            (FitOptions::SMOOTH_RANGE, d.smooth),
        ] {
            assert!(range.check(x).is_ok(), "default {x} outside {range}");
        }
        assert!(FitOptions::PATIENCE_RANGE.check(d.patience).is_ok());
        assert!(FitOptions::PATIENCE_RANGE.check(0).is_err());
    }

    /// `fit` checks library callers against the same ranges, naming the field, and a given
    /// rig the animation lacks by the initialisation's name.
    #[test]
    fn fit_refuses_options_out_of_range_by_name() {
        use crate::{animation::Animation, Error};
        let rest: Vec<_> = (0..8)
            .map(|i| nalgebra::Vector3::new(i as f64, (i % 2) as f64, 0.0))
            .collect();
        let frames: Vec<[f32; 3]> = (0..3)
            .flat_map(|p| {
                rest.iter()
                    .map(move |v| [v.x as f32 + p as f32, v.y as f32, 0.0])
            })
            .collect();
        let anim =
            Animation::new(rest, frames, Animation::single_clip("c", 3, 30.0), vec![]).unwrap();
        let base = FitOptions {
            bones: 2,
            max_influences: 2,
            ..FitOptions::default()
        };
        let cases: [(&str, FitOptions); 12] = [
            (
                "basis_tolerance",
                FitOptions {
                    basis_tolerance: 2.0,
                    ..base.clone()
                },
            ),
            (
                "tolerance",
                FitOptions {
                    tolerance: 1.0,
                    ..base.clone()
                },
            ),
            (
                "reduced_tolerance",
                FitOptions {
                    reduced_tolerance: 0.0,
                    ..base.clone()
                },
            ),
            (
                "patience",
                FitOptions {
                    patience: 0,
                    ..base.clone()
                },
            ),
            (
                "relocations",
                FitOptions {
                    relocations: 17,
                    ..base.clone()
                },
            ),
            (
                "prune_sample_vertices",
                FitOptions {
                    prune_sample_vertices: 0,
                    ..base.clone()
                },
            ),
            (
                "splits",
                FitOptions {
                    splits: 17,
                    ..base.clone()
                },
            ),
            (
                "prune_sample_frames",
                FitOptions {
                    prune_sample_frames: 0,
                    ..base.clone()
                },
            ),
            (
                "trades",
                FitOptions {
                    trades: 17,
                    ..base.clone()
                },
            ),
            (
                "trade_bones",
                FitOptions {
                    trade_bones: 0,
                    ..base.clone()
                },
            ),
            (
                "trade_gain",
                FitOptions {
                    trade_gain: 1.5,
                    ..base.clone()
                },
            ),
            (
                "lbfgs.ftol",
                FitOptions {
                    lbfgs: LbfgsOptions {
                        ftol: 1.5,
                        ..LbfgsOptions::default()
                    },
                    ..base.clone()
                },
            ),
        ];
        for (field, opts) in cases {
            match crate::fit(&anim, &opts, None, &|_| {}) {
                Err(Error::InvalidOption { name, .. }) => assert_eq!(name, field),
                other => panic!("{field}: {other:?}"),
            }
        }
        let e = crate::fit(
            &anim,
            &FitOptions {
                basis_tolerance: 2.0,
                ..base.clone()
            },
            None,
            &|_| {},
        )
        .unwrap_err();
        assert_eq!(
            e.to_string(),
            "invalid option basis_tolerance: 2 must be a number between 0 and 1 (0 < x < 1)"
        );
        let e = crate::fit(
            &anim,
            &FitOptions {
                trades: 17,
                ..base.clone()
            },
            None,
            &|_| {},
        )
        .unwrap_err();
        assert_eq!(e.to_string(), "invalid option trades: 17 is not in 0..=16");
        let given = FitOptions {
            init: Init::GivenBones,
            ..base.clone()
        };
        let e = crate::fit(&anim, &given, None, &|_| {}).unwrap_err();
        assert_eq!(
            e,
            Error::NoRig {
                init: Init::GivenBones
            }
        );
        assert_eq!(
            e.to_string(),
            "init given-bones needs a skinned input; this animation has no skin"
        );
        assert!(crate::fit(&anim, &base, None, &|_| {}).is_ok());
    }

    #[test]
    fn ranges_display_as_the_help_states_them() {
        assert_eq!(FitOptions::MAX_INFLUENCES_RANGE.to_string(), "1 ≤ n ≤ 8");
        assert_eq!(FitOptions::BONES_RANGE.to_string(), "n ≥ 1");
        assert_eq!(RealRange::OpenUnit.to_string(), "0 < x < 1");
        assert_eq!(RealRange::Positive.to_string(), "x > 0");
        assert_eq!(RealRange::NonNegative.to_string(), "x ≥ 0");
    }

    #[test]
    fn inits_are_named_as_the_command_line_spells_them() {
        let names = [
            Init::Auto,
            Init::RandomWeights,
            Init::GivenBones,
            Init::GivenWeights,
        ]
        .map(Init::name);
        assert_eq!(
            names,
            ["auto", "random-weights", "given-bones", "given-weights"]
        );
    }
}
