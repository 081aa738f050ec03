//! The reduced method (the default): alternating least squares against a trajectory basis.
//!
//! The animation is first projected onto a [`Basis`] U (vᵢ ≈ U cᵢ, rank r). Then each
//! iteration solves the weights for fixed bones ([`weights::update_reduced`]: O(Br) per vertex)
//! and the rigid bones for fixed weights ([`update_rigid`]: no pass over the vertices per
//! frame), so an iteration costs O(N(B + K²)r + PB(r + B)), never O(NP). The true error is
//! measured once, on the result.
//!
//! The rigid bone update works from moments. With ãᵢ = [vᵢᴿ − o; 1] (o the rest centroid) and
//! T_b = [M_b | t′_b] (3 × 4, t′ = t + M o), frame p's error is
//!
//! ```text
//! Eᵖ = ‖Vᵖ‖² − 2 Σ_b ⟨T_b, R_b⟩ + Σ_b Σ_c ⟨T_b S_bc, T_c⟩,
//! S_bc = Σᵢ w_ib w_ic ãᵢ ãᵢᵀ (4 × 4, once per update),   R_b = Σᵢ w_ib vᵢᵖ ãᵢᵀ = Uᵖ Z_b,
//! Z_b = Σᵢ w_ib cᵢ ãᵢᵀ (r × 4, once per update; Uᵖ the three rows of U for frame p).
//! ```
//!
//! For bone b with the others fixed (Gauss–Seidel), G = R_b − Σ_{c≠b} T_c S_cb and, with
//! s₀ = (S_bb)₃₃, s₁ = (S_bb)_{0..3,3}, g = G₍·,₃₎: t′ = (g − M s₁)/s₀ and M is the rotation
//! maximising tr(Mᵀ H), H = G₍·,0..3₎ − g s₁ᵀ/s₀ (the Procrustes problem of the bone).
//!
//! The bones are a fixed point of one iteration x ↦ G(x) (weights, then bones, from bones x);
//! [`Anderson`] acceleration extrapolates from the last [`DEPTH`] iterates (rotations projected
//! back to the nearest rotation). A step whose error is not the lowest so far is undone: the
//! run goes on from the best state with an empty history.
//!
//! Stopping: the error estimate (the error against U C plus the part of V outside U) is
//! recorded every iteration. The run has converged when the best error fell by less than
//! `reduced_tolerance` per iteration (relative, on average) over the last [`WINDOW`]
//! iterations, when a plain step from the best state fails to lower it (the alternation's fixed
//! point: every further step would repeat it), when the RMS error is below
//! [`linear::RMS_FLOOR`] of the diagonal, or when the error is within 10× the squared norm the
//! basis leaves out (finer progress cannot show: [`crate::fit::fit_from`] then goes on with the
//! linear method against the frames, which resolves it; the start itself may already be there,
//! as an input's own rig is).
//!
//! Relocation: when the window or the fixed-point test first says converged, the run may
//! move a bone ([`FitOptions::relocations`], default 1): the most redundant bone
//! ([`relocation::most_redundant_bone`]) is seeded where the error is largest
//! ([`linear::seed_bone`]) and the alternation starts a new descent from there (its own best
//! state, window and acceleration). It is kept if it converges below the fixed point it left;
//! it is given up, and the run goes on from that fixed point, if it converges above it or is
//! not below it after [`RELOCATION_TRIAL`] iterations. A relocation that pays at all pays at
//! once (horse-gallop: below after 1 iteration, −9 % at convergence); one that needs a long
//! recovery costs a whole descent for an uncertain gain, so the trial bounds what a relocation
//! that does not pay costs to 2 iterations (docs/methods.md).
//!
//! Swaps: cutting to the K largest weights is where most of a K-sparse fit's error comes
//! from, so with [`FitOptions::swap_stage`] (the default) every weight update adds the swap
//! search of [`weights::update_reduced`] (a vertex cut to K bones may trade a kept bone for a
//! dropped one; [`DESCENT_SWAP_ROUNDS`] trade an update), and when the window or the
//! fixed-point test says converged and no relocation is left to try, the run goes on from the
//! best state for [`SWAP_ITERATIONS`] more iterations with a fresh acceleration and
//! [`weights::SWAP_ROUNDS`] trades an update (the swap stage). Then the run stops as converged
//! (or earlier, by the same tests). Swapping from the first iteration instead of in the stage
//! alone lowers the median error over seeds 0–4 on every real input measured, for about 10 %
//! more time (docs/methods.md). The pruning start's descents and the rig's second start leave
//! the swaps out (`swap_stage` false): there they cost 1.5–2 × the time and moved the exact
//! rigs' starts.

use crate::anderson::Anderson;
use crate::animation::Animation;
use crate::basis::Basis;
use crate::bones::{self, BoneLists};
use crate::error::Result;
use crate::linear::{self, RESEEDS};
use crate::moments::RestMoments;
use crate::options::{BoneModel, FitOptions};
use crate::procrustes::rotation_near;
use crate::record::{IterationRecord, Phase, Stop};
use crate::relocation;
use crate::skinning::Skinning;
use crate::transform::{try_nearest_rotation, BoneTransform};
use crate::weights::{self, pair_moments, project_rows, row_transforms};
use crate::CHUNK;
use nalgebra::{Matrix3, Matrix3x4, Vector3};
use rayon::prelude::*;

/// Iterations the stopping test looks back over.
pub const WINDOW: usize = 5;
/// Gauss–Seidel sweeps over the bones per rigid update (each costs O(PB²), not O(NP)).
pub const SWEEPS: usize = 2;
/// Differences the Anderson acceleration of the bones mixes.
pub const DEPTH: usize = 4;
/// The most iterations, a guard only: the stopping test ends the run.
pub const MAX_ITERATIONS: usize = 2000;
/// Iterations of the swap stage that ends a converged run (see the module).
pub const SWAP_ITERATIONS: usize = 3;
/// Rounds of the swap search in each weight update before the swap stage (one trade a vertex
/// an iteration: over the iterations a vertex makes as many as it needs; the stage's updates
/// run [`weights::SWAP_ROUNDS`]).
pub const DESCENT_SWAP_ROUNDS: usize = 1;
/// Iterations a relocated run has to get below the fixed point it left before it is given up
/// (see the module).
pub const RELOCATION_TRIAL: usize = 2;

/// How a reduced run ended.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The state of least error.
    pub skinning: Skinning,
    pub stop: Stop,
    /// It stopped because its error came within 10× of what the basis leaves out: the model may
    /// be better than the basis can show (a near-exact LBS input), and only a fit against the
    /// frames themselves can tell (see [`crate::fit::fit_from`]).
    pub at_basis_floor: bool,
    /// The squared error estimate of `skinning` (against the basis, with its residual).
    pub sq_error: f64,
}

/// Alternates reduced weight and bone updates against `basis` (the [`Basis`] of `anim` for
/// `opts`) from `start` until the stopping test (see the module) or the error floor of the
/// linear method.
pub fn solve(
    anim: &Animation,
    basis: &Basis,
    start: Skinning,
    opts: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Outcome> {
    let k = opts.max_influences;
    let diag = anim.rest_diagonal();
    let mut s = start;
    let first = bone_update(anim, basis, &mut s, opts.bone_model, 0)?;
    record(IterationRecord::new(anim, first, Phase::Reduced, 0));
    if first <= 10.0 * basis.residual {
        // the start (e.g. an input's own rig) is already as good as the basis can show
        return Ok(Outcome {
            skinning: s,
            stop: Stop::Converged,
            at_basis_floor: true,
            sq_error: first,
        });
    }
    let mut best = (first, s.clone());
    let mut bests = vec![first];
    let mut reseeds = 0;
    let mut stop = Stop::IterationCap;
    let mut at_basis_floor = false;
    let frame = Frame::new(anim, opts.bone_model);
    let mut accel = Anderson::new(DEPTH);
    // whether this iteration starts plainly from the best state (after an undone step)
    let mut from_best = false;
    // iterations done in the swap stage, once it has begun
    let mut swapping: Option<usize> = None;
    // relocations tried, and the fixed point the current one left
    let mut relocated = 0;
    let mut fallback: Option<Fallback> = None;
    for it in 1..=MAX_ITERATIONS {
        let x = frame.pack(&s.transforms);
        // the swap search: one round a weight update in the descent, more in the swap stage
        let rounds = match swapping {
            Some(_) => weights::SWAP_ROUNDS,
            None if opts.swap_stage => DESCENT_SWAP_ROUNDS,
            None => 0,
        };
        weights::update_reduced(anim, basis, &mut s, k, None, rounds);
        let sq_error = bone_update(anim, basis, &mut s, opts.bone_model, SWEEPS)?;
        let prev = *bests.last().unwrap_or(&first);
        let r = IterationRecord {
            decrease: Some(if prev > 0.0 {
                (prev - sq_error) / prev
            } else {
                0.0
            }),
            ..IterationRecord::new(anim, sq_error, Phase::Reduced, it)
        };
        record(r);
        let improved = sq_error < best.0;
        if improved {
            best = (sq_error, s.clone());
        }
        bests.push(best.0);
        let rms = r.erms / 100.0;
        let before = bests[bests.len().saturating_sub(WINDOW + 1)];
        let window = bests.len() > WINDOW
            && before - best.0 < WINDOW as f64 * opts.reduced_tolerance * before;
        // a plain step from the best state that does not improve it is the alternation's
        // fixed point: every further step would repeat it
        let stuck = !improved && from_best;
        let floor = sq_error <= 10.0 * basis.residual;
        let exact = rms <= linear::RMS_FLOOR * diag || floor;
        if let Some(done) = swapping.as_mut() {
            *done += 1;
        }
        // a relocation that is not yet below the fixed point it left after its trial is
        // given up: the run goes on as converged there
        let abandon = fallback.as_mut().is_some_and(|f| {
            f.iterations += 1;
            f.iterations >= RELOCATION_TRIAL && best.0 >= f.best.0
        });
        let stuck = stuck || abandon;
        if (window || stuck) && swapping.is_none() && !exact {
            // a relocated run has converged: on from the better of the two fixed points
            if let Some(f) = fallback.take() {
                f.keep_better(&mut best);
            }
            let bone = (relocated < opts.relocations)
                .then(|| relocation::most_redundant_bone(anim, &best.1))
                .flatten();
            if let Some(bone) = bone {
                log::info!(
                    "reduced: converged at iteration {it}; relocation {}: bone {bone} moved to \
                     the largest error (given up unless below this fixed point within \
                     {RELOCATION_TRIAL} iterations)",
                    relocated + 1
                );
                relocated += 1;
                fallback = Some(Fallback {
                    best: best.clone(),
                    iterations: 0,
                });
                s = best.1.clone();
                let err = errors(basis, anim, &s);
                linear::seed_bone(anim, &mut s, bone, &err);
                let e = bone_update(anim, basis, &mut s, opts.bone_model, 4 * SWEEPS)?;
                // a new descent: its own best state, window and acceleration
                best = (e, s.clone());
                restart(&mut bests, &mut accel, &mut from_best, e);
                continue;
            }
            if opts.swap_stage {
                // converged without swaps: the swap stage goes on from the best state
                log::info!("reduced: converged at iteration {it}; the swap stage begins");
                swapping = Some(0);
                s = best.1.clone();
                restart(&mut bests, &mut accel, &mut from_best, best.0);
                continue;
            }
        }
        if window || stuck || exact || swapping.is_some_and(|d| d >= SWAP_ITERATIONS) {
            stop = Stop::Converged;
            at_basis_floor = floor && rms > linear::RMS_FLOOR * diag;
            break;
        }
        from_best = false;
        if reseeds < RESEEDS && linear::reseed_weights(anim, &mut s, &|s| errors(basis, anim, s)) {
            reseeds += 1;
            bone_update(anim, basis, &mut s, opts.bone_model, 4 * SWEEPS)?;
            // a re-seed starts a new descent: the window and the acceleration start again
            restart(&mut bests, &mut accel, &mut from_best, best.0);
        } else if improved {
            let next = accel.step(x, frame.pack(&s.transforms));
            frame.unpack(&next, &mut s.transforms);
        } else {
            // the extrapolation did not pay: on from the best state, plainly
            accel.reset();
            s = best.1.clone();
            from_best = true;
        }
    }
    // a relocated run that ended by another test still keeps the better state
    if let Some(f) = fallback {
        f.keep_better(&mut best);
    }
    Ok(Outcome {
        sq_error: best.0,
        skinning: best.1,
        stop,
        at_basis_floor,
    })
}

/// The converged state a relocation left, kept until the relocated run settles.
struct Fallback {
    /// Its squared error and model.
    best: (f64, Skinning),
    /// Iterations of the relocated run so far.
    iterations: usize,
}

impl Fallback {
    /// `best` becomes the better of itself and the fixed point left (the latter on a tie).
    fn keep_better(self, best: &mut (f64, Skinning)) {
        if self.best.0 <= best.0 {
            log::info!("reduced: the relocation given up, on from the fixed point it left");
            *best = self.best;
        } else {
            let change = 100.0 * (best.0 / self.best.0 - 1.0);
            log::info!("reduced: the relocation kept (squared error {change:+.2} %)");
        }
    }
}

/// A new descent from error `e`: the stopping window and the acceleration start again.
fn restart(bests: &mut Vec<f64>, accel: &mut Anderson, from_best: &mut bool, e: f64) {
    bests.clear();
    bests.push(e);
    accel.reset();
    *from_best = false;
}

/// The bone transforms as one vector for [`Anderson`]: per bone and frame the 9 entries of M
/// and t′/σ (t′ = t + M o, o the rest centroid, σ the rest diagonal: all entries of one scale).
struct Frame {
    origin: Vector3<f64>,
    scale: f64,
    rigid: bool,
}

impl Frame {
    fn new(anim: &Animation, model: BoneModel) -> Self {
        let n = anim.num_vertices() as f64;
        Self {
            origin: anim.rest.iter().sum::<Vector3<f64>>() / n,
            scale: anim.rest_diagonal().max(1e-300),
            rigid: model == BoneModel::Rigid,
        }
    }

    fn pack(&self, tf: &[BoneTransform]) -> Vec<f64> {
        let mut x = vec![0.0; 12 * tf.len()];
        x.par_chunks_exact_mut(12)
            .zip(tf.par_iter())
            .with_min_len(CHUNK)
            .for_each(|(v, t)| {
                v[..9].copy_from_slice(t.m.as_slice());
                v[9..].copy_from_slice(((t.t + t.m * self.origin) / self.scale).as_slice());
            });
        x
    }

    /// Back from [`Self::pack`]; rigid bones get the rotation nearest to M (polar factor).
    fn unpack(&self, x: &[f64], tf: &mut [BoneTransform]) {
        tf.par_iter_mut()
            .zip(x.par_chunks_exact(12))
            .with_min_len(CHUNK)
            .for_each(|(t, v)| {
                let m = Matrix3::from_column_slice(&v[..9]);
                let m = if self.rigid {
                    try_nearest_rotation(&m).unwrap_or(t.m)
                } else {
                    m
                };
                let tp = Vector3::from_column_slice(&v[9..]) * self.scale;
                *t = BoneTransform::new(m, tp - m * self.origin);
            });
    }
}

/// The bone update of the reduced method: rigid bones from moments ([`update_rigid`], `sweeps`
/// sweeps; 0 only measures), affine bones by the exact solve over the frames. Returns the
/// squared error estimate of the result.
pub(crate) fn bone_update(
    anim: &Animation,
    basis: &Basis,
    s: &mut Skinning,
    model: BoneModel,
    sweeps: usize,
) -> Result<f64> {
    match model {
        BoneModel::Rigid => Ok(update_rigid(anim, basis, s, sweeps)),
        BoneModel::Affine if sweeps == 0 => Ok(crate::record::squared_error(anim, s)),
        BoneModel::Affine => bones::update(anim, s, model, 1),
    }
}

/// Rigid bones by `sweeps` Gauss–Seidel sweeps per frame on the moments of the module doc;
/// returns Σ_p Eᵖ for the updated bones (with the basis' residual: the error estimate).
pub fn update_rigid(anim: &Animation, basis: &Basis, s: &mut Skinning, sweeps: usize) -> f64 {
    let nb = s.num_bones;
    let r = basis.rank;
    let moments = RestMoments::new(anim, s);
    let (pair, o) = (&moments.pair, moments.origin);
    let a = |i: usize| moments.rest(anim, i);
    // each bone's coupled bones
    let coupled: Vec<Vec<usize>> = (0..nb)
        .map(|b| {
            (0..nb)
                .filter(|&c| c != b && pair[b * nb + c][(3, 3)] > 0.0)
                .collect()
        })
        .collect();
    // Z_b (4 × r: row k = Σᵢ w_ib ã_ik cᵢ), in parallel over bones
    let lists = BoneLists::new(&s.weights, nb);
    let z: Vec<Vec<f64>> = (0..nb)
        .into_par_iter()
        .map(|b| {
            let mut zb = vec![0.0; 4 * r];
            for &(i, w) in lists.bone(b) {
                let ai = a(i as usize);
                let c = basis.vertex(i as usize);
                for (k, row) in zb.chunks_exact_mut(r.max(1)).enumerate().take(4) {
                    let f = w * ai[k];
                    for (x, ci) in row.iter_mut().zip(c) {
                        *x += f * ci;
                    }
                }
            }
            zb
        })
        .collect();
    let errors: Vec<f64> = s
        .transforms
        .par_chunks_mut(nb)
        .enumerate()
        .map(|(p, tf)| {
            let u = basis.frame_rows(p);
            // R_b = Uᵖ Z_b, its twelve sums over the basis index run side by side (each in
            // the order of a plain dot product, without one long dependency chain)
            let rb: Vec<Matrix3x4<f64>> = z
                .iter()
                .map(|zb| {
                    let mut acc = [[0.0f64; 4]; 3];
                    for e in 0..r {
                        let ze = [zb[e], zb[r + e], zb[2 * r + e], zb[3 * r + e]];
                        for (d, row) in acc.iter_mut().enumerate() {
                            let ude = u[d * r + e];
                            for (x, zk) in row.iter_mut().zip(ze) {
                                *x += ude * zk;
                            }
                        }
                    }
                    Matrix3x4::from_fn(|d, k| acc[d][k])
                })
                .collect();
            let mut t: Vec<Matrix3x4<f64>> = tf.iter().map(|x| moments.augmented(x)).collect();
            for _ in 0..sweeps {
                for b in 0..nb {
                    let sbb = &pair[b * nb + b];
                    let s0 = sbb[(3, 3)];
                    if s0 <= 0.0 {
                        continue;
                    }
                    let mut g = rb[b];
                    for &c in &coupled[b] {
                        g -= t[c] * pair[c * nb + b];
                    }
                    let s1 = Vector3::new(sbb[(0, 3)], sbb[(1, 3)], sbb[(2, 3)]);
                    let gt: Vector3<f64> = g.column(3).into();
                    let h: Matrix3<f64> = g.fixed_view::<3, 3>(0, 0) - gt * (s1 / s0).transpose();
                    let prior: Matrix3<f64> = t[b].fixed_view::<3, 3>(0, 0).into();
                    let m = rotation_near(&h.transpose(), &prior);
                    t[b].fixed_view_mut::<3, 3>(0, 0).copy_from(&m);
                    t[b].set_column(3, &((gt - m * s1) / s0));
                }
            }
            // Eᵖ, each coupled pair once: ⟨T_c S_cb, T_b⟩ = ⟨T_b S_bc, T_c⟩ (S_bc = S_cbᵀ)
            let mut e = basis.frame_norms[p];
            for b in 0..nb {
                e -= 2.0 * t[b].dot(&rb[b]);
                let mut tb_s = t[b] * pair[b * nb + b];
                for &c in coupled[b].iter().filter(|&&c| c > b) {
                    tb_s += 2.0 * (t[c] * pair[c * nb + b]);
                }
                e += tb_s.dot(&t[b]);
            }
            for (x, tb) in tf.iter_mut().zip(&t) {
                let m: Matrix3<f64> = tb.fixed_view::<3, 3>(0, 0).into();
                let tp: Vector3<f64> = tb.column(3).into();
                *x = BoneTransform::new(m, tp - m * o);
            }
            e
        })
        .collect();
    errors.iter().sum::<f64>().max(0.0)
}

/// Each vertex's error against its coordinates in the basis, ‖Σ_b w_ib T_b r̃ᵢ − U cᵢ‖²
/// = Σ_bc w_b w_c r̃ᵀ M_bc r̃ − 2 Σ_b w_b r̃·(P_b cᵢ) + ‖cᵢ‖² (for picking where to re-seed).
fn errors(basis: &Basis, anim: &Animation, s: &Skinning) -> Vec<f64> {
    let nb = s.num_bones;
    let rows = row_transforms(s);
    let coef = pair_moments(&rows, nb, s.num_frames());
    let proj = project_rows(&rows, nb, basis);
    let rank = basis.rank;
    (0..anim.num_vertices())
        .into_par_iter()
        .with_min_len(CHUNK)
        .map(|i| {
            let v = anim.rest[i];
            let rt = [v.x, v.y, v.z, 1.0];
            let c = basis.vertex(i);
            let mut e: f64 = c.iter().map(|x| x * x).sum();
            for (b, wb) in s.weights.vertex(i).filter(|x| x.1 > 0.0) {
                let mut h = 0.0;
                for (k, rk) in rt.iter().enumerate() {
                    let row = &proj[(4 * b + k) * rank..(4 * b + k + 1) * rank];
                    h += rk * row.iter().zip(c).map(|(x, y)| x * y).sum::<f64>();
                }
                e -= 2.0 * wb * h;
                for (c2, wc) in s.weights.vertex(i).filter(|x| x.1 > 0.0) {
                    e += wb * wc * weights::quad_form(&coef[b * nb + c2], &rt);
                }
            }
            e
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bones::tests::synthetic;
    use crate::options::{Init, Method};

    fn opts(bones: usize, k: usize) -> FitOptions {
        FitOptions {
            bones,
            max_influences: k,
            method: Method::Reduced,
            tolerance: 1e-6,
            ..FitOptions::default()
        }
    }

    #[test]
    fn rigid_update_matches_the_update_over_the_frames() {
        // with a full basis the moment form is the Procrustes update of `bones`, sweep for sweep
        let (anim, truth) = synthetic(15, 300, 5, 6, 3, false);
        let mut s = truth.clone();
        s.weights = crate::init::truncate_weights(&truth.weights, 1);
        let basis = Basis::new(&anim, 0.0, 0);
        let mut a = s.clone();
        let e = update_rigid(&anim, &basis, &mut a, 1);
        let mut b = s.clone();
        let want = bones::update_rigid(&anim, &mut b, 1);
        assert!((e - want).abs() < 1e-8 * want, "{e} vs {want}");
        for (x, y) in a.transforms.iter().zip(&b.transforms) {
            assert!((x.m - y.m).norm() + (x.t - y.t).norm() < 1e-8);
        }
        // the estimate is the true error of the result
        let exact = crate::record::squared_error(&anim, &a);
        assert!((e - exact).abs() < 1e-8 * exact, "{e} vs {exact}");
    }

    #[test]
    fn recovers_exact_lbs() {
        let (anim, _) = synthetic(31, 600, 6, 10, 3, false);
        let r = crate::fit(&anim, &opts(6, 3), None, &|_| {}).unwrap();
        let e = crate::metrics::measure_fit(&anim, &r.skinning)
            .metrics
            .erms_diag;
        assert!(e <= 0.05, "erms_diag {e}");
        assert_eq!(
            r.stops,
            vec![
                (Phase::Prune, Stop::Converged),
                (Phase::Reduced, Stop::Converged)
            ]
        );
    }

    #[test]
    fn a_relocation_keeps_the_better_fixed_point() {
        // exact LBS on B bones from a poor start: the last bone on the part of the one before
        // (its transforms copied, every other vertex of that bone on it), its own vertices on
        // their other bones. Without the swap stage the relocated fit is never worse than the
        // plain one (the first descent is the same, then the better fixed point is kept), and
        // on the largest case the relocation pays
        for (seed, n, nb, k) in [
            (11, 600, 6, 2),
            (12, 1000, 10, 2),
            (13, 1000, 12, 3),
            (14, 2000, 16, 2),
        ] {
            let (anim, truth) = synthetic(seed, n, nb, 10, k, false);
            let (a, b) = (nb - 2, nb - 1);
            let mut start = truth.clone();
            for p in 0..start.num_frames() {
                start.transforms[p * nb + b] = start.transforms[p * nb + a];
            }
            let mut flip = false;
            for i in 0..n {
                let mut w: Vec<(usize, f64)> = start.weights.vertex(i).collect();
                if w.iter().any(|x| x.0 == b) {
                    w.retain(|x| x.0 != b);
                    if w.is_empty() {
                        w.push((a, 1.0));
                    }
                } else if w.iter().any(|x| x.0 == a) {
                    flip = !flip;
                    if flip {
                        w.iter_mut().filter(|x| x.0 == a).for_each(|x| x.0 = b);
                    }
                }
                let sum: f64 = w.iter().map(|x| x.1).sum();
                w.iter_mut().for_each(|x| x.1 /= sum);
                start.weights.set_vertex(i, &w);
            }
            let basis = Basis::new(&anim, 1e-9, 0);
            let fit = |relocations| {
                let o = FitOptions {
                    relocations,
                    swap_stage: false,
                    ..opts(nb, k)
                };
                let s = solve(&anim, &basis, start.clone(), &o, &mut |_| {})
                    .unwrap()
                    .skinning;
                crate::metrics::measure_fit(&anim, &s).metrics.erms_diag
            };
            let (plain, relocated) = (fit(0), fit(1));
            assert!(
                relocated <= plain,
                "case {seed}: relocated {relocated}, plain {plain}"
            );
            if seed == 14 {
                assert!(
                    relocated < 0.97 * plain,
                    "relocated {relocated}, plain {plain}"
                );
            }
        }
    }

    #[test]
    fn given_bones_recover_the_weights_through_the_basis() {
        let (anim, truth) = synthetic(41, 400, 5, 8, 3, false);
        let basis = Basis::new(&anim, 1e-9, 0);
        let mut s = truth.clone();
        s.weights = crate::skinning::Weights::zeros(400, 3);
        weights::update_reduced(&anim, &basis, &mut s, 3, None, 0);
        let worst = (0..400)
            .map(|i| {
                let mut d = [0.0f64; 5];
                s.weights.vertex(i).for_each(|(b, w)| d[b] += w);
                truth.weights.vertex(i).for_each(|(b, w)| d[b] -= w);
                d.iter().fold(0.0f64, |m, x| m.max(x.abs()))
            })
            .fold(0.0, f64::max);
        assert!(worst < 1e-6, "largest weight error {worst}");
    }

    /// Σ_p ‖Σ_b w_b T_bᵖ vᵢᴿ − vᵢᵖ‖² for weights `w` (pairs) and the bones of `s`.
    fn vertex_error(anim: &Animation, s: &Skinning, i: usize, w: &[(usize, f64)]) -> f64 {
        (0..anim.num_frames())
            .map(|p| {
                let tf = s.frame_transforms(p);
                let x: Vector3<f64> = w
                    .iter()
                    .map(|&(b, wb)| wb * tf[b].apply(&anim.rest[i]))
                    .sum();
                (x - anim.position(p, i)).norm_squared()
            })
            .sum()
    }

    #[test]
    fn the_swap_search_finds_the_best_pair_where_the_cut_does_not() {
        // exact LBS with 4 bones a vertex, fitted with K = 2 on the true bones: the 2 largest
        // weights of the 4-bone optimum are often not the best pair. Both updates with a swap
        // search: through the basis (this method's) and over the frames (the skeleton's re-fit)
        let (anim, truth) = synthetic(47, 400, 6, 8, 4, false);
        let basis = Basis::new(&anim, 1e-9, 0);
        for frames in [false, true] {
            let fit = |swap: bool| {
                let mut s = truth.clone();
                s.weights = crate::skinning::Weights::zeros(400, 2);
                match (frames, swap) {
                    (false, _) => {
                        let rounds = if swap { weights::SWAP_ROUNDS } else { 0 };
                        weights::update_reduced(&anim, &basis, &mut s, 2, None, rounds)
                    }
                    (true, false) => weights::update(&anim, &mut s, 2, None),
                    (true, true) => weights::update_with_swaps(&anim, &mut s, 2),
                }
                s
            };
            swaps_reach_the_best_pair(&anim, &truth, &fit(false), &fit(true));
        }
    }

    #[test]
    fn the_swaps_run_from_the_first_iteration() {
        // exact LBS with 4 bones a vertex, fitted with K = 2 from the true bones cut to their 2
        // largest weights: with the swaps the first weight update already trades for better
        // pairs, so the first iteration's error is lower than the plain cut's, and so is the end
        let (anim, truth) = synthetic(47, 400, 6, 8, 4, false);
        let basis = Basis::new(&anim, 1e-9, 0);
        let run = |swap_stage| {
            let o = FitOptions {
                swap_stage,
                relocations: 0,
                ..opts(6, 2)
            };
            let start = Skinning {
                weights: crate::init::truncate_weights(&truth.weights, 2),
                ..truth.clone()
            };
            let mut first = f64::NAN;
            let out = solve(&anim, &basis, start, &o, &mut |r| {
                if r.iteration == 1 {
                    first = r.sq_error;
                }
            })
            .unwrap();
            (first, out.sq_error)
        };
        let (plain, swapped) = (run(false), run(true));
        assert!(
            swapped.0 < 0.99 * plain.0,
            "first iteration: swaps {} against {}",
            swapped.0,
            plain.0
        );
        assert!(
            swapped.1 < plain.1,
            "end: swaps {} against {}",
            swapped.1,
            plain.1
        );
    }

    /// Every vertex of `swapped` at least as good as in `cut`, and at the brute-force best pair.
    fn swaps_reach_the_best_pair(
        anim: &Animation,
        truth: &Skinning,
        cut: &Skinning,
        swapped: &Skinning,
    ) {
        let (mut best_pair, mut cut_best) = (0, 0);
        for i in 0..400 {
            let e_cut = vertex_error(anim, cut, i, &cut.weights.vertex(i).collect::<Vec<_>>());
            let e_swap = vertex_error(
                anim,
                swapped,
                i,
                &swapped.weights.vertex(i).collect::<Vec<_>>(),
            );
            // the best pair by brute force: w ∈ [0, 1] on bones (a, b) in closed form
            let mut e_best = f64::INFINITY;
            for a in 0..6 {
                for b in a + 1..6 {
                    let (ea, eb) = (
                        vertex_error(anim, truth, i, &[(a, 1.0)]),
                        vertex_error(anim, truth, i, &[(b, 1.0)]),
                    );
                    let eh = vertex_error(anim, truth, i, &[(a, 0.5), (b, 0.5)]);
                    // e(w) = ea·w + eb·(1 − w) − c·w(1 − w) is quadratic: c from e(½)
                    let c = 2.0 * (ea + eb) - 4.0 * eh;
                    let w = if c > 0.0 {
                        (0.5 - (ea - eb) / (2.0 * c)).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let e = ea * w + eb * (1.0 - w) - c * w * (1.0 - w);
                    e_best = e_best.min(e.min(ea).min(eb));
                }
            }
            let tol = 1e-9 * (1.0 + e_best);
            assert!(
                e_swap <= e_cut + tol,
                "vertex {i}: swaps {e_swap} > cut {e_cut}"
            );
            assert!(e_swap >= e_best - tol, "vertex {i}: below the best pair");
            best_pair += (e_swap <= e_best + tol) as usize;
            cut_best += (e_cut <= e_best + tol) as usize;
        }
        assert!(
            cut_best < 390,
            "the case should need swaps: {cut_best} of 400 cut right"
        );
        assert_eq!(best_pair, 400, "the swaps reach the best pair");
    }

    #[test]
    fn an_exact_given_rig_is_finished_against_the_frames() {
        // the basis leaves out ~1e-4 of the motion; the input's own rig is exact, so the run
        // hands over to the linear method, which reaches the rounding floor
        let (anim, truth) = synthetic(47, 500, 5, 8, 3, false);
        let o = FitOptions {
            init: Init::GivenBones,
            basis_tolerance: 1e-3,
            ..opts(5, 3)
        };
        let err = |o: &FitOptions| {
            let r = crate::fit(&anim, o, Some(&truth), &|_| {}).unwrap();
            let e = crate::metrics::measure_fit(&anim, &r.skinning);
            (r.stops, e.metrics.erms_diag)
        };
        let (stops, e) = err(&o);
        assert_eq!(stops[0], (Phase::Reduced, Stop::Converged));
        assert_eq!(stops[1].0, Phase::Linear);
        let (_, linear) = err(&FitOptions {
            method: Method::Linear,
            ..o.clone()
        });
        // the basis alone would leave ~1e-3 of the motion out: ~1e-3 of the diagonal
        assert!(
            e <= 1e-5 && e <= 1.5 * linear,
            "erms_diag {e}, linear {linear}"
        );
    }

    #[test]
    fn same_result_for_any_thread_count() {
        let (anim, _) = synthetic(43, 700, 5, 6, 3, false);
        let o = FitOptions {
            init: Init::Auto,
            ..opts(5, 3)
        };
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| crate::fit(&anim, &o, None, &|_| {}).unwrap().skinning)
        };
        assert_eq!(run(1), run(3));
    }
}
