//! The blend over a fixed slot pattern and its weight parameters, shared by every L-BFGS
//! objective (free bones, [`super::objective`]; a rig, [`crate::skeleton::rig`]).
//!
//! ```text
//! v'ᵢᵖ = Σ_k w_ik T_{b_ik}ᵖ vᵢᴿ,   w_ik = u_ik² / Uᵢ,   Uᵢ = Σ_k u_ik²,   penalty λ Σ_i (Uᵢ − 1)²
//! ```
//!
//! The first N·K entries of x are the weight parameters, vertex-major (`u[i*K + k]` for slot k
//! of vertex i, whose bone `b_ik` is fixed for the whole run). w ≥ 0 and Σ_k w_ik = 1 for every
//! x, so the line search never meets a constraint; the raw weights ŵ = u² are free in scale
//! (u → cu leaves w alone) and the penalty fixes that scale without moving the optimum. A slot
//! at u = 0 has zero gradient, so slots that start empty are seeded at u = 10⁻² (w ≈ 10⁻⁴).
//! x holds u preconditioned per vertex by the full K×K block Aᵢ = Hᵢ^(−1/2) of the
//! Gauss–Newton Hessian at the start (u = Aᵢ x, see `weight_block`).

use crate::animation::Animation;
use crate::skinning::{Skinning, Weights};
use crate::CHUNK;
use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

/// u of a slot that starts at zero weight (w = u² = 10⁻⁴).
const EMPTY_SLOT_SEED: f64 = 1e-2;
/// Most slots per vertex (the fixed size of the per-vertex scratch arrays).
pub const MAX_SLOTS: usize = crate::MAX_INFLUENCES;

/// One bone in one frame as the blend sees it: T(vᴿ) = m vᴿ + t.
#[derive(Clone, Copy)]
pub struct Bone {
    pub m: Matrix3<f64>,
    pub t: Vector3<f64>,
    /// Rotations only: the left Jacobian J(ω) of the exponential map (identity for affine).
    pub jac: Matrix3<f64>,
}

/// The slot pattern, the weight preconditioner and λ for one run.
pub struct Blend {
    n: usize,
    k: usize,
    lambda: f64,
    /// N·K slot bones, distinct within a vertex.
    slots: Vec<u32>,
    /// Weight preconditioner of vertex i: u = Aᵢ x, Aᵢ the symmetric K×K block at
    /// `pre[i*K*K..]` (row-major), Aᵢ⁻¹ at `pre_inv[i*K*K..]`.
    pre: Vec<f64>,
    pre_inv: Vec<f64>,
}

impl Blend {
    /// The pattern around `start` (N vertices, K slots): each vertex keeps the start's
    /// non-zero bones; slots with zero weight get the bones not yet on the vertex that best
    /// move it on their own, i.e. with the smallest Σ_p ‖T_bᵖ vᵢᴿ − vᵢᵖ‖² (ties: lower index).
    /// Returns it and the unscaled start u.
    pub fn new(anim: &Animation, start: &Skinning, lambda: f64) -> (Self, Vec<f64>) {
        let (n, k) = (anim.num_vertices(), start.weights.max_influences);
        let patterns: Vec<(Vec<u32>, Vec<f64>)> = (0..n)
            .into_par_iter()
            .map(|i| vertex_pattern(anim, start, i, k))
            .collect();
        let mut slots = Vec::with_capacity(n * k);
        let mut u = Vec::with_capacity(n * k);
        for (b, ui) in patterns {
            slots.extend(b);
            u.extend(ui);
        }
        let blocks: Vec<(Vec<f64>, Vec<f64>)> = (0..n)
            .into_par_iter()
            .map(|i| {
                weight_block(
                    anim,
                    start,
                    &slots[i * k..(i + 1) * k],
                    &u[i * k..(i + 1) * k],
                    i,
                    lambda,
                )
            })
            .collect();
        let mut pre = Vec::with_capacity(n * k * k);
        let mut pre_inv = Vec::with_capacity(n * k * k);
        for (a, a_inv) in blocks {
            pre.extend(a);
            pre_inv.extend(a_inv);
        }
        let blend = Self {
            n,
            k,
            lambda,
            slots,
            pre,
            pre_inv,
        };
        (blend, u)
    }

    /// N·K, the number of weight parameters.
    pub fn num_params(&self) -> usize {
        self.n * self.k
    }

    /// The bone of slot s of vertex i.
    pub fn slot(&self, i: usize, s: usize) -> usize {
        self.slots[i * self.k + s] as usize
    }

    /// Applies the weight preconditioner A (or A⁻¹) to the first N·K entries, vertex by
    /// vertex; A is symmetric, so it also maps ∂f/∂u to ∂f/∂x.
    pub fn precondition(&self, x: &mut [f64], inverse: bool) {
        let k = self.k;
        let blocks = if inverse { &self.pre_inv } else { &self.pre };
        let mut tmp = [0.0; MAX_SLOTS];
        for (xi, a) in x[..self.n * k].chunks_mut(k).zip(blocks.chunks(k * k)) {
            for (r, t) in tmp[..k].iter_mut().enumerate() {
                *t = (0..k).map(|c| a[r * k + c] * xi[c]).sum();
            }
            xi.copy_from_slice(&tmp[..k]);
        }
    }

    /// Blends vertex i in one frame: v' = Σ_k w_k T_{b_k}(vᵢᴿ); fills `y[k]` with T_{b_k}(vᵢᴿ).
    #[inline]
    pub fn blend(
        &self,
        anim: &Animation,
        frame: &[Bone],
        w: &[f64],
        i: usize,
        y: &mut [Vector3<f64>; MAX_SLOTS],
    ) -> Vector3<f64> {
        let k = self.k;
        let x = &anim.rest[i];
        let mut v = Vector3::zeros();
        for s in 0..k {
            let bone = &frame[self.slots[i * k + s] as usize];
            y[s] = bone.m * x + bone.t;
            v += w[i * k + s] * y[s];
        }
        v
    }

    /// λ Σ_i (Σ_k u_ik² − 1)² over vertices `range`.
    pub fn penalty(&self, u: &[f64], range: std::ops::Range<usize>) -> f64 {
        range
            .map(|i| {
                let d = u[i * self.k..(i + 1) * self.k]
                    .iter()
                    .map(|u| u * u)
                    .sum::<f64>()
                    - 1.0;
                self.lambda * d * d
            })
            .sum()
    }

    /// The blend weights w = u²/Σu² of every vertex (0 where all of a vertex's u are 0).
    pub fn weights(&self, u: &[f64]) -> Vec<f64> {
        let mut w: Vec<f64> = u.iter().map(|u| u * u).collect();
        for wi in w.chunks_mut(self.k) {
            let total: f64 = wi.iter().sum();
            if total > 0.0 {
                wi.iter_mut().for_each(|w| *w /= total);
            }
        }
        w
    }

    /// Σ_p Σ_i ‖v'ᵢᵖ − vᵢᵖ‖² of frame p alone, and the bone sums of its gradient: for each
    /// bone, Σ_{i,k: b_ik = b} 2 w_ik rᵢ vᵢᴿᵀ (= ∂f/∂m_b) and Σ 2 w_ik rᵢ (= ∂f/∂t_b), with
    /// rᵢ = v'ᵢᵖ − vᵢᵖ.
    pub fn frame_sums(
        &self,
        anim: &Animation,
        frame: &[Bone],
        w: &[f64],
        p: usize,
    ) -> (f64, Vec<Matrix3<f64>>, Vec<Vector3<f64>>) {
        let k = self.k;
        let mut gm = vec![Matrix3::<f64>::zeros(); frame.len()];
        let mut gt = vec![Vector3::<f64>::zeros(); frame.len()];
        let mut y = [Vector3::zeros(); MAX_SLOTS];
        let mut cost = 0.0;
        for i in 0..self.n {
            let r = self.blend(anim, frame, w, i, &mut y) - anim.position(p, i);
            cost += r.norm_squared();
            for s in 0..k {
                let b = self.slots[i * k + s] as usize;
                let c = 2.0 * w[i * k + s] * r;
                gm[b] += c * anim.rest[i].transpose();
                gt[b] += c;
            }
        }
        (cost, gm, gt)
    }

    /// ∂f/∂u into `gu` (N·K, unscaled) for the P·B `bones` (frame-major), and the penalty.
    /// Parallel over fixed chunks of [`CHUNK`] vertices, every sum in a fixed order.
    ///
    /// Vertex i, slot k (bone b = b_ik, yᵢₖᵖ = T_bᵖ vᵢᴿ), U = Σ_k u_ik²:
    /// g_k = ∂E/∂w_ik = Σ_p 2 rᵢᵖ·yᵢₖᵖ,   ∂w_ij/∂u_ik = (2u_ik/U)(δ_jk − w_ij), so
    /// ∂f/∂u_ik = (2u_ik/U)(g_k − Σ_j w_ij g_j) + 4λ (U − 1) u_ik.
    pub fn gradient(
        &self,
        anim: &Animation,
        bones: &[Bone],
        u: &[f64],
        w: &[f64],
        gu: &mut [f64],
    ) -> f64 {
        let k = self.k;
        let nb = bones.len() / anim.num_frames().max(1);
        let per_chunk: Vec<f64> = gu
            .par_chunks_mut(CHUNK * k)
            .enumerate()
            .map(|(c, g)| {
                let range = c * CHUNK..(c * CHUNK + g.len() / k);
                let mut y = [Vector3::zeros(); MAX_SLOTS];
                for p in 0..anim.num_frames() {
                    let frame = &bones[p * nb..(p + 1) * nb];
                    for (j, i) in range.clone().enumerate() {
                        let r = self.blend(anim, frame, w, i, &mut y) - anim.position(p, i);
                        for s in 0..k {
                            g[j * k + s] += 2.0 * r.dot(&y[s]);
                        }
                    }
                }
                for (j, i) in range.clone().enumerate() {
                    let (ui, wi, gi) = (
                        &u[i * k..(i + 1) * k],
                        &w[i * k..(i + 1) * k],
                        &mut g[j * k..(j + 1) * k],
                    );
                    let total: f64 = ui.iter().map(|u| u * u).sum();
                    let mean: f64 = wi.iter().zip(gi.iter()).map(|(w, g)| w * g).sum();
                    for s in 0..k {
                        let data = if total > 0.0 {
                            2.0 * ui[s] / total * (gi[s] - mean)
                        } else {
                            0.0
                        };
                        gi[s] = data + 4.0 * self.lambda * (total - 1.0) * ui[s];
                    }
                }
                self.penalty(u, range)
            })
            .collect();
        per_chunk.iter().sum()
    }

    /// The weights u encodes, w = u²/U (Σ = 1 to the last bit: the rounding residue goes to
    /// the largest; zero weights dropped). A vertex whose u are all zero keeps `fallback`'s.
    pub fn to_weights(&self, u: &[f64], fallback: &Weights) -> Weights {
        let k = self.k;
        let mut weights = Weights::zeros(self.n, k);
        let mut pairs = Vec::with_capacity(k);
        for i in 0..self.n {
            pairs.clear();
            let u = &u[i * k..(i + 1) * k];
            let total: f64 = u.iter().map(|u| u * u).sum();
            if total > 0.0 && total.is_finite() {
                pairs.extend((0..k).map(|s| (self.slots[i * k + s] as usize, u[s] * u[s] / total)));
                let sum: f64 = pairs.iter().map(|p| p.1).sum();
                // put the rounding residue on the largest weight so Σ = 1 as exactly as f64 allows
                let top = (0..k)
                    .max_by(|&a, &b| pairs[a].1.total_cmp(&pairs[b].1))
                    .unwrap_or(0);
                pairs[top].1 += 1.0 - sum;
            } else {
                pairs.extend(fallback.vertex(i));
            }
            weights.set_vertex(i, &pairs);
        }
        weights
    }
}

/// The weight preconditioner of vertex i and its inverse, (A, A⁻¹) row-major, from the
/// Gauss–Newton Hessian of f in u at the start (y_s = T_{b_s}ᵖ vᵢᴿ, r the residual,
/// g = ∂E/∂w, ḡ = Σ w_s g_s, J = ∂w/∂u with J_ts = 2u_s(δ_ts − w_t)/U):
///
/// ```text
/// H = Jᵀ (2 Σ_p YᵖᵀYᵖ) J + 8λ u uᵀ + diag(2|g_s − ḡ|/U)
/// ```
///
/// A = H^(−1/2), its eigenvalues floored at 10⁻⁶ of the largest (flat directions get a bounded
/// scale). The diagonal term is the leading curvature of w = u²/U where the data pull is
/// g_s − ḡ: it keeps small slots' scale finite; 8λ u uᵀ is the only curvature along u.
fn weight_block(
    anim: &Animation,
    start: &Skinning,
    slots: &[u32],
    u: &[f64],
    i: usize,
    lambda: f64,
) -> (Vec<f64>, Vec<f64>) {
    let k = slots.len();
    let total: f64 = u.iter().map(|u| u * u).sum();
    let w: Vec<f64> = u.iter().map(|u| u * u / total).collect();
    let mut hw = nalgebra::DMatrix::<f64>::zeros(k, k);
    let mut g = vec![0.0; k];
    let mut y = [Vector3::zeros(); MAX_SLOTS];
    for p in 0..anim.num_frames() {
        let mut r = -anim.position(p, i);
        for s in 0..k {
            y[s] = start.transform(p, slots[s] as usize).apply(&anim.rest[i]);
            r += w[s] * y[s];
        }
        for s in 0..k {
            g[s] += 2.0 * r.dot(&y[s]);
            for t in 0..k {
                hw[(s, t)] += 2.0 * y[s].dot(&y[t]);
            }
        }
    }
    let mean: f64 = w.iter().zip(&g).map(|(w, g)| w * g).sum();
    let jac = nalgebra::DMatrix::<f64>::from_fn(k, k, |t, s| {
        2.0 * u[s] * (f64::from(u8::from(t == s)) - w[t]) / total
    });
    let mut h = jac.transpose() * hw * &jac;
    for s in 0..k {
        for t in 0..k {
            h[(s, t)] += 8.0 * lambda * u[s] * u[t];
        }
        h[(s, s)] += 2.0 * (g[s] - mean).abs() / total;
    }
    let eig = h.symmetric_eigen();
    let top = eig.eigenvalues.max();
    if !(top > 0.0 && top.is_finite()) {
        let id: Vec<f64> = (0..k * k)
            .map(|j| if j % (k + 1) == 0 { 1.0 } else { 0.0 })
            .collect();
        return (id.clone(), id);
    }
    let q = &eig.eigenvectors;
    let floor = top * 1e-6;
    let build = |power: f64| {
        let d = eig.eigenvalues.map(|l| l.max(floor).powf(power));
        let m = q * nalgebra::DMatrix::from_diagonal(&d) * q.transpose();
        (0..k * k).map(|j| m[(j / k, j % k)]).collect::<Vec<f64>>()
    };
    (build(-0.5), build(0.5))
}

/// The K slots (bones, u) of vertex i: the start's non-zero slots, then the bones that best
/// move the vertex alone (smallest Σ_p ‖T_bᵖ vᵢᴿ − vᵢᵖ‖², ties by index), seeded small.
fn vertex_pattern(anim: &Animation, start: &Skinning, i: usize, k: usize) -> (Vec<u32>, Vec<f64>) {
    let mut bones = Vec::with_capacity(k);
    let mut u = Vec::with_capacity(k);
    for (b, w) in start.weights.vertex(i) {
        if w > 0.0 && b < start.num_bones && !bones.contains(&(b as u32)) {
            bones.push(b as u32);
            u.push(w.sqrt());
        }
    }
    if bones.len() < k {
        let rest = &anim.rest[i];
        let mut candidates: Vec<(f64, u32)> = (0..start.num_bones as u32)
            .filter(|b| !bones.contains(b))
            .map(|b| {
                let e = (0..anim.num_frames())
                    .map(|p| {
                        (start.transform(p, b as usize).apply(rest) - anim.position(p, i))
                            .norm_squared()
                    })
                    .sum::<f64>();
                (e, b)
            })
            .collect();
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        for &(_, b) in candidates.iter().take(k - bones.len()) {
            bones.push(b);
            u.push(EMPTY_SLOT_SEED);
        }
    }
    bones.truncate(k);
    u.truncate(k);
    (bones, u)
}
