//! The bone update for fixed weights: rigid (Procrustes, bone by bone) or affine (one linear solve).

use crate::animation::Animation;
use crate::error::{Error, Result};
use crate::options::BoneModel;
use crate::procrustes::{RestMoments, RigidFit};
use crate::skinning::{Skinning, Weights};
use crate::transform::BoneTransform;
use nalgebra::{DMatrix, Matrix3, Vector3};
use rayon::prelude::*;

/// Updates every bone transform of `s` for its weights: `sweeps` Gauss–Seidel sweeps for rigid
/// bones, one exact solve for affine ones. Returns the squared error Σ_p Σᵢ ‖v̂ᵢᵖ − vᵢᵖ‖² of the
/// updated model.
pub fn update(anim: &Animation, s: &mut Skinning, model: BoneModel, sweeps: usize) -> Result<f64> {
    match model {
        BoneModel::Rigid => Ok(update_rigid(anim, s, sweeps)),
        BoneModel::Affine => {
            update_affine(anim, s)?;
            Ok(crate::record::squared_error(anim, s))
        }
    }
}

/// [`update`] for callers that do not use the error, which costs affine bones a pass over the
/// data (rigid ones get it on the way).
pub fn refit(anim: &Animation, s: &mut Skinning, model: BoneModel, sweeps: usize) -> Result<()> {
    match model {
        BoneModel::Rigid => {
            update_rigid(anim, s, sweeps);
            Ok(())
        }
        BoneModel::Affine => update_affine(anim, s),
    }
}

/// The non-zero weights of each bone: bone b's (vertex, weight) pairs at
/// `entries[offsets[b]..offsets[b + 1]]`, vertices increasing.
pub(crate) struct BoneLists {
    offsets: Vec<usize>,
    entries: Vec<(u32, f64)>,
}

impl BoneLists {
    pub(crate) fn new(w: &Weights, nb: usize) -> Self {
        let n = w.num_vertices();
        let mut offsets = vec![0usize; nb + 1];
        for i in 0..n {
            for (b, x) in w.vertex(i) {
                if x > 0.0 {
                    offsets[b + 1] += 1;
                }
            }
        }
        for b in 0..nb {
            offsets[b + 1] += offsets[b];
        }
        let mut fill = offsets.clone();
        let mut entries = vec![(0u32, 0.0); offsets[nb]];
        for i in 0..n {
            for (b, x) in w.vertex(i) {
                if x > 0.0 {
                    entries[fill[b]] = (i as u32, x);
                    fill[b] += 1;
                }
            }
        }
        Self { offsets, entries }
    }

    pub(crate) fn bone(&self, b: usize) -> &[(u32, f64)] {
        &self.entries[self.offsets[b]..self.offsets[b + 1]]
    }
}

/// Rigid bones, frame by frame (frames are independent, so in parallel). Within a frame,
/// Gauss–Seidel over bones: with the current reconstruction v̂ᵢ = Σ_c w_ic T_c vᵢᴿ, bone b's
/// targets are qᵢ = vᵢᵖ − (v̂ᵢ − w_ib T_b vᵢᴿ) = dᵢ + w_ib T_b vᵢᴿ (dᵢ = vᵢᵖ − v̂ᵢ) over its
/// vertices, and T_b minimises Σᵢ ‖qᵢ − w_ib T_b vᵢᴿ‖² (the SSDR form of [`RigidFit`]). The
/// w T vᴿ part of its sums comes from the bone's rest moments ([`RigidFit::mapped`]), so the
/// pass over the vertices adds only dᵢ; then v̂ᵢ += w_ib (T_b' − T_b) vᵢᴿ. Bones without
/// vertices keep their transform. Returns the squared error of the result, Σ_p Σᵢ ‖vᵢᵖ − v̂ᵢ‖².
pub fn update_rigid(anim: &Animation, s: &mut Skinning, sweeps: usize) -> f64 {
    let nb = s.num_bones;
    let n = anim.num_vertices();
    let lists = BoneLists::new(&s.weights, nb);
    // each bone's origin o (the w²-weighted centroid of its rest vertices), its rest moments
    // about o, and a′ᵢ = vᵢᴿ − o for each of its entries (parallel to `lists.entries`)
    let mut rel = vec![Vector3::zeros(); lists.entries.len()];
    let moments: Vec<RestMoments> = (0..nb)
        .map(|b| {
            let list = lists.bone(b);
            let (mut sw, mut sa) = (0.0, Vector3::zeros());
            for &(i, w) in list {
                sw += w * w;
                sa += (w * w) * anim.rest[i as usize];
            }
            let origin = if sw > 0.0 { sa / sw } else { Vector3::zeros() };
            let mut m = RestMoments::new(origin);
            for (&(i, w), a) in list.iter().zip(&mut rel[lists.offsets[b]..]) {
                *a = anim.rest[i as usize] - origin;
                m.add(a, w);
            }
            m
        })
        .collect();
    let rel_of = |b: usize| &rel[lists.offsets[b]..lists.offsets[b + 1]];
    let errors: Vec<f64> = s
        .transforms
        .par_chunks_mut(nb)
        .enumerate()
        .map_init(
            || vec![Vector3::zeros(); n],
            |recon, (p, tf)| {
                let target = |i: usize| anim.position(p, i);
                recon.iter_mut().for_each(|x| *x = Vector3::zeros());
                for (b, t) in tf.iter().enumerate() {
                    // T vᴿ = M a′ + (t + M o)
                    let tp = t.t + t.m * moments[b].origin;
                    for (&(i, w), a) in lists.bone(b).iter().zip(rel_of(b)) {
                        recon[i as usize] += w * (t.m * a + tp);
                    }
                }
                for _ in 0..sweeps {
                    for (b, t) in tf.iter_mut().enumerate() {
                        let list = lists.bone(b);
                        if list.is_empty() {
                            continue;
                        }
                        let mut fit = RigidFit::mapped(&moments[b], t);
                        for (&(i, w), a) in list.iter().zip(rel_of(b)) {
                            let i = i as usize;
                            fit.add_residual(a, &(target(i) - recon[i]), w);
                        }
                        if let Some(new) = fit.solve(&t.m) {
                            // (T' − T) vᴿ = ΔM a′ + (Δt + ΔM o)
                            let dm = new.m - t.m;
                            let dt = new.t - t.t + dm * moments[b].origin;
                            for (&(i, w), a) in list.iter().zip(rel_of(b)) {
                                recon[i as usize] += w * (dm * a + dt);
                            }
                            *t = new;
                        }
                    }
                }
                (0..n)
                    .map(|i| (target(i) - recon[i]).norm_squared())
                    .sum::<f64>()
            },
        )
        .collect();
    errors.iter().sum()
}

/// Affine bones: for fixed weights, frame p's 12B unknowns are one linear least-squares
/// problem. With r̂ᵢ = [(vᵢᴿ − o)/σ; 1] (rest centred and scaled for conditioning) and
/// X_b = T̂_bᵀ (4×3), v̂ᵢ = Σ_b w_ib X_bᵀ r̂ᵢ. The normal equations
///
/// ```text
/// Σ_c (Σᵢ w_ib w_ic r̂ᵢ r̂ᵢᵀ) X_c = Σᵢ w_ib r̂ᵢ (vᵢᵖ)ᵀ      for every b
/// ```
///
/// share one 4B×4B matrix over all frames and coordinates: it is factored once (Cholesky) and
/// solved against all 3P right-hand sides. A ridge ε‖X − X_old‖² keeps bones without vertices
/// (and undetermined directions) at their current transform.
pub fn update_affine(anim: &Animation, s: &mut Skinning) -> Result<()> {
    let nb = s.num_bones;
    let n = anim.num_vertices();
    let pc = anim.num_frames();
    let dim = 4 * nb;
    let o = anim.rest.iter().sum::<Vector3<f64>>() / n as f64;
    let sigma = match anim.rest_diagonal() {
        d if d > 0.0 => d,
        _ => 1.0,
    };
    let hat = |i: usize| -> [f64; 4] {
        let r = (anim.rest[i] - o) / sigma;
        [r.x, r.y, r.z, 1.0]
    };
    // A_(4b+k, 4c+l) = Σᵢ w_ib w_ic r̂_k r̂_l
    let mut a = DMatrix::<f64>::zeros(dim, dim);
    for i in 0..n {
        let r = hat(i);
        for (b, wb) in s.weights.vertex(i).filter(|&(_, w)| w > 0.0) {
            for (c, wc) in s.weights.vertex(i).filter(|&(_, w)| w > 0.0) {
                for k in 0..4 {
                    for l in 0..4 {
                        a[(4 * b + k, 4 * c + l)] += wb * wc * r[k] * r[l];
                    }
                }
            }
        }
    }
    let maxd = (0..dim).map(|j| a[(j, j)]).fold(0.0, f64::max);
    let eps = 1e-10 * maxd.max(1e-300);
    for j in 0..dim {
        a[(j, j)] += eps;
    }
    let chol = a.cholesky().ok_or_else(|| {
        Error::Solver("the affine bone normal equations are not positive definite".into())
    })?;
    // X_old: rows 4b..4b+3 = [σ Mᵀ; (t + M o)ᵀ]
    let old = |t: &BoneTransform, k: usize, d: usize| -> f64 {
        if k < 3 {
            sigma * t.m[(d, k)]
        } else {
            t.t[d] + (t.m * o)[d]
        }
    };
    // right-hand sides, one dim×3 block per frame, in parallel over frames
    let blocks: Vec<Vec<f64>> = (0..pc)
        .into_par_iter()
        .map(|p| {
            let frame = anim.frame(p);
            let mut rhs = vec![0.0; dim * 3];
            for (i, v) in frame.iter().enumerate() {
                let r = hat(i);
                for (b, w) in s.weights.vertex(i).filter(|&(_, w)| w > 0.0) {
                    for (k, rk) in r.iter().enumerate() {
                        for d in 0..3 {
                            rhs[(4 * b + k) * 3 + d] += w * rk * v[d] as f64;
                        }
                    }
                }
            }
            for b in 0..nb {
                let t = s.transform(p, b);
                for k in 0..4 {
                    for d in 0..3 {
                        rhs[(4 * b + k) * 3 + d] += eps * old(t, k, d);
                    }
                }
            }
            rhs
        })
        .collect();
    let mut rhs = DMatrix::<f64>::zeros(dim, 3 * pc);
    for (p, block) in blocks.iter().enumerate() {
        for row in 0..dim {
            for d in 0..3 {
                rhs[(row, 3 * p + d)] = block[row * 3 + d];
            }
        }
    }
    let x = chol.solve(&rhs);
    // back from (centred, scaled) X_b to T: M = M̂/σ, t = t̂ − M o
    for p in 0..pc {
        for b in 0..nb {
            let mhat = Matrix3::from_fn(|d, k| x[(4 * b + k, 3 * p + d)]);
            let that = Vector3::from_fn(|d, _| x[(4 * b + 3, 3 * p + d)]);
            let m = mhat / sigma;
            s.transforms[p * nb + b] = BoneTransform::new(m, that - m * o);
        }
    }
    if s.transforms
        .iter()
        .any(|t| !t.m.iter().chain(t.t.iter()).all(|x| x.is_finite()))
    {
        return Err(Error::Solver(
            "the affine bone update produced non-finite transforms".into(),
        ));
    }
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::animation::Animation;
    use nalgebra::UnitQuaternion;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// An exact LBS animation: a grid of `n` points in a unit box, `nb` bones with random
    /// rigid (or, with `affine`, general affine) transforms over `p` frames, and K-sparse
    /// weights that favour the nearest bone centre. Returns the animation and the truth.
    pub(crate) fn synthetic(
        seed: u64,
        n: usize,
        nb: usize,
        p: usize,
        k: usize,
        affine: bool,
    ) -> (Animation, Skinning) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let rest: Vec<Vector3<f64>> = (0..n)
            .map(|_| Vector3::from_fn(|_, _| rng.gen_range(0.0..1.0)))
            .collect();
        let centres: Vec<Vector3<f64>> = (0..nb).map(|b| rest[b * n / nb]).collect();
        let mut weights = Weights::zeros(n, k);
        for (i, r) in rest.iter().enumerate() {
            let mut order: Vec<(f64, usize)> = centres
                .iter()
                .enumerate()
                .map(|(b, c)| ((r - c).norm(), b))
                .collect();
            order.sort_by(|a, b| a.0.total_cmp(&b.0));
            // w ∝ exp(−(d_b − d_min)/τ) over the k nearest centres: rigid cores, blended seams
            let mut pairs: Vec<(usize, f64)> = order[..k]
                .iter()
                .map(|&(d, b)| (b, (-(d - order[0].0) / 0.04).exp()))
                .filter(|&(_, w)| w > 0.02)
                .collect();
            let sum: f64 = pairs.iter().map(|x| x.1).sum();
            pairs.iter_mut().for_each(|x| x.1 /= sum);
            weights.set_vertex(i, &pairs);
        }
        // bone b turns about its centre c_b: T(x) = M (x − c_b) + c_b + d, growing over time
        let mut transforms = Vec::with_capacity(p * nb);
        for f in 0..p {
            let s = (f as f64 + 1.0) / p as f64;
            for c in &centres {
                let axis = Vector3::from_fn(|_, _| rng.gen_range(-1.0..1.0)).normalize();
                let rot = UnitQuaternion::from_scaled_axis(rng.gen_range(0.2..0.8) * s * axis);
                let mut m = *rot.to_rotation_matrix().matrix();
                if affine {
                    m += Matrix3::from_fn(|_, _| rng.gen_range(-0.15..0.15) * s);
                }
                let d = Vector3::from_fn(|_, _| rng.gen_range(-0.2..0.2) * s);
                transforms.push(BoneTransform::new(m, c + d - m * c));
            }
        }
        let truth = Skinning {
            num_bones: nb,
            transforms,
            weights,
        };
        let frames = truth.deform_all(&rest);
        let anim =
            Animation::new(rest, frames, Animation::single_clip("t", p, 30.0), vec![]).unwrap();
        (anim, truth)
    }

    fn rms(anim: &Animation, s: &Skinning) -> f64 {
        let e = crate::record::squared_error(anim, s);
        (e / (3 * anim.num_vertices() * anim.num_frames()) as f64).sqrt()
    }

    #[test]
    fn rigid_update_recovers_true_transforms_from_true_weights() {
        let (anim, truth) = synthetic(11, 300, 5, 6, 3, false);
        let mut s = truth.clone();
        s.transforms
            .iter_mut()
            .for_each(|t| *t = BoneTransform::IDENTITY);
        for _ in 0..30 {
            update_rigid(&anim, &mut s, 5);
        }
        assert!(rms(&anim, &s) < 1e-5, "rms {}", rms(&anim, &s));
        // each transform is a rotation
        for t in &s.transforms {
            assert!((t.m.determinant() - 1.0).abs() < 1e-9);
        }
    }

    #[test]
    fn rigid_update_returns_the_error_of_its_result() {
        let (anim, truth) = synthetic(14, 300, 5, 6, 3, false);
        // the nearest bone only: the bones cannot fit exactly
        let mut s = truth.clone();
        s.weights = crate::init::truncate_weights(&truth.weights, 1);
        let before = crate::record::squared_error(&anim, &s);
        let e = update_rigid(&anim, &mut s, 2);
        let exact = crate::record::squared_error(&anim, &s);
        assert!(e > 0.0 && e < before, "{before} → {e}");
        assert!((e - exact).abs() < 1e-9 * exact, "{e} vs {exact}");
    }

    #[test]
    fn affine_update_is_exact_in_one_solve() {
        let (anim, truth) = synthetic(12, 300, 5, 6, 3, true);
        let mut s = truth.clone();
        s.transforms
            .iter_mut()
            .for_each(|t| *t = BoneTransform::IDENTITY);
        update_affine(&anim, &mut s).unwrap();
        assert!(rms(&anim, &s) < 1e-6, "rms {}", rms(&anim, &s));
        for (a, b) in s.transforms.iter().zip(&truth.transforms) {
            assert!((a.m - b.m).norm() < 1e-4 && (a.t - b.t).norm() < 1e-4);
        }
    }

    #[test]
    fn bone_without_vertices_keeps_its_transform() {
        let (anim, truth) = synthetic(13, 100, 3, 2, 1, false);
        let mut s = truth.clone();
        // move every vertex off bone 2
        for i in 0..100 {
            let pairs: Vec<_> = s.weights.vertex(i).map(|(b, w)| (b % 2, w)).collect();
            s.weights.set_vertex(i, &pairs);
        }
        let before: Vec<_> = (0..2).map(|p| *s.transform(p, 2)).collect();
        update_rigid(&anim, &mut s, 2);
        update_affine(&anim, &mut s).unwrap();
        for (p, b) in before.iter().enumerate() {
            let a = s.transform(p, 2);
            assert!((a.m - b.m).norm() < 1e-6 && (a.t - b.t).norm() < 1e-6);
        }
    }
}
