//! Picks the reader for an input path: glTF, PC2 point cache (+ OBJ rest mesh) or OBJ frames.

use crate::cli::ReadArgs;
use crate::error::{Error, Result};
use crate::gltf_doc::uri_file;
use crate::gltf_read::{self, ReadOptions};
use crate::meshseq;
use crate::source::Source;
use std::path::{Path, PathBuf};

/// The kinds of input skinfit reads, by file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InputKind {
    Gltf,
    PointCache,
    ObjSequence,
}

/// What kind of input `path` is: .glb/.gltf, .pc2, or a directory / .obj file of OBJ frames.
pub fn input_kind(path: &Path) -> Result<InputKind> {
    if path.is_dir() {
        return Ok(InputKind::ObjSequence);
    }
    match extension(path).as_str() {
        "glb" | "gltf" => Ok(InputKind::Gltf),
        "pc2" => Ok(InputKind::PointCache),
        "obj" => Ok(InputKind::ObjSequence),
        _ => Err(Error::input(
            path,
            "unknown input type: expected .glb, .gltf, .pc2, .obj or a directory of .obj frames",
        )),
    }
}

/// Reads `paths` (one input, or several .obj frames of one sequence).
pub fn read_source(paths: &[PathBuf], args: &ReadArgs) -> Result<Source> {
    let first = paths
        .first()
        .ok_or_else(|| Error::Usage("no input given".into()))?;
    let kind = input_kind(first)?;
    if kind != InputKind::ObjSequence && paths.len() > 1 {
        return Err(Error::Usage(
            "only OBJ frames can be given as several files of one input".into(),
        ));
    }
    if kind != InputKind::PointCache && args.mesh.is_some() {
        return Err(Error::Usage(
            "--mesh goes with a .pc2 point cache input only".into(),
        ));
    }
    let opts = ReadOptions {
        clip: args.clip.clone(),
        fps: args.fps,
        merge: args.merge,
        max_bytes: Some(args.memory_limit()),
    };
    // --fps is checked by each reader (`check_fps`) before it allocates anything
    match kind {
        InputKind::Gltf => gltf_read::read_gltf(first, &opts),
        InputKind::PointCache => {
            let mesh = args.mesh.as_ref().ok_or_else(|| {
                Error::Usage(format!(
                    "{}: a .pc2 point cache needs its rest mesh: --mesh REST.obj",
                    first.display()
                ))
            })?;
            meshseq::read_point_cache(first, mesh, args.fps)
        }
        InputKind::ObjSequence => meshseq::read_obj_sequence(paths, args.fps),
    }
}

/// `--fps`, if given, as a positive number.
pub fn check_fps(fps: Option<f64>) -> Result<Option<f64>> {
    match fps {
        Some(f) if !(f.is_finite() && f > 0.0) => Err(Error::Usage(format!(
            "--fps must be a positive number, got {f}"
        ))),
        _ => Ok(fps),
    }
}

/// Total bytes of the input files (0 for ones that cannot be read): OBJ frames, the rest
/// mesh, and a .gltf with the buffers and images it names.
pub fn input_bytes(paths: &[PathBuf], args: &ReadArgs) -> u64 {
    let mut files: Vec<PathBuf> = match paths.first().map(|p| input_kind(p)) {
        Some(Ok(InputKind::ObjSequence)) => meshseq::sequence_files(paths).unwrap_or_default(),
        _ => paths.to_vec(),
    };
    for p in paths.iter().filter(|p| extension(p) == "gltf") {
        files.extend(gltf_resources(p));
    }
    files.extend(args.mesh.iter().cloned());
    files.sort();
    files.dedup();
    files
        .iter()
        .filter_map(|f| std::fs::metadata(f).ok())
        .map(|m| m.len())
        .sum()
}

/// The external files (buffers, images) a .gltf names.
fn gltf_resources(gltf: &Path) -> Vec<PathBuf> {
    let Some(json) = std::fs::read(gltf)
        .ok()
        .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
    else {
        return Vec::new();
    };
    ["buffers", "images"]
        .iter()
        .filter_map(|k| json[k].as_array())
        .flatten()
        .filter_map(|v| v["uri"].as_str())
        .filter_map(|uri| uri_file(gltf, uri))
        .collect()
}

/// The lower-case extension of a path ("" for none).
pub fn extension(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}
