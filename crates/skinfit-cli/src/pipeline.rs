//! The compress pipeline as a library function: read → fit every animated group → write →
//! decode the written file again and measure its error → rename it into place → report.
//!
//! [`compress`] is what the `skinfit compress` command runs for each input, and what a
//! program (an asset pipeline's build step, a test) calls with plain options:
//!
//! ```no_run
//! use skinfit_cli::{compress, CompressOptions};
//! use std::path::{Path, PathBuf};
//!
//! let mut opts = CompressOptions::default();
//! opts.fit.bones = 20;
//! let done = compress(&[PathBuf::from("horse.glb")], Path::new("horse-skinned.glb"), &opts, &())?;
//! println!("{}", done.report.summary());
//! # Ok::<(), skinfit_cli::Error>(())
//! ```

use crate::error::{Error, Result};
use crate::io::gltf::doc::GltfFile;
use crate::io::gltf::read;
use crate::io::gltf::write::{self, Format};
use crate::io::source::{AnimatedGroup, Source};
use crate::io::{self, ReadOptions};
use crate::memory;
use crate::mesh_view::Mesh;
use crate::output::{check_output, PendingFile};
use crate::report::{
    Bandwidth, Bytes, CurveEntry, GroupReport, HistoryEntry, PhaseStop, Report, SearchReport,
    SearchedSkeleton, SkeletonReport,
};
use skinfit_core::metrics::{ErrorAccumulator, ErrorReport};
use skinfit_core::skeleton::{self, RefitOptions};
use skinfit_core::{BoneModel, Bound, FitOptions, IterationRecord, Skeleton, Skinning, Target};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Everything a compress job is asked to do, as plain data (the command line builds it in
/// `cli.rs`; a program fills it in itself).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct CompressOptions {
    /// The solver options (B, K, method, …).
    pub fit: FitOptions,
    /// How the input is read; `read.max_bytes` also bounds the fit's memory estimate.
    pub read: ReadOptions,
    /// Overwrite an existing output.
    pub force: bool,
    /// Search B for an error target instead of fitting `fit.bones` (see [`BoneSearch`]).
    pub search: Option<BoneSearch>,
    /// Find a joint hierarchy over the fitted bones and re-fit under it (`--skeleton`): the
    /// file gets a rig with rotation tracks below its root. `None`: free bones.
    pub skeleton: Option<RefitOptions>,
    /// Keep the input's rig and turn its animated morph targets into `fit.bones` joints added
    /// to it (`--keep-skeleton`, see [`crate::keep_skeleton`]).
    pub keep_skeleton: bool,
}

/// Fit the fewest bones that meet `target` (at most `max_bones` a skeleton), judged on the
/// written file in world space; relative bounds are shares of the input's world-space rest
/// diagonal. Each skeleton gets its own B ([`skinfit_core::search`]).
#[derive(Debug, Clone, PartialEq)]
pub struct BoneSearch {
    pub target: Target,
    pub max_bones: usize,
    /// The bounds as the user wrote them (for reports), e.g. "--max-error 0.1%".
    pub described: String,
}

/// The default of `--max-bones`: engines commonly allow 64–256 joints a skin.
pub const DEFAULT_MAX_BONES: usize = 128;

/// Sees a job's progress: each phase as it starts and each solver iteration as it ends.
/// `&()` is the observer that ignores everything.
pub trait Observer: Sync {
    /// A new phase (reading, fitting, writing, …), in words.
    fn phase(&self, _what: &str) {}
    /// A solver iteration ended.
    fn iteration(&self, _record: &IterationRecord) {}
}

impl Observer for () {}

/// The outcome of one input: the report, plus the per-frame and per-vertex error of the
/// written file (for plots).
#[derive(Debug, Clone)]
pub struct Compressed {
    pub report: Report,
    pub error_detail: ErrorReport,
    /// The rest mesh in world space with each vertex's written-file error and dominant bone
    /// (bones numbered over all skeletons), for pictures.
    pub mesh: Mesh,
}

/// Compresses `inputs` (one input; several only for OBJ frames) into `output` (.glb or
/// .gltf), which is written whole or not at all. The input is never written.
pub fn compress(
    inputs: &[PathBuf],
    output: &Path,
    opts: &CompressOptions,
    observer: &dyn Observer,
) -> Result<Compressed> {
    let started = Instant::now();
    let first = inputs
        .first()
        .ok_or_else(|| Error::Usage("no input given".into()))?;
    check_output(first, output, opts.force)?;
    let format = Format::from_path(output)?;
    if opts.keep_skeleton {
        return crate::keep_skeleton::compress(inputs, output, format, opts, observer, started);
    }
    let fit_opts = &opts.fit;
    if opts.skeleton.is_some() && fit_opts.bone_model == BoneModel::Affine {
        return Err(Error::Usage(
            "--skeleton needs rigid bones (a rig turns its joints): drop --bone-model affine"
                .into(),
        ));
    }
    let mut warnings = Vec::new();
    if fit_opts.max_influences > 4 {
        warnings.push(format!(
            "{} influences are written as JOINTS_0/WEIGHTS_0 + JOINTS_1/WEIGHTS_1; three.js and many engines read only the first 4",
            fit_opts.max_influences
        ));
    }

    observer.phase(&format!("reading {}", first.display()));
    let src = io::read_source(inputs, &opts.read)?;
    warnings.extend(read::scene_notes(&src));
    let frames = src.num_frames();
    memory::check(
        &format!(
            "fitting {} ({} vertices × {frames} frames)",
            first.display(),
            src.num_vertices()
        ),
        memory::estimate_compress(src.num_vertices(), frames, fit_opts),
        opts.read.max_bytes,
    )?;

    let mut fits = Vec::with_capacity(src.groups.len());
    let mut solved = Vec::with_capacity(src.groups.len());
    let mut history = Vec::new();
    let world_diag = world_rest_diagonal(&src);
    let mut searched = Vec::new();
    let mut skeletons: Vec<Option<Skeleton>> = Vec::with_capacity(src.groups.len());
    for g in &src.groups {
        observer.phase(&format!(
            "fitting {} ({} vertices)",
            g.name,
            g.animation.num_vertices()
        ));
        let given = g.rig.as_ref().map(|r| &r.skinning);
        let group_opts = fit_opts.clamped_to_rig(given);
        if group_opts.max_influences < fit_opts.max_influences {
            warnings.push(format!(
                "{}: its skin has {b} joints, so at most {b} influences per vertex",
                g.name,
                b = group_opts.max_influences
            ));
        }
        if group_opts.smooth > 0.0 && !skinfit_core::linear::smooths(&g.animation, &group_opts) {
            warnings.push(format!(
                "{}: --smooth needs the mesh's triangles and it has none (a .pc2 without \
                 --mesh?): nothing is smoothed",
                g.name
            ));
        }
        let observe = |r: &IterationRecord| observer.iteration(r);
        let mut fitted = match &opts.search {
            None => skinfit_core::fit(&g.animation, &group_opts, given, &observe),
            Some(search) => {
                let target = group_target(&search.target, world_diag, g);
                skinfit_core::search(
                    &g.animation,
                    &group_opts,
                    &target,
                    search.max_bones,
                    &observe,
                )
                .map(|found| {
                    searched.push(SearchedSkeleton {
                        name: g.name.clone(),
                        chosen: found.fit.skinning.num_bones,
                        met: found.met,
                        curve: found.curve.iter().map(CurveEntry::from).collect(),
                    });
                    found.fit
                })
            }
        }
        .map_err(|e| contextualise(first, e))?;
        let rig = match &opts.skeleton {
            None => None,
            Some(refit) => {
                observer.phase(&format!("fitting the skeleton of {}", g.name));
                let mut records = Vec::new();
                let (s, sk, stops) = skeleton::rig(
                    &g.animation,
                    fitted.skinning,
                    &group_opts,
                    given,
                    refit,
                    &mut |r| {
                        observer.iteration(&r);
                        records.push(r);
                    },
                )
                .map_err(|e| contextualise(first, e))?;
                fitted.skinning = s;
                fitted.history.extend(records);
                fitted.stops.extend(stops);
                Some(sk)
            }
        };
        let entries: Vec<HistoryEntry> = fitted.history.iter().map(HistoryEntry::from).collect();
        history.extend(entries.iter().cloned());
        solved.push((PhaseStop::of(&fitted), entries));
        fits.push(fitted.skinning);
        skeletons.push(rig);
    }
    let (group_errors, fit_error) = fit_errors(&src, world_diag, &fits);
    let groups: Vec<GroupReport> = src
        .groups
        .iter()
        .zip(&fits)
        .zip(solved)
        .zip(group_errors)
        .zip(&skeletons)
        .map(|((((g, s), (stopped, entries)), e), sk)| GroupReport {
            name: g.name.clone(),
            vertices: g.animation.num_vertices(),
            bones: s.num_bones,
            fit_error: e.metrics.into(),
            stopped,
            history: entries,
            skeleton: sk.as_ref().map(SkeletonReport::new),
        })
        .collect();

    // The file is measured from its bytes before it is written, so that it is on disk only
    // for the moment of writing and renaming.
    let bytes = write::write_rigged(&src, &fits, &skeletons, format)?;
    observer.phase("measuring the written file");
    let read_opts = ReadOptions {
        fps: opts.read.fps,
        ..ReadOptions::default()
    };
    let error_detail = measure_written(output, &bytes, &read_opts, &src, world_diag, false)?;
    observer.phase(&format!("writing {}", output.display()));
    PendingFile::write(output, &bytes)?.commit(opts.force)?;

    let bones: usize = fits.iter().map(|s| s.num_bones).sum();
    let search = opts.search.as_ref().map(|search| SearchReport {
        target: search.described.clone(),
        rms_bound: search.target.rms.map(|b| b.resolve(world_diag)),
        max_distance_bound: search.target.max_distance.map(|b| b.resolve(world_diag)),
        max_bones: search.max_bones,
        met: search.target.met_by(&error_detail.metrics),
        skeletons: std::mem::take(&mut searched),
    });
    let mesh = rest_mesh(&src, &fits, &error_detail);
    let report = Report {
        status: "ok",
        input: first.display().to_string(),
        output: output.display().to_string(),
        vertices: src.num_vertices(),
        frames,
        bones,
        max_influences: fits
            .iter()
            .map(|s| s.weights.max_influences)
            .max()
            .unwrap_or(fit_opts.max_influences),
        method: crate::report::variant_name(&fit_opts.method),
        init: init_name(fit_opts),
        bone_model: crate::report::variant_name(&fit_opts.bone_model),
        iterations: history.iter().filter(|h| h.iteration > 0).count(),
        seconds: started.elapsed().as_secs_f64(),
        error: error_detail.metrics.into(),
        fit_error: fit_error.metrics.into(),
        bandwidth: Bandwidth::of_floats(
            src.num_vertices(),
            fits.iter()
                .zip(&skeletons)
                .map(|(f, sk)| Bandwidth::skin_floats(f.num_bones, sk.is_some()))
                .sum(),
        ),
        bytes: Bytes {
            input: io::input_bytes(inputs, &opts.read, &src),
            output: bytes.len() as u64,
        },
        seed: fit_opts.seed,
        options: crate::report::options_of(fit_opts),
        threads: rayon::current_num_threads(),
        groups,
        history,
        warnings,
        search,
        keep_skeleton: None,
    };
    Ok(Compressed {
        report,
        error_detail,
        mesh,
    })
}

/// Compares what a viewer shows of the file `bytes` (to be written at `path`) with `input`,
/// frame by frame in world space, the scale being `diag`, the world-space rest-pose diagonal of
/// the input; decodes it a block of frames at a time: only one block of positions is held at
/// once. `by_name`: the written file may hold the groups in another order; each input group
/// is compared with the first written one of its name and size.
pub(crate) fn measure_written(
    path: &Path,
    bytes: &[u8],
    opts: &ReadOptions,
    input: &Source,
    diag: f64,
    by_name: bool,
) -> Result<ErrorReport> {
    let n = input.num_vertices();
    let frames = input.num_frames();
    let block = (memory::MEASURE_BLOCK_BYTES / (12 * n.max(1))).max(1);
    let mut acc = ErrorAccumulator::new(n, diag);
    let mut start = 0;
    let mismatch = |vertices: usize, total: usize| {
        Error::Internal(format!(
            "the written file reads back as {vertices} vertices × {total} frames, the input has {n} × {frames}"
        ))
    };
    let doc = GltfFile::from_bytes(path, bytes).map_err(unreadable)?;
    let total = read::read_document_blocks(&doc, opts, block, &mut |groups, clips| {
        let groups = match by_name {
            true => in_input_order(input, groups).ok_or_else(|| mismatch(0, start))?,
            false => groups,
        };
        let got: usize = clips.iter().map(|c| c.times.len()).sum();
        let vertices: usize = groups.iter().map(|g| g.animation.num_vertices()).sum();
        if start + got > frames || vertices != n {
            return Err(mismatch(vertices, start + got));
        }
        for p in 0..got {
            let written: Vec<[f32; 3]> = groups.iter().flat_map(|g| g.world_frame(p)).collect();
            acc.add_frame(&input.world_frame(start + p), &written);
        }
        start += got;
        Ok(())
    })
    .map_err(unreadable)?;
    if total != frames || start != frames {
        return Err(mismatch(n, total));
    }
    Ok(acc.finish())
}

/// `written` in the order of `input.groups`, matched by name and vertex count (None when one
/// has no match).
fn in_input_order(input: &Source, written: Vec<AnimatedGroup>) -> Option<Vec<AnimatedGroup>> {
    let mut left: Vec<Option<AnimatedGroup>> = written.into_iter().map(Some).collect();
    input
        .groups
        .iter()
        .map(|g| {
            let n = g.animation.num_vertices();
            let k = left.iter().position(|w| {
                w.as_ref()
                    .is_some_and(|w| w.name == g.name && w.animation.num_vertices() == n)
            })?;
            left[k].take()
        })
        .collect()
}

/// An error reading back the written file: a bug.
fn unreadable(e: Error) -> Error {
    match e {
        Error::Internal(_) => e,
        other => Error::Internal(format!("the written file does not read back: {other}")),
    }
}

/// `target` (world space; relative bounds against `world_diag`) in the units of `g`'s fit
/// space: divided by the largest scale its world transform applies in any frame.
pub(crate) fn group_target(target: &Target, world_diag: f64, g: &AnimatedGroup) -> Target {
    let scale = g
        .to_world
        .iter()
        .map(|m| m.fixed_view::<3, 3>(0, 0).singular_values().max())
        .fold(0.0, f64::max);
    let scale = if scale > 0.0 { scale } else { 1.0 };
    let local = |b: Option<Bound>| b.map(|b| Bound::absolute(b.resolve(world_diag) / scale));
    Target {
        rms: local(target.rms),
        max_distance: local(target.max_distance),
    }
}

/// The rest mesh as placed in the world at frame 0, with each vertex's RMS distance in the
/// written file and its dominant bone (numbered over all skeletons in order).
pub(crate) fn rest_mesh(src: &Source, fits: &[Skinning], detail: &ErrorReport) -> Mesh {
    let mut mesh = Mesh {
        positions: Vec::new(),
        triangles: Vec::new(),
        error: detail.vertex_rms.clone(),
        bone: Vec::new(),
    };
    let mut bone_base = 0;
    for (g, s) in src.groups.iter().zip(fits) {
        let base = mesh.positions.len() as u32;
        let m = g.to_world[0];
        mesh.positions.extend(
            g.animation
                .rest
                .iter()
                .map(|r| -> [f64; 3] { (m * r.push(1.0)).xyz().into() }),
        );
        mesh.triangles
            .extend(g.animation.triangles.iter().map(|t| t.map(|v| v + base)));
        let k = s.weights.max_influences;
        mesh.bone
            .extend((0..g.animation.num_vertices()).map(|i| s.weights.bones[i * k] + bone_base));
        bone_base += s.num_bones as u32;
    }
    mesh
}

/// Bounding-box diagonal of the rest poses placed in the world as at frame 0.
pub(crate) fn world_rest_diagonal(src: &Source) -> f64 {
    skinfit_core::animation::bounding_diagonal(src.groups.iter().flat_map(|g| {
        let m = g.to_world[0];
        g.animation
            .rest
            .iter()
            .map(move |r| (m * r.push(1.0)).xyz())
    }))
}

/// The error of the fitted models as solved, from one deformation of each frame: each
/// group's in its own fit space (as `skinfit_core::metrics::measure_fit`, scaled by its
/// rest-pose diagonal) and all groups together in world space (like `measure_written`, scaled
/// by `world_diag`).
fn fit_errors(src: &Source, world_diag: f64, fits: &[Skinning]) -> (Vec<ErrorReport>, ErrorReport) {
    let mut per_group: Vec<ErrorAccumulator> = src
        .groups
        .iter()
        .map(|g| ErrorAccumulator::new(g.animation.num_vertices(), g.animation.rest_diagonal()))
        .collect();
    let mut world = ErrorAccumulator::new(src.num_vertices(), world_diag);
    let mut deformed = Vec::new();
    for p in 0..src.num_frames() {
        let mut approx = Vec::with_capacity(src.num_vertices());
        for ((g, s), acc) in src.groups.iter().zip(fits).zip(&mut per_group) {
            g.deform(s, p, &mut deformed);
            acc.add_frame(g.animation.frame(p), &deformed);
            approx.extend(g.world_points(p, &deformed));
        }
        world.add_frame(&src.world_frame(p), &approx);
    }
    (
        per_group
            .into_iter()
            .map(ErrorAccumulator::finish)
            .collect(),
        world.finish(),
    )
}

fn init_name(opts: &FitOptions) -> String {
    opts.init.name().into()
}

/// Core errors about options keep their form; others name the input (and, for a missing
/// rig, the flag that asked for it).
fn contextualise(file: &Path, e: skinfit_core::Error) -> Error {
    match e {
        skinfit_core::Error::InvalidOption { .. } => Error::Fit(e),
        skinfit_core::Error::NoRig { init } => Error::input(
            file,
            format!(
                "--init {} needs a skinned input; this animation has no skin",
                init.name()
            ),
        ),
        other => Error::input(file, other.to_string()),
    }
}
