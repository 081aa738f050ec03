//! The command line: every flag, its default, its meaning and its check, in one place, and
//! the one translation of flags into the library's plain options ([`CompressOptions`],
//! [`ReadOptions`]). Nothing else in the crate sees a clap type.

use crate::error::{Error, Result};
use crate::io::ReadOptions;
use crate::pipeline::{BoneSearch, CompressOptions, DEFAULT_MAX_BONES};
use crate::units::ErrorBound;
use clap::{Args, Parser, Subcommand, ValueEnum};
use skinfit_core::options::{CountRange, RealRange};
use skinfit_core::skeleton::RefitOptions;
use skinfit_core::{BoneModel, FitOptions, Init, LbfgsOptions, Method, Target};
use std::path::PathBuf;

const EXAMPLES: &str = "\
Examples:
  skinfit compress horse.glb horse-skinned.glb --bones 20
  skinfit compress horse.glb horse-skinned.glb --max-error 0.1%
  skinfit compress horse.glb horse-skinned.glb --max-distance 2mm --max-bones 64
  skinfit compress horse.glb horse-rig.glb --bones 20 --skeleton
  skinfit compress CesiumMan.glb cesium-refit.glb --init given-bones
  skinfit compress gallop.pc2 gallop.glb --mesh gallop.obj --bones 20 --report gallop.json
  skinfit compress cloth.pc2 cloth.glb --mesh cloth.obj --bones 30 --smooth 0.01
  skinfit compress assets/*.glb --out-dir skinned/ -q --report batch.json
  skinfit bake CesiumMan.glb cesium.pc2
  skinfit inspect Fox.glb

Exit codes: 0 success, 2 bad input or usage, 1 internal error, 3 an error target was not met
within --max-bones (the best file found is written).

More: docs/options.md (this reference), docs/error-targets.md, docs/methods.md.";

/// Turn mesh animations into linear blend skinning (bones + weights) and write skinned glTF.
#[derive(Debug, Parser)]
#[command(name = "skinfit", version, after_help = EXAMPLES)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fit bones and weights to an animation and write a skinned glTF.
    #[command(after_help = EXAMPLES, next_line_help = true)]
    Compress(Box<CompressArgs>),
    /// Write the world-space vertex positions skinfit reads from an input as a PC2 cache.
    Bake(BakeArgs),
    /// List what an input holds and what `compress` would convert.
    Inspect(InspectArgs),
}

/// How the input is read (shared by every command).
#[derive(Debug, Args, Clone, Default)]
pub struct ReadArgs {
    /// Fit only the glTF animation of this name (default: all clips together).
    #[arg(verbatim_doc_comment, long, value_name = "NAME", help_heading = INPUT)]
    pub clip: Option<String>,
    /// Sample at k/F seconds instead of at the clip's keyframe times. [range: x > 0]
    #[arg(verbatim_doc_comment, long, allow_negative_numbers = true, value_name = "F", value_parser = real(ReadOptions::FPS_RANGE), help_heading = INPUT)]
    pub fps: Option<f64>,
    /// Put all animated meshes on one skeleton (default: one skeleton each).
    #[arg(verbatim_doc_comment, long, help_heading = INPUT)]
    pub merge: bool,
    /// Rest mesh (.obj) with the faces, UVs and normals of a .pc2 point cache.
    #[arg(verbatim_doc_comment, long, value_name = "REST.obj", help_heading = INPUT)]
    pub mesh: Option<PathBuf>,
    /// Refuse jobs estimated to need more memory than this many MiB (default: half of RAM).
    /// [range: n ≥ 1]
    #[arg(verbatim_doc_comment, long, value_name = "MIB", value_parser = count_u64(MAX_MEMORY_RANGE), help_heading = INPUT)]
    pub max_memory: Option<u64>,
}

impl ReadArgs {
    /// The read options these flags ask for; the memory limit is `--max-memory`, or half of
    /// the physical memory.
    pub fn read_options(&self) -> ReadOptions {
        ReadOptions {
            clip: self.clip.clone(),
            fps: self.fps,
            merge: self.merge,
            mesh: self.mesh.clone(),
            max_bytes: Some(
                self.max_memory
                    .map(|m| m.saturating_mul(1 << 20))
                    .unwrap_or_else(crate::memory::default_limit),
            ),
        }
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum InitArg {
    /// Cluster the vertex trajectories into B rigid parts.
    Auto,
    /// Random K-sparse weights (seeded), then the bones.
    RandomWeights,
    /// A skinned input's own joints (B is the input's), then the weights.
    GivenBones,
    /// A skinned input's own weights (B is the input's), then the bones.
    GivenWeights,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum BoneModelArg {
    /// Rotation and translation: exact in glTF.
    Rigid,
    /// Any 3×4 affine map: fits better, written as the closest TRS.
    Affine,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MethodArg {
    /// Alternating least squares in a reduced basis of the trajectories, to convergence.
    Reduced,
    /// Alternating least squares over all the frames.
    Linear,
    /// L-BFGS on the weights and bones together.
    Lbfgs,
    /// Linear, then L-BFGS from its result: the least error, at 5–10× the time.
    Both,
}

#[derive(Debug, Args)]
pub struct CompressArgs {
    /// INPUT OUTPUT, or several inputs with --out-dir. Inputs: .glb, .gltf, .pc2 (with
    /// --mesh), a directory of .obj frames, or several .obj files.
    #[arg(verbatim_doc_comment, required = true, value_name = "FILES")]
    pub files: Vec<PathBuf>,
    /// Write each input's result here as NAME.glb (then every FILE is an input).
    #[arg(verbatim_doc_comment, long, value_name = "DIR", help_heading = OUTPUT)]
    pub out_dir: Option<PathBuf>,
    /// B, the number of bones [default: 16, or searched with --max-error/--max-distance].
    /// [range: n ≥ 1, at most one a vertex]
    #[arg(verbatim_doc_comment, short = 'b', long, value_parser = count(FitOptions::BONES_RANGE), conflicts_with_all = ["max_error", "max_distance"], help_heading = BONES)]
    pub bones: Option<usize>,
    /// Fit the fewest bones whose written file has at most this coordinate RMS error (the
    /// report's `rms`): 0.5mm, 2cm, 0.001m, a plain number (model units; glTF: metres), or
    /// 0.1% / 1‰ of the rest pose's bounding-box diagonal. [range: x > 0]
    #[arg(verbatim_doc_comment, long, value_name = "ERROR", allow_hyphen_values = true, value_parser = crate::units::parse_bound, help_heading = BONES)]
    pub max_error: Option<ErrorBound>,
    /// Fit the fewest bones whose written file moves no vertex in any frame farther than this
    /// from the input (units as --max-error); with --max-error, both must hold. [range: x > 0]
    #[arg(verbatim_doc_comment, long, value_name = "DISTANCE", allow_hyphen_values = true, value_parser = crate::units::parse_bound, help_heading = BONES)]
    pub max_distance: Option<ErrorBound>,
    /// The most bones a search may give one skeleton. [range: n ≥ 1]
    #[arg(verbatim_doc_comment, long, default_value_t = DEFAULT_MAX_BONES, value_parser = count(FitOptions::BONES_RANGE), help_heading = BONES)]
    pub max_bones: usize,
    /// K, the most bones per vertex (three.js and most engines read only 4)
    /// [default: 4, or B when B < 4 without --keep-skeleton]. [range: 1 ≤ n ≤ 8, at most B]
    #[arg(verbatim_doc_comment, short = 'k', long, value_parser = count(FitOptions::MAX_INFLUENCES_RANGE), help_heading = BONES)]
    pub max_influences: Option<usize>,
    /// How the first bones and weights are chosen.
    #[arg(verbatim_doc_comment, long, value_enum, default_value_t = InitArg::Auto, help_heading = SOLVER)]
    pub init: InitArg,
    /// What a bone transform may be (the report gives the error of the model and of the file).
    #[arg(verbatim_doc_comment, long, value_enum, default_value_t = BoneModelArg::Rigid, help_heading = SOLVER)]
    pub bone_model: BoneModelArg,
    /// The solver (docs/methods.md compares them).
    #[arg(verbatim_doc_comment, long, value_enum, default_value_t = MethodArg::Reduced, help_heading = SOLVER)]
    pub method: MethodArg,
    /// Most iterations of the linear method (0: the initialisation alone). [range: n ≥ 0]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().iterations, value_parser = count(FitOptions::ITERATIONS_RANGE), help_heading = LINEAR)]
    pub iterations: usize,
    /// Stop the linear method when the error's relative decrease stays below this.
    /// [range: 0 < x < 1]
    #[arg(verbatim_doc_comment, long, allow_negative_numbers = true, default_value_t = FitOptions::default().tolerance, value_parser = real(FitOptions::TOLERANCE_RANGE), help_heading = LINEAR)]
    pub tolerance: f64,
    /// Iterations in a row below --tolerance before stopping. [range: n ≥ 1]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().patience, value_parser = count(FitOptions::PATIENCE_RANGE), help_heading = LINEAR)]
    pub patience: usize,
    /// Stop the reduced method when the error's relative decrease per iteration (mean over 5)
    /// is below this. [range: 0 < x < 1]
    #[arg(verbatim_doc_comment, long, allow_negative_numbers = true, default_value_t = FitOptions::default().reduced_tolerance, value_parser = real(FitOptions::REDUCED_TOLERANCE_RANGE), help_heading = REDUCED)]
    pub reduced_tolerance: f64,
    /// The reduced method's basis leaves out at most this share of the motion.
    /// [range: 0 < x < 1]
    #[arg(verbatim_doc_comment, long, allow_negative_numbers = true, default_value_t = FitOptions::default().basis_tolerance, value_parser = real(FitOptions::BASIS_TOLERANCE_RANGE), help_heading = REDUCED)]
    pub basis_tolerance: f64,
    /// Bone relocations the reduced method tries once converged: each moves the most redundant
    /// bone to where the error is largest, converges again and keeps the better (0 = none).
    /// [range: 0 ≤ n ≤ 16]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().relocations, value_parser = count(FitOptions::RELOCATIONS_RANGE), help_heading = REDUCED)]
    pub relocations: usize,
    /// The pruning start of the reduced method: cluster ⌈(1 + SHARE)·B⌉ bones, remove the
    /// cheapest until B are left, then trade bones while a trade pays (0 = cluster B bones).
    /// [range: 0 ≤ x ≤ 4]
    #[arg(verbatim_doc_comment, long, value_name = "SHARE", default_value_t = FitOptions::default().prune, value_parser = real(FitOptions::PRUNE_RANGE), help_heading = REDUCED)]
    pub prune: f64,
    /// The pruning start runs on a strided sample of about this many vertices (all when fewer).
    /// [range: n ≥ 1]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().prune_sample_vertices, value_parser = count(FitOptions::PRUNE_SAMPLE_RANGE), help_heading = REDUCED)]
    pub prune_sample_vertices: usize,
    /// The pruning start runs on a strided sample of about this many frames (all when fewer).
    /// [range: n ≥ 1]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().prune_sample_frames, value_parser = count(FitOptions::PRUNE_SAMPLE_RANGE), help_heading = REDUCED)]
    pub prune_sample_frames: usize,
    /// Most trades the pruning start tries: each adds --trade-bones bones where the error is
    /// largest, converges, removes as many and is kept if it pays --trade-gain (0 = none).
    /// [range: 0 ≤ n ≤ 16]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().trades, value_parser = count(FitOptions::TRADES_RANGE), help_heading = REDUCED)]
    pub trades: usize,
    /// Bones one trade adds and removes. [range: n ≥ 1]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().trade_bones, value_parser = count(FitOptions::TRADE_BONES_RANGE), help_heading = REDUCED)]
    pub trade_bones: usize,
    /// A trade (or a split) is kept if it lowers the squared error by more than this share.
    /// [range: 0 ≤ x ≤ 1]
    #[arg(verbatim_doc_comment, long, value_name = "SHARE", allow_negative_numbers = true, default_value_t = FitOptions::default().trade_gain, value_parser = real(FitOptions::TRADE_GAIN_RANGE), help_heading = REDUCED)]
    pub trade_gain: f64,
    /// Most splits the pruning start tries after its trades: the bone with the most error
    /// gives half its vertices to the most redundant bone, converges and is kept if it pays
    /// --trade-gain (0 = none; on exact LBS data 2–4 recover most rigs, at a descent each).
    /// [range: 0 ≤ n ≤ 16]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().splits, value_parser = count(FitOptions::SPLITS_RANGE), help_heading = REDUCED)]
    pub splits: usize,
    /// Runs of the pruning start from clusterings of different seeds (the first --seed's),
    /// the one of least error going on: less dependence on the seed, at about one pruning
    /// start's time each (they run in parallel). [range: 1 ≤ n ≤ 32]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().restarts, value_parser = count(FitOptions::RESTARTS_RANGE), help_heading = REDUCED)]
    pub restarts: usize,
    /// L-BFGS stops when (fᵏ − fᵏ⁺¹)/max(|fᵏ|, |fᵏ⁺¹|, 1) ≤ FTOL. [range: 0 < x < 1]
    #[arg(verbatim_doc_comment, long, allow_negative_numbers = true, default_value_t = LbfgsOptions::default().ftol, value_parser = real(LbfgsOptions::FTOL_RANGE), help_heading = LBFGS)]
    pub ftol: f64,
    /// λ of the L-BFGS affinity penalty λ Σᵢ (Σ_b w_ib − 1)². [range: x ≥ 0]
    #[arg(verbatim_doc_comment, long, allow_negative_numbers = true, default_value_t = LbfgsOptions::default().lambda, value_parser = real(LbfgsOptions::LAMBDA_RANGE), help_heading = LBFGS)]
    pub lambda: f64,
    /// Most L-BFGS iterations of the method (--skeleton's stage on the rig has its own:
    /// --skeleton-lbfgs-iterations). [range: n ≥ 0]
    #[arg(verbatim_doc_comment, long, default_value_t = LbfgsOptions::default().max_iterations, value_parser = count_u64(LbfgsOptions::MAX_ITERATIONS_RANGE), help_heading = LBFGS)]
    pub lbfgs_iterations: u64,
    /// Weight smoothness over mesh neighbours (0 = off; with it, reduced runs the linear
    /// method and both skips L-BFGS: they have no smoothness term). [range: x ≥ 0]
    #[arg(verbatim_doc_comment, long, allow_negative_numbers = true, default_value_t = FitOptions::default().smooth, value_parser = real(FitOptions::SMOOTH_RANGE), help_heading = SOLVER)]
    pub smooth: f64,
    /// Seed of every random choice: the same input and seed give the same file for any
    /// number of threads. [range: n ≥ 0]
    #[arg(verbatim_doc_comment, long, default_value_t = FitOptions::default().seed, value_parser = count_u64(FitOptions::SEED_RANGE), help_heading = SOLVER)]
    pub seed: u64,
    /// Find a joint hierarchy over the bones and re-fit under it: the file gets a rig (joints
    /// in a tree, fixed bone lengths, rotation tracks below the root). Rigid bones only.
    #[arg(verbatim_doc_comment, long, help_heading = BONES)]
    pub skeleton: bool,
    /// Keep the input's rig (joints, hierarchy, bind matrices, tracks) and turn its animated
    /// morph targets into --bones new joints under its joints (or as few as --max-error
    /// needs); only the weights of vertices a morph moves are solved again. Skinned input
    /// with morph targets only.
    #[arg(verbatim_doc_comment, long, conflicts_with = "skeleton", help_heading = BONES)]
    pub keep_skeleton: bool,
    /// Most iterations of the --skeleton re-fit. [range: n ≥ 0]
    #[arg(verbatim_doc_comment, long, default_value_t = RefitOptions::default().iterations, value_parser = count(SKELETON_ITERATIONS_RANGE), help_heading = BONES)]
    pub skeleton_iterations: usize,
    /// Most L-BFGS iterations on the rig after the --skeleton re-fit (it stops earlier by
    /// its own test; 0 = none). [range: n ≥ 0]
    #[arg(verbatim_doc_comment, long, default_value_t = RefitOptions::default().lbfgs_iterations, value_parser = count_u64(LbfgsOptions::MAX_ITERATIONS_RANGE), help_heading = BONES)]
    pub skeleton_lbfgs_iterations: u64,
    /// Worker threads (default: all cores). [range: n ≥ 1]
    #[arg(verbatim_doc_comment, short = 'j', long, value_parser = count(THREADS_RANGE), help_heading = SOLVER)]
    pub threads: Option<usize>,
    /// Write the report as JSON (also, as an error record, when the run fails).
    #[arg(verbatim_doc_comment, long, value_name = "FILE.json", help_heading = OUTPUT)]
    pub report: Option<PathBuf>,
    /// Write a self-contained HTML page with the summary and plots of the error.
    #[arg(verbatim_doc_comment, long, value_name = "FILE.html", help_heading = OUTPUT)]
    pub report_html: Option<PathBuf>,
    /// Overwrite an existing output.
    #[arg(verbatim_doc_comment, short = 'f', long, help_heading = OUTPUT)]
    pub force: bool,
    /// No progress and no summary.
    #[arg(verbatim_doc_comment, short, long, help_heading = OUTPUT)]
    pub quiet: bool,
    /// More detail: the error after every iteration, and each stage of the fit
    /// (prunings, trades, splits, relocations, the swap stage) as it ends.
    #[arg(verbatim_doc_comment, short, long, help_heading = OUTPUT)]
    pub verbose: bool,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// One input (or one OBJ frame set) of `compress` and where its result goes.
#[derive(Debug, Clone, PartialEq)]
pub struct Job {
    pub inputs: Vec<PathBuf>,
    pub output: PathBuf,
}

impl CompressArgs {
    /// The jobs the FILES and `--out-dir` ask for (checked: the directory exists, an output
    /// is given, `--report-html` has a single job).
    pub fn jobs(&self) -> Result<Vec<Job>> {
        let jobs = match &self.out_dir {
            Some(dir) => {
                if !dir.is_dir() {
                    return Err(Error::Usage(format!(
                        "--out-dir {} is not a directory",
                        dir.display()
                    )));
                }
                self.files
                    .iter()
                    .map(|f| {
                        let stem = f
                            .file_stem()
                            .map(|s| s.to_string_lossy().into_owned())
                            .unwrap_or_else(|| "out".into());
                        Job {
                            inputs: vec![f.clone()],
                            output: dir.join(format!("{stem}.glb")),
                        }
                    })
                    .collect()
            }
            None => match self.files.as_slice() {
                [] | [_] => {
                    return Err(Error::Usage(
                        "compress needs INPUT OUTPUT (or several inputs with --out-dir DIR)".into(),
                    ))
                }
                [inputs @ .., output] => vec![Job {
                    inputs: inputs.to_vec(),
                    output: output.clone(),
                }],
            },
        };
        if jobs.len() > 1 && self.report_html.is_some() {
            return Err(Error::Usage("--report-html takes a single input".into()));
        }
        Ok(jobs)
    }

    /// The pipeline options these flags ask for.
    pub fn options(&self) -> CompressOptions {
        let mut fit = self.fit_options();
        if self.keep_skeleton && self.max_influences.is_none() {
            // a moved vertex blends its own joints with the added ones, whatever their number
            fit.max_influences = FitOptions::default().max_influences;
        }
        CompressOptions {
            fit,
            read: self.read.read_options(),
            force: self.force,
            search: self.search(),
            skeleton: self.skeleton.then_some(RefitOptions {
                iterations: self.skeleton_iterations,
                lbfgs_iterations: self.skeleton_lbfgs_iterations,
                ..RefitOptions::default()
            }),
            keep_skeleton: self.keep_skeleton,
        }
    }

    /// The bone search `--max-error`/`--max-distance` ask for, if any.
    pub fn search(&self) -> Option<BoneSearch> {
        if self.max_error.is_none() && self.max_distance.is_none() {
            return None;
        }
        let described = [
            ("--max-error", &self.max_error),
            ("--max-distance", &self.max_distance),
        ]
        .iter()
        .filter_map(|(flag, b)| b.as_ref().map(|b| format!("{flag} {b}")))
        .collect::<Vec<_>>()
        .join(" ");
        Some(BoneSearch {
            target: Target {
                rms: self.max_error.as_ref().map(|b| b.bound),
                max_distance: self.max_distance.as_ref().map(|b| b.bound),
            },
            max_bones: self.max_bones,
            described,
        })
    }

    /// The solver options these flags ask for.
    pub fn fit_options(&self) -> FitOptions {
        let bones = self.bones.unwrap_or(FitOptions::default().bones);
        FitOptions {
            bones,
            max_influences: self
                .max_influences
                .unwrap_or(FitOptions::default().max_influences.min(bones)),
            init: match self.init {
                InitArg::Auto => Init::Auto,
                InitArg::RandomWeights => Init::RandomWeights,
                InitArg::GivenBones => Init::GivenBones,
                InitArg::GivenWeights => Init::GivenWeights,
            },
            bone_model: match self.bone_model {
                BoneModelArg::Rigid => BoneModel::Rigid,
                BoneModelArg::Affine => BoneModel::Affine,
            },
            method: match self.method {
                MethodArg::Linear => Method::Linear,
                MethodArg::Lbfgs => Method::Lbfgs,
                MethodArg::Both => Method::Both,
                MethodArg::Reduced => Method::Reduced,
            },
            iterations: self.iterations,
            tolerance: self.tolerance,
            patience: self.patience,
            reduced_tolerance: self.reduced_tolerance,
            basis_tolerance: self.basis_tolerance,
            swap_stage: FitOptions::default().swap_stage,
            relocations: self.relocations,
            prune: self.prune,
            prune_sample_vertices: self.prune_sample_vertices,
            prune_sample_frames: self.prune_sample_frames,
            trades: self.trades,
            trade_bones: self.trade_bones,
            trade_gain: self.trade_gain,
            splits: self.splits,
            restarts: self.restarts,
            seed: self.seed,
            smooth: self.smooth,
            lbfgs: LbfgsOptions {
                ftol: self.ftol,
                lambda: self.lambda,
                max_iterations: self.lbfgs_iterations,
                ..LbfgsOptions::default()
            },
        }
    }
}

#[derive(Debug, Args)]
pub struct BakeArgs {
    /// Input animation (.glb, .gltf, .pc2 with --mesh, OBJ frames).
    pub input: PathBuf,
    /// Output point cache (.pc2).
    pub output: PathBuf,
    /// Overwrite an existing output.
    #[arg(verbatim_doc_comment, short = 'f', long)]
    pub force: bool,
    #[command(flatten)]
    pub read: ReadArgs,
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Input animation.
    pub input: PathBuf,
    /// Bones to assume for the bandwidth estimate. [range: n ≥ 1]
    #[arg(verbatim_doc_comment, short = 'b', long, default_value_t = FitOptions::default().bones, value_parser = count(FitOptions::BONES_RANGE))]
    pub bones: usize,
    #[command(flatten)]
    pub read: ReadArgs,
}

/// The flag that sets a `FitOptions` field, for messages (core errors name the field).
pub fn flag_of(field: &str) -> String {
    match field {
        "lbfgs.ftol" => "--ftol".into(),
        "lbfgs.lambda" => "--lambda".into(),
        "lbfgs.max_iterations" => "--lbfgs-iterations".into(),
        other => format!("--{}", other.replace('_', "-")),
    }
}

/// An error as the command line says it: a core option error, or the memory limit, names
/// the flag.
pub fn describe(e: &Error) -> String {
    match e {
        Error::Fit(skinfit_core::Error::InvalidOption { name, reason }) => {
            format!("invalid option {}: {reason}", flag_of(name))
        }
        Error::OverMemory {
            what,
            needed,
            limit,
        } => crate::error::over_memory(what, *needed, *limit, "--max-memory"),
        other => other.to_string(),
    }
}

/// The values of `--threads`.
const THREADS_RANGE: CountRange = CountRange { min: 1, max: None };
/// The values of `--max-memory`.
const MAX_MEMORY_RANGE: CountRange = CountRange { min: 1, max: None };
/// The values of `--skeleton-iterations`.
const SKELETON_ITERATIONS_RANGE: CountRange = CountRange { min: 0, max: None };

// The headings of `skinfit compress --help`.
const BONES: &str = "Bones and error targets";
const SOLVER: &str = "Solver";
const REDUCED: &str = "The reduced method (--method reduced, the default)";
const LINEAR: &str = "The linear method (--method linear, both)";
const LBFGS: &str = "L-BFGS (--method lbfgs, both; --skeleton)";
const INPUT: &str = "Input";
const OUTPUT: &str = "Output";

/// A value parser of whole numbers in `range` (the ranges are the library's, so that a rule
/// is written once).
fn count(
    range: CountRange,
) -> impl Fn(&str) -> std::result::Result<usize, String> + Clone + Send + Sync {
    move |s| {
        let n = s.parse::<usize>().map_err(|e| e.to_string())?;
        range.check(n).map(|()| n)
    }
}

/// A value parser of 64-bit whole numbers in `range`.
fn count_u64(
    range: CountRange,
) -> impl Fn(&str) -> std::result::Result<u64, String> + Clone + Send + Sync {
    move |s| {
        let n = s.parse::<u64>().map_err(|e| e.to_string())?;
        // a count past usize (only on 32-bit targets) is past any bound here
        range
            .check(usize::try_from(n).unwrap_or(usize::MAX))
            .map(|()| n)
    }
}

/// A value parser of real numbers in `range`.
fn real(
    range: RealRange,
) -> impl Fn(&str) -> std::result::Result<f64, String> + Clone + Send + Sync {
    move |s| {
        let x = s.parse::<f64>().map_err(|e| e.to_string())?;
        range.check(x).map(|()| x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `compress` without options asks for exactly the library's defaults (the method, the
    /// L-BFGS options and all the rest), so the two cannot drift apart.
    #[test]
    fn compress_defaults_are_the_library_defaults() {
        let cli = Cli::try_parse_from(["skinfit", "compress", "in.glb", "out.glb"]).unwrap();
        let Command::Compress(args) = cli.command else {
            panic!("not the compress command");
        };
        assert_eq!(args.fit_options(), FitOptions::default());
        assert_eq!(FitOptions::default().method, Method::Reduced);
    }

    /// Every option that takes a number states its range in `--help`, and the range it states
    /// is the one its parser checks (the library's, where the library has the option).
    #[test]
    fn every_numeric_option_states_the_range_it_checks() {
        use clap::CommandFactory;
        let ranges: &[(&str, String)] = &[
            (
                "bones",
                format!("{}, at most one a vertex", FitOptions::BONES_RANGE),
            ),
            ("max-error", ReadOptions::FPS_RANGE.to_string()),
            ("max-distance", ReadOptions::FPS_RANGE.to_string()),
            ("max-bones", FitOptions::BONES_RANGE.to_string()),
            (
                "max-influences",
                format!("{}, at most B", FitOptions::MAX_INFLUENCES_RANGE),
            ),
            ("iterations", FitOptions::ITERATIONS_RANGE.to_string()),
            ("tolerance", FitOptions::TOLERANCE_RANGE.to_string()),
            ("patience", FitOptions::PATIENCE_RANGE.to_string()),
            (
                "reduced-tolerance",
                FitOptions::REDUCED_TOLERANCE_RANGE.to_string(),
            ),
            (
                "basis-tolerance",
                FitOptions::BASIS_TOLERANCE_RANGE.to_string(),
            ),
            ("relocations", FitOptions::RELOCATIONS_RANGE.to_string()),
            ("prune", FitOptions::PRUNE_RANGE.to_string()),
            (
                "prune-sample-vertices",
                FitOptions::PRUNE_SAMPLE_RANGE.to_string(),
            ),
            (
                "prune-sample-frames",
                FitOptions::PRUNE_SAMPLE_RANGE.to_string(),
            ),
            ("trades", FitOptions::TRADES_RANGE.to_string()),
            ("trade-bones", FitOptions::TRADE_BONES_RANGE.to_string()),
            ("trade-gain", FitOptions::TRADE_GAIN_RANGE.to_string()),
            ("splits", FitOptions::SPLITS_RANGE.to_string()),
            ("restarts", FitOptions::RESTARTS_RANGE.to_string()),
            ("ftol", LbfgsOptions::FTOL_RANGE.to_string()),
            ("lambda", LbfgsOptions::LAMBDA_RANGE.to_string()),
            (
                "lbfgs-iterations",
                LbfgsOptions::MAX_ITERATIONS_RANGE.to_string(),
            ),
            ("smooth", FitOptions::SMOOTH_RANGE.to_string()),
            ("seed", FitOptions::SEED_RANGE.to_string()),
            ("skeleton-iterations", SKELETON_ITERATIONS_RANGE.to_string()),
            (
                "skeleton-lbfgs-iterations",
                LbfgsOptions::MAX_ITERATIONS_RANGE.to_string(),
            ),
            ("threads", THREADS_RANGE.to_string()),
            ("fps", ReadOptions::FPS_RANGE.to_string()),
            ("max-memory", MAX_MEMORY_RANGE.to_string()),
        ];
        // the options that take a value which is not a number
        let not_numbers = [
            "out-dir",
            "init",
            "bone-model",
            "method",
            "report",
            "report-html",
            "clip",
            "mesh",
        ];
        let mut cli = Cli::command();
        cli.build();
        let mut seen = 0;
        for sub in cli.get_subcommands() {
            for arg in sub.get_arguments() {
                let (Some(long), true) = (arg.get_long(), arg.get_action().takes_values()) else {
                    continue;
                };
                if not_numbers.contains(&long) || long == "help" {
                    continue;
                }
                let help = arg.get_help().map(|h| h.to_string()).unwrap_or_default();
                let help = help.split_whitespace().collect::<Vec<_>>().join(" ");
                let stated = match (sub.get_name(), long) {
                    ("inspect", "bones") => FitOptions::BONES_RANGE.to_string(),
                    (_, long) => match ranges.iter().find(|(l, _)| *l == long) {
                        Some((_, r)) => r.clone(),
                        None => panic!(
                            "--{long} of {} takes a value: state its range",
                            sub.get_name()
                        ),
                    },
                };
                assert!(
                    help.contains(&format!("[range: {stated}]")),
                    "{} --{long}: {help}",
                    sub.get_name()
                );
                seen += 1;
            }
        }
        assert!(seen >= ranges.len(), "{seen} numeric options");
        // the stated range is the checked one: just outside it is refused by the parser
        for (args, flag) in [
            (&["--basis-tolerance", "2"][..], "--basis-tolerance"),
            (&["--basis-tolerance", "0"], "--basis-tolerance"),
            (&["--reduced-tolerance", "1"], "--reduced-tolerance"),
            (&["--tolerance", "1"], "--tolerance"),
            (&["--ftol", "1"], "--ftol"),
            (&["--lambda", "-1"], "--lambda"),
            (&["--smooth", "-0.5"], "--smooth"),
            (&["--patience", "0"], "--patience"),
            (&["--relocations", "17"], "--relocations"),
            (&["--splits", "17"], "--splits"),
            (&["--restarts", "0"], "--restarts"),
            (&["--prune", "4.5"], "--prune"),
            (&["--prune-sample-vertices", "0"], "--prune-sample-vertices"),
            (&["--prune-sample-frames", "0"], "--prune-sample-frames"),
            (&["--trades", "17"], "--trades"),
            (&["--trade-bones", "0"], "--trade-bones"),
            (&["--trade-gain", "1.5"], "--trade-gain"),
            (&["--max-influences", "9"], "--max-influences"),
            (&["--bones", "0"], "--bones"),
            (&["--max-bones", "0"], "--max-bones"),
            (&["--threads", "0"], "--threads"),
            (&["--max-memory", "0"], "--max-memory"),
            (&["--fps", "0"], "--fps"),
            (&["--max-error", "0"], "--max-error"),
            (&["--max-distance", "-1mm"], "--max-distance"),
            (&["--iterations=-1"], "--iterations"),
            (&["--seed=-1"], "--seed"),
        ] {
            let all = ["skinfit", "compress", "in.glb", "out.glb"]
                .iter()
                .chain(args);
            let e = Cli::try_parse_from(all).unwrap_err();
            assert_eq!(
                e.kind(),
                clap::error::ErrorKind::ValueValidation,
                "{args:?}"
            );
            assert!(e.to_string().contains(flag), "{args:?}: {e}");
        }
        let share =
            Cli::try_parse_from(["skinfit", "compress", "a", "b", "--basis-tolerance", "2"]);
        assert!(share
            .unwrap_err()
            .to_string()
            .contains("must be a number between 0 and 1 (0 < x < 1)"));
        // and just inside it is accepted
        for args in [
            &["--basis-tolerance", "0.5"][..],
            &["--tolerance", "1e-12"],
            &["--lambda", "0"],
            &["--relocations", "16"],
            &["--prune", "4"],
            &["--trades", "0"],
            &["--trade-gain", "0"],
            &["--max-influences", "8"],
            &["--iterations", "0"],
        ] {
            let all = ["skinfit", "compress", "in.glb", "out.glb"]
                .iter()
                .chain(args);
            assert!(Cli::try_parse_from(all).is_ok(), "{args:?}");
        }
    }

    /// The library names the memory limit by its option, the command line by its flag.
    #[test]
    fn memory_limit_is_named_by_option_then_by_flag() {
        let e = crate::memory::check("job", 3 << 20, Some(2 << 20)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "job needs about 3 MiB, more than the read.max_bytes limit of 2 MiB"
        );
        assert_eq!(
            describe(&e),
            "job needs about 3 MiB, more than the --max-memory limit of 2 MiB"
        );
        assert_eq!(e.exit_code(), 2);
        assert!(crate::memory::check("job", 2 << 20, Some(2 << 20)).is_ok());
        assert!(crate::memory::check("job", 3 << 20, None).is_ok());
    }
}
