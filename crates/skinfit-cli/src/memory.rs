//! Estimates what a job needs before the big allocations, and refuses jobs past the limit.

use crate::error::{Error, Result};
use skinfit_core::FitOptions;

/// Bytes a `compress` job holds at its peak, from its sizes: the input frames (f32), the
/// decoded output frames used to measure the written file (f32), the per-frame bone
/// transforms (f64, 12 numbers a bone) and the solvers' per-vertex state (about 64 bytes a
/// vertex and bone for Gram matrices and weights).
pub fn estimate_compress(vertices: usize, frames: usize, opts: &FitOptions) -> u64 {
    let (n, p, b, k) = (
        vertices as u64,
        frames as u64,
        opts.bones as u64,
        opts.max_influences as u64,
    );
    let positions = 2 * n * p * 12;
    let bones = p * b * 96 * 2;
    let per_vertex = n * (b * 64 + k * 16 + 64);
    positions + bones + per_vertex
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

/// Refuses a job whose estimate exceeds `limit` bytes, naming both.
pub fn check(what: &str, needed: u64, limit: u64) -> Result<()> {
    if needed > limit {
        return Err(Error::Usage(format!(
            "{what} needs about {} MiB, more than the --max-memory limit of {} MiB",
            needed >> 20,
            limit >> 20
        )));
    }
    Ok(())
}
