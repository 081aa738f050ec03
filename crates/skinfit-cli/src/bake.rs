//! `skinfit bake`: the world-space positions skinfit reads from an input, as a PC2 cache
//! (all animated meshes in scene order, concatenated; frames at the sampled times).

use crate::error::{Error, Result};
use crate::io::{self, meshseq, ReadOptions};
use crate::output::{check_output, PendingFile};
use std::path::Path;

/// Reads `input` and writes its world-space frames to `output` (.pc2), overwriting it only
/// with `force`; returns the line to print.
pub fn bake(input: &Path, output: &Path, opts: &ReadOptions, force: bool) -> Result<String> {
    check_output(input, output, force)?;
    if io::extension(output) != "pc2" {
        return Err(Error::Usage(format!(
            "{}: bake writes .pc2 point caches",
            output.display()
        )));
    }
    let src = io::read_source(&[input.to_path_buf()], opts)?;
    let frames = src.world_frames();
    let n = src.num_vertices();
    // PC2 stores a start frame and a frame step, not times: samples are frames 0, 1, 2, …
    let bytes = meshseq::pc2_bytes(&frames, n, 0.0, 1.0)?;
    PendingFile::write(output, &bytes)?.commit(force)?;
    Ok(format!(
        "{}: {n} vertices × {} frames → {}",
        input.display(),
        frames.len() / n.max(1),
        output.display()
    ))
}
