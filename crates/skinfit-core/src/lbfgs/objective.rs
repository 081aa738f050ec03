//! The L-BFGS objective f(x) and its analytic gradient over one flat parameter vector x.
//!
//! ```text
//! f = Σ_p Σ_i ‖v'ᵢᵖ − vᵢᵖ‖² + λ Σ_i (Uᵢ − 1)²,   v'ᵢᵖ = Σ_k w_ik T_{b_ik}ᵖ vᵢᴿ,
//! w_ik = u_ik² / Uᵢ,   Uᵢ = Σ_k u_ik²
//! ```
//!
//! Layout of x: first N·K weight parameters, vertex-major (`u[i*K + k]` for slot k of vertex i,
//! whose bone `b_ik` is fixed for the whole run), then one block of D numbers per bone per frame
//! (`x[N·K + (p·B + b)·D ..]`).
//!
//! - Weights: w = u²/U, so w ≥ 0 and Σ_k w_ik = 1 for every x and the line search never meets
//!   a constraint; f's data term is exactly the error of the model that gets written. The raw
//!   weights ŵ = u² are free in scale (u → cu leaves w alone): the affinity penalty
//!   λ (Σŵ − 1)² fixes that scale without moving the optimum. A slot at u = 0 has zero
//!   gradient, so slots that start empty are seeded at u = 10⁻² (w ≈ 10⁻⁴) to let them grow.
//! - Bone b turns about its own centre c_b (the w²-weighted centroid of its vertices at the
//!   start): T(vᴿ) = M (vᴿ − c_b) + a, i.e. t = a − M c_b. Turning about c_b instead of the origin
//!   makes rotation and translation nearly independent (their Gauss–Newton cross terms vanish).
//!   - rigid (D = 6): (ω, a − c_b), M = exp([ω]×)·R₀, so M is exactly a rotation; R₀ is the
//!     start rotation, and [`Objective::recentre`] folds ω into it.
//!   - affine (D = 12): (M row-major, a − c_b).
//! - Preconditioning: x holds the parameters scaled by 1/√h, h their Gauss–Newton curvature at
//!   the start (see [`Objective::new`]), so that L-BFGS sees about unit curvature instead of
//!   weights, rotations and translations that differ by orders of magnitude. For the weights of
//!   a vertex it is the full K×K block (u = Aᵢ x, Aᵢ = Hᵢ^(−1/2), see `weight_block`), so
//!   small and large weights, and the scale direction, all get their own curvature. All
//!   public methods take and return this scaled x.

use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::options::{BoneModel, FitOptions};
use crate::skinning::{Skinning, Weights};
use crate::transform::BoneTransform;
use crate::CHUNK;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rayon::prelude::*;

/// u of a slot that starts at zero weight (w = u² = 10⁻⁴).
const EMPTY_SLOT_SEED: f64 = 1e-2;
/// Most slots per vertex (the fixed size of the per-vertex scratch arrays).
const MAX_SLOTS: usize = crate::MAX_INFLUENCES;

/// f and ∇f at one point.
pub struct Evaluation {
    /// Σ_p Σ_i ‖v'ᵢᵖ − vᵢᵖ‖², the squared error of the model x encodes.
    pub data: f64,
    /// λ Σ_i (Uᵢ − 1)².
    pub penalty: f64,
    pub gradient: Vec<f64>,
}

impl Evaluation {
    /// f = data + penalty.
    pub fn cost(&self) -> f64 {
        self.data + self.penalty
    }
}

/// One bone in one frame, evaluated from x: T(vᴿ) = m (vᴿ − c_b) + a = m vᴿ + t.
#[derive(Clone, Copy)]
struct Bone {
    m: Matrix3<f64>,
    /// t = a − m c_b.
    t: Vector3<f64>,
    /// Rigid only: the left Jacobian J(ω) of the exponential map (identity for affine).
    jac: Matrix3<f64>,
}

/// f and ∇f for one animation, one fixed sparsity pattern and one bone model.
pub struct Objective<'a> {
    anim: &'a Animation,
    n: usize,
    frames: usize,
    bones: usize,
    k: usize,
    model: BoneModel,
    lambda: f64,
    /// N·K slot bones, distinct within a vertex.
    slots: Vec<u32>,
    /// c_b, the centre bone b turns about.
    centres: Vec<Vector3<f64>>,
    /// Rigid only: R₀ of each (frame, bone), P·B.
    base: Vec<Matrix3<f64>>,
    /// Bone parameters = σ ⊙ x (the first N·K entries are unused).
    sigma: Vec<f64>,
    /// Weight preconditioner of vertex i: u = Aᵢ x, Aᵢ the symmetric K×K block at
    /// `wpre[i*K*K..]` (row-major), Aᵢ⁻¹ at `wpre_inv[i*K*K..]`.
    wpre: Vec<f64>,
    wpre_inv: Vec<f64>,
    /// The start, unscaled.
    start: Vec<f64>,
}

impl<'a> Objective<'a> {
    /// The objective around `start` (its bones, weights and K), with the bone model and λ of
    /// `opts`.
    ///
    /// Each vertex keeps its K slots for the whole run. Slots of `start` with zero weight get
    /// new bones: the bones not yet on the vertex that best move it on their own, i.e. with the
    /// smallest Σ_p ‖T_bᵖ vᵢᴿ − vᵢᵖ‖² (ties: lower index). For rigid bones a non-rotation
    /// start matrix is replaced by its nearest rotation.
    ///
    /// Weights are scaled by [`weight_block`]; bones by σ = 1/√h from the Gauss–Newton
    /// diagonal h at the start (w = u², eᵢ = vᵢᴿ − c_b):
    /// - ω_j:   h = 2 Σ_{i,k: b_ik = b} w² (‖eᵢ‖² − e_ij²)   (rotation about axis j)
    /// - M_rc:  h = 2 Σ w² e_ic²
    /// - a_j:   h = 2 Σ w²
    pub fn new(anim: &'a Animation, start: &Skinning, opts: &FitOptions) -> Result<Self> {
        let (n, frames) = (anim.num_vertices(), anim.num_frames());
        let (bones, k) = (start.num_bones, start.weights.max_influences);
        if start.weights.num_vertices() != n
            || start.transforms.len() != frames * bones
            || start.weights.values.len() != n * k
        {
            return Err(Error::Solver(format!(
                "L-BFGS start has {} vertices and {} frames of {bones} bones, the animation {n} \
                 vertices and {frames} frames",
                start.weights.num_vertices(),
                start.num_frames()
            )));
        }
        if k == 0 || k > MAX_SLOTS || k > bones {
            return Err(Error::Solver(format!(
                "L-BFGS needs 1 ≤ K ≤ min(8, B); got K = {k}, B = {bones}"
            )));
        }
        let lambda = opts.lbfgs.lambda;

        // weight slots: the start's non-zero bones, then the best single-bone fits
        let patterns: Vec<(Vec<u32>, Vec<f64>)> = (0..n)
            .into_par_iter()
            .map(|i| vertex_pattern(anim, start, i, k))
            .collect();
        let mut slots = Vec::with_capacity(n * k);
        let mut x = Vec::with_capacity(n * k + frames * bones * 12);
        for (b, u) in patterns {
            slots.extend(b);
            x.extend(u);
        }

        // c_b = Σ w² vᴿ / Σ w², and the per-bone sums the bone scales need
        let rest_centre = anim.rest.iter().sum::<Vector3<f64>>() / n as f64;
        let mut mass = vec![0.0; bones];
        let mut moment = vec![Vector3::zeros(); bones];
        for i in 0..n {
            for s in 0..k {
                let (b, w2) = (slots[i * k + s] as usize, x[i * k + s].powi(4));
                mass[b] += w2;
                moment[b] += w2 * anim.rest[i];
            }
        }
        let centres: Vec<Vector3<f64>> = (0..bones)
            .map(|b| {
                if mass[b] > 0.0 {
                    moment[b] / mass[b]
                } else {
                    rest_centre
                }
            })
            .collect();
        let mut spread = vec![Vector3::<f64>::zeros(); bones]; // Σ w² e_j²
        for i in 0..n {
            for s in 0..k {
                let (b, w2) = (slots[i * k + s] as usize, x[i * k + s].powi(4));
                spread[b] += w2 * (anim.rest[i] - centres[b]).map(|e| e * e);
            }
        }

        let mut base = Vec::new();
        for (j, tr) in start.transforms.iter().enumerate() {
            let c = centres[j % bones];
            let m = match opts.bone_model {
                BoneModel::Rigid => crate::transform::nearest_rotation(&tr.m),
                BoneModel::Affine => tr.m,
            };
            match opts.bone_model {
                BoneModel::Rigid => {
                    base.push(m);
                    x.extend([0.0, 0.0, 0.0]);
                }
                BoneModel::Affine => x.extend(m.transpose().iter()),
            }
            // a − c_b = M c_b + t − c_b
            x.extend((m * c + tr.t - c).iter());
        }

        let scale = |h: f64| {
            if h > 0.0 && h.is_finite() {
                1.0 / h.sqrt()
            } else {
                1.0
            }
        };
        // weights: per vertex, the inverse square root of the Gauss–Newton block
        let blocks: Vec<(Vec<f64>, Vec<f64>)> = (0..n)
            .into_par_iter()
            .map(|i| {
                weight_block(
                    anim,
                    start,
                    &slots[i * k..(i + 1) * k],
                    &x[i * k..(i + 1) * k],
                    i,
                    lambda,
                )
            })
            .collect();
        let mut wpre = Vec::with_capacity(n * k * k);
        let mut wpre_inv = Vec::with_capacity(n * k * k);
        for (a, a_inv) in blocks {
            wpre.extend(a);
            wpre_inv.extend(a_inv);
        }
        let mut sigma = vec![1.0; n * k];
        for j in 0..frames * bones {
            let b = j % bones;
            let (sp, total) = (spread[b], spread[b].sum());
            match opts.bone_model {
                BoneModel::Rigid => sigma.extend((0..3).map(|a| scale(2.0 * (total - sp[a])))),
                BoneModel::Affine => {
                    sigma.extend((0..9).map(|rc| scale(2.0 * sp[rc % 3])));
                }
            }
            sigma.extend([scale(2.0 * mass[b]); 3]);
        }
        Ok(Self {
            anim,
            n,
            frames,
            bones,
            k,
            model: opts.bone_model,
            lambda,
            slots,
            centres,
            base,
            sigma,
            wpre,
            wpre_inv,
            start: x,
        })
    }

    /// Length of x.
    pub fn num_params(&self) -> usize {
        self.start.len()
    }

    /// Number of weight parameters (they come first in x).
    pub fn num_weight_params(&self) -> usize {
        self.n * self.k
    }

    /// x at the start (ω = 0 for rigid bones).
    pub fn start_params(&self) -> Vec<f64> {
        let mut x: Vec<f64> = self
            .start
            .iter()
            .zip(&self.sigma)
            .map(|(v, s)| v / s)
            .collect();
        self.precondition_weights(&mut x, true);
        x
    }

    /// Applies the weight preconditioner A (or A⁻¹) to the first N·K entries, vertex by
    /// vertex; A is symmetric, so it also maps ∂f/∂u to ∂f/∂x.
    fn precondition_weights(&self, x: &mut [f64], inverse: bool) {
        let k = self.k;
        let blocks = if inverse { &self.wpre_inv } else { &self.wpre };
        let mut tmp = [0.0; MAX_SLOTS];
        for (xi, a) in x[..self.n * k].chunks_mut(k).zip(blocks.chunks(k * k)) {
            for (r, t) in tmp[..k].iter_mut().enumerate() {
                *t = (0..k).map(|c| a[r * k + c] * xi[c]).sum();
            }
            xi.copy_from_slice(&tmp[..k]);
        }
    }

    fn dof(&self) -> usize {
        match self.model {
            BoneModel::Rigid => 6,
            BoneModel::Affine => 12,
        }
    }

    /// The unscaled parameters σ ⊙ x.
    fn unscale(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(
            x.len(),
            self.sigma.len(),
            "parameter vector of the wrong length"
        );
        let mut q: Vec<f64> = x.iter().zip(&self.sigma).map(|(v, s)| v * s).collect();
        self.precondition_weights(&mut q, false);
        q
    }

    /// The P·B bones encoded in the unscaled parameters q.
    fn eval_bones(&self, q: &[f64]) -> Vec<Bone> {
        let d = self.dof();
        let qb = &q[self.n * self.k..];
        (0..self.frames * self.bones)
            .map(|j| {
                let q = &qb[j * d..(j + 1) * d];
                let c = self.centres[j % self.bones];
                let (m, da, jac) = match self.model {
                    BoneModel::Rigid => {
                        let w = Vector3::new(q[0], q[1], q[2]);
                        let m = Rotation3::new(w).into_inner() * self.base[j];
                        (m, Vector3::new(q[3], q[4], q[5]), left_jacobian(&w))
                    }
                    BoneModel::Affine => (
                        Matrix3::from_row_slice(&q[..9]),
                        Vector3::new(q[9], q[10], q[11]),
                        Matrix3::identity(),
                    ),
                };
                // a = c + da, t = a − m c
                Bone {
                    m,
                    t: c + da - m * c,
                    jac,
                }
            })
            .collect()
    }

    /// Blends vertex i in one frame: v' = Σ_k w_k T_{b_k}(vᵢᴿ); fills `y[k]` with T_{b_k}(vᵢᴿ).
    #[inline]
    fn blend(
        &self,
        frame: &[Bone],
        w: &[f64],
        i: usize,
        y: &mut [Vector3<f64>; MAX_SLOTS],
    ) -> Vector3<f64> {
        let k = self.k;
        let x = &self.anim.rest[i];
        let mut v = Vector3::zeros();
        for s in 0..k {
            let bone = &frame[self.slots[i * k + s] as usize];
            y[s] = bone.m * x + bone.t;
            v += w[i * k + s] * y[s];
        }
        v
    }

    /// λ Σ_i (Σ_k u_ik² − 1)² over vertices `range`.
    fn penalty(&self, u: &[f64], range: std::ops::Range<usize>) -> f64 {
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
    fn blend_weights(&self, u: &[f64]) -> Vec<f64> {
        let mut w: Vec<f64> = u.iter().map(|u| u * u).collect();
        for wi in w.chunks_mut(self.k) {
            let total: f64 = wi.iter().sum();
            if total > 0.0 {
                wi.iter_mut().for_each(|w| *w /= total);
            }
        }
        w
    }

    /// f(x).
    pub fn cost(&self, x: &[f64]) -> f64 {
        let q = self.unscale(x);
        let bones = self.eval_bones(&q);
        let w = self.blend_weights(&q[..self.n * self.k]);
        let per_frame: Vec<f64> = (0..self.frames)
            .into_par_iter()
            .map(|p| {
                let frame = &bones[p * self.bones..(p + 1) * self.bones];
                let mut y = [Vector3::zeros(); MAX_SLOTS];
                (0..self.n)
                    .map(|i| {
                        (self.blend(frame, &w, i, &mut y) - self.anim.position(p, i)).norm_squared()
                    })
                    .sum::<f64>()
            })
            .collect();
        per_frame.iter().sum::<f64>() + self.penalty(&q, 0..self.n)
    }

    /// f(x) and ∇f(x).
    pub fn cost_and_gradient(&self, x: &[f64]) -> (f64, Vec<f64>) {
        let e = self.evaluate(x);
        (e.cost(), e.gradient)
    }

    /// f(x) in its two parts and ∇f(x). Bone derivatives are computed in parallel over frames,
    /// weight derivatives over fixed chunks of [`CHUNK`] vertices; every sum runs in a fixed
    /// order.
    pub fn evaluate(&self, x: &[f64]) -> Evaluation {
        let (n, k, nb, d) = (self.n, self.k, self.bones, self.dof());
        let q = self.unscale(x);
        let bones = self.eval_bones(&q);
        let u = &q[..n * k];
        let w = self.blend_weights(u);
        let mut grad = vec![0.0; x.len()];
        let (gu, gbones) = grad.split_at_mut(n * k);

        // Bones, frame p. With rᵢ = v'ᵢᵖ − vᵢᵖ and eᵢ = vᵢᴿ − c_b:
        //   ∂f/∂M_b = Σ_i Σ_{k: b_ik = b} 2 w_ik rᵢ eᵢᵀ,   ∂f/∂a_b = Σ_i Σ_{k: b_ik = b} 2 w_ik rᵢ
        // (accumulated as Σ 2w r vᴿᵀ − (∂f/∂a) c_bᵀ), then per parametrisation:
        //   affine: ∂f/∂M as is
        //   rigid:  M(ω + δ) ≈ (I + [J(ω) δ]×) M(ω), so ∂f/∂ω = J(ω)ᵀ h with h the axial vector
        //           of H = (∂f/∂M) Mᵀ: h = (H₃₂ − H₂₃, H₁₃ − H₃₁, H₂₁ − H₁₂).
        let per_frame: Vec<f64> = gbones
            .par_chunks_mut(nb * d)
            .enumerate()
            .map(|(p, g)| {
                let frame = &bones[p * nb..(p + 1) * nb];
                let mut gm = vec![Matrix3::<f64>::zeros(); nb];
                let mut ga = vec![Vector3::<f64>::zeros(); nb];
                let mut y = [Vector3::zeros(); MAX_SLOTS];
                let mut cost = 0.0;
                for i in 0..n {
                    let r = self.blend(frame, &w, i, &mut y) - self.anim.position(p, i);
                    cost += r.norm_squared();
                    for s in 0..k {
                        let b = self.slots[i * k + s] as usize;
                        let c = 2.0 * w[i * k + s] * r;
                        gm[b] += c * self.anim.rest[i].transpose();
                        ga[b] += c;
                    }
                }
                for b in 0..nb {
                    let gm = gm[b] - ga[b] * self.centres[b].transpose();
                    let out = &mut g[b * d..(b + 1) * d];
                    match self.model {
                        BoneModel::Rigid => {
                            let h = gm * frame[b].m.transpose();
                            let axial = Vector3::new(
                                h[(2, 1)] - h[(1, 2)],
                                h[(0, 2)] - h[(2, 0)],
                                h[(1, 0)] - h[(0, 1)],
                            );
                            let gw = frame[b].jac.transpose() * axial;
                            out[..3].copy_from_slice(gw.as_slice());
                            out[3..].copy_from_slice(ga[b].as_slice());
                        }
                        BoneModel::Affine => {
                            out[..9].copy_from_slice(gm.transpose().as_slice());
                            out[9..].copy_from_slice(ga[b].as_slice());
                        }
                    }
                }
                cost
            })
            .collect();

        // Weights, vertex i, slot k (bone b = b_ik, yᵢₖᵖ = T_bᵖ vᵢᴿ), U = Σ_k u_ik²:
        //   g_k = ∂E/∂w_ik = Σ_p 2 rᵢᵖ·yᵢₖᵖ,   ∂w_ij/∂u_ik = (2u_ik/U)(δ_jk − w_ij), so
        //   ∂f/∂u_ik = (2u_ik/U)(g_k − Σ_j w_ij g_j) + 4λ (U − 1) u_ik
        let per_chunk: Vec<f64> = gu
            .par_chunks_mut(CHUNK * k)
            .enumerate()
            .map(|(c, g)| {
                let range = c * CHUNK..(c * CHUNK + g.len() / k);
                let mut y = [Vector3::zeros(); MAX_SLOTS];
                for p in 0..self.frames {
                    let frame = &bones[p * nb..(p + 1) * nb];
                    for (j, i) in range.clone().enumerate() {
                        let r = self.blend(frame, &w, i, &mut y) - self.anim.position(p, i);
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
        // chain rule for the scaling: ∂f/∂x = Aᵀ ∂f/∂q with q = A x (A: σ ⊙ for bones, the
        // symmetric per-vertex preconditioner for weights)
        grad.iter_mut().zip(&self.sigma).for_each(|(g, s)| *g *= s);
        self.precondition_weights(&mut grad, false);
        Evaluation {
            data: per_frame.iter().sum(),
            penalty: per_chunk.iter().sum(),
            gradient: grad,
        }
    }

    /// ∇f(x).
    pub fn gradient(&self, x: &[f64]) -> Vec<f64> {
        self.cost_and_gradient(x).1
    }

    /// Rigid bones: folds the rotation increments into the base rotations, R₀ ← exp([ω]×)·R₀,
    /// and sets ω = 0 in x (the model x encodes is unchanged). Affine bones: nothing to do.
    pub fn recentre(&mut self, x: &mut [f64]) {
        if self.model != BoneModel::Rigid {
            return;
        }
        let off = self.n * self.k;
        for (j, r0) in self.base.iter_mut().enumerate() {
            let o = off + j * 6;
            let s = &self.sigma[o..o + 3];
            let w = Vector3::new(x[o] * s[0], x[o + 1] * s[1], x[o + 2] * s[2]);
            *r0 = Rotation3::new(w).into_inner() * *r0;
            x[o..o + 3].fill(0.0);
        }
    }

    /// The model x encodes: the blend weights w = u²/U (Σ = 1 to the last bit: the rounding
    /// residue goes to the largest; zero weights dropped). A vertex whose weights are all zero keeps `fallback`'s.
    pub fn skinning(&self, x: &[f64], fallback: &Weights) -> Skinning {
        let k = self.k;
        let q = self.unscale(x);
        let mut weights = Weights::zeros(self.n, k);
        let mut pairs = Vec::with_capacity(k);
        for i in 0..self.n {
            pairs.clear();
            let u = &q[i * k..(i + 1) * k];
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
        let transforms = self
            .eval_bones(&q)
            .iter()
            .map(|b| BoneTransform::new(b.m, b.t))
            .collect();
        Skinning {
            num_bones: self.bones,
            transforms,
            weights,
        }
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

/// Left Jacobian of the rotation exponential:
/// J(ω) = I + ((1 − cos θ)/θ²)[ω]× + ((θ − sin θ)/θ³)[ω]×², θ = ‖ω‖ (Taylor series near 0).
fn left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
    let t2 = w.norm_squared();
    let (a, b) = if t2 < 1e-8 {
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let t = t2.sqrt();
        ((1.0 - t.cos()) / t2, (t - t.sin()) / (t2 * t))
    };
    let s = w.cross_matrix();
    Matrix3::identity() + a * s + b * s * s
}
