//! Linear blend skinning (LBS) decomposition of mesh animations.
//!
//! Given a mesh animation — N vertices moving over P frames — find B bones with a 3×4
//! transform per frame and sparse per-vertex weights such that
//!
//! ```text
//! v'ᵢᵖ = Σ_b w_ib T_bᵖ vᵢᴿ,   w_ib ≥ 0,   Σ_b w_ib = 1,   at most K non-zero w_ib per vertex
//! ```
//!
//! reproduces the animation. The flow is one way: an [`Animation`] goes into [`fit`], which
//! returns a [`Skinning`]; [`metrics`] compares any two animations. This crate knows nothing
//! of file formats.

pub mod animation;
pub mod bones;
pub mod error;
pub mod fit;
pub mod init;
pub mod lbfgs;
pub mod linear;
pub mod metrics;
pub mod options;
pub mod procrustes;
pub mod skinning;
pub mod transform;
pub mod weights;

pub use animation::{Animation, Clip};
pub use error::Error;
pub use fit::{fit, FitResult, IterationRecord, Phase};
pub use metrics::ErrorMetrics;
pub use options::{BoneModel, FitOptions, Init, LbfgsOptions, Method};
pub use skinning::{Skinning, Weights};
pub use transform::BoneTransform;

/// Vertices per parallel work item. Reductions sum fixed-size chunks in order, so results do
/// not depend on the number of threads.
pub const CHUNK: usize = 256;
