//! Reading and writing files, with no knowledge of the command line: the glTF reader and
//! writer ([`gltf`]), PC2 point caches and OBJ frame sequences ([`meshseq`], [`obj`]), and
//! what a reader hands on ([`source::Source`]). Every reader takes a [`ReadOptions`].
//!
//! This file picks the reader for an input path by its kind.

pub mod gltf;
pub mod meshseq;
pub mod obj;
pub mod source;

use crate::error::{Error, Result};
use gltf::doc::uri_file;
use skinfit_core::options::RealRange;
use source::Source;
use std::path::{Path, PathBuf};

/// How an input is read (plain data: what a command line or a program asks for).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadOptions {
    /// Read only the glTF animation with this name (default: all, frames concatenated).
    pub clip: Option<String>,
    /// Sample at k/fps seconds (glTF: k = 0 ..= floor(duration·fps), default the union of
    /// key times; point caches and OBJ frames: default 24 fps).
    pub fps: Option<f64>,
    /// Fit every animated glTF mesh together in world space, as one group.
    pub merge: bool,
    /// The rest mesh (.obj) of a .pc2 point cache.
    pub mesh: Option<PathBuf>,
    /// Refuse, before allocating, a read that would take more than this many bytes (readers
    /// also have fixed caps that apply regardless); `None`: no limit.
    pub max_bytes: Option<u64>,
}

impl ReadOptions {
    /// The values of `fps`.
    pub const FPS_RANGE: RealRange = RealRange::Positive;

    /// Checks the options every reader shares: `fps`, if given, is in [`Self::FPS_RANGE`].
    pub fn check(&self) -> Result<()> {
        match self.fps.map(|f| (f, Self::FPS_RANGE.check(f))) {
            Some((f, Err(why))) => Err(Error::Usage(format!("fps {why}, got {f}"))),
            _ => Ok(()),
        }
    }
}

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
pub fn read_source(paths: &[PathBuf], opts: &ReadOptions) -> Result<Source> {
    let first = paths
        .first()
        .ok_or_else(|| Error::Usage("no input given".into()))?;
    let kind = input_kind(first)?;
    if kind != InputKind::ObjSequence && paths.len() > 1 {
        return Err(Error::Usage(
            "only OBJ frames can be given as several files of one input".into(),
        ));
    }
    if kind != InputKind::PointCache && opts.mesh.is_some() {
        return Err(Error::Usage(
            "--mesh goes with a .pc2 point cache input only".into(),
        ));
    }
    match kind {
        InputKind::Gltf => gltf::read::read_gltf(first, opts),
        InputKind::PointCache => {
            let mesh = opts.mesh.as_ref().ok_or_else(|| {
                Error::Usage(format!(
                    "{}: a .pc2 point cache needs its rest mesh: --mesh REST.obj",
                    first.display()
                ))
            })?;
            meshseq::read_point_cache(first, mesh, opts)
        }
        InputKind::ObjSequence => meshseq::read_obj_sequence(paths, opts),
    }
}

/// Total bytes of the input files `src` was read from (0 for ones that cannot be read): OBJ
/// frames, the rest mesh, and a .gltf with the buffers and images its JSON names.
pub fn input_bytes(paths: &[PathBuf], opts: &ReadOptions, src: &Source) -> u64 {
    let mut files: Vec<PathBuf> = match paths.first().map(|p| input_kind(p)) {
        Some(Ok(InputKind::ObjSequence)) => meshseq::sequence_files(paths).unwrap_or_default(),
        _ => paths.to_vec(),
    };
    if let [gltf] = paths {
        if extension(gltf) == "gltf" {
            files.extend(
                ["buffers", "images"]
                    .iter()
                    .filter_map(|k| src.doc.json()[k].as_array())
                    .flatten()
                    .filter_map(|v| v["uri"].as_str())
                    .filter_map(|uri| uri_file(gltf, uri)),
            );
        }
    }
    files.extend(opts.mesh.iter().cloned());
    files.sort();
    files.dedup();
    files
        .iter()
        .filter_map(|f| std::fs::metadata(f).ok())
        .map(|m| m.len())
        .sum()
}

/// The lower-case extension of a path ("" for none).
pub fn extension(path: &Path) -> String {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default()
}
