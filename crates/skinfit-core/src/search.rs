//! The fewest bones that meet an error budget.
//!
//! A [`Target`] bounds the coordinate RMS ‖V − V'‖_F/√(3NP) (the `rms` of [`crate::metrics`])
//! and/or the largest vertex distance max_{p,i} ‖vᵢᵖ − v'ᵢᵖ‖, each in model units or as a share
//! of the rest pose's bounding-box diagonal. [`search`] finds the smallest B ≤ `max_bones` whose
//! fit meets every bound, without a sweep of cold fits. With r(B) = the largest of error/bound
//! over the bounds (a fit meets the target when r ≤ 1):
//!
//! 1. **Locate** with quick fits on a sample of the vertices and frames ([`sample`]), each
//!    warm-started from the largest quick fit below it by splitting bones ([`grow`]) and run to
//!    the looser tolerance [`LOCATE_TOLERANCE`] (the reduced method for `reduced`, else the
//!    linear method): bracket from B = 1 (each next B at least 1.25× and at most 8× the last,
//!    where the log–log line through the last two points reaches r = 1, with 20 % to spare),
//!    then bisect (the log–log interpolation, kept within the bracket's middle half) until the
//!    bracket is at most [`LOCATE_RESOLUTION`] of its top, and take the interpolation there,
//!    rounded: G.
//! 2. **Prove and grow**: fit B = G − 1 exactly as a run with `bones = B` would
//!    ([`crate::fit`]). When it misses, fit B + 1 from it, grown by one bone ([`split`]: the
//!    worst bone's cluster split in two, every other bone and weight kept) and run with the
//!    same options to the same stopping test; when that meets, B + 1 is the answer. When it
//!    misses too, fit B + 1 exactly and go on from there. When the exact fit at B meets, walk
//!    down with exact fits until one misses.
//!
//! The answer B thus has a fit that meets the target — the grown one, or the plain run's when
//! the walk came down to it — and the plain run at B − 1 provably misses it: it was fitted,
//! and its error is above the bound by more than the rounding of a written file can move it
//! ([`Target::proof_limits`]). A grown fit starts near a converged one and skips the
//! clustering, so it costs about half a plain run, and it is usually at least as good. Every
//! fit of the full animation shares one trajectory basis ([`Shared`]), and the quick fits one
//! of the sample. A search is a handful of quick fits (together a fraction of one plain run),
//! the proving fit at B − 1 and the grown fit at B (measured in docs/benchmarks.md).
//! When nothing within `max_bones` meets the target, the result is the fit of least r
//! found, marked as not met.
//!
//! Bounds are judged on the model as solved, tightened by a safety margin ([`REL_MARGIN`],
//! [`FLOAT_SLACK`]) for the f32 rounding of the written file; a caller that can measure the
//! written file (the command line does) checks it again there.

use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::fit::{
    fit_shared, fit_with, start, vertex_squared_errors, FitResult, IterationRecord, Shared,
};
use crate::metrics::{measure_fit, ErrorMetrics};
use crate::options::{FitOptions, Init, Method};
use crate::skinning::{Skinning, Weights};
use std::collections::BTreeMap;

/// A bound is judged tightened by this share of itself …
pub const REL_MARGIN: f64 = 1e-3;
/// … and by this share of the rest diagonal: about 8 f32 ulps at the model's scale, more than
/// the rounding of the written transforms, weights and positions moves a vertex.
pub const FLOAT_SLACK: f64 = 1e-6;
/// The linear tolerance of the quick fits that locate B (the user's, if looser).
pub const LOCATE_TOLERANCE: f64 = 3e-3;
/// The sample the quick fits run on ([`sample`]) has at least about this many vertices …
pub const SAMPLE_VERTICES: usize = 512;
/// … and about this many frames, at least.
pub const SAMPLE_FRAMES: usize = 100;
/// Locating stops bisecting when the bracket is at most this share of its top, and
/// interpolates, rounded (the exact fits take it from there).
pub const LOCATE_RESOLUTION: f64 = 0.25;

/// One error bound: `value` in model units, or with `relative` a share of the rest diagonal
/// (0.001 = 0.1 %).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound {
    pub value: f64,
    pub relative: bool,
}

impl Bound {
    /// A bound in model units.
    pub fn absolute(value: f64) -> Self {
        Self {
            value,
            relative: false,
        }
    }

    /// A bound as a share of the rest diagonal.
    pub fn relative(share: f64) -> Self {
        Self {
            value: share,
            relative: true,
        }
    }

    /// The bound in model units for a model of diagonal `diag`.
    pub fn resolve(&self, diag: f64) -> f64 {
        if self.relative {
            self.value * diag
        } else {
            self.value
        }
    }
}

/// What a fit must reach: either bound or both (none: every fit meets it).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Target {
    /// On the coordinate RMS, ‖V − V'‖_F/√(3NP).
    pub rms: Option<Bound>,
    /// On the largest vertex distance over all frames.
    pub max_distance: Option<Bound>,
}

impl Target {
    /// The bounds in model units for a model of diagonal `diag`, tightened by
    /// `REL_MARGIN`·bound + `FLOAT_SLACK`·diag; an absent bound is +∞.
    pub fn limits(&self, diag: f64) -> Limits {
        self.moved_by_margin(diag, -1.0)
    }

    /// The bounds loosened by the same margin, `(1 + REL_MARGIN)`·bound + `FLOAT_SLACK`·diag: a
    /// fit above one of these misses the target in any file written from it, so it proves
    /// that its B is too few. An absent bound is +∞ (it proves nothing).
    pub fn proof_limits(&self, diag: f64) -> Limits {
        self.moved_by_margin(diag, 1.0)
    }

    /// Each bound moved by `sign`·(`REL_MARGIN`·bound + `FLOAT_SLACK`·diag); absent: +∞.
    fn moved_by_margin(&self, diag: f64, sign: f64) -> Limits {
        let judge = |b: Option<Bound>| {
            b.map_or(f64::INFINITY, |b| {
                b.resolve(diag) * (1.0 + sign * REL_MARGIN) + sign * FLOAT_SLACK * diag
            })
        };
        Limits {
            rms: judge(self.rms),
            max_distance: judge(self.max_distance),
        }
    }

    /// Whether `m` meets every bound as given (no margin; relative bounds against `m.diag`):
    /// how a written file is judged.
    pub fn met_by(&self, m: &ErrorMetrics) -> bool {
        self.rms.is_none_or(|b| m.rms <= b.resolve(m.diag))
            && self.max_distance.is_none_or(|b| m.max <= b.resolve(m.diag))
    }

    /// Whether any bound is set.
    pub fn is_set(&self) -> bool {
        self.rms.is_some() || self.max_distance.is_some()
    }
}

/// A target in model units, as judged (each bound tightened by the margin; absent = +∞).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    pub rms: f64,
    pub max_distance: f64,
}

impl Limits {
    /// r: the largest error/bound ratio (≤ 1: met). A bound ≤ 0 cannot be met.
    pub fn ratio(&self, m: &ErrorMetrics) -> f64 {
        let one = |e: f64, l: f64| {
            if l == f64::INFINITY {
                0.0
            } else if l > 0.0 {
                e / l
            } else {
                f64::INFINITY
            }
        };
        one(m.rms, self.rms).max(one(m.max, self.max_distance))
    }

    /// Whether `m` meets every bound.
    pub fn met_by(&self, m: &ErrorMetrics) -> bool {
        self.ratio(m) <= 1.0
    }

    /// Whether `m` is above some bound (with `INFINITY` for absent bounds: never).
    pub fn exceeded_by(&self, m: &ErrorMetrics) -> bool {
        m.rms > self.rms || m.max > self.max_distance
    }
}

/// Which kind of fit a curve point is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// A quick fit on the sample, grown from a smaller one (locating B).
    Locate,
    /// The fit a run with that many bones makes (proving a B too few, or the answer).
    Exact,
    /// The exact fit at B − 1 grown by one bone ([`split`]) and run on with the same options.
    Grown,
}

/// One fit the search made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvePoint {
    pub bones: usize,
    pub stage: Stage,
    /// Its error as solved (against the animation, in model units).
    pub error: ErrorMetrics,
    /// Whether it meets the target (with the margin).
    pub meets: bool,
    /// Whether it misses the target by more than the margin (a proof that B is too few, for
    /// an exact fit).
    pub misses: bool,
}

/// The outcome of a search.
#[derive(Debug, Clone)]
pub struct SearchResult {
    /// A fit with the fewest bones B that meets the target while the exact fit at B − 1
    /// provably misses it (the exact fit at B if it meets, else the grown one); when none
    /// within `max_bones` meets it, the fit of least r found.
    pub fit: FitResult,
    /// Whether `fit` meets the target (with the margin).
    pub met: bool,
    /// Every fit made, in order.
    pub curve: Vec<CurvePoint>,
    /// The bounds as judged, in model units.
    pub limits: Limits,
}

/// Finds the smallest B ≤ `max_bones` whose fit with `opts` (`opts.bones` aside) meets
/// `target`; see the module documentation. `observe` sees every solver iteration.
pub fn search(
    anim: &Animation,
    opts: &FitOptions,
    target: &Target,
    max_bones: usize,
    observe: &(dyn Fn(&IterationRecord) + Sync),
) -> Result<SearchResult> {
    let bad = |name, reason: String| Err(Error::InvalidOption { name, reason });
    if !target.is_set() {
        return bad("max-error", "a search needs a target".into());
    }
    let bounds = [
        ("max-error", &target.rms),
        ("max-distance", &target.max_distance),
    ];
    for (name, b) in bounds
        .iter()
        .filter_map(|(n, b)| b.as_ref().map(|b| (*n, b)))
    {
        if !(b.value.is_finite() && b.value > 0.0) {
            return bad(name, format!("{} must be a positive number", b.value));
        }
    }
    if matches!(opts.init, Init::GivenBones | Init::GivenWeights) {
        return bad(
            "init",
            "given bones or weights fix B: there is nothing to search".into(),
        );
    }
    let max_bones = max_bones.min(anim.num_vertices());
    if max_bones == 0 {
        return bad("max-bones", "must be at least 1".into());
    }
    let limits = target.limits(anim.rest_diagonal());
    let sample = sample(anim);
    let mut s = Search {
        anim,
        opts,
        limits,
        proof: target.proof_limits(anim.rest_diagonal()),
        max_bones,
        observe,
        shared: Shared::default(),
        sample_shared: Shared::default(),
        sample: &sample,
        quick: BTreeMap::new(),
        exact: BTreeMap::new(),
        grown: BTreeMap::new(),
        curve: Vec::new(),
    };

    let located = s.locate()?.unwrap_or(max_bones);
    s.exact_at(located.saturating_sub(1).max(1))?;
    loop {
        let proven =
            |s: &Search, b: usize| b == 1 || s.exact.get(&(b - 1)).is_some_and(|f| f.misses);
        if let Some(m) = s.smallest_met() {
            if proven(&s, m) {
                return Ok(s.finish(m));
            }
            let below = m - 1;
            if !s.exact.contains_key(&below) {
                // the proof that m is the fewest, or a smaller answer
                s.exact_at(below)?;
            } else if below > 1 && !s.exact.contains_key(&(below - 1)) {
                // the exact fit at m − 1 is within the margin: neither met nor a proof; a fit
                // grown from m − 2 may still meet it
                s.exact_at(below - 1)?;
            } else if below > 1 && proven(&s, below) && !s.grown.contains_key(&below) {
                s.grown_at(below)?;
            } else {
                // m − 1 cannot be met, nor shown to miss beyond the margin
                return Ok(s.finish(m));
            }
            continue;
        }
        // nothing meets yet: on up from the largest exact fit
        let top = *s.exact.keys().next_back().expect("an exact fit was made");
        if top >= max_bones {
            let best = s
                .exact
                .iter()
                .chain(&s.grown)
                .min_by(|x, y| {
                    limits
                        .ratio(&x.1.error)
                        .total_cmp(&limits.ratio(&y.1.error))
                        .then(x.0.cmp(y.0))
                })
                .map(|(&b, _)| b)
                .expect("an exact fit was made");
            return Ok(s.finish(best));
        }
        if s.exact[&top].misses && !s.grown.contains_key(&(top + 1)) {
            s.grown_at(top + 1)?;
        } else {
            s.exact_at(top + 1)?;
        }
    }
}

/// The animation the quick fits run on: every (N/[`SAMPLE_VERTICES`])-th vertex and every
/// (P/[`SAMPLE_FRAMES`])-th frame ([`Animation::sample`]). A uniform sample of the vertices has
/// about the error of the whole at a fraction of the cost, and so has one of the frames when
/// they are many (neighbouring frames are nearly alike); the quick fits only locate B.
fn sample(anim: &Animation) -> Animation {
    anim.sample(SAMPLE_VERTICES, SAMPLE_FRAMES).anim
}

struct Search<'a> {
    anim: &'a Animation,
    opts: &'a FitOptions,
    limits: Limits,
    /// The loosened bounds a miss must exceed to prove its B too few.
    proof: Limits,
    max_bones: usize,
    observe: &'a (dyn Fn(&IterationRecord) + Sync),
    /// The basis every fit of the full animation shares (the reduced method's).
    shared: Shared,
    /// The vertex sample the quick fits run on ([`sample`]), and its basis.
    sample: &'a Animation,
    sample_shared: Shared,
    /// Quick (locating) fits by B.
    quick: BTreeMap<usize, Fitted>,
    /// Exact fits by B.
    exact: BTreeMap<usize, Fitted>,
    /// Fits grown from the exact fit one bone below, by B.
    grown: BTreeMap<usize, Fitted>,
    curve: Vec<CurvePoint>,
}

struct Fitted {
    fit: FitResult,
    error: ErrorMetrics,
    meets: bool,
    misses: bool,
}

impl Search<'_> {
    /// The options of a run with `b` bones (K ≤ B).
    fn options(&self, b: usize) -> FitOptions {
        FitOptions {
            bones: b,
            max_influences: self.opts.max_influences.min(b),
            ..self.opts.clone()
        }
    }

    /// The fit of `b` bones that `opts` makes from `start` (`None`: a plain run's, with its
    /// pruning start), measured and recorded: on the sample for [`Stage::Locate`], else on the
    /// full animation (each with its shared basis).
    fn run(
        &mut self,
        b: usize,
        stage: Stage,
        opts: &FitOptions,
        start: Option<Skinning>,
    ) -> Result<Fitted> {
        let (anim, shared) = if stage == Stage::Locate {
            (self.sample, &self.sample_shared)
        } else {
            (self.anim, &self.shared)
        };
        let fit = match start {
            Some(start) => fit_shared(anim, opts, start, shared, self.observe)?,
            None => fit_with(anim, opts, None, shared, self.observe)?,
        };
        let error = measure_fit(anim, &fit.skinning).metrics;
        let meets = self.limits.met_by(&error);
        let misses = self.proof.exceeded_by(&error);
        self.curve.push(CurvePoint {
            bones: b,
            stage,
            error,
            meets,
            misses,
        });
        Ok(Fitted {
            fit,
            error,
            meets,
            misses,
        })
    }

    /// The smallest B with a fit (exact or grown) that meets the target.
    fn smallest_met(&self) -> Option<usize> {
        let first = |m: &BTreeMap<usize, Fitted>| m.iter().find(|(_, f)| f.meets).map(|(&b, _)| b);
        match (first(&self.exact), first(&self.grown)) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The quick fit's error at `b` (made if needed).
    fn quick_error(&mut self, b: usize) -> Result<ErrorMetrics> {
        if !self.quick.contains_key(&b) {
            let f = self.quick_fit(b)?;
            self.quick.insert(b, f);
        }
        Ok(self.quick[&b].error)
    }

    /// A quick fit on the vertex sample at the locating tolerance: at B = 1 from the usual
    /// start, above grown from the largest quick fit below `b`. The reduced method for
    /// `reduced` (the cheaper one), else the linear method.
    fn quick_fit(&mut self, b: usize) -> Result<Fitted> {
        let anim = self.sample;
        let b_sample = b.min(anim.num_vertices());
        let opts = if self.opts.method == Method::Reduced {
            FitOptions {
                reduced_tolerance: self.opts.reduced_tolerance.max(LOCATE_TOLERANCE),
                ..self.options(b_sample)
            }
        } else {
            FitOptions {
                method: Method::Linear,
                tolerance: self.opts.tolerance.max(LOCATE_TOLERANCE),
                ..self.options(b_sample)
            }
        };
        let below = self.quick.range(..b).next_back().map(|(_, f)| &f.fit);
        let start = match below {
            Some(f) => grow(anim, &f.skinning, b_sample, &opts),
            None => start(anim, &opts, None)?,
        };
        self.run(b, Stage::Locate, &opts, Some(start))
    }

    /// The smallest B whose quick fit meets the target: bracketing up from what is known, then
    /// bisecting. None when even `max_bones` does not.
    fn locate(&mut self) -> Result<Option<usize>> {
        self.quick_error(1)?;
        let limits = self.limits;
        loop {
            let r = |f: &Fitted| limits.ratio(&f.error);
            let hi = self
                .quick
                .iter()
                .find(|(_, f)| r(f) <= 1.0)
                .map(|(&b, f)| (b, r(f)));
            let below = |b: usize| {
                self.quick
                    .range(..b)
                    .rev()
                    .map(|(&b, f)| (b, r(f)))
                    .collect::<Vec<_>>()
            };
            let next = match hi {
                None => {
                    let known = below(usize::MAX);
                    let (top, r_top) = known[0];
                    if top >= self.max_bones {
                        return Ok(None);
                    }
                    let guess = known.get(1).map_or(2.0 * top as f64, |&(b, rb)| {
                        1.2 * loglog(b as f64, rb, top as f64, r_top)
                    });
                    (guess.clamp(1.25 * top as f64, 8.0 * top as f64).ceil() as usize)
                        .min(self.max_bones)
                }
                Some((hi, r_hi)) => {
                    let (lo, r_lo) = below(hi).into_iter().next().unwrap_or((0, f64::INFINITY));
                    let guess = if lo == 0 {
                        hi as f64 / 2.0
                    } else {
                        loglog(lo as f64, r_lo, hi as f64, r_hi)
                    };
                    if (hi - lo) as f64 <= (LOCATE_RESOLUTION * hi as f64).max(1.0) {
                        return Ok(Some((guess.round() as usize).clamp(lo + 1, hi)));
                    }
                    let quarter = (hi - lo) as f64 / 4.0;
                    let g = guess
                        .clamp(lo as f64 + quarter, hi as f64 - quarter)
                        .round() as usize;
                    g.clamp(lo + 1, hi - 1)
                }
            };
            self.quick_error(next)?;
        }
    }

    /// The exact fit at `b` (made if needed): a plain run, on the shared basis.
    fn exact_at(&mut self, b: usize) -> Result<()> {
        if !self.exact.contains_key(&b) {
            let opts = self.options(b);
            let f = self.run(b, Stage::Exact, &opts, None)?;
            self.exact.insert(b, f);
        }
        Ok(())
    }

    /// The fit at `b` grown from the exact fit at `b` − 1 by one bone ([`split`]) and run with
    /// the options of a plain run at `b` (the same method and stopping test).
    fn grown_at(&mut self, b: usize) -> Result<()> {
        let opts = self.options(b);
        let from = &self.exact[&(b - 1)].fit.skinning;
        let grown = split(self.anim, from, b, opts.max_influences);
        let f = self.run(b, Stage::Grown, &opts, Some(grown))?;
        self.grown.insert(b, f);
        Ok(())
    }

    /// The result at `b`: the exact fit if it meets the target (or no grown fit is there),
    /// else the grown one.
    fn finish(mut self, b: usize) -> SearchResult {
        let exact_meets = self.exact.get(&b).is_some_and(|f| f.meets);
        let f = match (exact_meets, self.grown.remove(&b)) {
            (false, Some(g)) if g.meets || !self.exact.contains_key(&b) => g,
            (false, Some(g)) => {
                // neither meets (the target was not reached): the one of least r
                let e = self.exact.remove(&b).expect("fitted");
                if self.limits.ratio(&g.error) < self.limits.ratio(&e.error) {
                    g
                } else {
                    e
                }
            }
            _ => self.exact.remove(&b).expect("the chosen B was fitted"),
        };
        SearchResult {
            fit: f.fit,
            met: f.meets,
            curve: self.curve,
            limits: self.limits,
        }
    }
}

/// Where the line through (ln b₀, ln r₀), (ln b₁, ln r₁) reaches r = 1 (b₀ < b₁); +∞ when the
/// error does not fall.
fn loglog(b0: f64, r0: f64, b1: f64, r1: f64) -> f64 {
    if !(r0 > r1 && r1 > 0.0 && r0.is_finite()) {
        return f64::INFINITY;
    }
    let slope = (r0 / r1).ln() / (b1 / b0).ln();
    b1 * r1.powf(1.0 / slope)
}

/// A start with `to` bones grown from `s` by splitting: each vertex is labelled by the bone it
/// weighs most; each split takes the label whose vertices have the largest error
/// Σ_p ‖v'ᵢᵖ − vᵢᵖ‖² under `s` and moves those whose trajectories are nearer its worst vertex's
/// than the trajectory farthest from that one to a new label, as Dem Bones grows its bones by
/// splitting clusters. The labels then go through the rigid clustering of
/// [`crate::init::cluster_from`] (one-hot weights, K slots as `opts.max_influences` ≤ `to`).
pub fn grow(anim: &Animation, s: &Skinning, to: usize, opts: &FitOptions) -> Skinning {
    let (labels, nb) = split_labels(anim, s, to);
    crate::init::cluster_from(anim, labels, nb, opts.max_influences.min(nb))
}

/// `s` with bones added up to `to` by the splits of [`grow`], keeping every bone and weight:
/// each new bone gets the rigid motion (per frame, Procrustes) of the vertices split off to
/// it, and each of those vertices moves its largest weight to it. The model a solver goes on
/// from when B − 1 bones were already fitted (`k` weight slots, at least those of `s`).
pub fn split(anim: &Animation, s: &Skinning, to: usize, k: usize) -> Skinning {
    let nb0 = s.num_bones;
    let (labels, nb) = split_labels(anim, s, to);
    let all: Vec<usize> = (0..anim.num_frames()).collect();
    let fitted = crate::init::fit_clusters(anim, &labels, nb, &all);
    let transforms = (0..anim.num_frames())
        .flat_map(|p| {
            s.frame_transforms(p)
                .iter()
                .chain(&fitted[p * nb + nb0..(p + 1) * nb])
                .copied()
        })
        .collect();
    let k = k.max(s.weights.max_influences);
    let mut weights = Weights::zeros(labels.len(), k);
    let mut pairs = Vec::with_capacity(k);
    for (i, &l) in labels.iter().enumerate() {
        pairs.clear();
        pairs.extend(s.weights.vertex(i));
        if l as usize >= nb0 {
            // slot 0 holds the largest weight: the bone the vertex was labelled by
            pairs[0].0 = l as usize;
        }
        weights.set_vertex(i, &pairs);
    }
    Skinning {
        num_bones: nb,
        transforms,
        weights,
    }
}

/// Each vertex labelled by the bone it weighs most in `s`, then labels split as [`grow`]
/// describes until there are `to` (or no label has two vertices): the labels and their count.
fn split_labels(anim: &Animation, s: &Skinning, to: usize) -> (Vec<u32>, usize) {
    let n = anim.num_vertices();
    let err = vertex_squared_errors(anim, s);
    // slots hold non-zero weights first, largest first: slot 0 is the dominant bone
    let k0 = s.weights.max_influences;
    let mut labels: Vec<u32> = (0..n).map(|i| s.weights.bones[i * k0]).collect();
    let frames = crate::init::cluster_frames(anim);
    let traj_dist = |i: usize, j: usize| -> f64 {
        frames
            .iter()
            .map(|&p| (anim.position(p, i) - anim.position(p, j)).norm_squared())
            .sum::<f64>()
            + (anim.rest[i] - anim.rest[j]).norm_squared()
    };
    let mut nb = s.num_bones;
    let mut label_err = vec![0.0; nb];
    let mut count = vec![0usize; nb];
    for i in 0..n {
        label_err[labels[i] as usize] += err[i];
        count[labels[i] as usize] += 1;
    }
    let mut members: Vec<usize> = Vec::new();
    while nb < to {
        let Some(b) = (0..nb)
            .filter(|&b| count[b] >= 2)
            .max_by(|&a, &c| label_err[a].total_cmp(&label_err[c]).then(c.cmp(&a)))
        else {
            break;
        };
        members.clear();
        members.extend((0..n).filter(|&i| labels[i] as usize == b));
        let pick = |key: &dyn Fn(usize) -> f64| {
            members
                .iter()
                .copied()
                .max_by(|&i, &j| key(i).total_cmp(&key(j)).then(j.cmp(&i)))
                .unwrap_or(members[0])
        };
        let worst = pick(&|i| err[i]);
        let far = pick(&|i| traj_dist(worst, i));
        let (mut e_new, mut c_new) = (0.0, 0);
        for &i in &members {
            if i == worst || (i != far && traj_dist(worst, i) < traj_dist(far, i)) {
                labels[i] = nb as u32;
                e_new += err[i];
                c_new += 1;
            }
        }
        label_err[b] -= e_new;
        count[b] -= c_new;
        label_err.push(e_new);
        count.push(c_new);
        nb += 1;
    }
    (labels, nb)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bones::tests::synthetic;
    use crate::fit::{fit, fit_from};

    fn opts() -> FitOptions {
        FitOptions {
            max_influences: 2,
            ..FitOptions::default()
        }
    }

    fn rms_target(share: f64) -> Target {
        Target {
            rms: Some(Bound::relative(share)),
            max_distance: None,
        }
    }

    #[test]
    fn exact_lbs_is_found_at_its_own_bone_count() {
        // 5 true bones: a tight target needs all of them, and no more
        let (anim, _) = synthetic(3, 500, 5, 8, 2, false);
        // the reduced method stops near what its basis leaves out (`basis_tolerance`), so
        // its target is looser
        for (method, share) in [
            (Method::Linear, 1e-4),
            (Method::Reduced, 1e-3),
            (Method::Both, 1e-4),
        ] {
            let o = FitOptions { method, ..opts() };
            let r = search(&anim, &o, &rms_target(share), 32, &|_| {}).unwrap();
            assert!(r.met, "{method:?}: {:?}", r.curve);
            assert_eq!(r.fit.skinning.num_bones, 5, "{method:?}: {:?}", r.curve);
            let e = measure_fit(&anim, &r.fit.skinning).metrics;
            assert!(e.rms <= share * anim.rest_diagonal(), "{e:?}");
            // the one below was fitted exactly and misses beyond the margin
            assert!(
                r.curve
                    .iter()
                    .any(|c| c.bones == 4 && c.stage == Stage::Exact && c.misses),
                "{:?}",
                r.curve
            );
        }
    }

    /// The plain fit with `b` bones.
    fn plain(anim: &Animation, o: &FitOptions, b: usize) -> Skinning {
        let o = FitOptions {
            bones: b,
            max_influences: o.max_influences.min(b),
            ..o.clone()
        };
        fit(anim, &o, None, &|_| {}).unwrap().skinning
    }

    #[test]
    fn the_result_meets_the_target_and_the_plain_fit_below_it_misses() {
        let mut grown_results = 0;
        for (seed, method) in [
            (8, Method::Reduced),
            (8, Method::Linear),
            (4, Method::Reduced),
        ] {
            let (anim, _) = synthetic(seed, 400, 6, 6, 2, false);
            let o = FitOptions { method, ..opts() };
            let target = Target {
                rms: None,
                max_distance: Some(Bound::relative(0.02)),
            };
            let r = search(&anim, &o, &target, 16, &|_| {}).unwrap();
            assert!(r.met, "{:?}", r.curve);
            let b = r.fit.skinning.num_bones;
            assert!(target.met_by(&measure_fit(&anim, &r.fit.skinning).metrics));
            // the result is the plain fit at B, or the plain fit at B − 1 grown by one bone
            // and run on with the same options
            let exact = plain(&anim, &o, b);
            if r.fit.skinning != exact {
                assert!(b > 1, "{:?}", r.curve);
                let ob = FitOptions {
                    bones: b,
                    max_influences: o.max_influences.min(b),
                    ..o.clone()
                };
                let grown = split(&anim, &plain(&anim, &o, b - 1), b, ob.max_influences);
                let grown = fit_from(&anim, &ob, grown, &|_| {}).unwrap().skinning;
                assert_eq!(r.fit.skinning, grown, "{:?}", r.curve);
                grown_results += 1;
            }
            if b > 1 {
                let fewer = measure_fit(&anim, &plain(&anim, &o, b - 1)).metrics;
                assert!(!target.met_by(&fewer), "{fewer:?}");
            }
        }
        // on these inputs the grown fit is the answer every time
        assert_eq!(grown_results, 3);
    }

    #[test]
    fn a_split_keeps_the_model_and_adds_the_worst_part_as_a_bone() {
        let (anim, _) = synthetic(5, 600, 6, 10, 2, false);
        let o = FitOptions {
            method: Method::Linear,
            ..opts()
        };
        let s = plain(&anim, &o, 3);
        let grown = split(&anim, &s, 5, 2);
        assert_eq!(grown.num_bones, 5);
        assert!(grown.validate(600, 10).is_ok());
        // the old bones move as before; the vertices moved to a new bone carry their weight
        for p in 0..10 {
            assert_eq!(&grown.frame_transforms(p)[..3], s.frame_transforms(p));
        }
        let moved: Vec<usize> = (0..600)
            .filter(|&i| grown.weights.vertex(i).any(|(b, w)| b >= 3 && w > 0.0))
            .collect();
        assert!(!moved.is_empty());
        for i in 0..600 {
            let total: f64 = grown.weights.vertex(i).map(|(_, w)| w).sum();
            assert!((total - 1.0).abs() < 1e-12);
        }
        // run on from there, it fits better than the three bones did
        let before = crate::record::squared_error(&anim, &s);
        let o5 = FitOptions { bones: 5, ..o };
        let after = fit_from(&anim, &o5, grown, &|_| {}).unwrap().skinning;
        assert!(crate::record::squared_error(&anim, &after) < 0.8 * before);
    }

    #[test]
    fn the_sample_takes_every_stride_th_vertex_and_frame() {
        let (anim, _) = synthetic(
            2,
            2 * SAMPLE_VERTICES + 1,
            3,
            2 * SAMPLE_FRAMES + 1,
            2,
            false,
        );
        let s = sample(&anim);
        assert_eq!(s.num_vertices(), SAMPLE_VERTICES + 1);
        assert_eq!(s.num_frames(), SAMPLE_FRAMES + 1);
        assert_eq!(s.rest[3], anim.rest[6]);
        assert_eq!(s.position(4, 3), anim.position(8, 6));
        assert_eq!(
            s.clips.iter().map(|c| c.times.len()).sum::<usize>(),
            s.num_frames()
        );
    }

    #[test]
    fn quick_fits_on_a_vertex_sample_still_find_the_fewest_bones() {
        // N = 3·SAMPLE_VERTICES: the quick fits see every third vertex
        let n = 3 * SAMPLE_VERTICES;
        let (anim, _) = synthetic(9, n, 6, 8, 2, false);
        let sample = sample(&anim);
        assert_eq!(sample.num_vertices(), SAMPLE_VERTICES);
        assert_eq!(sample.num_frames(), anim.num_frames());
        assert_eq!(sample.rest[7], anim.rest[21]);
        assert_eq!(sample.position(5, 7), anim.position(5, 21));
        let r = search(&anim, &opts(), &rms_target(1e-3), 32, &|_| {}).unwrap();
        assert!(r.met, "{:?}", r.curve);
        assert_eq!(r.fit.skinning.num_bones, 6, "{:?}", r.curve);
        let fewer = measure_fit(&anim, &plain(&anim, &opts(), 5)).metrics;
        assert!(!rms_target(1e-3).met_by(&fewer), "{fewer:?}");
    }

    #[test]
    fn an_unreachable_target_gives_the_best_fit_found() {
        let (anim, _) = synthetic(3, 500, 5, 8, 2, false);
        let r = search(&anim, &opts(), &rms_target(1e-4), 3, &|_| {}).unwrap();
        assert!(!r.met);
        assert!(r.fit.skinning.num_bones <= 3);
        let rms = measure_fit(&anim, &r.fit.skinning).metrics.rms;
        for c in r.curve.iter().filter(|c| c.stage != Stage::Locate) {
            assert!(
                !c.meets && c.error.rms >= rms * (1.0 - 1e-12),
                "{c:?} vs {rms}"
            );
        }
    }

    #[test]
    fn growing_splits_the_worst_part_and_lowers_the_error() {
        let (anim, _) = synthetic(5, 600, 6, 10, 2, false);
        let o = FitOptions {
            method: Method::Linear,
            ..opts()
        };
        let mut s = fit(
            &anim,
            &FitOptions {
                bones: 2,
                ..o.clone()
            },
            None,
            &|_| {},
        )
        .unwrap()
        .skinning;
        for b in [3, 4, 6] {
            let before = crate::record::squared_error(&anim, &s);
            let o = FitOptions {
                bones: b,
                ..o.clone()
            };
            let grown = grow(&anim, &s, b, &o);
            assert_eq!(grown.num_bones, b);
            s = fit_from(&anim, &o, grown, &|_| {}).unwrap().skinning;
            let after = crate::record::squared_error(&anim, &s);
            assert!(after < 0.9 * before, "B {b}: {before} -> {after}");
        }
        // all 6 true bones found again
        let rms = (crate::record::squared_error(&anim, &s) / (3 * 600 * 10) as f64).sqrt();
        assert!(rms < 1e-3 * anim.rest_diagonal(), "{rms}");
    }

    #[test]
    fn limits_tighten_bounds_and_ratio_judges_both() {
        let t = Target {
            rms: Some(Bound::absolute(0.01)),
            max_distance: Some(Bound::relative(0.1)),
        };
        let l = t.limits(2.0);
        assert!((l.rms - (0.01 * (1.0 - REL_MARGIN) - 2.0 * FLOAT_SLACK)).abs() < 1e-15);
        assert!((l.max_distance - (0.2 * (1.0 - REL_MARGIN) - 2.0 * FLOAT_SLACK)).abs() < 1e-15);
        let m = ErrorMetrics {
            rms: 0.005,
            max: 0.15,
            diag: 2.0,
            ..Default::default()
        };
        assert!(t.met_by(&m) && l.met_by(&m));
        assert!((l.ratio(&m) - 0.15 / l.max_distance).abs() < 1e-12);
        let worse = ErrorMetrics { max: 0.25, ..m };
        assert!(!t.met_by(&worse) && !l.met_by(&worse));
        // a proof of a miss needs the error above the bound loosened by the same margin
        let p = t.proof_limits(2.0);
        assert!((p.max_distance - (0.2 * (1.0 + REL_MARGIN) + 2.0 * FLOAT_SLACK)).abs() < 1e-15);
        assert!(p.exceeded_by(&worse) && !p.exceeded_by(&m));
        let close = ErrorMetrics { max: 0.2, ..m };
        assert!(!l.met_by(&close) && !p.exceeded_by(&close));
        // a bound too small for f32 at this scale cannot be met at all
        let tiny = Target {
            rms: Some(Bound::absolute(1e-7)),
            max_distance: None,
        }
        .limits(2.0);
        assert_eq!(tiny.ratio(&ErrorMetrics::default()), f64::INFINITY);
    }
}
