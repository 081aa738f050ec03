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
//!
//! # Example
//!
//! Two rigid halves of a strip of vertices, one of which turns about the z axis over
//! 10 frames, are found again as two bones:
//!
//! ```
//! use nalgebra::{Rotation3, Vector3};
//! use skinfit_core::{fit, metrics::measure_fit, Animation, FitOptions};
//!
//! let rest: Vec<Vector3<f64>> = (0..40)
//!     .map(|i| Vector3::new(i as f64 / 10.0, (i % 2) as f64 * 0.1, 0.0))
//!     .collect();
//! let mut frames = Vec::new();
//! for p in 0..10 {
//!     let turn = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.1 * p as f64);
//!     for v in &rest {
//!         // vertices past x = 2 turn about the point (2, 0, 0)
//!         let pivot = Vector3::new(2.0, 0.0, 0.0);
//!         let moved = if v.x < 2.0 { *v } else { turn * (v - pivot) + pivot };
//!         frames.push([moved.x as f32, moved.y as f32, moved.z as f32]);
//!     }
//! }
//! let clips = Animation::single_clip("bend", 10, 24.0);
//! let anim = Animation::new(rest, frames, clips, Vec::new())?;
//!
//! let opts = FitOptions { bones: 2, max_influences: 2, ..FitOptions::default() };
//! let result = fit(&anim, &opts, None, &|_| {})?;
//! let error = measure_fit(&anim, &result.skinning).metrics;
//! assert_eq!(result.skinning.num_bones, 2);
//! assert!(error.erms_diag < 0.01, "{error:?}");
//! # Ok::<(), skinfit_core::Error>(())
//! ```

pub mod anderson;
pub mod animation;
pub mod basis;
pub mod bones;
pub mod error;
pub mod extra_joints;
pub mod fit;
pub mod init;
pub mod lbfgs;
pub mod linear;
pub mod metrics;
pub mod moments;
mod nearest;
pub mod options;
pub mod pays;
pub mod procrustes;
pub mod prune;
pub mod record;
pub mod reduced;
pub mod relocation;
pub mod search;
pub mod skeleton;
pub mod skinning;
pub mod split;
pub mod transform;
pub mod weights;

pub use animation::{Animation, Clip};
pub use error::Error;
pub use fit::{
    fit, fit_from, fit_shared, fit_with, FitResult, IterationRecord, Phase, Shared, Stop,
};
pub use metrics::ErrorMetrics;
pub use options::{BoneModel, FitOptions, Init, LbfgsOptions, Method};
pub use search::{search, Bound, SearchResult, Target};
pub use skeleton::Skeleton;
pub use skinning::{Skinning, Weights, MAX_INFLUENCES};
pub use transform::BoneTransform;

/// Vertices per parallel work item. Reductions sum fixed-size chunks in order, so results do
/// not depend on the number of threads.
pub const CHUNK: usize = 256;
