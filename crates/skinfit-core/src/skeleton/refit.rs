//! The constrained re-fit: weights, rotations and joints under the joint constraint.
//!
//! With the constraint T_bᵖ j_b = T_π(b)ᵖ j_b, bone b's transform is x ↦ R_b (x − j_b) + P_b,
//! P_b = T_π(b)(j_b) the position of its joint, and P_b = P_r + Σ_{edges e on the path from the
//! root r to b} R_π(e)(j_e − j_π(e)). Summed over a vertex's weights (Σ_b w_ib = 1) the model is
//!
//! ```text
//! v̂ᵢ = P + Σ_b R_b u_ib,   u_ib = w_ib vᵢ + Σ_{k child of b} W_ik j_k − W_ib j_b,
//! ```
//!
//! W_ib = Σ_{c in the subtree of b} w_ic and P = P_r the root's joint position (the root's
//! own −R_r j_r is in its lever, W_ir = 1). The levers u_ib do not
//! depend on the rotations, so for fixed weights and joints, frame by frame:
//!
//! - **rotation of bone b** (the others fixed): minimise Σᵢ ‖R u_ib − qᵢ‖², qᵢ = vᵢᵖ − v̂ᵢ +
//!   R_b u_ib — an orthogonal Procrustes problem, R = argmax tr(R H), H = Σᵢ u_ib qᵢᵀ;
//! - **root position** P: the mean of vᵢᵖ − Σ_b R_b u_ib.
//!
//! Gauss–Seidel over the bones, each update from sums over the vertices made once per weight
//! update ([`LeverMoments`]: H = Y_b − s_b Pᵀ − Σ_{c ≠ b} M_bc R_cᵀ with M_bc = Σᵢ u_ib u_icᵀ,
//! s_b = Σᵢ u_ib, Y_b = Σᵢ u_ib vᵢᵖᵀ), not from a pass over them per bone and sweep. For fixed
//! rotations the model is linear in the joints, with
//! ∂v̂ᵢ/∂j_e = W_ie (R_π(e) − R_e) for every non-root e: one linear least-squares problem of
//! 3(B − 1) unknowns over all frames, whose normal matrix has blocks
//! Σᵢ W_ie W_if · Σ_p (R_π(e)ᵖ − R_eᵖ)ᵀ(R_π(f)ᵖ − R_fᵖ). A penalty λ Σ_e (j_e − ĵ_e)ᵀ H_e (j_e −
//! ĵ_e) toward the joints ĵ the topology found, λ = 10⁻³ of the matrix's largest diagonal,
//! holds a joint where the motion fixes it weakly (a hinge's along its axis) where the pair's
//! own solve put it, at the seam of the two bones: H_e ([`super::joint::hold`]) is 1 in those
//! directions and 10⁻³ in the others, which the data decide. With 10⁻⁶ in every direction the
//! horse's hinges slid along their axes to half the model's diagonal beside the mesh for a
//! 3 % lower error; with 10⁻³ in every direction a generated chain's joint stayed 1 % of the
//! diagonal off along the chain, where the free fit's bones had put it. A joint the update
//! takes out of its ball (the seam and reach of [`super::topology`]: the body's cross-section
//! where the two bones meet) is put back on its surface: without it the data slid
//! dembones-bone's joints along the limb to 39 % of the diagonal beside the mesh. The weights are solved by the
//! free fit's own update with its swap search ([`crate::weights::update_with_swaps`]: it takes
//! any transforms; a vertex cut to K bones may trade a kept bone for a dropped one). The
//! supports the free bones liked are not the rig's: without the swaps horse-gallop's rig
//! (B 20) ended at E_RMS_r 2.31, with them 2.18, and with `--method both` 2.27 against 2.13.
//! Each step cannot increase the error (up to the weights' K-truncation); the best state is
//! returned.
//!
//! The alternation moves one block at a time; L-BFGS on the rig ([`super::rig`]: all of them
//! together, the joints too, with slot swaps between rounds) then takes the best state on.

use super::joint;
use super::rig::Rig;
use super::topology::seam_balls;
use super::Skeleton;
use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::lbfgs;
use crate::linear::RMS_FLOOR;
use crate::options::{CountRange, FitOptions, LbfgsOptions, RealRange};
use crate::procrustes::rotation_near;
use crate::record::{squared_error, IterationRecord, Phase, Stop};
use crate::skinning::Skinning;
use crate::transform::BoneTransform;
use crate::weights;
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use rayon::prelude::*;

/// Gauss–Seidel sweeps over the rotations per iteration.
pub const SWEEPS: usize = 2;
/// Sweeps before the first iteration (after the free fit is projected onto the constraint).
pub const START_SWEEPS: usize = 6;
/// Iterations the stopping test looks back over.
pub const WINDOW: usize = 5;
/// λ of the joint update's penalty toward the found joints, relative to its largest diagonal.
pub(super) const JOINT_ANCHOR: f64 = 1e-3;

/// The re-fitted model, its skeleton and how each stage stopped.
pub type Refitted = (Skinning, Skeleton, Vec<(Phase, Stop)>);

/// When the re-fit stops.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefitOptions {
    /// Most iterations (default 200: the alternation converges more slowly than the free
    /// fit's, the joints and weights being coupled).
    pub iterations: usize,
    /// Stop when the best squared error fell by less than this per iteration (relative, on
    /// average) over the last [`WINDOW`] iterations (default 10⁻³: horse-gallop B 20 stops
    /// after 84 iterations at E_RMS_r 2.257; 10⁻⁴ takes 174 for 2.214).
    pub tolerance: f64,
    /// Most iterations of L-BFGS on the rig after the alternation (default 300; 0 = none).
    pub lbfgs_iterations: u64,
    /// τ: L-BFGS on the rig stops when an iteration (with its slot swaps, as the free
    /// method's rounds) lowers the error by less than this share of the error it started from
    /// (default 10⁻⁴: horse-gallop B 20 stops after 12 iterations, dembones-bone B 10 after
    /// 30 at seed 0; at 10⁻⁵ they take 146 and the cap of 300 for 0.5 % and 8 % less error).
    pub lbfgs_tolerance: f64,
    /// Iterations of the alternation each of the rig's starts gets before the one of lower
    /// error goes on (default 5; see [`super::race`]).
    pub race_iterations: usize,
    /// The race and the winner's descent run on a strided sample of about this many vertices
    /// and every frame (all vertices when fewer; default 2048).
    pub sample_vertices: usize,
    /// The descent on that sample stops at this share of `tolerance` (default 0.25).
    pub sample_tolerance: f64,
}

impl Default for RefitOptions {
    fn default() -> Self {
        Self {
            iterations: 200,
            tolerance: 1e-3,
            lbfgs_iterations: 300,
            lbfgs_tolerance: 1e-4,
            race_iterations: 5,
            sample_vertices: 2048,
            sample_tolerance: 0.25,
        }
    }
}

impl RefitOptions {
    /// The values of `sample_vertices`.
    pub const SAMPLE_VERTICES_RANGE: CountRange = CountRange { min: 1, max: None };
    /// The values of `sample_tolerance` (a share).
    pub const SAMPLE_TOLERANCE_RANGE: RealRange = RealRange::Between(0, 1);

    /// Rejects options out of range, naming the option (`skeleton.` and the field).
    pub fn check(&self) -> Result<()> {
        let bad = |name, reason| Err(Error::InvalidOption { name, reason });
        if let Err(why) = Self::SAMPLE_VERTICES_RANGE.check(self.sample_vertices) {
            return bad("skeleton.sample_vertices", why);
        }
        let x = self.sample_tolerance;
        if let Err(why) = Self::SAMPLE_TOLERANCE_RANGE.check(x) {
            return bad("skeleton.sample_tolerance", format!("{x} {why}"));
        }
        Ok(())
    }
}

/// Re-fits `start` (any fit with `skeleton.num_bones()` rigid bones, K = `fit.max_influences`)
/// under the joint constraint of `skeleton`, whose joints are refined too: the alternation
/// until `opts` says stop (or the error is below [`RMS_FLOOR`]), then L-BFGS on the rig
/// ([`super::rig`]: at most `opts.lbfgs_iterations`, to the test of `opts.lbfgs_tolerance`, the
/// other options of `fit.lbfgs`). `record` sees
/// each iteration. Returns the best constrained model, its skeleton and why each stage
/// stopped. [`super::race::rig`] chooses the start.
pub fn solve(
    anim: &Animation,
    start: Skinning,
    skeleton: &Skeleton,
    fit: &FitOptions,
    opts: &RefitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Refitted> {
    let anchor = Anchor::new(anim, &start, skeleton);
    solve_from(anim, start, skeleton.clone(), anchor, fit, opts, record)
}

/// [`solve`] with the anchor given (made on the fit that found `skeleton`).
pub(super) fn solve_from(
    anim: &Animation,
    start: Skinning,
    skeleton: Skeleton,
    anchor: Anchor,
    fit: &FitOptions,
    opts: &RefitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Refitted> {
    let (s, sk, e0, stop) = alternate(anim, start, &skeleton, &anchor, fit, opts, record)?;
    let mut stops = vec![(Phase::Skeleton, stop)];
    // L-BFGS's test, (fᵏ − fᵏ⁺¹)/max(|fᵏ|, |fᵏ⁺¹|, 1) ≤ ftol, relative to the rig's error E₀
    // at the start: ftol = τ·E₀/max(E₀, 1); none at the error floor (an exact rig), where
    // that test could not be met
    let rms = (e0 / (3 * anim.num_vertices() * anim.num_frames()) as f64).sqrt();
    if opts.lbfgs_iterations == 0 || rms <= RMS_FLOOR * anim.rest_diagonal() {
        return Ok((s, sk, stops));
    }
    let fit = &FitOptions {
        lbfgs: LbfgsOptions {
            max_iterations: opts.lbfgs_iterations,
            ftol: opts.lbfgs_tolerance * e0 / e0.max(1.0),
            ..fit.lbfgs
        },
        ..fit.clone()
    };
    let rig = Rig {
        skinning: s,
        skeleton: sk,
        anchor,
    };
    let (rig, stop) = lbfgs::refine(anim, rig, fit, Phase::SkeletonLbfgs, record)?;
    stops.push((Phase::SkeletonLbfgs, stop));
    Ok((rig.skinning, rig.skeleton, stops))
}

/// The alternation of the module doc from `start`, until `opts` says stop; the best state,
/// its squared error and why it stopped.
pub(super) fn alternate(
    anim: &Animation,
    start: Skinning,
    skeleton: &Skeleton,
    anchor: &Anchor,
    fit: &FitOptions,
    opts: &RefitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<(Skinning, Skeleton, f64, Stop)> {
    if skeleton.num_bones() != start.num_bones {
        return Err(Error::InvalidOption {
            name: "skeleton",
            reason: format!(
                "a skeleton of {} bones for a fit of {}",
                skeleton.num_bones(),
                start.num_bones
            ),
        });
    }
    let mut sk = skeleton.clone();
    let mut s = start;
    sk.constrain(&mut s);
    // W_ib depends on the weights and the tree only, the lever moments on the joints too: both
    // made once per weight update (the joint update comes last)
    let sub = subtree_weights(&s, &sk);
    let lm = LeverMoments::new(anim, &s, &sk, &sub);
    rotations(&mut s, &sk, &lm, START_SWEEPS);
    let mut error = update_joints(anim, &mut s, &mut sk, &lm, anchor)?;
    let first = IterationRecord::new(anim, error, Phase::Skeleton, 0);
    record(first);
    let mut best = (error, s.clone(), sk.clone());
    let diag = anim.rest_diagonal();
    // the best error after each iteration of the current descent, for the window test
    let mut bests = vec![error];
    let mut stop = Stop::IterationCap;
    for it in 1..=opts.iterations {
        weights::update_with_swaps(anim, &mut s, fit.max_influences);
        let sub = subtree_weights(&s, &sk);
        let lm = LeverMoments::new(anim, &s, &sk, &sub);
        rotations(&mut s, &sk, &lm, SWEEPS);
        let sq_error = update_joints(anim, &mut s, &mut sk, &lm, anchor)?;
        let r = IterationRecord {
            decrease: Some(if error > 0.0 {
                (error - sq_error) / error
            } else {
                0.0
            }),
            ..IterationRecord::new(anim, sq_error, Phase::Skeleton, it)
        };
        record(r);
        if sq_error < best.0 {
            best = (sq_error, s.clone(), sk.clone());
        }
        error = sq_error;
        bests.push(best.0);
        let before = bests[bests.len().saturating_sub(WINDOW + 1)];
        let window =
            bests.len() > WINDOW && before - best.0 < WINDOW as f64 * opts.tolerance * before;
        if window || r.erms / 100.0 <= RMS_FLOOR * diag {
            stop = Stop::Converged;
            break;
        }
    }
    Ok((best.1, best.2, best.0, stop))
}

/// Where the re-fit holds each joint: ĵ_e, the joint the topology found; H_e, how strongly in
/// each direction ([`super::joint::hold`] of the bone and its parent in the free fit; the
/// identity for the root, which has no penalty); and the ball (c_e, r_e) the joint stays in,
/// the seam and reach the topology solved it in ([`super::topology::seam_balls`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Anchor {
    pub joints: Vec<Vector3<f64>>,
    pub hold: Vec<Matrix3<f64>>,
    pub balls: Vec<(Vector3<f64>, f64)>,
}

impl Anchor {
    /// The anchor of `skeleton`'s joints, found on the fit `s` of `anim` (bones beyond `s` get
    /// the identity and no ball; [`solve`] refuses such a skeleton anyway).
    pub fn new(anim: &Animation, s: &Skinning, skeleton: &Skeleton) -> Self {
        Self::with_balls(s, skeleton, seam_balls(anim, s, skeleton))
    }

    /// [`Anchor::new`] with the balls given (as [`seam_balls`] makes them).
    pub fn with_balls(s: &Skinning, skeleton: &Skeleton, balls: Vec<(Vector3<f64>, f64)>) -> Self {
        let hold = (0..skeleton.num_bones())
            .map(|b| match skeleton.parents[b] {
                Some(q) if b < s.num_bones && q < s.num_bones => joint::hold(s, b, q),
                _ => Matrix3::identity(),
            })
            .collect();
        Self {
            joints: skeleton.joints.clone(),
            hold,
            balls,
        }
    }

    /// Σ_e (j_e − ĵ_e)ᵀ H_e (j_e − ĵ_e) over the non-root joints.
    pub fn penalty(&self, joints: &[Vector3<f64>], root: usize) -> f64 {
        (0..joints.len())
            .filter(|&b| b != root)
            .map(|b| (joints[b] - self.joints[b]).dot(&self.pull(b, &joints[b])))
            .sum()
    }

    /// H_b (j − ĵ_b): half the penalty's gradient at joint b placed at `j`.
    pub fn pull(&self, b: usize, j: &Vector3<f64>) -> Vector3<f64> {
        self.hold[b] * (j - self.joints[b])
    }

    /// How far joint b lies outside its ball, (‖j − c‖ − r)₊, and the unit vector from c to j.
    pub fn outside(&self, b: usize, j: &Vector3<f64>) -> (f64, Vector3<f64>) {
        let (c, r) = self.balls[b];
        let d = j - c;
        let n = d.norm();
        if n > r && n > 0.0 {
            (n - r, d / n)
        } else {
            (0.0, Vector3::zeros())
        }
    }
}

/// Per vertex, W_ib = Σ_{c in the subtree of b} w_ic for every b with W_ib > 0, in the order
/// of the ancestors of the vertex's bones as met.
pub(super) fn subtree_weights(s: &Skinning, sk: &Skeleton) -> Vec<Vec<(usize, f64)>> {
    let nb = s.num_bones;
    (0..s.weights.num_vertices())
        .into_par_iter()
        .with_min_len(crate::CHUNK)
        .map(|i| {
            let mut sums: Vec<(usize, f64)> = Vec::with_capacity(8);
            for (c, w) in s.weights.vertex(i).filter(|x| x.1 > 0.0) {
                let mut a = Some(c);
                while let Some(b) = a {
                    match sums.iter_mut().find(|x| x.0 == b) {
                        Some(x) => x.1 += w,
                        None => sums.push((b, w)),
                    }
                    a = sk.parents[b];
                }
            }
            debug_assert!(sums.iter().all(|x| x.0 < nb));
            sums
        })
        .collect()
}

/// Calls `f(i, levers)` for every vertex in order, levers = its (b, W_ib, u_ib) for every b
/// with W_ib > 0 (`sub`'s order), u_ib = w_ib vᵢ + Σ_{k child of b} W_ik j_k − W_ib j_b.
fn each_vertex_levers(
    anim: &Animation,
    s: &Skinning,
    sk: &Skeleton,
    sub: &[Vec<(usize, f64)>],
    mut f: impl FnMut(usize, &[(usize, f64, Vector3<f64>)]),
) {
    let nb = s.num_bones;
    let mut own = vec![0.0; nb];
    let mut child_sum = vec![Vector3::zeros(); nb];
    let mut levers = Vec::with_capacity(8);
    for (i, sums) in sub.iter().enumerate() {
        for &(b, _) in sums {
            own[b] = 0.0;
            child_sum[b] = Vector3::zeros();
        }
        for (b, w) in s.weights.vertex(i).filter(|x| x.1 > 0.0) {
            own[b] += w;
        }
        for &(k, wk) in sums {
            if let Some(b) = sk.parents[k] {
                child_sum[b] += wk * sk.joints[k];
            }
        }
        levers.clear();
        levers.extend(sums.iter().map(|&(b, wb)| {
            (
                b,
                wb,
                own[b] * anim.rest[i] + child_sum[b] - wb * sk.joints[b],
            )
        }));
        f(i, &levers);
    }
}

/// S_b = Σᵢ u_ib u_ibᵀ of each bone (the L-BFGS stage's scales, [`super::rig`]).
pub(super) struct Levers {
    pub second: Vec<Matrix3<f64>>,
}

impl Levers {
    pub(super) fn new(
        anim: &Animation,
        s: &Skinning,
        sk: &Skeleton,
        sub: &[Vec<(usize, f64)>],
    ) -> Self {
        let mut second = vec![Matrix3::zeros(); s.num_bones];
        each_vertex_levers(anim, s, sk, sub, |_, levers| {
            for &(b, _, u) in levers {
                second[b] += u * u.transpose();
            }
        });
        Self { second }
    }
}

/// The frame-independent sums over the vertices that let the rotation and joint updates run
/// without a pass over the vertices per sweep: with v̂ᵢ = P + Σ_c R_c u_ic,
///
/// ```text
/// Σᵢ u_ib (vᵢ − v̂ᵢ)ᵀ = Y_b − s_b Pᵀ − Σ_c M_bc R_cᵀ,    Σᵢ W_ie (vᵢ − v̂ᵢ) = Z_e − w_e P − Σ_c R_c g_ec,
/// Σᵢ (vᵢ − v̂ᵢ) = Σᵢ vᵢ − N P − Σ_c R_c s_c,
/// ```
///
/// M_bc = Σᵢ u_ib u_icᵀ, s_b = Σᵢ u_ib, g_ec = Σᵢ W_ie u_ic, w_e = Σᵢ W_ie (and m_ef = Σᵢ W_ie W_if
/// for the joints' normal matrix): fixed for fixed weights and joints, summed once; only
/// Y_b = Σᵢ u_ib vᵢᵖᵀ and Z_e = Σᵢ W_ie vᵢᵖ are per frame, one pass over the levers
/// ([`Self::frame_sums`], kept for the rotations and the joint update alike). A Gauss–Seidel sweep then costs O(B²) per frame instead of two
/// passes over every vertex's levers (dembones-bone B 10, seed 0: the same rig, the whole
/// run 21 % shorter).
pub(super) struct LeverMoments {
    /// Per bone b, its (vertex, u_ib, W_ib), vertices increasing.
    pub(super) lists: Vec<Vec<(u32, Vector3<f64>, f64)>>,
    /// Per bone b, (c, M_bc) for every c ≠ b that shares a vertex with it.
    pub(super) cross: Vec<Vec<(usize, Matrix3<f64>)>>,
    /// s_b.
    pub(super) sum: Vec<Vector3<f64>>,
    /// Per bone e, (c, g_ec) for every c that shares a vertex with it (c = e included).
    pub(super) g: Vec<Vec<(usize, Vector3<f64>)>>,
    /// w_e.
    pub(super) w: Vec<f64>,
    /// m_ef, B × B row-major.
    pub(super) ww: Vec<f64>,
    /// N.
    vertices: usize,
    /// Each frame's [`Self::frame_sums`], made once for both the rotations and the joints.
    pub(super) frames: Vec<FrameSums>,
}

impl LeverMoments {
    pub(super) fn new(
        anim: &Animation,
        s: &Skinning,
        sk: &Skeleton,
        sub: &[Vec<(usize, f64)>],
    ) -> Self {
        let nb = s.num_bones;
        let mut lists = vec![Vec::new(); nb];
        let mut m = vec![Matrix3::zeros(); nb * nb];
        let mut g = vec![Vector3::zeros(); nb * nb];
        let mut ww = vec![0.0; nb * nb];
        let mut shared = vec![false; nb * nb];
        let mut sum = vec![Vector3::zeros(); nb];
        let mut w = vec![0.0; nb];
        each_vertex_levers(anim, s, sk, sub, |i, levers| {
            for &(b, wb, u) in levers {
                lists[b].push((i as u32, u, wb));
                sum[b] += u;
                w[b] += wb;
                for &(c, wc, v) in levers {
                    shared[b * nb + c] = true;
                    if c != b {
                        m[b * nb + c] += u * v.transpose();
                    }
                    g[b * nb + c] += wb * v;
                    ww[b * nb + c] += wb * wc;
                }
            }
        });
        let shared = &shared;
        let pairs = |b: usize, with_self: bool| {
            (0..nb).filter(move |&c| (with_self || c != b) && shared[b * nb + c])
        };
        let cross = (0..nb)
            .map(|b| pairs(b, false).map(|c| (c, m[b * nb + c])).collect())
            .collect();
        let g = (0..nb)
            .map(|e| pairs(e, true).map(|c| (c, g[e * nb + c])).collect())
            .collect();
        let mut moments = Self {
            lists,
            cross,
            sum,
            g,
            w,
            ww,
            vertices: anim.num_vertices(),
            frames: Vec::new(),
        };
        moments.frames = (0..anim.num_frames())
            .into_par_iter()
            .map(|p| moments.frame_sums(anim, p))
            .collect();
        moments
    }

    /// Frame p's pass over the levers: Y_b = Σᵢ u_ib vᵢᵖᵀ and Z_b = Σᵢ W_ib vᵢᵖ for every bone b,
    /// and Σᵢ vᵢᵖ.
    pub(super) fn frame_sums(&self, anim: &Animation, p: usize) -> FrameSums {
        let mut y = Vec::with_capacity(self.lists.len());
        let mut z = Vec::with_capacity(self.lists.len());
        for list in &self.lists {
            let (mut yb, mut zb) = (Matrix3::zeros(), Vector3::zeros());
            for &(i, u, wb) in list {
                let v = anim.position(p, i as usize);
                yb += u * v.transpose();
                zb += wb * v;
            }
            y.push(yb);
            z.push(zb);
        }
        let total = (0..anim.num_vertices()).map(|i| anim.position(p, i)).sum();
        FrameSums { y, z, total }
    }

    /// Bone b's Procrustes matrix H = Σᵢ u_ib (vᵢ − v̂ᵢ + R_b u_ib)ᵀ = Y_b − s_b Pᵀ −
    /// Σ_{c ≠ b} M_bc R_cᵀ for the root position P and the frame's rotations `tf`.
    pub(super) fn procrustes(
        &self,
        b: usize,
        sums: &FrameSums,
        pos: &Vector3<f64>,
        tf: &[BoneTransform],
    ) -> Matrix3<f64> {
        let mut h = sums.y[b] - self.sum[b] * pos.transpose();
        for &(c, m) in &self.cross[b] {
            h -= m * tf[c].m.transpose();
        }
        h
    }

    /// The root position that fits the frame best for its rotations: P = (Σᵢ vᵢ − Σ_c R_c s_c)/N.
    pub(super) fn root_position(&self, sums: &FrameSums, tf: &[BoneTransform]) -> Vector3<f64> {
        let placed: Vector3<f64> = tf.iter().zip(&self.sum).map(|(t, s)| t.m * s).sum();
        (sums.total - placed) / self.vertices as f64
    }

    /// ρ_e = Σᵢ W_ie (vᵢ − v̂ᵢ) = Z_e − w_e P − Σ_c R_c g_ec.
    pub(super) fn joint_residual(
        &self,
        e: usize,
        sums: &FrameSums,
        pos: &Vector3<f64>,
        tf: &[BoneTransform],
    ) -> Vector3<f64> {
        let mut r = sums.z[e] - self.w[e] * pos;
        for &(c, g) in &self.g[e] {
            r -= tf[c].m * g;
        }
        r
    }
}

/// One frame's sums over the vertices ([`LeverMoments::frame_sums`]).
pub(super) struct FrameSums {
    /// Y_b = Σᵢ u_ib vᵢᵖᵀ.
    pub(super) y: Vec<Matrix3<f64>>,
    /// Z_b = Σᵢ W_ib vᵢᵖ.
    pub(super) z: Vec<Vector3<f64>>,
    /// Σᵢ vᵢᵖ.
    pub(super) total: Vector3<f64>,
}

/// `sweeps` Gauss–Seidel sweeps over the rotations and the root position, frame by frame in
/// parallel; the translations of `s` are rebuilt to satisfy the constraint. `lm` is
/// [`LeverMoments`] of `s` and `sk`. Bone b's Procrustes matrix H = Σᵢ u_ib qᵢᵀ (module doc)
/// is Y_b − s_b Pᵀ − Σ_{c ≠ b} M_bc R_cᵀ, the root position (Σᵢ vᵢ − Σ_c R_c s_c)/N.
fn rotations(s: &mut Skinning, sk: &Skeleton, lm: &LeverMoments, sweeps: usize) {
    let nb = s.num_bones;
    let order = sk.order();
    let root = sk.root();
    s.transforms
        .par_chunks_mut(nb)
        .enumerate()
        .for_each(|(p, tf)| {
            let sums = &lm.frames[p];
            let mut pos = tf[root].apply(&sk.joints[root]);
            for _ in 0..sweeps {
                for &b in &order {
                    if lm.lists[b].is_empty() {
                        continue;
                    }
                    let h = lm.procrustes(b, sums, &pos, tf);
                    tf[b].m = rotation_near(&h, &tf[b].m);
                }
                pos = lm.root_position(sums, tf);
            }
            let m = tf[root].m;
            tf[root] = BoneTransform::new(m, pos - m * sk.joints[root]);
        });
    sk.constrain(s);
}

/// Re-solves the non-root joints for the rotations and root positions of `s` (one linear
/// least-squares problem over all frames, penalised toward `anchor`), updates `sk` and the
/// translations of `s`, and returns the squared error. `lm` is [`LeverMoments`] of `s` and
/// `sk`.
fn update_joints(
    anim: &Animation,
    s: &mut Skinning,
    sk: &mut Skeleton,
    lm: &LeverMoments,
    anchor: &Anchor,
) -> Result<f64> {
    let nb = s.num_bones;
    let root = sk.root();
    // unknown index of each non-root bone
    let free: Vec<usize> = (0..nb).filter(|&b| b != root).collect();
    let mut index = vec![usize::MAX; nb];
    for (x, &b) in free.iter().enumerate() {
        index[b] = x;
    }
    let e_count = free.len();
    if e_count == 0 {
        return Ok(squared_error(anim, s));
    }
    let delta = |p: usize, e: usize| -> Matrix3<f64> {
        let q = sk.parents[e].expect("non-root bone has a parent");
        s.transform(p, q).m - s.transform(p, e).m
    };
    let frames = s.num_frames();
    // C_ef = Σ_p Δ_eᵖᵀ Δ_fᵖ and ρ_eᵖ = Σᵢ W_ie rᵢᵖ, per frame in parallel, summed in order
    type FrameSums = (Vec<Matrix3<f64>>, Vec<Vector3<f64>>);
    let per_frame: Vec<FrameSums> = (0..frames)
        .into_par_iter()
        .map(|p| {
            let d: Vec<Matrix3<f64>> = free.iter().map(|&e| delta(p, e)).collect();
            let mut c = vec![Matrix3::zeros(); e_count * e_count];
            for x in 0..e_count {
                for y in x..e_count {
                    c[x * e_count + y] = d[x].transpose() * d[y];
                }
            }
            // ρ_e = Σᵢ W_ie rᵢ from the lever moments
            let sums = &lm.frames[p];
            let pos = s.transform(p, root).apply(&sk.joints[root]);
            let tf = s.frame_transforms(p);
            let rhs: Vec<Vector3<f64>> = free
                .iter()
                .map(|&e| lm.joint_residual(e, sums, &pos, tf))
                .collect();
            let rhs = rhs.iter().zip(&d).map(|(r, d)| d.transpose() * r).collect();
            (c, rhs)
        })
        .collect();
    let mut c = vec![Matrix3::zeros(); e_count * e_count];
    let mut rhs = vec![Vector3::zeros(); e_count];
    for (pc, pr) in &per_frame {
        c.iter_mut().zip(pc).for_each(|(a, b)| *a += b);
        rhs.iter_mut().zip(pr).for_each(|(a, b)| *a += b);
    }
    let dim = 3 * e_count;
    let mut a = DMatrix::<f64>::zeros(dim, dim);
    for x in 0..e_count {
        for y in x..e_count {
            let block = c[x * e_count + y] * lm.ww[free[x] * nb + free[y]];
            for k in 0..3 {
                for l in 0..3 {
                    a[(3 * x + k, 3 * y + l)] = block[(k, l)];
                    a[(3 * y + l, 3 * x + k)] = block[(k, l)];
                }
            }
        }
    }
    // (JᵀJ + λH) Δ = Jᵀr − λ H (j − ĵ), H block-diagonal of the H_e
    let maxd = (0..dim).map(|j| a[(j, j)]).fold(0.0, f64::max);
    let lambda = JOINT_ANCHOR * maxd;
    for (x, &e) in free.iter().enumerate() {
        let h = anchor.hold[e];
        for k in 0..3 {
            a[(3 * x + k, 3 * x + k)] += f64::MIN_POSITIVE.sqrt();
            for l in 0..3 {
                a[(3 * x + k, 3 * x + l)] += lambda * h[(k, l)];
            }
        }
    }
    let b = DVector::from_iterator(
        dim,
        free.iter().zip(&rhs).flat_map(|(&e, r)| {
            let pull = r - lambda * anchor.pull(e, &sk.joints[e]);
            [pull.x, pull.y, pull.z]
        }),
    );
    let step = a
        .cholesky()
        .ok_or_else(|| {
            Error::Solver("the joint normal equations are not positive definite".into())
        })?
        .solve(&b);
    if !step.iter().all(|x| x.is_finite()) {
        return Err(Error::Solver("the joint update is not finite".into()));
    }
    for (x, &e) in free.iter().enumerate() {
        // a joint that leaves its ball goes back to its surface
        let j = sk.joints[e] + Vector3::new(step[3 * x], step[3 * x + 1], step[3 * x + 2]);
        let (out, n) = anchor.outside(e, &j);
        sk.joints[e] = j - out * n;
    }
    sk.constrain(s);
    Ok(squared_error(anim, s))
}
