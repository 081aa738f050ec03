//! The rest-pose moments of a model's weights, which the reduced bone update
//! ([`crate::reduced::update_rigid`]) and the relocation's redundancy test
//! ([`crate::relocation`]) both work from.

use crate::animation::Animation;
use crate::skinning::Skinning;
use crate::transform::BoneTransform;
use nalgebra::{Matrix3x4, Matrix4, Vector3};

/// The coordinates of the moments (see [`crate::reduced`]): o the rest centroid, ãᵢ = [vᵢᴿ − o; 1] and
/// S_bc = Σᵢ w_ib w_ic ãᵢãᵢᵀ, dense B × B, summed vertex by vertex (deterministic).
pub(crate) struct RestMoments {
    /// o.
    pub origin: Vector3<f64>,
    /// S_bc at b·B + c.
    pub pair: Vec<Matrix4<f64>>,
}

impl RestMoments {
    pub fn new(anim: &Animation, s: &Skinning) -> Self {
        let nb = s.num_bones;
        let origin = anim.rest.iter().sum::<Vector3<f64>>() / anim.num_vertices() as f64;
        let mut moments = Self {
            origin,
            pair: vec![Matrix4::zeros(); nb * nb],
        };
        for i in 0..anim.num_vertices() {
            let ai = moments.rest(anim, i);
            let outer = Matrix4::from_fn(|k, l| ai[k] * ai[l]);
            for (b, wb) in s.weights.vertex(i).filter(|x| x.1 > 0.0) {
                for (c, wc) in s.weights.vertex(i).filter(|x| x.1 > 0.0) {
                    moments.pair[b * nb + c] += (wb * wc) * outer;
                }
            }
        }
        moments
    }

    /// ãᵢ.
    pub fn rest(&self, anim: &Animation, i: usize) -> [f64; 4] {
        let x = anim.rest[i] - self.origin;
        [x.x, x.y, x.z, 1.0]
    }

    /// A bone in these coordinates: T = [M | t + M o] (3 × 4), so that T ãᵢ = M vᵢᴿ + t.
    pub fn augmented(&self, x: &BoneTransform) -> Matrix3x4<f64> {
        let mut m = Matrix3x4::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&x.m);
        m.set_column(3, &(x.t + x.m * self.origin));
        m
    }
}
