//! Splits: the pruning start's last step (off by default, [`FitOptions::splits`]). A bone that
//! carries two parts of the motion is split in two, and the most redundant bone moves there.
//!
//! At a fixed point of the alternation a chain of two true bones can share one fitted bone
//! while a neighbouring part holds one bone too many. A relocation that seeds the moved bone on
//! a patch at the largest error starts it from a blend, and it slides back. A split starts it
//! from the shared bone itself:
//!
//! ```text
//! load(b)  = Σᵢ w_ib eᵢ                       (eᵢ vertex i's squared error)
//! s        = argmax_b load(b), b ≠ r           (r the most redundant bone, relocation.rs)
//! region   = {i : b = s is i's largest weight}
//! a        = the longest principal axis of the region at rest, c its centroid
//! half     = {i ∈ region : ±⟨vᵢᴿ − c, a⟩ > 0}, the sign of the half with more error
//! T_rᵖ     = T_sᵖ for every frame; in half, s's weight goes to r
//! ```
//!
//! then the weights are solved again and the alternation converges. The split is kept if it
//! lowers the squared error by more than `trade_gain`; the next is tried, up to `splits`; the
//! first that does not pay ends the step.

use crate::animation::Animation;
use crate::basis::Basis;
use crate::error::Result;
use crate::options::FitOptions;
use crate::record::{vertex_squared_errors, IterationRecord};
use crate::skinning::Skinning;
use crate::{reduced, relocation, weights};
use nalgebra::{Matrix3, Vector3};

/// One split of `s` (see the module), the weights solved again and the alternation converged
/// (`descent` its options, K among them): the model and its squared error, for
/// [`crate::pays`] to keep if it pays. `None` when there is no bone to move or none to split.
/// Logged after `label`.
pub fn attempt(
    label: &str,
    anim: &Animation,
    basis: &Basis,
    s: &Skinning,
    descent: &FitOptions,
    record: &mut dyn FnMut(IterationRecord),
) -> Result<Option<(Skinning, f64)>> {
    let Some(moved) = relocation::most_redundant_bone(anim, s) else {
        return Ok(None);
    };
    let mut split = s.clone();
    let err = vertex_squared_errors(anim, &split);
    let Some(halved) = split_bone(anim, &mut split, moved, &err) else {
        return Ok(None);
    };
    log::info!(
        "{label}split: bone {halved} halved, bone {moved} moved to its half with more error"
    );
    weights::update_reduced(anim, basis, &mut split, descent.max_influences, None, 0);
    let split = reduced::solve(anim, basis, split, descent, record)?;
    Ok(Some((split.skinning, split.sq_error)))
}

/// Moves bone `r` to half of the region of the bone with the most error on it (see the module;
/// `err` the vertices' squared errors); the weights are not solved again. Returns the bone
/// split, `None` when no other bone dominates two vertices.
pub fn split_bone(anim: &Animation, s: &mut Skinning, r: usize, err: &[f64]) -> Option<usize> {
    let (n, nb, k) = (anim.num_vertices(), s.num_bones, s.weights.max_influences);
    // slots hold a vertex's weights largest first: slot 0 is its dominant bone
    let dominant = |i: usize| s.weights.bones[i * k] as usize;
    let mut load = vec![0.0; nb];
    for (i, e) in err.iter().enumerate() {
        for (b, w) in s.weights.vertex(i) {
            load[b] += w * e;
        }
    }
    // the most load, the lower index on ties
    let split = (0..nb)
        .filter(|&b| b != r)
        .max_by(|&a, &b| load[a].total_cmp(&load[b]).then(b.cmp(&a)))?;
    let region: Vec<usize> = (0..n).filter(|&i| dominant(i) == split).collect();
    if region.len() < 2 {
        return None;
    }
    let centre = region.iter().map(|&i| anim.rest[i]).sum::<Vector3<f64>>() / region.len() as f64;
    let spread: Matrix3<f64> = region
        .iter()
        .map(|&i| (anim.rest[i] - centre) * (anim.rest[i] - centre).transpose())
        .sum();
    let eigen = spread.symmetric_eigen();
    let axis = eigen
        .eigenvectors
        .column(eigen.eigenvalues.imax())
        .into_owned();
    let side = |i: usize| (anim.rest[i] - centre).dot(&axis) > 0.0;
    let (ahead, behind) = region.iter().fold((0.0, 0.0), |(a, b), &i| {
        if side(i) {
            (a + err[i], b)
        } else {
            (a, b + err[i])
        }
    });
    for p in 0..s.num_frames() {
        s.transforms[p * nb + r] = s.transforms[p * nb + split];
    }
    let mut pairs = Vec::new();
    for &i in region.iter().filter(|&&i| side(i) == (ahead >= behind)) {
        // split's weight (slot 0) goes to r, added to r's own if the vertex has r already
        pairs.clear();
        pairs.extend(s.weights.vertex(i));
        pairs[0].0 = r;
        if let Some(j) = (1..pairs.len()).find(|&j| pairs[j].0 == r && pairs[j].1 > 0.0) {
            pairs[0].1 += pairs.swap_remove(j).1;
        }
        s.weights.set_vertex(i, &pairs);
    }
    Some(split)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bones::tests::synthetic;
    use crate::record::squared_error;

    #[test]
    fn a_split_gives_the_worse_half_of_the_loaded_bone_to_the_moved_one() {
        let (anim, truth) = synthetic(5, 400, 4, 6, 2, false);
        let n = anim.num_vertices();
        // all the error on the vertices bone 1 dominates, growing with x
        let dominant = |s: &Skinning, i: usize| {
            s.weights
                .vertex(i)
                .fold(
                    (0, f64::NEG_INFINITY),
                    |t, (b, w)| if w > t.1 { (b, w) } else { t },
                )
                .0
        };
        let region: Vec<usize> = (0..n).filter(|&i| dominant(&truth, i) == 1).collect();
        let err: Vec<f64> = (0..n)
            .map(|i| f64::from(u8::from(dominant(&truth, i) == 1)) * (1.0 + anim.rest[i].x))
            .collect();
        let mut s = truth.clone();
        assert_eq!(split_bone(&anim, &mut s, 3, &err), Some(1));
        for p in 0..s.num_frames() {
            assert_eq!(s.transform(p, 3), truth.transform(p, 1));
            for b in 0..3 {
                assert_eq!(s.transform(p, b), truth.transform(p, b));
            }
        }
        let (mut moved, mut kept) = (0, 0);
        for i in 0..n {
            let sum: f64 = s.weights.vertex(i).map(|x| x.1).sum();
            assert!(
                (sum - 1.0).abs() < 1e-12,
                "vertex {i}: weights sum to {sum}"
            );
            let had = |m: &Skinning, b| {
                m.weights
                    .vertex(i)
                    .filter(|&(c, _)| c == b)
                    .map(|x| x.1)
                    .sum::<f64>()
            };
            if region.contains(&i) && had(&s, 3) > had(&truth, 3) {
                // the bone 1 weight went to 3, whole
                assert_eq!(had(&s, 1), 0.0);
                assert!((had(&s, 3) - had(&truth, 3) - had(&truth, 1)).abs() < 1e-12);
                moved += 1;
            } else {
                assert_eq!(had(&s, 1), had(&truth, 1), "vertex {i}");
                kept += 1;
            }
        }
        assert!(
            moved > 0 && moved < region.len(),
            "{moved} of {} moved",
            region.len()
        );
        assert!(kept > n - region.len());
    }

    #[test]
    fn splits_are_kept_only_when_they_pay() {
        // 6 bones for a rig of 9: the start misses parts, so splits are tried; the result's
        // error is never above the start's, and each split tried records a descent
        let (anim, _) = synthetic(21, 1200, 9, 12, 3, false);
        let opts = FitOptions {
            bones: 6,
            max_influences: 3,
            splits: 4,
            ..FitOptions::default()
        };
        let descent = FitOptions {
            relocations: 0,
            swap_stage: false,
            ..opts.clone()
        };
        let basis = Basis::new(&anim, opts.basis_tolerance, opts.seed);
        let start = crate::init::cluster(&anim, 6, 3, 0);
        let start = reduced::solve(&anim, &basis, start, &descent, &mut |_| {}).unwrap();
        let e0 = squared_error(&anim, &start.skinning);
        let mut records = 0;
        let (s, e) = crate::pays::while_it_pays(
            "",
            "split",
            start.skinning.clone(),
            start.sq_error,
            opts.splits,
            opts.trade_gain,
            &mut |m| attempt("", &anim, &basis, m, &descent, &mut |_| records += 1),
        )
        .unwrap();
        assert!(records > 0, "no split was tried");
        assert!(
            e <= start.sq_error,
            "{e} above the start's {}",
            start.sq_error
        );
        assert!(squared_error(&anim, &s) <= e0 * (1.0 + 1e-9));
        assert_eq!(s.num_bones, 6);
    }
}
