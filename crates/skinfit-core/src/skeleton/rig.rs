//! The rig as an L-BFGS objective: weights, rotations, root positions and joints together,
//! after the alternating re-fit ([`super::refit`]) has brought them close.
//!
//! Under the joint constraint bone b's transform is x ↦ R_b (x − j_b) + P_b with
//!
//! ```text
//! P_r = the root's position (free),   P_b = P_π(b) + R_π(b) (j_b − j_π(b)),
//! t_b = P_b − R_b j_b,   v'ᵢᵖ = Σ_k w_ik (R_{b_ik}ᵖ vᵢᴿ + t_{b_ik}ᵖ),
//! f = Σ_p Σ_i ‖v'ᵢᵖ − vᵢᵖ‖² + λ Σ_i (Uᵢ − 1)² + μ Σ_{e ≠ r} (j_e − ĵ_e)ᵀ H_e (j_e − ĵ_e)
//!     + ρ Σ_{e ≠ r} (‖j_e − c_e‖ − r_e)₊²
//! ```
//!
//! (μ and H: the alternation's joint penalty toward the topology's joints ĵ, λ_J = 10⁻³ of the
//! largest joint curvature, μ = λ_J · max h / 2 with h below; (c_e, r_e) the ball the
//! alternation keeps the joint in, ρ = max h / 2: leaving it costs as much as the data's
//! stiffest joint direction), so every x is a rig: bone
//! lengths fixed, only rotations animate below the root. Layout of x: the N·K weight
//! parameters of [`Blend`] (w = u²/U on a fixed slot pattern); per frame p, the root position
//! P_rᵖ and every bone's rotation increment ω_bᵖ, R_bᵖ = exp(ω_bᵖ ×) R₀ (global rotations, R₀
//! the start's; `RigObjective::recentre` folds ω in); then the rest
//! joints j_e of the non-root bones (the root's joint is only its pivot: P_r absorbs it).
//!
//! **Gradient** (reverse mode through the tree, per frame). The blend gives ∂f/∂m_b and
//! ∂f/∂t_b of the bone's affine map m x + t ([`Blend::frame_sums`]); then, from t_b =
//! P_b − R_b j_b, ∂f/∂R_b = ∂f/∂m_b − (∂f/∂t_b) j_bᵀ, ∂f/∂P_b = ∂f/∂t_b, ∂f/∂j_b = −R_bᵀ ∂f/∂t_b,
//! and, children before parents, each P_b = P_π + R_π (j_b − j_π) passes its ∂f/∂P_b on:
//! ∂f/∂P_π += ∂f/∂P_b, ∂f/∂R_π += (∂f/∂P_b)(j_b − j_π)ᵀ, ∂f/∂j_b += R_πᵀ ∂f/∂P_b,
//! ∂f/∂j_π −= R_πᵀ ∂f/∂P_b. A rotation's ∂f/∂ω = J(ω)ᵀ axial((∂f/∂R) Rᵀ), as for free bones.
//!
//! **Scaling** (x = parameters/σ, σ = 1/√h, h the Gauss–Newton diagonal at the start). With
//! the levers u_ib of [`super::refit`] (v̂ᵢ = P_r + Σ_b R_b u_ib) and S_b = Σᵢ u_ib u_ibᵀ:
//! rotation of bone b about world axis a, h = 2 (tr S_b − (R_b S_b R_bᵀ)_aa); root position,
//! h = 2N; joint e along axis a, h = 2 Σᵢ W_ie² · Σ_p ((R_π(e)ᵖ − R_eᵖ)ᵀ(R_π(e)ᵖ − R_eᵖ))_aa,
//! floored at 10⁻⁶ of the largest joint h (a joint that never bends is barely determined).

use super::refit::{subtree_weights, Anchor, Levers, JOINT_ANCHOR};
use super::Skeleton;
use crate::animation::Animation;
use crate::error::Result;
use crate::lbfgs::blend::{Blend, Bone};
use crate::lbfgs::objective::{axial, check_start, cost, left_jacobian, scale, Scaled};
use crate::lbfgs::{Evaluation, Refinable, Smooth};
use crate::options::FitOptions;
use crate::skinning::Skinning;
use crate::transform::{nearest_rotation, BoneTransform};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rayon::prelude::*;

/// Floor of a joint's curvature, relative to the largest joint curvature.
const JOINT_CURVATURE_FLOOR: f64 = 1e-6;

/// A constrained model: its skinning satisfies its skeleton's joint constraint.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    pub skinning: Skinning,
    pub skeleton: Skeleton,
    /// ĵ and H: the penalty μ Σ_e (j_e − ĵ_e)ᵀ H_e (j_e − ĵ_e) holds the rest joints near ĵ.
    pub anchor: Anchor,
}

impl Refinable for Rig {
    type Objective<'a> = RigObjective<'a>;
    fn objective<'a>(&self, anim: &'a Animation, opts: &FitOptions) -> Result<RigObjective<'a>> {
        RigObjective::new(anim, self, opts)
    }
    fn at(&self, objective: &RigObjective<'_>, x: &[f64]) -> Self {
        objective.rig(x, self)
    }
    fn skinning(&self) -> &Skinning {
        &self.skinning
    }
    fn skinning_mut(&mut self) -> &mut Skinning {
        &mut self.skinning
    }
}

/// f and ∇f of a rig with a fixed tree and slot pattern (see the module doc).
pub struct RigObjective<'a> {
    anim: &'a Animation,
    frames: usize,
    bones: usize,
    blend: Blend,
    parents: Vec<Option<usize>>,
    /// Parents before children.
    order: Vec<usize>,
    root: usize,
    /// The root's joint (fixed).
    root_joint: Vector3<f64>,
    /// Index of each bone's joint among the non-root joints (`None` for the root).
    joint_index: Vec<Option<usize>>,
    /// R₀ of each (frame, bone), P·B.
    base: Vec<Matrix3<f64>>,
    /// ĵ and H of each bone and μ of the joint penalty.
    anchor: Anchor,
    mu: f64,
    /// ρ of the penalty on leaving the balls.
    rho: f64,
    /// x ↔ the parameters.
    scaled: Scaled,
}

impl<'a> RigObjective<'a> {
    /// The objective around `rig` (its weights and K, its tree, joints and rotations; its
    /// skinning must satisfy the constraint) with λ of `opts`.
    pub fn new(anim: &'a Animation, rig: &Rig, opts: &FitOptions) -> Result<Self> {
        let (s, sk) = (&rig.skinning, &rig.skeleton);
        check_start(anim, s)?;
        let (n, frames, nb) = (anim.num_vertices(), anim.num_frames(), s.num_bones);
        if sk.num_bones() != nb {
            return Err(crate::error::Error::Solver(format!(
                "a rig of {} joints for {nb} bones",
                sk.num_bones()
            )));
        }
        let (blend, mut x) = Blend::new(anim, s, opts.lbfgs.lambda);
        let root = sk.root();
        let order = sk.order();
        let mut joint_index = vec![None; nb];
        let free: Vec<usize> = (0..nb).filter(|&b| b != root).collect();
        for (k, &b) in free.iter().enumerate() {
            joint_index[b] = Some(k);
        }
        let base: Vec<Matrix3<f64>> = s
            .transforms
            .iter()
            .map(|t| nearest_rotation(&t.m))
            .collect();
        for p in 0..frames {
            x.extend(s.transform(p, root).apply(&sk.joints[root]).iter());
            x.extend(std::iter::repeat_n(0.0, 3 * nb));
        }
        for &b in &free {
            x.extend(sk.joints[b].iter());
        }

        // scales: levers for the rotations, subtree weights for the joints
        let sub = subtree_weights(s, sk);
        let levers = Levers::new(anim, s, sk, &sub);
        let mut sigma = vec![1.0; blend.num_params()];
        for p in 0..frames {
            sigma.extend([scale(2.0 * n as f64); 3]);
            for b in 0..nb {
                let r = base[p * nb + b];
                let sb = levers.second[b];
                let world = r * sb * r.transpose();
                sigma.extend((0..3).map(|a| scale(2.0 * (sb.trace() - world[(a, a)]))));
            }
        }
        let mut w2 = vec![0.0; nb];
        for sums in &sub {
            for &(b, w) in sums {
                w2[b] += w * w;
            }
        }
        let joint_h: Vec<Vector3<f64>> = free
            .iter()
            .map(|&e| {
                let q = sk.parents[e].expect("non-root bone has a parent");
                let bend: Vector3<f64> = (0..frames)
                    .map(|p| {
                        let d = base[p * nb + q] - base[p * nb + e];
                        (d.transpose() * d).diagonal()
                    })
                    .sum();
                2.0 * w2[e] * bend
            })
            .collect();
        let top = joint_h.iter().map(|h| h.max()).fold(0.0, f64::max);
        let mu = JOINT_ANCHOR * top / 2.0;
        for h in &joint_h {
            sigma.extend(h.iter().map(|&h| scale(h.max(JOINT_CURVATURE_FLOOR * top))));
        }
        Ok(Self {
            anim,
            frames,
            bones: nb,
            blend,
            parents: sk.parents.clone(),
            order,
            root,
            root_joint: sk.joints[root],
            joint_index,
            base,
            anchor: rig.anchor.clone(),
            mu,
            rho: top / 2.0,
            scaled: Scaled { sigma, start: x },
        })
    }

    /// Number of weight parameters (they come first in x).
    pub fn num_weight_params(&self) -> usize {
        self.blend.num_params()
    }

    /// Numbers per frame in x: the root position and B rotations.
    fn frame_len(&self) -> usize {
        3 + 3 * self.bones
    }

    /// Where the joints start in x.
    fn joints_offset(&self) -> usize {
        self.blend.num_params() + self.frames * self.frame_len()
    }

    /// The unscaled parameters σ ⊙ x.
    fn unscale(&self, x: &[f64]) -> Vec<f64> {
        self.scaled.unscale(&self.blend, x)
    }

    /// The rest joints in the unscaled parameters q (the root's fixed).
    fn joints(&self, q: &[f64]) -> Vec<Vector3<f64>> {
        let qj = &q[self.joints_offset()..];
        (0..self.bones)
            .map(|b| match self.joint_index[b] {
                None => self.root_joint,
                Some(k) => Vector3::new(qj[3 * k], qj[3 * k + 1], qj[3 * k + 2]),
            })
            .collect()
    }

    /// The P·B bones (m = R_b, t_b = P_b − R_b j_b) of the unscaled parameters q.
    fn eval_bones(&self, q: &[f64], joints: &[Vector3<f64>]) -> Vec<Bone> {
        let (nb, len) = (self.bones, self.frame_len());
        let qf = &q[self.blend.num_params()..self.joints_offset()];
        let mut out = Vec::with_capacity(self.frames * nb);
        let mut pos = vec![Vector3::zeros(); nb];
        for p in 0..self.frames {
            let f = &qf[p * len..(p + 1) * len];
            let first = out.len();
            for b in 0..nb {
                let w = Vector3::new(f[3 + 3 * b], f[4 + 3 * b], f[5 + 3 * b]);
                let m = Rotation3::new(w).into_inner() * self.base[p * nb + b];
                out.push(Bone {
                    m,
                    t: Vector3::zeros(),
                    jac: left_jacobian(&w),
                });
            }
            let frame = &mut out[first..];
            pos[self.root] = Vector3::new(f[0], f[1], f[2]);
            for &b in &self.order[1..] {
                let q = self.parents[b].expect("non-root bone has a parent");
                pos[b] = pos[q] + frame[q].m * (joints[b] - joints[q]);
            }
            for (b, bone) in frame.iter_mut().enumerate() {
                bone.t = pos[b] - bone.m * joints[b];
            }
        }
        out
    }

    /// f(x).
    pub fn cost(&self, x: &[f64]) -> f64 {
        let q = self.unscale(x);
        let joints = self.joints(&q);
        let bones = self.eval_bones(&q, &joints);
        cost(self.anim, &self.blend, &bones, &q) + self.joint_penalty(&joints)
    }

    /// μ Σ_e (j_e − ĵ_e)ᵀ H_e (j_e − ĵ_e) + ρ Σ_e (‖j_e − c_e‖ − r_e)₊² over the non-root
    /// joints.
    fn joint_penalty(&self, joints: &[Vector3<f64>]) -> f64 {
        let out: f64 = (0..self.bones)
            .filter(|&b| b != self.root)
            .map(|b| self.anchor.outside(b, &joints[b]).0.powi(2))
            .sum();
        self.mu * self.anchor.penalty(joints, self.root) + self.rho * out
    }

    /// The rig x encodes: `like`'s tree, the joints and the (constrained) transforms of x,
    /// the weights by [`Blend::to_weights`] (a vertex whose weights are all zero keeps
    /// `like`'s).
    pub fn rig(&self, x: &[f64], like: &Rig) -> Rig {
        let q = self.unscale(x);
        let joints = self.joints(&q);
        let transforms = self
            .eval_bones(&q, &joints)
            .iter()
            .map(|b| BoneTransform::new(b.m, b.t))
            .collect();
        Rig {
            skinning: Skinning {
                num_bones: self.bones,
                transforms,
                weights: self
                    .blend
                    .to_weights(&q[..self.blend.num_params()], &like.skinning.weights),
            },
            skeleton: Skeleton {
                parents: like.skeleton.parents.clone(),
                joints,
            },
            anchor: like.anchor.clone(),
        }
    }
}

impl Smooth for RigObjective<'_> {
    fn start_params(&self) -> Vec<f64> {
        self.scaled.start_params(&self.blend)
    }

    /// Frames in parallel, each back-propagating through the tree (module doc); the joints'
    /// per-frame sums are added in frame order.
    fn evaluate(&self, x: &[f64]) -> Evaluation {
        let (nk, nb, len) = (self.blend.num_params(), self.bones, self.frame_len());
        let q = self.unscale(x);
        let joints = self.joints(&q);
        let bones = self.eval_bones(&q, &joints);
        let u = &q[..nk];
        let w = self.blend.weights(u);
        let mut grad = vec![0.0; x.len()];
        let joints_at = self.joints_offset();
        let (gu, rest) = grad.split_at_mut(nk);
        let (gframes, gjoints) = rest.split_at_mut(joints_at - nk);
        let per_frame: Vec<(f64, Vec<Vector3<f64>>)> = gframes
            .par_chunks_mut(len)
            .enumerate()
            .map(|(p, g)| {
                let frame = &bones[p * nb..(p + 1) * nb];
                let (cost, gm, gt) = self.blend.frame_sums(self.anim, frame, &w, p);
                let mut gr: Vec<Matrix3<f64>> = (0..nb)
                    .map(|b| gm[b] - gt[b] * joints[b].transpose())
                    .collect();
                let mut gj: Vec<Vector3<f64>> =
                    (0..nb).map(|b| -(frame[b].m.transpose() * gt[b])).collect();
                let mut gp = gt;
                for &b in self.order[1..].iter().rev() {
                    let q = self.parents[b].expect("non-root bone has a parent");
                    let pass = gp[b];
                    gp[q] += pass;
                    gr[q] += pass * (joints[b] - joints[q]).transpose();
                    let back = frame[q].m.transpose() * pass;
                    gj[b] += back;
                    gj[q] -= back;
                }
                g[..3].copy_from_slice(gp[self.root].as_slice());
                for b in 0..nb {
                    let gw = frame[b].jac.transpose() * axial(&(gr[b] * frame[b].m.transpose()));
                    g[3 + 3 * b..6 + 3 * b].copy_from_slice(gw.as_slice());
                }
                (cost, gj)
            })
            .collect();
        for (_, gj) in &per_frame {
            for (g, k) in gj.iter().zip(&self.joint_index) {
                if let Some(k) = k {
                    for a in 0..3 {
                        gjoints[3 * k + a] += g[a];
                    }
                }
            }
        }
        for (b, k) in self.joint_index.iter().enumerate() {
            if let Some(k) = k {
                let (out, n) = self.anchor.outside(b, &joints[b]);
                let pull =
                    2.0 * self.mu * self.anchor.pull(b, &joints[b]) + 2.0 * self.rho * out * n;
                for a in 0..3 {
                    gjoints[3 * k + a] += pull[a];
                }
            }
        }
        let penalty = self.blend.gradient(self.anim, &bones, u, &w, gu);
        self.scaled.chain(&self.blend, &mut grad);
        Evaluation {
            data: per_frame.iter().map(|f| f.0).sum(),
            penalty: penalty + self.joint_penalty(&joints),
            gradient: grad,
        }
    }

    /// R₀ ← exp(ω×) R₀ for every (frame, bone), ω = 0 in x.
    fn recentre(&mut self, x: &mut [f64]) {
        let (nk, nb, len) = (self.blend.num_params(), self.bones, self.frame_len());
        self.scaled.fold_rotations(&mut self.base, x, |j| {
            nk + (j / nb) * len + 3 + 3 * (j % nb)
        });
    }
}
