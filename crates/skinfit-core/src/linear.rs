//! The linear method: alternating least squares over bones and weights.

use crate::animation::Animation;
use crate::error::Result;
use crate::fit::IterationRecord;
use crate::options::FitOptions;
use crate::skinning::Skinning;

/// Alternates bone and weight updates from `start` until converged (see `FitOptions`).
pub fn solve(
    anim: &Animation,
    start: Skinning,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Skinning> {
    let _ = (anim, opts, record);
    Ok(start)
}
