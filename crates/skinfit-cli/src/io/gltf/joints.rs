//! The skeleton a fitted `Skinning` becomes in glTF: one joint per bone, placed at the bone's
//! rest-pose centroid, with a translation/rotation(/scale) track per frame.
//!
//! Joint b sits at c_b (weighted centroid of its vertices), so IBM_b = translate(−c_b) and the
//! joint's local matrix at frame p is L_bᵖ = T_bᵖ·translate(c_b); then L_bᵖ·IBM_b = T_bᵖ and the
//! glTF skin reproduces v' = Σ_b w_b T_bᵖ v. glTF joints are TRS, so an affine T_bᵖ = (M, t)
//! is written as translation T_bᵖ(c_b) and the closest R·S (rotation R, diagonal S) to M.
//!
//! With a [`Skeleton`] (`--skeleton`) the joints are a rig instead ([`SkeletonPose::rig`]):
//! joint b sits at its rest joint j_b, hangs from its parent's node with the constant local
//! translation j_b − j_π(b) and animates its local rotation R_π(b)ᵖᵀ R_bᵖ only; the root alone
//! has a translation track (T_rᵖ j_r). IBM_b = translate(−c_b), c_b the sum of the written
//! local translations from the root down (the rest pose as a viewer chains it).

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rayon::prelude::*;
use skinfit_core::transform::nearest_rotation;
use skinfit_core::{BoneTransform, Skeleton, Skinning};

/// ‖MᵀM − I‖_max below this for every transform (and det M > 0) means rigid bones.
const RIGID_TOLERANCE: f64 = 1e-5;
/// Alternations of the rotation / scale fit for affine bones.
const TRS_ITERATIONS: usize = 30;

/// One joint's animation: P samples of each track.
#[derive(Debug, Clone, PartialEq)]
pub struct JointTrack {
    /// `None` below the root of a rig: the translation is the node's constant rest one.
    pub translations: Option<Vec<[f32; 3]>>,
    /// Unit quaternions [x, y, z, w], sign-continuous along the frames.
    pub rotations: Vec<[f32; 4]>,
    /// Present for affine bones only.
    pub scales: Option<Vec<[f32; 3]>>,
}

/// The skeleton of one fitted group.
#[derive(Debug, Clone, PartialEq)]
pub struct SkeletonPose {
    /// c_b, the rest position of each joint (f32, as written: IBM_b = translate(−c_b)).
    pub centers: Vec<[f32; 3]>,
    /// The parent joint of each joint; `None`: it hangs from the skeleton's root node.
    pub parents: Vec<Option<usize>>,
    /// The node's rest translation (relative to its parent).
    pub rest_translations: Vec<[f32; 3]>,
    /// The node's rest rotation (relative to its parent); `None`: the identity.
    pub rest_rotations: Option<Vec<[f32; 4]>>,
    /// Each joint's world rest rotation (IBM_b = (bind rotation, c_b)⁻¹).
    pub bind_rotations: Vec<[f32; 4]>,
    /// One track per bone.
    pub tracks: Vec<JointTrack>,
}

impl SkeletonPose {
    /// Builds the skeleton of `fit` over the rest pose `rest`.
    pub fn new(rest: &[Vector3<f64>], fit: &Skinning) -> Self {
        let b_count = fit.num_bones;
        let (centers, covariances) = bone_moments(rest, fit);
        let rigid = fit.transforms.iter().all(is_rotation_transform);
        let frames = fit.num_frames();
        let tracks = (0..b_count)
            .into_par_iter()
            .map(|b| {
                let c = Vector3::new(
                    centers[b][0] as f64,
                    centers[b][1] as f64,
                    centers[b][2] as f64,
                );
                let mut translations = Vec::with_capacity(frames);
                let mut rotations = Vec::with_capacity(frames);
                let mut scales = Vec::with_capacity(if rigid { 0 } else { frames });
                let mut previous = None;
                for p in 0..frames {
                    let t = fit.transform(p, b);
                    let pos = t.apply(&c);
                    translations.push([pos.x as f32, pos.y as f32, pos.z as f32]);
                    let (r, s) = if rigid {
                        (closest_rotation(&t.m), Vector3::repeat(1.0))
                    } else {
                        closest_rotation_scale(&t.m, &covariances[b])
                    };
                    let q = continuing(&mut previous, UnitQuaternion::from_rotation_matrix(&r));
                    rotations.push(quaternion_f32(&q));
                    scales.push([s.x as f32, s.y as f32, s.z as f32]);
                }
                JointTrack {
                    translations: Some(translations),
                    rotations,
                    scales: (!rigid).then_some(scales),
                }
            })
            .collect();
        Self {
            rest_translations: centers.clone(),
            centers,
            parents: vec![None; b_count],
            rest_rotations: None,
            bind_rotations: vec![[0.0, 0.0, 0.0, 1.0]; b_count],
            tracks,
        }
    }

    /// The rig of a fit under the joint constraint of `sk` (rigid bones). Joint b's rest
    /// frame W_b = (B_b, j_b) turns its +Y axis toward its main child's joint (see
    /// `bone_axes`; a leaf continues its parent's direction), so that viewers which draw a
    /// bone along +Y (Blender) draw it from joint to child joint. With N_bᵖ = T_bᵖ ∘ W_b the animated node
    /// (N_bᵖ·IBM_b = T_bᵖ, IBM_b = W_b⁻¹), the local transform N_π(b)ᵖ⁻¹ N_bᵖ has the constant
    /// translation B_π(b)ᵀ(j_b − j_π(b)) and the rotation B_π(b)ᵀ R_π(b)ᵖᵀ R_bᵖ B_b; the root's
    /// is (R_rᵖ B_r, T_rᵖ j_r).
    pub fn rig(fit: &Skinning, sk: &Skeleton) -> Self {
        let nb = fit.num_bones;
        let frames = fit.num_frames();
        let f32s = |v: &Vector3<f64>| [v.x as f32, v.y as f32, v.z as f32];
        let axes = bone_axes(sk);
        let rest_translations: Vec<[f32; 3]> = (0..nb)
            .map(|b| match sk.parents[b] {
                Some(q) => f32s(&(axes[q].inverse() * (sk.joints[b] - sk.joints[q]))),
                None => f32s(&sk.joints[b]),
            })
            .collect();
        let rest_rotations: Vec<[f32; 4]> = (0..nb)
            .map(|b| match sk.parents[b] {
                Some(q) => quaternion_f32(&(axes[q].inverse() * axes[b])),
                None => quaternion_f32(&axes[b]),
            })
            .collect();
        // the world rest frames as a viewer chains the written (f32) rest TRS
        let mut world = vec![(UnitQuaternion::identity(), Vector3::zeros()); nb];
        for b in sk.order() {
            let t = Vector3::from(rest_translations[b].map(|x| x as f64));
            let r = quaternion_f64(&rest_rotations[b]);
            world[b] = match sk.parents[b] {
                Some(q) => (world[q].0 * r, world[q].1 + world[q].0 * t),
                None => (r, t),
            };
        }
        let tracks = (0..nb)
            .into_par_iter()
            .map(|b| {
                let mut previous = None;
                let mut rotations = Vec::with_capacity(frames);
                let mut translations = Vec::with_capacity(frames);
                let into = sk.parents[b].map_or(UnitQuaternion::identity(), |q| axes[q].inverse());
                for p in 0..frames {
                    let (q, t) = sk.local(fit, p, b);
                    translations.push(f32s(&t));
                    let turn = UnitQuaternion::from_rotation_matrix(&closest_rotation(&q));
                    let q = continuing(&mut previous, into * turn * axes[b]);
                    rotations.push(quaternion_f32(&q));
                }
                JointTrack {
                    translations: sk.parents[b].is_none().then_some(translations),
                    rotations,
                    scales: None,
                }
            })
            .collect();
        Self {
            centers: world.iter().map(|w| f32s(&w.1)).collect(),
            bind_rotations: world.iter().map(|w| quaternion_f32(&w.0)).collect(),
            parents: sk.parents.clone(),
            rest_translations,
            rest_rotations: Some(rest_rotations),
            tracks,
        }
    }

    /// IBM_b = W_b⁻¹, W_b = (bind rotation, centre): column-major 4×4.
    pub fn inverse_bind(&self, b: usize) -> [f32; 16] {
        let r = quaternion_f64(&self.bind_rotations[b]).inverse();
        let c = Vector3::from(self.centers[b].map(|x| x as f64));
        let m = r.to_rotation_matrix();
        let t = -(m * c);
        let m = m.matrix();
        [
            m[(0, 0)] as f32,
            m[(1, 0)] as f32,
            m[(2, 0)] as f32,
            0.,
            m[(0, 1)] as f32,
            m[(1, 1)] as f32,
            m[(2, 1)] as f32,
            0.,
            m[(0, 2)] as f32,
            m[(1, 2)] as f32,
            m[(2, 2)] as f32,
            0.,
            t.x as f32,
            t.y as f32,
            t.z as f32,
            1.,
        ]
    }
}

/// B_b, the rest orientation of each joint of a rig: +Y toward its main child's joint (the
/// child heading the most bones, ties: the lower index — a spine rather than a limb), or for a
/// leaf along its parent's joint → its own; the identity where neither exists. A bone drawn
/// along +Y (Blender) then ends on one child's joint, which can be connected to it; a bone
/// has one tail, so its other children cannot.
fn bone_axes(sk: &Skeleton) -> Vec<UnitQuaternion<f64>> {
    let children = sk.children();
    let mut size = vec![1usize; sk.num_bones()];
    for &b in sk.order().iter().rev() {
        if let Some(q) = sk.parents[b] {
            size[q] += size[b];
        }
    }
    (0..sk.num_bones())
        .map(|b| {
            let j = sk.joints[b];
            let main = children[b]
                .iter()
                .copied()
                .max_by(|&x, &y| size[x].cmp(&size[y]).then(y.cmp(&x)));
            let toward = match main {
                None => sk.parents[b].map(|q| j - sk.joints[q]),
                Some(c) => Some(sk.joints[c] - j),
            };
            toward
                .filter(|d| d.norm() > 0.0)
                .map_or(UnitQuaternion::identity(), |d| {
                    UnitQuaternion::rotation_between(&Vector3::y(), &d).unwrap_or_else(|| {
                        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
                    })
                })
        })
        .collect()
}

/// Per bone: the weighted centroid c_b = Σᵢ w_ib vᵢ / Σᵢ w_ib (rounded to f32) and the
/// weighted covariance C_b = Σᵢ w_ib (vᵢ − c_b)(vᵢ − c_b)ᵀ. A bone without vertices sits at
/// the centroid of the whole rest pose. Summed sequentially in vertex order (deterministic).
fn bone_moments(rest: &[Vector3<f64>], fit: &Skinning) -> (Vec<[f32; 3]>, Vec<Matrix3<f64>>) {
    let b_count = fit.num_bones;
    let mut mass = vec![0.0; b_count];
    let mut first = vec![Vector3::zeros(); b_count];
    for (i, v) in rest.iter().enumerate() {
        for (b, w) in fit.weights.vertex(i) {
            if w > 0.0 {
                mass[b] += w;
                first[b] += w * v;
            }
        }
    }
    let mean = rest.iter().fold(Vector3::zeros(), |a, v| a + v) / rest.len().max(1) as f64;
    let centers: Vec<[f32; 3]> = (0..b_count)
        .map(|b| {
            let c = if mass[b] > 0.0 {
                first[b] / mass[b]
            } else {
                mean
            };
            [c.x as f32, c.y as f32, c.z as f32]
        })
        .collect();
    let mut cov = vec![Matrix3::zeros(); b_count];
    for (i, v) in rest.iter().enumerate() {
        for (b, w) in fit.weights.vertex(i) {
            if w > 0.0 {
                let c = &centers[b];
                let d = v - Vector3::new(c[0] as f64, c[1] as f64, c[2] as f64);
                cov[b] += w * d * d.transpose();
            }
        }
    }
    (centers, cov)
}

/// Whether T's linear part is a rotation (within `RIGID_TOLERANCE`).
fn is_rotation_transform(t: &BoneTransform) -> bool {
    let e = t.m.transpose() * t.m - Matrix3::identity();
    e.amax() < RIGID_TOLERANCE && t.m.determinant() > 0.0
}

/// The rotation closest to `m` in Frobenius norm ([`nearest_rotation`]).
fn closest_rotation(m: &Matrix3<f64>) -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(nearest_rotation(m))
}

/// The R·diag(s) closest to M on the bone's vertices: minimises
/// Σᵢ wᵢ ‖(M − R S) dᵢ‖² = tr((M − RS) C (M − RS)ᵀ), C = the bone's covariance, by
/// alternating R = closest rotation to M·C·S and sⱼ = (C aⱼ)ⱼ / Cⱼⱼ with aⱼ the j-th row of
/// A = RᵀM, from R = closest rotation to M. C gets a small ridge so a flat bone still has
/// a well-defined scale on every axis.
pub fn closest_rotation_scale(
    m: &Matrix3<f64>,
    cov: &Matrix3<f64>,
) -> (Rotation3<f64>, Vector3<f64>) {
    let ridge = (cov.trace() / 3.0).max(f64::MIN_POSITIVE) * 1e-3;
    let c = if cov.trace() > 0.0 {
        cov + Matrix3::identity() * ridge
    } else {
        Matrix3::identity()
    };
    let mut r = closest_rotation(m);
    let mut s = Vector3::zeros();
    for _ in 0..TRS_ITERATIONS {
        let a = r.matrix().transpose() * m;
        for j in 0..3 {
            let row = a.row(j).transpose();
            s[j] = (c * row)[j] / c[(j, j)];
        }
        r = closest_rotation(&(m * c * Matrix3::from_diagonal(&s)));
    }
    let a = r.matrix().transpose() * m;
    for j in 0..3 {
        let row = a.row(j).transpose();
        s[j] = (c * row)[j] / c[(j, j)];
    }
    (r, s)
}

/// [x, y, z, w] in f32, renormalised after rounding.
fn quaternion_f32(q: &UnitQuaternion<f64>) -> [f32; 4] {
    let c = q.coords;
    let mut out = [c.x as f32, c.y as f32, c.z as f32, c.w as f32];
    let n = out
        .iter()
        .map(|&x| (x as f64) * (x as f64))
        .sum::<f64>()
        .sqrt();
    for x in &mut out {
        *x = (*x as f64 / n) as f32;
    }
    out
}

/// The unit quaternion of [x, y, z, w] as written (normalised in f64).
fn quaternion_f64(q: &[f32; 4]) -> UnitQuaternion<f64> {
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
        q[3] as f64,
        q[0] as f64,
        q[1] as f64,
        q[2] as f64,
    ))
}

/// `q` or −q (the same rotation), whichever is nearer `previous`, the track's last sample,
/// which it then becomes: a track without sign flips, which would play as a full turn.
fn continuing(
    previous: &mut Option<UnitQuaternion<f64>>,
    q: UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    let q = match previous {
        Some(prev) if prev.coords.dot(&q.coords) < 0.0 => {
            UnitQuaternion::new_unchecked(-q.into_inner())
        }
        _ => q,
    };
    *previous = Some(q);
    q
}

#[cfg(test)]
mod tests {
    use super::*;
    use skinfit_core::Weights;

    fn rot(axis: [f64; 3], angle: f64) -> Matrix3<f64> {
        *Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(Vector3::from(axis)), angle)
            .matrix()
    }

    /// Σ_i w_i ‖(M − RS) d_i‖² over points `d` with unit weights.
    fn trs_error(
        m: &Matrix3<f64>,
        r: &Rotation3<f64>,
        s: &Vector3<f64>,
        d: &[Vector3<f64>],
    ) -> f64 {
        let e = m - r.matrix() * Matrix3::from_diagonal(s);
        d.iter().map(|x| (e * x).norm_squared()).sum()
    }

    #[test]
    fn rotation_times_diagonal_scale_is_recovered() {
        let r0 = rot([0.3, -1.0, 0.5], 2.1);
        let s0 = Vector3::new(1.5, 0.7, 2.0);
        let m = r0 * Matrix3::from_diagonal(&s0);
        let cov = Matrix3::from_diagonal(&Vector3::new(2.0, 1.0, 0.5));
        let (r, s) = closest_rotation_scale(&m, &cov);
        assert!((r.matrix() - r0).amax() < 1e-9, "{r:?}");
        assert!((s - s0).amax() < 1e-9, "{s:?}");
    }

    #[test]
    fn sheared_matrix_gets_a_better_fit_than_the_polar_rotation_alone() {
        let m =
            rot([1.0, 0.2, 0.0], 0.8) * Matrix3::new(1.2, 0.3, 0.0, 0.0, 0.9, 0.1, 0.0, 0.0, 1.1);
        let d: Vec<Vector3<f64>> = (0..20)
            .map(|k| {
                let t = k as f64;
                Vector3::new(t.sin() * 2.0, (t * 0.7).cos(), (t * 1.3).sin() * 0.5)
            })
            .collect();
        let cov = d
            .iter()
            .fold(Matrix3::zeros(), |a, x| a + x * x.transpose());
        let (r, s) = closest_rotation_scale(&m, &cov);
        let polar = closest_rotation(&m);
        let polar_s =
            Vector3::from_iterator((0..3).map(|j| (polar.matrix().transpose() * m)[(j, j)]));
        let best = trs_error(&m, &r, &s, &d);
        assert!(best < trs_error(&m, &polar, &polar_s, &d), "{best}");
        // A local optimum: nudging the scale does not help.
        for j in 0..3 {
            for delta in [-1e-4, 1e-4] {
                let mut s2 = s;
                s2[j] += delta;
                assert!(trs_error(&m, &r, &s2, &d) >= best - 1e-12);
            }
        }
    }

    #[test]
    fn rigid_pose_reproduces_the_transforms_and_keeps_quaternions_continuous() {
        let rest: Vec<Vector3<f64>> = (0..6)
            .map(|i| Vector3::new(i as f64, (i % 2) as f64, 0.5 * i as f64))
            .collect();
        let mut weights = Weights::zeros(6, 2);
        for i in 0..6 {
            let w = i as f64 / 5.0;
            weights.set_vertex(i, &[(0, 1.0 - w), (1, w)]);
        }
        // Bone 1 turns through more than a half turn, where a naive quaternion flips sign.
        let transforms: Vec<BoneTransform> = (0..12)
            .flat_map(|p| {
                let a = p as f64 * 0.4;
                [
                    BoneTransform::new(rot([0.0, 0.0, 1.0], 0.1 * a), Vector3::new(a, 0.0, 0.0)),
                    BoneTransform::new(rot([0.0, 1.0, 0.0], a), Vector3::new(0.0, 1.0, -a)),
                ]
            })
            .collect();
        let fit = Skinning {
            num_bones: 2,
            transforms,
            weights,
        };
        let pose = SkeletonPose::new(&rest, &fit);
        for (b, track) in pose.tracks.iter().enumerate() {
            assert!(track.scales.is_none());
            let c = Vector3::from_iterator(pose.centers[b].iter().map(|&x| x as f64));
            for p in 0..12 {
                let uq = quaternion_f64(&track.rotations[p]);
                let t = track.translations.as_ref().unwrap()[p];
                let t = Vector3::from_iterator(t.iter().map(|&x| x as f64));
                // L·IBM applied to a rest point x: R (x − c) + t must equal T(x).
                let x = Vector3::new(0.3, -2.0, 1.0);
                let want = fit.transform(p, b).apply(&x);
                let got = uq * (x - c) + t;
                assert!(
                    (want - got).norm() < 1e-5,
                    "bone {b} frame {p}: {got} vs {want}"
                );
                if p > 0 {
                    let prev = track.rotations[p - 1];
                    let dot: f32 = (0..4).map(|k| prev[k] * track.rotations[p][k]).sum();
                    assert!(dot > 0.0, "bone {b} frame {p}: sign flip");
                }
            }
        }
        // Centroid of bone 1 = Σ w v / Σ w.
        let (mut num, mut den) = (Vector3::zeros(), 0.0);
        for (i, v) in rest.iter().enumerate() {
            num += (i as f64 / 5.0) * v;
            den += i as f64 / 5.0;
        }
        let c1 = num / den;
        assert!(
            (Vector3::from_iterator(pose.centers[1].iter().map(|&x| x as f64)) - c1).norm() < 1e-6
        );
    }
}
