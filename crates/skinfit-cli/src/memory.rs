//! Estimates what a job needs before the big allocations, and refuses jobs past the limit:
//! the one check of the memory limit, for the readers and for the fit.

use crate::error::{Error, Result};
use skinfit_core::FitOptions;

/// Positions of the written file decoded at a time when measuring it (bytes of f32).
pub const MEASURE_BLOCK_BYTES: usize = 16 << 20;

/// Bytes a `compress` job holds at its peak: what the fit holds
/// ([`skinfit_core::fit::estimated_bytes`]) plus the block of decoded output frames used to
/// measure the written file (f32, at most [`MEASURE_BLOCK_BYTES`]).
pub fn estimate_compress(vertices: usize, frames: usize, opts: &FitOptions) -> u64 {
    let input = vertices as u64 * frames as u64 * 12;
    skinfit_core::fit::estimated_bytes(vertices, frames, opts)
        + input.min(MEASURE_BLOCK_BYTES as u64)
}

/// The default limit: half of the physical memory (1 GiB if it cannot be read).
pub fn default_limit() -> u64 {
    let mut sys = sysinfo::System::new();
    sys.refresh_memory();
    match sys.total_memory() {
        0 => 1 << 30,
        total => total / 2,
    }
}

/// Refuses `what` (e.g. "reading a.pc2 (10 points × 3 frames)") when its estimate `needed`
/// exceeds `limit` bytes (`None`: no limit), naming both.
pub fn check(what: &str, needed: u64, limit: Option<u64>) -> Result<()> {
    match limit {
        Some(limit) if needed > limit => Err(Error::OverMemory {
            what: what.into(),
            needed,
            limit,
        }),
        _ => Ok(()),
    }
}
