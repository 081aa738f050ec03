//! The report of one `compress` run: a JSON record (`--report`) and the summary printed at the end.

use serde::Serialize;
use skinfit_core::metrics::ErrorMetrics;
use skinfit_core::search::{CurvePoint, Stage};
use skinfit_core::{FitOptions, FitResult, IterationRecord, Phase, Skeleton, Stop};
use std::fmt::Write as _;

/// Frames per second and bits per number of the streaming comparison (as in the original work).
pub const STREAM_FPS: u64 = 24;
pub const STREAM_BITS: u64 = 64;

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ErrorFigures {
    pub erms: f64,
    pub disper: f64,
    pub max_avg_dist: f64,
    pub max: f64,
    pub rms: f64,
    pub erms_diag: f64,
    pub diag: f64,
}

impl From<ErrorMetrics> for ErrorFigures {
    fn from(m: ErrorMetrics) -> Self {
        Self {
            erms: m.erms,
            disper: m.disper,
            max_avg_dist: m.max_avg_dist,
            max: m.max,
            rms: m.rms,
            erms_diag: m.erms_diag,
            diag: m.diag,
        }
    }
}

/// What streaming the animation costs as vertex positions versus as bone transforms.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Bandwidth {
    /// 3N numbers a frame.
    pub mesh_floats_per_frame: u64,
    /// 12B numbers a frame (a 3×4 matrix per bone); with `--skeleton` 7 + 4(B − 1) (the
    /// root's rotation and translation, a rotation per other joint).
    pub skin_floats_per_frame: u64,
    /// 3N · 64 bit · 24 fps.
    pub mesh_bits_per_second: u64,
    /// skin floats · 64 bit · 24 fps.
    pub skin_bits_per_second: u64,
    /// mesh / skin.
    pub ratio: f64,
}

impl Bandwidth {
    /// Free bones: 12 numbers (a 3×4 matrix) per bone a frame.
    pub fn new(vertices: usize, bones: usize) -> Self {
        Self::of_floats(vertices, Self::skin_floats(bones, false))
    }

    /// The numbers a frame of `bones` bones streams: 12 each when free; as a rig, a
    /// quaternion each (4) and the root's translation (3).
    pub fn skin_floats(bones: usize, rig: bool) -> u64 {
        match (rig, bones) {
            (false, _) | (true, 0) => 12 * bones as u64,
            (true, b) => 3 + 4 * b as u64,
        }
    }

    /// Streaming `vertices` positions against `skin` numbers a frame.
    pub fn of_floats(vertices: usize, skin: u64) -> Self {
        let mesh = 3 * vertices as u64;
        Self {
            mesh_floats_per_frame: mesh,
            skin_floats_per_frame: skin,
            mesh_bits_per_second: mesh * STREAM_BITS * STREAM_FPS,
            skin_bits_per_second: skin * STREAM_BITS * STREAM_FPS,
            ratio: if skin > 0 {
                mesh as f64 / skin as f64
            } else {
                0.0
            },
        }
    }
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Bytes {
    pub input: u64,
    pub output: u64,
}

#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct HistoryEntry {
    /// Written as [`phase_name`] says.
    #[serde(serialize_with = "by_name")]
    pub phase: Phase,
    pub iteration: usize,
    pub erms: f64,
    /// L-BFGS: the objective f.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub objective: Option<f64>,
    /// The relative decrease the phase's stopping test looks at.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub decrease: Option<f64>,
}

impl From<&IterationRecord> for HistoryEntry {
    fn from(r: &IterationRecord) -> Self {
        Self {
            phase: r.phase,
            iteration: r.iteration,
            erms: r.erms,
            objective: r.objective,
            decrease: r.decrease,
        }
    }
}

/// The name of a solver phase in reports.
pub fn phase_name(p: Phase) -> &'static str {
    match p {
        Phase::Linear => "linear",
        Phase::Lbfgs => "lbfgs",
        Phase::Skeleton => "skeleton",
        Phase::SkeletonLbfgs => "skeleton-lbfgs",
        Phase::SkeletonStart => "skeleton-start",
        Phase::Reduced => "reduced",
        Phase::Prune => "prune",
    }
}

/// A solver kind that the report writes by its name: [`Phase`], [`Stop`] and [`Stage`].
trait Named: Copy {
    fn name(self) -> &'static str;
}

impl Named for Phase {
    fn name(self) -> &'static str {
        phase_name(self)
    }
}

impl Named for Stop {
    fn name(self) -> &'static str {
        stop_name(self)
    }
}

impl Named for Stage {
    fn name(self) -> &'static str {
        stage_name(self)
    }
}

/// Serialises a [`Named`] kind as its name (`#[serde(serialize_with = "by_name")]`).
fn by_name<T: Named, S: serde::Serializer>(value: &T, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(value.name())
}

/// One fitted skeleton (one per animated mesh, or one for all with --merge).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct GroupReport {
    pub name: String,
    pub vertices: usize,
    pub bones: usize,
    /// Error of the model as solved, in its fit space.
    pub fit_error: ErrorFigures,
    /// How each solver phase stopped.
    pub stopped: Vec<PhaseStop>,
    pub history: Vec<HistoryEntry>,
    /// The joint hierarchy (`--skeleton` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skeleton: Option<SkeletonReport>,
}

/// A group's joint tree: bone b hangs from `parents[b]` (null: the root) at its rest joint
/// `joints[b]`, `bone_lengths[b]` = ‖j_b − j_parent‖ from it.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SkeletonReport {
    pub root: usize,
    pub parents: Vec<Option<usize>>,
    pub bone_lengths: Vec<Option<f64>>,
    pub joints: Vec<[f64; 3]>,
    /// Bones dropped for explaining too little (none are: every fitted bone is kept).
    pub pruned: usize,
}

impl SkeletonReport {
    pub fn new(sk: &Skeleton) -> Self {
        Self {
            root: sk.root(),
            parents: sk.parents.clone(),
            bone_lengths: (0..sk.num_bones()).map(|b| sk.bone_length(b)).collect(),
            joints: sk.joints.iter().map(|j| [j.x, j.y, j.z]).collect(),
            pruned: 0,
        }
    }

    /// "root 3; parents 3 0 – 1 …; bone lengths 0.12–0.48".
    pub fn line(&self) -> String {
        let parents: Vec<String> = self
            .parents
            .iter()
            .map(|p| p.map_or("–".into(), |p| p.to_string()))
            .collect();
        let lengths: Vec<f64> = self.bone_lengths.iter().flatten().copied().collect();
        let lo = lengths.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = lengths.iter().copied().fold(0.0, f64::max);
        let range = if lengths.is_empty() {
            String::new()
        } else {
            format!("; bone lengths {lo:.4}–{hi:.4}")
        };
        format!("root {}; parents {}{range}", self.root, parents.join(" "))
    }
}

/// How one solver phase of a group stopped.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PhaseStop {
    /// Written as [`phase_name`] says.
    #[serde(serialize_with = "by_name")]
    pub phase: Phase,
    /// Written as [`stop_name`] says.
    #[serde(serialize_with = "by_name")]
    pub by: Stop,
    pub iterations: usize,
}

/// An option's enum value as reports spell it: its variant name in lower case (`reduced`,
/// `rigid`).
pub fn variant_name(x: &impl std::fmt::Debug) -> String {
    format!("{x:?}").to_lowercase()
}

/// Every field of `o` by the name Python's `skinfit.fit` gives it (`lbfgs_ftol` for
/// `lbfgs.ftol`), enums as the command line spells them.
pub fn options_of(o: &FitOptions) -> serde_json::Map<String, serde_json::Value> {
    use serde_json::Value;
    let fields: [(&str, Value); 26] = [
        ("bones", o.bones.into()),
        ("max_influences", o.max_influences.into()),
        ("init", o.init.name().into()),
        ("bone_model", variant_name(&o.bone_model).into()),
        ("method", variant_name(&o.method).into()),
        ("iterations", o.iterations.into()),
        ("tolerance", o.tolerance.into()),
        ("patience", o.patience.into()),
        ("reduced_tolerance", o.reduced_tolerance.into()),
        ("basis_tolerance", o.basis_tolerance.into()),
        ("swap_stage", o.swap_stage.into()),
        ("relocations", o.relocations.into()),
        ("prune", o.prune.into()),
        ("prune_sample_vertices", o.prune_sample_vertices.into()),
        ("prune_sample_frames", o.prune_sample_frames.into()),
        ("trades", o.trades.into()),
        ("trade_bones", o.trade_bones.into()),
        ("trade_gain", o.trade_gain.into()),
        ("splits", o.splits.into()),
        ("restarts", o.restarts.into()),
        ("seed", o.seed.into()),
        ("smooth", o.smooth.into()),
        ("lbfgs_ftol", o.lbfgs.ftol.into()),
        ("lbfgs_lambda", o.lbfgs.lambda.into()),
        ("lbfgs_max_iterations", o.lbfgs.max_iterations.into()),
        ("lbfgs_memory", o.lbfgs.memory.into()),
    ];
    fields
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect()
}

/// "converged" (the phase's own stopping test), "iteration cap" or "no progress" (L-BFGS: the
/// line search found no lower point).
pub fn stop_name(stop: Stop) -> &'static str {
    match stop {
        Stop::Converged => "converged",
        Stop::IterationCap => "iteration cap",
        Stop::NoProgress => "no progress",
    }
}

impl PhaseStop {
    /// The stops of one fit, with each phase's iteration count from its history.
    pub fn of(fitted: &FitResult) -> Vec<Self> {
        fitted
            .stops
            .iter()
            .map(|&(phase, stop)| Self {
                phase,
                by: stop,
                iterations: fitted
                    .history
                    .iter()
                    .filter(|h| h.phase == phase && h.iteration > 0)
                    .count(),
            })
            .collect()
    }
}

/// The whole record of a successful run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    pub status: &'static str,
    pub input: String,
    pub output: String,
    pub vertices: usize,
    pub frames: usize,
    pub bones: usize,
    pub max_influences: usize,
    pub method: String,
    pub init: String,
    pub bone_model: String,
    /// Solver iterations over all groups and phases.
    pub iterations: usize,
    /// Wall time of the whole run (read, fit, write, re-measure).
    pub seconds: f64,
    /// Error of the file as written, measured by decoding it again, in world space.
    pub error: ErrorFigures,
    /// Error of the models as solved (differs from `error` for affine bones written as TRS).
    pub fit_error: ErrorFigures,
    pub bandwidth: Bandwidth,
    pub bytes: Bytes,
    pub seed: u64,
    /// Every fit option the run used ([`options_of`]): what reproduces it.
    pub options: serde_json::Map<String, serde_json::Value>,
    pub threads: usize,
    pub groups: Vec<GroupReport>,
    /// Error after each iteration (all groups, in order).
    pub history: Vec<HistoryEntry>,
    pub warnings: Vec<String>,
    /// With an error target: the search's curve and whether the written file meets it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub search: Option<SearchReport>,
    /// With `--keep-skeleton`: the joints kept and added, and what dropping the morphs costs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub keep_skeleton: Option<KeptSkeletonReport>,
}

/// What `--keep-skeleton` did to the converted skins.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct KeptSkeletonReport {
    /// The input's joints (all kept as they were).
    pub kept_joints: usize,
    /// The joints added for the morphs.
    pub added_joints: usize,
    /// Error (world space) of the input played without its morphs, for comparison with
    /// `error`.
    pub dropped_morphs_error: ErrorFigures,
}

/// What a bone search did: the target, each skeleton's visited curve and chosen B, and whether
/// the written file (`Report::error`, world space) meets the target.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SearchReport {
    /// The bounds as given, e.g. "--max-error 0.1%".
    pub target: String,
    /// The RMS bound in world units, if any.
    pub rms_bound: Option<f64>,
    /// The max-distance bound in world units, if any.
    pub max_distance_bound: Option<f64>,
    pub max_bones: usize,
    /// Whether the written file meets every bound.
    pub met: bool,
    /// Per skeleton, in the order of `groups`: the B written and every fit made.
    pub skeletons: Vec<SearchedSkeleton>,
}

/// One skeleton's search.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SearchedSkeleton {
    pub name: String,
    /// The B written (its error in the file: the report's `error`).
    pub chosen: usize,
    /// Whether the exact fit at `chosen` met the target as solved (with the margin).
    pub met: bool,
    /// Every fit the search made, in order.
    pub curve: Vec<CurveEntry>,
}

/// One fit of a search, in the skeleton's fit space.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CurveEntry {
    pub bones: usize,
    /// Which kind of fit it is, written as [`stage_name`] says.
    #[serde(serialize_with = "by_name")]
    pub fit: Stage,
    pub rms: f64,
    pub max: f64,
    pub erms: f64,
    pub erms_diag: f64,
    pub floats_per_frame: u64,
    pub bits_per_second: u64,
    /// Whether it meets the target (with the search's safety margin).
    pub meets: bool,
}

impl From<&CurvePoint> for CurveEntry {
    fn from(c: &CurvePoint) -> Self {
        let b = Bandwidth::new(0, c.bones);
        Self {
            bones: c.bones,
            fit: c.stage,
            rms: c.error.rms,
            max: c.error.max,
            erms: c.error.erms,
            erms_diag: c.error.erms_diag,
            floats_per_frame: b.skin_floats_per_frame,
            bits_per_second: b.skin_bits_per_second,
            meets: c.meets,
        }
    }
}

/// "locate" (a quick fit on a vertex sample, grown from a smaller one; its error is the
/// sample's), "exact" (what a run with --bones B gives) or "grown" (the exact fit at B − 1
/// grown by one bone and run on with the same options).
pub fn stage_name(stage: Stage) -> &'static str {
    match stage {
        Stage::Locate => "locate",
        Stage::Exact => "exact",
        Stage::Grown => "grown",
    }
}

/// The record of a failed run.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FailureReport {
    pub status: &'static str,
    pub input: String,
    pub output: String,
    pub message: String,
    pub exit_code: i32,
}

impl Report {
    /// "linear: converged after 26, lbfgs: iteration cap (300)", per group.
    pub fn stopped_line(&self) -> String {
        let group = |g: &GroupReport| {
            let phases: Vec<String> = g
                .stopped
                .iter()
                .map(|s| match s.by {
                    Stop::IterationCap => {
                        format!("{}: iteration cap ({})", phase_name(s.phase), s.iterations)
                    }
                    by => format!(
                        "{}: {} after {}",
                        phase_name(s.phase),
                        stop_name(by),
                        s.iterations
                    ),
                })
                .collect();
            phases.join(", ")
        };
        match self.groups.as_slice() {
            [g] => group(g),
            groups => groups
                .iter()
                .map(|g| format!("{} — {}", g.name, group(g)))
                .collect::<Vec<_>>()
                .join("; "),
        }
    }

    /// The summary table printed at the end of a run.
    pub fn summary(&self) -> String {
        let mut s = String::new();
        let e = &self.error;
        let b = &self.bandwidth;
        let rows: Vec<(&str, String)> = vec![
            ("input", self.input.clone()),
            ("output", self.output.clone()),
            (
                "vertices × frames",
                format!("{} × {}", self.vertices, self.frames),
            ),
            (
                "bones, influences",
                format!("{}, {}", self.bones, self.max_influences),
            ),
            (
                "method",
                format!(
                    "{} (init {}, {} bones)",
                    self.method, self.init, self.bone_model
                ),
            ),
            (
                "iterations, time",
                format!("{}, {:.2} s", self.iterations, self.seconds),
            ),
            ("stopped", self.stopped_line()),
        ];
        let mut rows: Vec<(String, String)> = rows
            .into_iter()
            .filter(|(k, v)| *k != "stopped" || !v.is_empty()) // --keep-skeleton has no phases
            .map(|(k, v)| (k.to_string(), v))
            .collect();
        if let Some(t) = &self.search {
            rows.push((
                "target".to_string(),
                format!(
                    "{}: {} within {} bones a skeleton ({} fits)",
                    t.target,
                    if t.met { "met" } else { "NOT met" },
                    t.max_bones,
                    t.skeletons.iter().map(|c| c.curve.len()).sum::<usize>()
                ),
            ));
        }
        if let Some(k) = &self.keep_skeleton {
            rows.push((
                "joints".to_string(),
                format!(
                    "{} kept, {} added (RMS {:.6}; without the morphs {:.6})",
                    k.kept_joints, k.added_joints, self.error.rms, k.dropped_morphs_error.rms
                ),
            ));
        }
        for g in &self.groups {
            if let Some(sk) = &g.skeleton {
                let label = if self.groups.len() == 1 {
                    "skeleton".to_string()
                } else {
                    format!("skeleton {}", g.name)
                };
                rows.push((label, sk.line()));
            }
        }
        let tail: Vec<(&str, String)> = vec![
            ("ERMS", format!("{:.4}", e.erms)),
            ("DisPer", format!("{:.4} %", e.disper)),
            ("MaxAvgDist", format!("{:.6}", e.max_avg_dist)),
            ("max error", format!("{:.6}", e.max)),
            (
                "RMS / diagonal",
                format!("{:.4} ‰ (diagonal {:.4})", e.erms_diag, e.diag),
            ),
            (
                "floats a frame",
                format!(
                    "{} → {} ({:.1}×)",
                    b.mesh_floats_per_frame, b.skin_floats_per_frame, b.ratio
                ),
            ),
            (
                "bit/s at 24 fps",
                format!("{} → {}", b.mesh_bits_per_second, b.skin_bits_per_second),
            ),
            (
                "file size",
                format!("{} → {} bytes", self.bytes.input, self.bytes.output),
            ),
        ];
        rows.extend(tail.into_iter().map(|(k, v)| (k.to_string(), v)));
        let width = rows
            .iter()
            .map(|(k, _)| k.chars().count())
            .max()
            .unwrap_or(0);
        for (k, v) in rows {
            let _ = writeln!(s, "  {k:<width$}  {v}");
        }
        for w in &self.warnings {
            let _ = writeln!(s, "  warning: {w}");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bandwidth_matches_the_worked_example() {
        // 5,006 vertices and 52 bones at 24 fps, 64-bit values (the worked example of the method)
        let b = Bandwidth::new(5006, 52);
        assert_eq!(b.mesh_bits_per_second, 23_067_648);
        assert_eq!(b.skin_bits_per_second, 958_464);
        assert_eq!(b.mesh_floats_per_frame, 15_018);
        assert_eq!(b.skin_floats_per_frame, 624);
    }
}
