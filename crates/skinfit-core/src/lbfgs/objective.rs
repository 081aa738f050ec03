//! The L-BFGS objective for free bones: f(x) and its analytic gradient over one flat x.
//!
//! ```text
//! f = Σ_p Σ_i ‖v'ᵢᵖ − vᵢᵖ‖² + λ Σ_i (Uᵢ − 1)²,   v'ᵢᵖ = Σ_k w_ik T_{b_ik}ᵖ vᵢᴿ
//! ```
//!
//! Layout of x: first the N·K weight parameters ([`super::blend`]: w = u²/U, the penalty, the
//! per-vertex preconditioner), then one block of D numbers per bone per frame
//! (`x[N·K + (p·B + b)·D ..]`).
//!
//! - Bone b turns about its own centre c_b (the w²-weighted centroid of its vertices at the
//!   start): T(vᴿ) = M (vᴿ − c_b) + a, i.e. t = a − M c_b. Turning about c_b instead of the origin
//!   makes rotation and translation nearly independent (their Gauss–Newton cross terms vanish).
//!   - rigid (D = 6): (ω, a − c_b), M = exp([ω]×)·R₀, so M is exactly a rotation; R₀ is the
//!     start rotation, and [`Objective::recentre`] folds ω into it.
//!   - affine (D = 12): (M row-major, a − c_b).
//! - Preconditioning: x holds the parameters scaled by 1/√h, h their Gauss–Newton curvature at
//!   the start (see [`Objective::new`]), so that L-BFGS sees about unit curvature instead of
//!   weights, rotations and translations that differ by orders of magnitude. All public
//!   methods take and return this scaled x.

use super::blend::{Blend, Bone};
use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::options::{BoneModel, FitOptions};
use crate::skinning::{Skinning, Weights};
use crate::transform::BoneTransform;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rayon::prelude::*;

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

/// f and ∇f for one animation, one fixed sparsity pattern and one bone model.
pub struct Objective<'a> {
    anim: &'a Animation,
    frames: usize,
    bones: usize,
    model: BoneModel,
    /// The slot pattern and the weight parameters.
    blend: Blend,
    /// c_b, the centre bone b turns about.
    centres: Vec<Vector3<f64>>,
    /// Rigid only: R₀ of each (frame, bone), P·B.
    base: Vec<Matrix3<f64>>,
    /// x ↔ the parameters.
    scaled: Scaled,
}

impl<'a> Objective<'a> {
    /// The objective around `start` (its bones, weights and K), with the bone model and λ of
    /// `opts`; the slot pattern as [`Blend::new`] makes it. For rigid bones a non-rotation
    /// start matrix is replaced by its nearest rotation.
    ///
    /// Bones are scaled by σ = 1/√h from the Gauss–Newton diagonal h at the start (w = u²,
    /// eᵢ = vᵢᴿ − c_b):
    /// - ω_j:   h = 2 Σ_{i,k: b_ik = b} w² (‖eᵢ‖² − e_ij²)   (rotation about axis j)
    /// - M_rc:  h = 2 Σ w² e_ic²
    /// - a_j:   h = 2 Σ w²
    pub fn new(anim: &'a Animation, start: &Skinning, opts: &FitOptions) -> Result<Self> {
        let (n, frames) = (anim.num_vertices(), anim.num_frames());
        let (bones, k) = (start.num_bones, start.weights.max_influences);
        check_start(anim, start)?;
        let (blend, mut x) = Blend::new(anim, start, opts.lbfgs.lambda);

        // c_b = Σ w² vᴿ / Σ w², and the per-bone sums the bone scales need
        let rest_centre = anim.rest.iter().sum::<Vector3<f64>>() / n as f64;
        let mut mass = vec![0.0; bones];
        let mut moment = vec![Vector3::zeros(); bones];
        for i in 0..n {
            for s in 0..k {
                let (b, w2) = (blend.slot(i, s), x[i * k + s].powi(4));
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
                let (b, w2) = (blend.slot(i, s), x[i * k + s].powi(4));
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
            frames,
            bones,
            model: opts.bone_model,
            blend,
            centres,
            base,
            scaled: Scaled { sigma, start: x },
        })
    }

    /// Length of x.
    pub fn num_params(&self) -> usize {
        self.scaled.start.len()
    }

    /// Number of weight parameters (they come first in x).
    pub fn num_weight_params(&self) -> usize {
        self.blend.num_params()
    }

    /// x at the start (ω = 0 for rigid bones).
    pub fn start_params(&self) -> Vec<f64> {
        self.scaled.start_params(&self.blend)
    }

    fn dof(&self) -> usize {
        match self.model {
            BoneModel::Rigid => 6,
            BoneModel::Affine => 12,
        }
    }

    /// The unscaled parameters σ ⊙ x.
    fn unscale(&self, x: &[f64]) -> Vec<f64> {
        self.scaled.unscale(&self.blend, x)
    }

    /// The P·B bones encoded in the unscaled parameters q.
    fn eval_bones(&self, q: &[f64]) -> Vec<Bone> {
        let d = self.dof();
        let qb = &q[self.blend.num_params()..];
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

    /// f(x).
    pub fn cost(&self, x: &[f64]) -> f64 {
        let q = self.unscale(x);
        cost(self.anim, &self.blend, &self.eval_bones(&q), &q)
    }

    /// f(x) and ∇f(x).
    pub fn cost_and_gradient(&self, x: &[f64]) -> (f64, Vec<f64>) {
        let e = self.evaluate(x);
        (e.cost(), e.gradient)
    }

    /// f(x) in its two parts and ∇f(x). Bone derivatives are computed in parallel over frames,
    /// weight derivatives by [`Blend::gradient`]; every sum runs in a fixed order.
    pub fn evaluate(&self, x: &[f64]) -> Evaluation {
        let (nk, nb, d) = (self.blend.num_params(), self.bones, self.dof());
        let q = self.unscale(x);
        let bones = self.eval_bones(&q);
        let u = &q[..nk];
        let w = self.blend.weights(u);
        let mut grad = vec![0.0; x.len()];
        let (gu, gbones) = grad.split_at_mut(nk);

        // Bones, frame p. With rᵢ = v'ᵢᵖ − vᵢᵖ and eᵢ = vᵢᴿ − c_b:
        //   ∂f/∂M_b = Σ_i Σ_{k: b_ik = b} 2 w_ik rᵢ eᵢᵀ,   ∂f/∂a_b = Σ_i Σ_{k: b_ik = b} 2 w_ik rᵢ
        // (accumulated as Σ 2w r vᴿᵀ − (∂f/∂a) c_bᵀ), then per parametrisation:
        //   affine: ∂f/∂M as is
        //   rigid:  M(ω + δ) ≈ (I + [J(ω) δ]×) M(ω), so ∂f/∂ω = J(ω)ᵀ h with h the axial vector
        //           of H = (∂f/∂M) Mᵀ.
        let per_frame: Vec<f64> = gbones
            .par_chunks_mut(nb * d)
            .enumerate()
            .map(|(p, g)| {
                let frame = &bones[p * nb..(p + 1) * nb];
                let (cost, gm, ga) = self.blend.frame_sums(self.anim, frame, &w, p);
                for b in 0..nb {
                    let gm = gm[b] - ga[b] * self.centres[b].transpose();
                    let out = &mut g[b * d..(b + 1) * d];
                    match self.model {
                        BoneModel::Rigid => {
                            let gw =
                                frame[b].jac.transpose() * axial(&(gm * frame[b].m.transpose()));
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
        let penalty = self.blend.gradient(self.anim, &bones, u, &w, gu);
        // chain rule for the scaling: ∂f/∂x = Aᵀ ∂f/∂q with q = A x (A: σ ⊙ for bones, the
        // symmetric per-vertex preconditioner for weights)
        self.scaled.chain(&self.blend, &mut grad);
        Evaluation {
            data: per_frame.iter().sum(),
            penalty,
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
        let off = self.blend.num_params();
        self.scaled
            .fold_rotations(&mut self.base, x, |j| off + j * 6);
    }

    /// The model x encodes (weights by [`Blend::to_weights`]; a vertex whose weights are all
    /// zero keeps `fallback`'s).
    pub fn skinning(&self, x: &[f64], fallback: &Weights) -> Skinning {
        let q = self.unscale(x);
        let weights = self
            .blend
            .to_weights(&q[..self.blend.num_params()], fallback);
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

/// The scaled x of an objective whose parameters q start with the N·K weight parameters of a
/// [`Blend`]: q = σ ⊙ x, the weights' part also through the blend's per-vertex preconditioner.
pub(crate) struct Scaled {
    /// σ (the first N·K entries are unused: the preconditioner scales the weights).
    pub sigma: Vec<f64>,
    /// The start, unscaled.
    pub start: Vec<f64>,
}

impl Scaled {
    /// x at the start.
    pub fn start_params(&self, blend: &Blend) -> Vec<f64> {
        let mut x: Vec<f64> = self
            .start
            .iter()
            .zip(&self.sigma)
            .map(|(v, s)| v / s)
            .collect();
        blend.precondition(&mut x, true);
        x
    }

    /// The unscaled parameters q of x.
    pub fn unscale(&self, blend: &Blend, x: &[f64]) -> Vec<f64> {
        assert_eq!(
            x.len(),
            self.sigma.len(),
            "parameter vector of the wrong length"
        );
        let mut q: Vec<f64> = x.iter().zip(&self.sigma).map(|(v, s)| v * s).collect();
        blend.precondition(&mut q, false);
        q
    }

    /// ∂f/∂q → ∂f/∂x in place, the chain rule for q = A x (A: σ ⊙ for the rest, the
    /// symmetric per-vertex preconditioner for the weights).
    pub fn chain(&self, blend: &Blend, grad: &mut [f64]) {
        grad.iter_mut().zip(&self.sigma).for_each(|(g, s)| *g *= s);
        blend.precondition(grad, false);
    }

    /// R₀ ← exp([ω]×)·R₀ for each base rotation j, ω the rotation increment at `at(j)` of x
    /// (three entries), which is then set to 0: the model x encodes is unchanged.
    pub fn fold_rotations(
        &self,
        base: &mut [Matrix3<f64>],
        x: &mut [f64],
        at: impl Fn(usize) -> usize,
    ) {
        for (j, r0) in base.iter_mut().enumerate() {
            let o = at(j);
            let s = &self.sigma[o..o + 3];
            let w = Vector3::new(x[o] * s[0], x[o + 1] * s[1], x[o + 2] * s[2]);
            *r0 = Rotation3::new(w).into_inner() * *r0;
            x[o..o + 3].fill(0.0);
        }
    }
}

/// An error unless `start` has the animation's vertices and frames and 1 ≤ K ≤ min(8, B).
pub(crate) fn check_start(anim: &Animation, start: &Skinning) -> Result<()> {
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
    if k == 0 || k > super::blend::MAX_SLOTS || k > bones {
        return Err(Error::Solver(format!(
            "L-BFGS needs 1 ≤ K ≤ min(8, B); got K = {k}, B = {bones}"
        )));
    }
    Ok(())
}

/// f for the P·B `bones` and the unscaled parameters q (weights first).
pub(crate) fn cost(anim: &Animation, blend: &Blend, bones: &[Bone], q: &[f64]) -> f64 {
    let (n, frames) = (anim.num_vertices(), anim.num_frames());
    let nb = bones.len() / frames.max(1);
    let w = blend.weights(&q[..blend.num_params()]);
    let per_frame: Vec<f64> = (0..frames)
        .into_par_iter()
        .map(|p| {
            let frame = &bones[p * nb..(p + 1) * nb];
            let mut y = [Vector3::zeros(); super::blend::MAX_SLOTS];
            (0..n)
                .map(|i| {
                    (blend.blend(anim, frame, &w, i, &mut y) - anim.position(p, i)).norm_squared()
                })
                .sum::<f64>()
        })
        .collect();
    per_frame.iter().sum::<f64>() + blend.penalty(q, 0..n)
}

/// 1/√h, or 1 where the curvature h is not positive and finite.
pub(crate) fn scale(h: f64) -> f64 {
    if h > 0.0 && h.is_finite() {
        1.0 / h.sqrt()
    } else {
        1.0
    }
}

/// The axial vector of H's skew part, h = (H₃₂ − H₂₃, H₁₃ − H₃₁, H₂₁ − H₁₂): with
/// H = (∂f/∂M) Mᵀ, the derivative of f along a rotation M ← (I + [δ]×) M is h·δ.
pub(crate) fn axial(h: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        h[(2, 1)] - h[(1, 2)],
        h[(0, 2)] - h[(2, 0)],
        h[(1, 0)] - h[(0, 1)],
    )
}

/// Left Jacobian of the rotation exponential:
/// J(ω) = I + ((1 − cos θ)/θ²)[ω]× + ((θ − sin θ)/θ³)[ω]×², θ = ‖ω‖ (Taylor series near 0).
pub(crate) fn left_jacobian(w: &Vector3<f64>) -> Matrix3<f64> {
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
