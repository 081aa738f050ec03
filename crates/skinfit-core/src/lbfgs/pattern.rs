//! Between L-BFGS rounds: the greedy slot swap that lets a vertex change which bones it uses.
//!
//! L-BFGS moves only the weights of each vertex's K slots, never which bones they hold. For
//! fixed bones the error is a sum of independent vertex terms Eᵢ = Σ_p ‖vᵢ'ᵖ − vᵢᵖ‖², so each
//! vertex is tried on its own: one of its slots is dropped (each in turn, when all K are in use)
//! and the rest renormalised to a blend aᵖ; each bone b not on the vertex comes in with weight t,
//! v'ᵖ(t) = (1 − t) aᵖ + t yᵖ with yᵖ = T_bᵖ vᵢᴿ. With dᵖ = yᵖ − aᵖ and eᵖ = vᵢᵖ − aᵖ,
//!
//! ```text
//! Eᵢ(t) = Σ‖eᵖ‖² − 2t Σ eᵖ·dᵖ + t² Σ‖dᵖ‖²,   t* = clamp(Σ eᵖ·dᵖ / Σ‖dᵖ‖², 0, 1)
//! ```
//!
//! The best candidate replaces the vertex's weights when it lowers Eᵢ by more than a relative
//! 10⁻⁹ (so rounding never swaps).

use crate::animation::Animation;
use crate::skinning::{canonical_pairs, Skinning};
use nalgebra::Vector3;
use rayon::prelude::*;

/// Swaps slots where that lowers the error (see the module doc), at most K in a row per vertex,
/// each from the last, until none does; returns how many swaps were made. Deterministic,
/// parallel over vertices (which are independent while the bones are fixed).
pub fn swap_slots(anim: &Animation, s: &mut Skinning) -> usize {
    let k = s.weights.max_influences;
    let changes: Vec<(usize, Vec<(usize, f64)>)> = (0..anim.num_vertices())
        .into_par_iter()
        .with_min_len(crate::CHUNK)
        .map(|i| vertex_swaps(anim, s, i, k))
        .collect();
    let mut total = 0;
    for (i, (count, pairs)) in changes.into_iter().enumerate() {
        if count > 0 {
            s.weights.set_vertex(i, &pairs);
            total += count;
        }
    }
    total
}

/// Vertex i's swaps: how many, and its (bone, weight) pairs after them in the order
/// [`canonical_pairs`] gives (as the weights hold them, so that each swap starts from what
/// the previous one stored).
fn vertex_swaps(anim: &Animation, s: &Skinning, i: usize, k: usize) -> (usize, Vec<(usize, f64)>) {
    let (frames, nb) = (anim.num_frames(), s.num_bones);
    let rest = &anim.rest[i];
    // y[b·P + p] = T_bᵖ vᵢᴿ and the targets vᵢᵖ, once for all the candidates
    let y: Vec<Vector3<f64>> = (0..nb)
        .flat_map(|b| (0..frames).map(move |p| s.transform(p, b).apply(rest)))
        .collect();
    let target: Vec<Vector3<f64>> = (0..frames).map(|p| anim.position(p, i)).collect();
    let mut pairs: Vec<(usize, f64)> = s.weights.vertex(i).filter(|p| p.1 > 0.0).collect();
    let mut count = 0;
    while count < k {
        let Some(mut next) = best_swap(&y, &target, &pairs, nb, k) else {
            break;
        };
        canonical_pairs(&mut next);
        pairs = next;
        count += 1;
    }
    (count, pairs)
}

/// A swap: the vertex's error after it, the slot dropped (if any), the bone brought in and
/// its weight.
type Candidate = (f64, Option<usize>, usize, f64);

/// The vertex's improved (bone, weight) pairs, if a swap lowers its error; `y` holds each
/// bone's position of the vertex in each frame (bone-major), `target` the vertex's positions.
fn best_swap(
    y: &[Vector3<f64>],
    target: &[Vector3<f64>],
    pairs: &[(usize, f64)],
    bones: usize,
    k: usize,
) -> Option<Vec<(usize, f64)>> {
    let frames = target.len();
    let blend = |pairs: &[(usize, f64)], p: usize| -> Vector3<f64> {
        pairs.iter().map(|&(b, w)| w * y[b * frames + p]).sum()
    };
    let now: f64 = (0..frames)
        .map(|p| (blend(pairs, p) - target[p]).norm_squared())
        .sum();
    // which slot makes room: none while one is free, else each in turn
    let drops: Vec<Option<usize>> = if pairs.len() < k {
        vec![None]
    } else {
        (0..pairs.len()).map(Some).collect()
    };
    // the pairs left after dropping slot `drop`, renormalised
    let kept_after = |drop: Option<usize>| -> Vec<(usize, f64)> {
        let mut kept = pairs.to_vec();
        if let Some(d) = drop {
            kept.remove(d);
        }
        let total: f64 = kept.iter().map(|p| p.1).sum();
        kept.iter_mut().for_each(|p| p.1 /= total);
        kept
    };
    let mut best: Option<Candidate> = None;
    let mut a = vec![Vector3::zeros(); frames];
    for drop in drops {
        let kept = kept_after(drop);
        for (p, a) in a.iter_mut().enumerate() {
            *a = blend(&kept, p);
        }
        for b in (0..bones).filter(|b| pairs.iter().all(|p| p.0 != *b)) {
            let (mut ee, mut ed, mut dd) = (0.0, 0.0, 0.0);
            for ((a, v), yb) in a.iter().zip(target).zip(&y[b * frames..(b + 1) * frames]) {
                let e = v - a;
                let d = yb - a;
                ee += e.norm_squared();
                ed += e.dot(&d);
                dd += d.norm_squared();
            }
            // with nothing kept the new bone takes all the weight
            let t = if kept.is_empty() {
                1.0
            } else if dd > 0.0 {
                (ed / dd).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let err = ee - 2.0 * t * ed + t * t * dd;
            let better = match &best {
                Some(c) => err < c.0,
                None => true,
            };
            if better {
                best = Some((err, drop, b, t));
            }
        }
    }
    let (err, drop, b, t) = best?;
    if err >= now * (1.0 - 1e-9) {
        return None;
    }
    let mut out: Vec<(usize, f64)> = kept_after(drop)
        .iter()
        .map(|&(c, w)| (c, (1.0 - t) * w))
        .collect();
    out.push((b, t));
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::skinning::Weights;
    use crate::transform::BoneTransform;
    use nalgebra::Matrix3;

    /// Three bones translating apart; vertex 0 truly follows bone 2 alone but starts on
    /// bones 0 and 1 (K = 2): the swap moves it onto bone 2.
    #[test]
    fn a_vertex_on_the_wrong_bones_moves_to_the_right_one() {
        let frames = 4;
        let offsets = |p: usize| {
            [
                Vector3::new(p as f64, 0.0, 0.0),
                Vector3::new(0.0, p as f64, 0.0),
                Vector3::new(0.0, 0.0, p as f64),
            ]
        };
        let mut transforms = Vec::new();
        for p in 0..frames {
            for t in offsets(p) {
                transforms.push(BoneTransform::new(Matrix3::identity(), t));
            }
        }
        let rest = vec![Vector3::new(0.1, 0.2, 0.3), Vector3::new(-0.2, 0.0, 0.5)];
        // vertex 0 on bone 2, vertex 1 on bones 0 and 1 half and half
        let positions: Vec<[f32; 3]> = (0..frames)
            .flat_map(|p| {
                let o = offsets(p);
                let v0 = rest[0] + o[2];
                let v1 = rest[1] + 0.5 * (o[0] + o[1]);
                [v0, v1].map(|v| [v.x as f32, v.y as f32, v.z as f32])
            })
            .collect();
        let anim = Animation::new(
            rest,
            positions,
            Animation::single_clip("all", frames, 30.0),
            vec![],
        )
        .unwrap();
        let mut weights = Weights::zeros(2, 2);
        weights.set_vertex(0, &[(0, 0.7), (1, 0.3)]);
        weights.set_vertex(1, &[(0, 0.5), (1, 0.5)]);
        let mut s = Skinning {
            num_bones: 3,
            transforms,
            weights,
        };
        let before = crate::record::record(&anim, &s, crate::record::Phase::Lbfgs, 0).sq_error;
        assert!(swap_slots(&anim, &mut s) >= 1);
        let after = crate::record::record(&anim, &s, crate::record::Phase::Lbfgs, 0).sq_error;
        // vertex 0 ends on bone 2 alone (exact), vertex 1 was already exact
        assert!(after < before * 1e-6, "error {before} → {after}");
        assert!(s.weights.vertex(0).any(|(b, w)| b == 2 && w > 0.999));
        assert_eq!(
            s.weights.vertex(1).collect::<Vec<_>>(),
            vec![(0, 0.5), (1, 0.5)]
        );
    }
}
