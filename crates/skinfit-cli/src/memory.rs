//! Estimates what a job needs before the big allocations, and refuses jobs past the limit.

use crate::error::{Error, Result};
use skinfit_core::{BoneModel, FitOptions, Method};

/// Positions of the written file decoded at a time when measuring it (bytes of f32).
pub const MEASURE_BLOCK_BYTES: usize = 16 << 20;

/// Bytes a `compress` job holds at its peak, from its sizes: the input frames (f32), the block
/// of decoded output frames used to measure the written file (f32, at most
/// [`MEASURE_BLOCK_BYTES`]), the per-frame bone transforms (f64, 12 numbers a bone, two copies),
/// the solvers' per-vertex state (about 64 bytes a vertex and bone for Gram matrices and
/// weights) and, for L-BFGS, its history: 2·m vectors of the N·K + 6·P·B parameters (12 for
/// affine bones), m = 10, plus 4 more (x, ∇f, the search direction, the best model).
pub fn estimate_compress(vertices: usize, frames: usize, opts: &FitOptions) -> u64 {
    let (n, p, b, k) = (
        vertices as u64,
        frames as u64,
        opts.bones as u64,
        opts.max_influences as u64,
    );
    let input = n * p * 12;
    let positions = input + input.min(MEASURE_BLOCK_BYTES as u64);
    let bones = p * b * 96 * 2;
    let per_vertex = n * (b * 64 + k * 16 + 64);
    let lbfgs = match opts.method {
        Method::Linear | Method::Reduced => 0,
        Method::Lbfgs | Method::Both => {
            let dof = match opts.bone_model {
                BoneModel::Rigid => 6,
                BoneModel::Affine => 12,
            };
            (2 * opts.lbfgs.memory as u64 + 4) * (n * k + p * b * dof) * 8
        }
    };
    positions + bones + per_vertex + lbfgs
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
