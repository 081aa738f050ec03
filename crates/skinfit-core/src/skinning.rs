//! The output of the solvers: bone transforms per frame and sparse vertex weights.

use crate::transform::BoneTransform;
use nalgebra::Vector3;

/// The most influences (K) a vertex may have: what glTF's two JOINTS/WEIGHTS sets hold, and
/// the fixed size of the solvers' per-vertex scratch arrays.
pub const MAX_INFLUENCES: usize = 8;

/// Sparse weights: each vertex has exactly `max_influences` slots (bone, weight); unused
/// slots hold weight 0 and bone 0. Non-zero slots come first, in decreasing weight.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// K, the slots per vertex.
    pub max_influences: usize,
    /// N·K bone indices, vertex i at `bones[i*K .. (i+1)*K]`.
    pub bones: Vec<u32>,
    /// N·K weights, w ≥ 0, Σ = 1 per vertex.
    pub values: Vec<f64>,
}

impl Weights {
    /// All-zero weights for `n` vertices and `k` slots.
    pub fn zeros(n: usize, k: usize) -> Self {
        Self {
            max_influences: k,
            bones: vec![0; n * k],
            values: vec![0.0; n * k],
        }
    }

    /// One-hot weights: vertex i fully on bone `labels[i]`.
    pub fn one_hot(labels: &[u32], k: usize) -> Self {
        let mut w = Self::zeros(labels.len(), k);
        for (i, &b) in labels.iter().enumerate() {
            w.bones[i * k] = b;
            w.values[i * k] = 1.0;
        }
        w
    }

    /// N, the number of vertices.
    pub fn num_vertices(&self) -> usize {
        self.bones.len() / self.max_influences
    }

    /// The (bone, weight) slots of vertex i.
    pub fn vertex(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        let k = self.max_influences;
        self.bones[i * k..(i + 1) * k]
            .iter()
            .zip(&self.values[i * k..(i + 1) * k])
            .map(|(&b, &w)| (b as usize, w))
    }

    /// Sets vertex i from (bone, weight) pairs: drops zeros, sorts by decreasing weight
    /// (ties by bone), and pads with (0, 0). Panics if more than K pairs are non-zero.
    pub fn set_vertex(&mut self, i: usize, pairs: &[(usize, f64)]) {
        let k = self.max_influences;
        let mut nz = pairs.to_vec();
        canonical_pairs(&mut nz);
        assert!(
            nz.len() <= k,
            "vertex {i}: {} non-zero weights for {k} slots",
            nz.len()
        );
        for s in 0..k {
            let (b, w) = nz.get(s).copied().unwrap_or((0, 0.0));
            self.bones[i * k + s] = b as u32;
            self.values[i * k + s] = w;
        }
    }
}

/// Scales (bone, weight) pairs to sum 1; `false` (pairs untouched) when their sum is not
/// positive, for the caller to decide where such a vertex goes.
pub fn normalise(pairs: &mut [(usize, f64)]) -> bool {
    let sum: f64 = pairs.iter().map(|p| p.1).sum();
    if sum > 0.0 {
        pairs.iter_mut().for_each(|p| p.1 /= sum);
    }
    sum > 0.0
}

/// (bone, weight) pairs as [`Weights::set_vertex`] stores them: zero weights dropped, in
/// [`canonical_order`].
pub fn canonical_pairs(pairs: &mut Vec<(usize, f64)>) {
    pairs.retain(|&(_, w)| w > 0.0);
    pairs.sort_by(canonical_order);
}

/// The canonical order of a vertex's (bone, weight) pairs: by decreasing weight, ties by
/// lower bone first.
pub fn canonical_order<B: Ord>(a: &(B, f64), b: &(B, f64)) -> std::cmp::Ordering {
    b.1.total_cmp(&a.1).then(a.0.cmp(&b.0))
}

/// An LBS model: B bones with a transform T_bᵖ (rest → frame p) for each of P frames, and
/// sparse weights over N vertices.
#[derive(Debug, Clone, PartialEq)]
pub struct Skinning {
    /// B, the number of bones.
    pub num_bones: usize,
    /// P·B transforms, T_bᵖ at `transforms[p*B + b]`.
    pub transforms: Vec<BoneTransform>,
    pub weights: Weights,
}

impl Skinning {
    /// Checks that this is a well-formed model of `vertices` vertices over `frames` frames:
    /// B ≥ 1, P·B transforms, all finite; N·K weight slots with 1 ≤ K ≤ [`MAX_INFLUENCES`],
    /// bones below B, weights finite and ≥ 0. A writer that calls this can trust the model.
    pub fn validate(&self, vertices: usize, frames: usize) -> Result<(), String> {
        let (b, w) = (self.num_bones, &self.weights);
        let k = w.max_influences;
        if b == 0 || self.transforms.len() != b * frames {
            return Err(format!(
                "{} transforms for {b} bones × {frames} frames",
                self.transforms.len()
            ));
        }
        if !(1..=MAX_INFLUENCES).contains(&k) {
            return Err(format!(
                "{k} influences per vertex, not in 1..={MAX_INFLUENCES}"
            ));
        }
        if w.bones.len() != vertices * k || w.values.len() != vertices * k {
            return Err("weights for another mesh".into());
        }
        if let Some(i) = w.bones.iter().position(|&j| j as usize >= b) {
            return Err(format!("vertex {} uses bone {} of {b}", i / k, w.bones[i]));
        }
        let finite = |t: &BoneTransform| t.m.iter().chain(t.t.iter()).all(|x| x.is_finite());
        if !self.transforms.iter().all(finite)
            || !w.values.iter().all(|x| x.is_finite() && *x >= 0.0)
        {
            return Err("non-finite transforms or weights".into());
        }
        Ok(())
    }

    /// P, the number of frames.
    pub fn num_frames(&self) -> usize {
        self.transforms.len() / self.num_bones.max(1)
    }

    /// T_bᵖ.
    #[inline]
    pub fn transform(&self, p: usize, b: usize) -> &BoneTransform {
        &self.transforms[p * self.num_bones + b]
    }

    /// The B transforms of frame p.
    pub fn frame_transforms(&self, p: usize) -> &[BoneTransform] {
        &self.transforms[p * self.num_bones..(p + 1) * self.num_bones]
    }

    /// v'ᵢᵖ = Σ_b w_ib T_bᵖ vᵢᴿ for one vertex.
    #[inline]
    pub fn deform_vertex(&self, p: usize, i: usize, rest: &Vector3<f64>) -> Vector3<f64> {
        let frame = self.frame_transforms(p);
        let mut out = Vector3::zeros();
        for (b, w) in self.weights.vertex(i) {
            if w != 0.0 {
                out += w * frame[b].apply(rest);
            }
        }
        out
    }

    /// All N positions of frame p, written into `out`.
    pub fn deform_frame(&self, p: usize, rest: &[Vector3<f64>], out: &mut [Vector3<f64>]) {
        for (i, (r, o)) in rest.iter().zip(out.iter_mut()).enumerate() {
            *o = self.deform_vertex(p, i, r);
        }
    }

    /// Every frame, frame-major, as f32 (the same layout as `Animation::frames`).
    pub fn deform_all(&self, rest: &[Vector3<f64>]) -> Vec<[f32; 3]> {
        use rayon::prelude::*;
        let n = rest.len();
        let mut out = vec![[0f32; 3]; n * self.num_frames()];
        out.par_chunks_mut(n).enumerate().for_each(|(p, frame)| {
            for (i, o) in frame.iter_mut().enumerate() {
                let v = self.deform_vertex(p, i, &rest[i]);
                *o = [v.x as f32, v.y as f32, v.z as f32];
            }
        });
        out
    }
}
