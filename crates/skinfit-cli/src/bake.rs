//! `skinfit bake`: the world-space positions skinfit reads from an input, as a PC2 cache
//! (all animated meshes in scene order, concatenated; frames at the sampled times).

use crate::cli::BakeArgs;
use crate::error::{Error, Result};
use crate::input;
use crate::meshseq;
use crate::output::{check_output, PendingFile};

/// Reads `args.input` and writes its world-space frames to `args.output`.
pub fn bake(args: &BakeArgs) -> Result<String> {
    check_output(&args.input, &args.output, args.force)?;
    if input::extension(&args.output) != "pc2" {
        return Err(Error::Usage(format!(
            "{}: bake writes .pc2 point caches",
            args.output.display()
        )));
    }
    let src = input::read_source(std::slice::from_ref(&args.input), &args.read)?;
    let frames = src.world_frames();
    let n = src.num_vertices();
    // PC2 stores a start frame and a frame step, not times: samples are frames 0, 1, 2, …
    let bytes = meshseq::pc2_bytes(&frames, n, 0.0, 1.0)?;
    PendingFile::write(&args.output, &bytes)?.commit(args.force)?;
    Ok(format!(
        "{}: {n} vertices × {} frames → {}",
        args.input.display(),
        frames.len() / n.max(1),
        args.output.display()
    ))
}
