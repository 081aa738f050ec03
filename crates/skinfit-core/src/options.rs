//! Solver parameters: one plain struct, shared by the library and the command line.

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
    /// Solver (default both).
    pub method: Method,
    /// Most linear (ALS) iterations (default 30).
    pub iterations: usize,
    /// The linear method stops when the relative decrease of the squared error over one
    /// iteration stays below this for `patience` iterations in a row (default 1e-4).
    pub tolerance: f64,
    /// See `tolerance` (default 1).
    pub patience: usize,
    /// The reduced method stops when its error fell by less than this per iteration (relative,
    /// on average over [`crate::reduced::WINDOW`] iterations; default 1e-3).
    pub reduced_tolerance: f64,
    /// The reduced method's basis leaves out at most this share of the motion,
    /// ‖V − UC‖ ≤ ε ‖V − V̄‖ (default 1e-4; see [`crate::basis`]).
    pub basis_tolerance: f64,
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
            reduced_tolerance: 1e-3,
            basis_tolerance: 1e-4,
            seed: 0,
            smooth: 0.0,
            lbfgs: LbfgsOptions::default(),
        }
    }
}
