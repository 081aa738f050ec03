//! What a reader hands to the fit and the writer: the animated meshes of one input file, each
//! as a core `Animation`, plus the document they came from.

use crate::io::gltf::doc::GltfFile;
use nalgebra::{Matrix4, Vector3};
use skinfit_core::{Animation, Skinning};

/// One primitive's share of a group's vertices: vertices `offset .. offset + count` of the
/// group's animation are this primitive's vertices, in accessor order.
#[derive(Debug, Clone, PartialEq)]
pub struct MeshPart {
    /// The node that instanced the mesh.
    pub node: usize,
    pub mesh: usize,
    pub primitive: usize,
    pub offset: usize,
    pub count: usize,
}

/// The space a group was fitted in, and so where its new skeleton hangs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SkeletonParent {
    /// The local space of this node (a morph-animated mesh's node): the node becomes the
    /// skeleton root and keeps its own transform, parents and animation.
    Node(usize),
    /// World space (skinned input, or meshes merged onto one skeleton): a new root node at
    /// the scene root, without a transform.
    World,
}

/// The model's own skeleton, for `--init given-bones` / `given-weights`.
#[derive(Debug, Clone)]
pub struct Rig {
    /// Per frame: each joint's skinning matrix (global joint transform × inverse bind matrix,
    /// so that rest → frame), and the model's own weights, in the group's vertex order.
    pub skinning: Skinning,
    /// The node of each bone.
    pub joints: Vec<usize>,
    /// What `--keep-skeleton` needs besides (empty for merged meshes).
    pub detail: SkinDetail,
}

/// A skin's bind frames and which vertices its mesh's morph targets move.
#[derive(Debug, Clone, Default)]
pub struct SkinDetail {
    /// Each joint's inverse bind matrix.
    pub inverse_bind: Vec<Matrix4<f64>>,
    /// Per vertex, in the group's order: a morph target's POSITION moves it.
    pub morphed: Vec<bool>,
    /// Per vertex: its skin weights were all zero.
    pub weightless: Vec<bool>,
    /// M, when the stored mesh is not the rest pose: the rest pose is M × the stored
    /// positions (the skinning matrix all joints share at rest) and the rig's transforms map
    /// the rest pose (S_j M⁻¹).
    pub rest_map: Option<Matrix4<f64>>,
}

/// A set of animated primitives fitted together onto one skeleton.
#[derive(Debug, Clone)]
pub struct AnimatedGroup {
    /// For messages and the skeleton's node names.
    pub name: String,
    /// Rest pose and frames in the fit space (see `parent`).
    pub animation: Animation,
    /// Where the vertices came from, in vertex order.
    pub parts: Vec<MeshPart>,
    pub parent: SkeletonParent,
    /// Fit space → world, per frame (identity for `SkeletonParent::World`).
    pub to_world: Vec<Matrix4<f64>>,
    /// The input's own skin, when it had one.
    pub rig: Option<Rig>,
}

impl AnimatedGroup {
    /// World-space positions of frame p (what a viewer shows).
    pub fn world_frame(&self, p: usize) -> Vec<[f32; 3]> {
        let m = &self.to_world[p];
        self.animation
            .frame(p)
            .iter()
            .map(|v| world_point(m, &Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64)))
            .collect()
    }

    /// Frame p as `s` deforms the rest pose, in the fit space, into `fit`.
    pub fn deform(&self, s: &Skinning, p: usize, fit: &mut Vec<Vector3<f64>>) {
        let rest = &self.animation.rest;
        fit.resize(rest.len(), Vector3::zeros());
        s.deform_frame(p, rest, fit);
    }

    /// `fit`, fit-space positions of frame p (as [`Self::deform`] leaves them), in world
    /// space: what a viewer shows.
    pub fn world_points<'a>(
        &'a self,
        p: usize,
        fit: &'a [Vector3<f64>],
    ) -> impl Iterator<Item = [f32; 3]> + 'a {
        let m = &self.to_world[p];
        fit.iter().map(move |v| world_point(m, v))
    }
}

/// `v` mapped by `m` (fit space → world), as f32.
fn world_point(m: &Matrix4<f64>, v: &Vector3<f64>) -> [f32; 3] {
    let w = m * v.push(1.0);
    [w.x as f32, w.y as f32, w.z as f32]
}

/// The sampling of one input clip: every group's animation has the same clips in the same
/// order, `Animation::clips[c]` matching `Source::clips[c]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ClipSampling {
    pub name: String,
    /// The glTF animation it came from (None for point caches).
    pub animation: Option<usize>,
    /// Sample times in seconds.
    pub times: Vec<f64>,
}

/// Everything read from one input.
#[derive(Debug, Clone)]
pub struct Source {
    /// The document to write back into (for point caches: one built from the rest mesh).
    pub doc: GltfFile,
    /// Animated groups in scene order.
    pub groups: Vec<AnimatedGroup>,
    pub clips: Vec<ClipSampling>,
}

impl Source {
    /// World-space positions of every group, frame-major, groups concatenated in each frame:
    /// the layout of `skinfit bake` and of three.js reference caches.
    pub fn world_frames(&self) -> Vec<[f32; 3]> {
        (0..self.num_frames())
            .flat_map(|p| self.world_frame(p))
            .collect()
    }

    /// Frame p of every group in world space, groups concatenated.
    pub fn world_frame(&self, p: usize) -> Vec<[f32; 3]> {
        self.groups.iter().flat_map(|g| g.world_frame(p)).collect()
    }

    /// Frames of all clips together.
    pub fn num_frames(&self) -> usize {
        self.clips.iter().map(|c| c.times.len()).sum()
    }

    /// Total vertices over all groups.
    pub fn num_vertices(&self) -> usize {
        self.groups.iter().map(|g| g.animation.num_vertices()).sum()
    }
}
