//! Initialisations: clustering (auto), random weights, given bones, given weights.

use crate::animation::Animation;
use crate::error::Result;
use crate::options::FitOptions;
use crate::skinning::Skinning;

/// The starting model for `opts.init`.
pub fn initialise(
    anim: &Animation,
    opts: &FitOptions,
    given: Option<&Skinning>,
) -> Result<Skinning> {
    let _ = (anim, opts, given);
    unimplemented!("init::initialise")
}
