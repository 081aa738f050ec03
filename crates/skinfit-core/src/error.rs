//! The one error type of skinfit-core.

/// What went wrong, in terms a caller can act on.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum Error {
    /// The animation itself is unusable (no vertices, no frames, NaN positions, …).
    #[error("invalid animation: {0}")]
    InvalidAnimation(String),
    /// An option is out of range for this animation.
    #[error("invalid option {name}: {reason}")]
    InvalidOption { name: &'static str, reason: String },
    /// An initialisation needs data the animation does not carry (e.g. given bones without a rig).
    #[error("{0}")]
    MissingRig(String),
    /// `init` is [`Init::GivenBones`](crate::Init::GivenBones) or
    /// [`Init::GivenWeights`](crate::Init::GivenWeights) but the animation has no skin.
    #[error("init {} needs a skinned input; this animation has no skin", .init.name())]
    NoRig { init: crate::Init },
    /// The solver met a numerical failure it could not recover from.
    #[error("solver failed: {0}")]
    Solver(String),
}

pub type Result<T> = std::result::Result<T, Error>;
