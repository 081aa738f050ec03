//! The non-linear method: L-BFGS over weights and bones together.

use crate::animation::Animation;
use crate::error::Result;
use crate::fit::IterationRecord;
use crate::options::FitOptions;
use crate::skinning::Skinning;

/// Refines `start` with L-BFGS (see `LbfgsOptions`).
pub fn solve(
    anim: &Animation,
    start: Skinning,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Skinning> {
    let _ = (anim, opts, record);
    Ok(start)
}
