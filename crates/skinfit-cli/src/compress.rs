//! `skinfit compress`: read → fit every animated group → write → decode the written file
//! again and measure its error → rename it into place → report.

use crate::cli::CompressArgs;
use crate::error::{Error, Result};
use crate::gltf_doc::GltfFile;
use crate::gltf_read::{self, ReadOptions};
use crate::gltf_write::{self, Format};
use crate::input;
use crate::memory;
use crate::output::{check_output, PendingFile};
use crate::progress::Progress;
use crate::report::{Bandwidth, Bytes, GroupReport, HistoryEntry, PhaseStop, Report};
use crate::source::Source;
use skinfit_core::metrics::{measure_fit, ErrorAccumulator, ErrorReport};
use skinfit_core::{FitOptions, Init, Skinning};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The outcome of one input: the report, plus the per-frame and per-vertex error of the
/// written file (for plots).
pub struct Compressed {
    pub report: Report,
    pub error_detail: ErrorReport,
}

/// Compresses `inputs` (one input; several only for OBJ frames) into `output`.
pub fn compress(
    inputs: &[PathBuf],
    output: &Path,
    args: &CompressArgs,
    progress: &Progress,
) -> Result<Compressed> {
    let started = Instant::now();
    let first = &inputs[0];
    check_output(first, output, args.force)?;
    let format = Format::from_path(output)?;
    let opts = args.fit_options();
    let mut warnings = Vec::new();
    if opts.max_influences > 4 {
        warnings.push(format!(
            "{} influences are written as JOINTS_0/WEIGHTS_0 + JOINTS_1/WEIGHTS_1; three.js and many engines read only the first 4",
            opts.max_influences
        ));
    }

    progress.phase(&format!("reading {}", first.display()));
    let src = input::read_source(inputs, &args.read)?;
    warnings.extend(crate::gltf_read::scene_notes(&src));
    let frames = src.num_frames();
    let limit = args.read.memory_limit();
    memory::check(
        &format!(
            "{} ({} vertices × {frames} frames)",
            first.display(),
            src.num_vertices()
        ),
        memory::estimate_compress(src.num_vertices(), frames, &opts),
        limit,
    )?;

    let mut fits = Vec::with_capacity(src.groups.len());
    let mut groups = Vec::with_capacity(src.groups.len());
    let mut history = Vec::new();
    for g in &src.groups {
        progress.phase(&format!(
            "fitting {} ({} vertices)",
            g.name,
            g.animation.num_vertices()
        ));
        let given = g.rig.as_ref().map(|r| &r.skinning);
        let opts = clamp_to_rig(&opts, given, &g.name, &mut warnings);
        if opts.smooth > 0.0 && !skinfit_core::linear::smooths(&g.animation, &opts) {
            warnings.push(format!(
                "{}: --smooth needs the mesh's triangles and it has none (a .pc2 without \
                 --mesh?): nothing is smoothed",
                g.name
            ));
        }
        let fitted = skinfit_core::fit(&g.animation, &opts, given, &|r| progress.iteration(r))
            .map_err(|e| contextualise(first, e))?;
        let fit_error = measure_fit(&g.animation, &fitted.skinning);
        let entries: Vec<HistoryEntry> = fitted.history.iter().map(HistoryEntry::from).collect();
        history.extend(entries.iter().cloned());
        groups.push(GroupReport {
            name: g.name.clone(),
            vertices: g.animation.num_vertices(),
            bones: fitted.skinning.num_bones,
            fit_error: fit_error.metrics.into(),
            stopped: PhaseStop::of(&fitted),
            history: entries,
        });
        fits.push(fitted.skinning);
    }

    // The file is measured from its bytes before it is written, so that it is on disk only
    // for the moment of writing and renaming.
    let bytes = gltf_write::write_skinned(&src, &fits, format)?;
    progress.phase("measuring the written file");
    let read_opts = ReadOptions {
        clip: None,
        fps: args.read.fps,
        merge: false,
        max_bytes: None,
    };
    let error_detail = measure_written(output, &bytes, &read_opts, &src)?;
    progress.phase(&format!("writing {}", output.display()));
    PendingFile::write(output, &bytes)?.commit(args.force)?;

    let bones: usize = fits.iter().map(|s| s.num_bones).sum();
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
            .unwrap_or(opts.max_influences),
        method: format!("{:?}", opts.method).to_lowercase(),
        init: init_name(&opts),
        bone_model: format!("{:?}", opts.bone_model).to_lowercase(),
        iterations: history.iter().filter(|h| h.iteration > 0).count(),
        seconds: started.elapsed().as_secs_f64(),
        error: error_detail.metrics.into(),
        fit_error: fit_error(&src, &fits).metrics.into(),
        bandwidth: Bandwidth::new(src.num_vertices(), bones),
        bytes: Bytes {
            input: input::input_bytes(inputs, &args.read),
            output: bytes.len() as u64,
        },
        seed: opts.seed,
        threads: rayon::current_num_threads(),
        groups,
        history,
        warnings,
    };
    Ok(Compressed {
        report,
        error_detail,
    })
}

/// Compares what a viewer shows of `written` with the input, frame by frame in world space.
/// The scale is the world-space rest-pose diagonal of the input.
pub fn compare_sources(input: &Source, written: &Source) -> Result<ErrorReport> {
    let (n, frames) = (input.num_vertices(), input.num_frames());
    let written_frames = written.num_frames();
    if written.num_vertices() != n || written_frames != frames {
        return Err(Error::Internal(format!(
            "the written file reads back as {} vertices × {written_frames} frames, the input has {n} × {frames}",
            written.num_vertices()
        )));
    }
    let mut acc = ErrorAccumulator::new(n, world_rest_diagonal(input));
    for p in 0..frames {
        acc.add_frame(&input.world_frame(p), &written.world_frame(p));
    }
    Ok(acc.finish())
}

/// [`compare_sources`] of the file `bytes` (to be written at `path`) with `input`, decoding
/// it a block of frames at a time: only one block of its positions is held at once.
fn measure_written(
    path: &Path,
    bytes: &[u8],
    opts: &ReadOptions,
    input: &Source,
) -> Result<ErrorReport> {
    let n = input.num_vertices();
    let frames = input.num_frames();
    let block = (memory::MEASURE_BLOCK_BYTES / (12 * n.max(1))).max(1);
    let mut acc = ErrorAccumulator::new(n, world_rest_diagonal(input));
    for start in (0..frames).step_by(block) {
        let end = (start + block).min(frames);
        let (written, total) = GltfFile::from_bytes(path, bytes)
            .and_then(|doc| gltf_read::read_document_frames(doc, opts, start..end))
            .map_err(|e| Error::Internal(format!("the written file does not read back: {e}")))?;
        let got = written.num_frames();
        if total != frames || got != end - start || written.num_vertices() != n {
            return Err(Error::Internal(format!(
                "the written file reads back as {} vertices × {total} frames, the input has {n} × {frames}",
                written.num_vertices()
            )));
        }
        for p in start..end {
            acc.add_frame(&input.world_frame(p), &written.world_frame(p - start));
        }
    }
    Ok(acc.finish())
}

/// Bounding-box diagonal of the rest poses placed in the world as at frame 0.
fn world_rest_diagonal(src: &Source) -> f64 {
    skinfit_core::animation::bounding_diagonal(src.groups.iter().flat_map(|g| {
        let m = g.to_world[0];
        g.animation
            .rest
            .iter()
            .map(move |r| (m * r.push(1.0)).xyz())
    }))
}

/// The error of the fitted models as solved, in world space like `compare_sources`.
fn fit_error(src: &Source, fits: &[Skinning]) -> ErrorReport {
    let frames = src.num_frames();
    let mut acc = ErrorAccumulator::new(src.num_vertices(), world_rest_diagonal(src));
    for p in 0..frames {
        let mut approx = Vec::with_capacity(src.num_vertices());
        for (g, s) in src.groups.iter().zip(fits) {
            let m = g.to_world[p];
            approx.extend(g.animation.rest.iter().enumerate().map(|(i, r)| {
                let v = m * s.deform_vertex(p, i, r).push(1.0);
                [v.x as f32, v.y as f32, v.z as f32]
            }));
        }
        acc.add_frame(&src.world_frame(p), &approx);
    }
    acc.finish()
}

fn init_name(opts: &FitOptions) -> String {
    match opts.init {
        skinfit_core::Init::Auto => "auto",
        skinfit_core::Init::RandomWeights => "random-weights",
        skinfit_core::Init::GivenBones => "given-bones",
        skinfit_core::Init::GivenWeights => "given-weights",
    }
    .into()
}

/// Core errors about options keep their form; others name the input.
fn contextualise(file: &Path, e: skinfit_core::Error) -> Error {
    match e {
        skinfit_core::Error::InvalidOption { .. } => Error::Fit(e),
        other => Error::input(file, other.to_string()),
    }
}

/// With `--init given-*` the rig fixes B; a rig with fewer joints than `--max-influences`
/// gets K = B (with a warning) rather than an error, since the user did not choose B.
fn clamp_to_rig(
    opts: &FitOptions,
    rig: Option<&Skinning>,
    name: &str,
    warnings: &mut Vec<String>,
) -> FitOptions {
    let mut o = opts.clone();
    if let (Init::GivenBones | Init::GivenWeights, Some(r)) = (o.init, rig) {
        if o.max_influences > r.num_bones {
            warnings.push(format!(
                "{name}: its skin has {} joints, so at most {} influences per vertex",
                r.num_bones, r.num_bones
            ));
            o.max_influences = r.num_bones;
        }
    }
    o
}
