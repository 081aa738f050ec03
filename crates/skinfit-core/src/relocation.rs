//! Bone relocation: which bone the reduced method moves when it tries a relocation.
//!
//! A converged alternation is a local optimum of where its bones are: clustering may leave two
//! bones on one nearly rigid part while a bending part has too few. A relocation takes the
//! bone the fit misses least, seeds it where the error is largest
//! ([`crate::linear::seed_bone`]) and lets the alternation converge again; the reduced method
//! keeps whichever fixed point is better ([`crate::reduced`]).
//!
//! The bone it misses least is the one another bone could take over at least cost. If bone c
//! took bone b's weights, vertex i would move by w_ib (T_cᵖ − T_bᵖ) ãᵢ in frame p
//! (ãᵢ = [vᵢᴿ − o; 1], T = [M | t + M o], o the rest centroid), adding
//!
//! ```text
//! cost(b, c) = Σ_p Σ_i w_ib² ‖(T_cᵖ − T_bᵖ) ãᵢ‖² = Σ_p ⟨Dᵖ S_b, Dᵖ⟩,
//! Dᵖ = T_cᵖ − T_bᵖ (3 × 4),   S_b = Σ_i w_ib² ãᵢ ãᵢᵀ (4 × 4)
//! ```
//!
//! to the squared error (to second order: the cross term with the residual vanishes where the
//! weights are optimal). The most redundant bone is argmin_b min_{c≠b} cost(b, c): O(N K²) for
//! the moments (the reduced method's [`RestMoments`]) and O(P B²) for the pairs, no pass over
//! the frames.

use crate::animation::Animation;
use crate::moments::RestMoments;
use crate::skinning::Skinning;
use nalgebra::Matrix3x4;
use rayon::prelude::*;

/// The bone another bone could take over at least cost (see the module); ties go to the lower
/// index. `None` with fewer than two bones.
pub fn most_redundant_bone(anim: &Animation, s: &Skinning) -> Option<usize> {
    let nb = s.num_bones;
    if nb < 2 {
        return None;
    }
    // S_b = S_bb of the reduced method's moments, T = [M | t + M o] of every (frame, bone)
    let moments = RestMoments::new(anim, s);
    let t: Vec<Matrix3x4<f64>> = s.transforms.iter().map(|x| moments.augmented(x)).collect();
    let frames = s.num_frames();
    let least: Vec<f64> = (0..nb)
        .into_par_iter()
        .map(|b| {
            (0..nb)
                .filter(|&c| c != b)
                .map(|c| {
                    (0..frames)
                        .map(|p| {
                            let d = t[p * nb + c] - t[p * nb + b];
                            (d * moments.pair[b * nb + b]).dot(&d)
                        })
                        .sum::<f64>()
                })
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    (0..nb).min_by(|&a, &b| least[a].total_cmp(&least[b]).then(a.cmp(&b)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bones::tests::synthetic;

    #[test]
    fn a_duplicated_bone_is_the_most_redundant() {
        // exact LBS on 5 bones; bone 3 is then made a copy of bone 1 in every frame: handing
        // the vertices of one to the other costs nothing, every other merge costs motion
        let (anim, truth) = synthetic(7, 300, 5, 6, 2, false);
        let mut s = truth.clone();
        for p in 0..s.num_frames() {
            s.transforms[p * 5 + 3] = s.transforms[p * 5 + 1];
        }
        let b = most_redundant_bone(&anim, &s);
        assert!(matches!(b, Some(1 | 3)), "{b:?}");
    }
}
