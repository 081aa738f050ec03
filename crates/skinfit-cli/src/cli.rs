//! The command line: every flag, its default and its meaning, in one place.

use clap::{Args, Parser, Subcommand, ValueEnum};
use skinfit_core::{BoneModel, FitOptions, Init, LbfgsOptions, Method};
use std::path::PathBuf;

const EXAMPLES: &str = "\
Examples:
  skinfit compress horse.glb horse-skinned.glb --bones 20
  skinfit compress gallop.pc2 gallop.glb --mesh gallop.obj --bones 20 --report gallop.json
  skinfit compress a.glb b.glb --out-dir skinned/
  skinfit bake CesiumMan.glb cesium.pc2
  skinfit inspect Fox.glb

Exit codes: 0 success, 2 bad input or usage, 1 internal error.";

/// Turn mesh animations into linear blend skinning (bones + weights) and write skinned glTF.
#[derive(Debug, Parser)]
#[command(name = "skinfit", version, about, after_help = EXAMPLES)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fit bones and weights to an animation and write a skinned glTF.
    #[command(after_help = EXAMPLES)]
    Compress(CompressArgs),
    /// Write the world-space vertex positions skinfit reads from an input as a PC2 cache.
    Bake(BakeArgs),
    /// List what an input holds and what `compress` would convert.
    Inspect(InspectArgs),
}

/// How the input is read (shared by every command).
#[derive(Debug, Args, Clone, Default)]
pub struct ReadArgs {
    /// Fit only the glTF animation of this name (default: all clips together).
    #[arg(long, value_name = "NAME")]
    pub clip: Option<String>,
    /// Sample at k/F seconds instead of at the clip's keyframe times.
    #[arg(long, allow_negative_numbers = true, value_name = "F")]
    pub fps: Option<f64>,
    /// Put all animated meshes on one skeleton (default: one skeleton each).
    #[arg(long)]
    pub merge: bool,
    /// Rest mesh (.obj) with the faces, UVs and normals of a .pc2 point cache.
    #[arg(long, value_name = "REST.obj")]
    pub mesh: Option<PathBuf>,
    /// Refuse jobs estimated to need more memory than this many MiB (default: half of RAM).
    #[arg(long, value_name = "MIB")]
    pub max_memory: Option<u64>,
}

impl ReadArgs {
    /// The memory limit in bytes: `--max-memory`, or half of the physical memory.
    pub fn memory_limit(&self) -> u64 {
        self.max_memory
            .map(|m| m.saturating_mul(1 << 20))
            .unwrap_or_else(crate::memory::default_limit)
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum InitArg {
    Auto,
    RandomWeights,
    GivenBones,
    GivenWeights,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum BoneModelArg {
    Rigid,
    Affine,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum MethodArg {
    Linear,
    Lbfgs,
    Both,
    Reduced,
}

#[derive(Debug, Args)]
pub struct CompressArgs {
    /// INPUT OUTPUT, or several inputs with --out-dir. Inputs: .glb, .gltf, .pc2 (with
    /// --mesh), a directory of .obj frames, or several .obj files.
    #[arg(required = true, value_name = "FILES")]
    pub files: Vec<PathBuf>,
    /// Write each input's result here as NAME.glb (then every FILE is an input).
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// B, the number of bones.
    #[arg(short = 'b', long, default_value_t = FitOptions::default().bones)]
    pub bones: usize,
    /// K, the most bones per vertex (1..=8; three.js and most engines read only 4)
    /// [default: 4, or B when B < 4].
    #[arg(short = 'k', long)]
    pub max_influences: Option<usize>,
    /// Initialisation.
    #[arg(long, value_enum, default_value_t = InitArg::Auto)]
    pub init: InitArg,
    /// Rigid bones (exact in glTF) or affine 3×4 bones (written as the closest TRS).
    #[arg(long, value_enum, default_value_t = BoneModelArg::Rigid)]
    pub bone_model: BoneModelArg,
    /// Solver: reduced (alternating least squares in a reduced trajectory basis), linear
    /// (alternating least squares), lbfgs, or both (linear, then L-BFGS).
    #[arg(long, value_enum, default_value_t = MethodArg::Reduced)]
    pub method: MethodArg,
    /// Most iterations of the linear method.
    #[arg(long, default_value_t = FitOptions::default().iterations)]
    pub iterations: usize,
    /// Stop the linear method when the error's relative decrease stays below this.
    #[arg(long, allow_negative_numbers = true, default_value_t = FitOptions::default().tolerance)]
    pub tolerance: f64,
    /// Iterations in a row below --tolerance before stopping.
    #[arg(long, default_value_t = FitOptions::default().patience)]
    pub patience: usize,
    /// Stop the reduced method when the error's relative decrease per iteration (mean over 5)
    /// is below this.
    #[arg(long, default_value_t = FitOptions::default().reduced_tolerance)]
    pub reduced_tolerance: f64,
    /// The reduced method's basis leaves out at most this share of the motion.
    #[arg(long, default_value_t = FitOptions::default().basis_tolerance)]
    pub basis_tolerance: f64,
    /// L-BFGS stops when (fᵏ − fᵏ⁺¹)/max(|fᵏ|, |fᵏ⁺¹|, 1) ≤ FTOL.
    #[arg(long, allow_negative_numbers = true, default_value_t = LbfgsOptions::default().ftol)]
    pub ftol: f64,
    /// λ of the L-BFGS affinity penalty λ Σᵢ (Σ_b w_ib − 1)².
    #[arg(long, allow_negative_numbers = true, default_value_t = LbfgsOptions::default().lambda)]
    pub lambda: f64,
    /// Most L-BFGS iterations.
    #[arg(long, default_value_t = LbfgsOptions::default().max_iterations)]
    pub lbfgs_iterations: u64,
    /// Weight smoothness over mesh neighbours (0 = off).
    #[arg(long, allow_negative_numbers = true, default_value_t = 0.0)]
    pub smooth: f64,
    /// Seed of every random choice.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(short = 'j', long)]
    pub threads: Option<usize>,
    /// Write the report as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Write a self-contained HTML page with the summary and plots of the error.
    #[arg(long, value_name = "FILE.html")]
    pub report_html: Option<PathBuf>,
    /// Overwrite an existing output.
    #[arg(short = 'f', long)]
    pub force: bool,
    /// No progress and no summary.
    #[arg(short, long)]
    pub quiet: bool,
    /// More detail (the error after every iteration).
    #[arg(short, long)]
    pub verbose: bool,
    #[command(flatten)]
    pub read: ReadArgs,
}

impl CompressArgs {
    /// The solver options these flags ask for.
    pub fn fit_options(&self) -> FitOptions {
        FitOptions {
            bones: self.bones,
            max_influences: self
                .max_influences
                .unwrap_or(FitOptions::default().max_influences.min(self.bones.max(1))),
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
    #[arg(short = 'f', long)]
    pub force: bool,
    #[command(flatten)]
    pub read: ReadArgs,
}

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Input animation.
    pub input: PathBuf,
    /// Bones to assume for the bandwidth estimate.
    #[arg(short = 'b', long, default_value_t = FitOptions::default().bones)]
    pub bones: usize,
    #[command(flatten)]
    pub read: ReadArgs,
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
}
