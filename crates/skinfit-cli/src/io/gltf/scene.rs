//! The node hierarchy of a glTF document and its pose at a time: local TRS (or matrix),
//! morph weights, and world matrices (world = parent world × local, M = T·R·S).

use crate::error::{Error, Result};
use crate::io::gltf::anim::{Clip, Property};
use crate::io::gltf::json::Root;
use nalgebra::Matrix4;
use std::path::Path;

/// Parents and traversal orders of the nodes (checked: one parent at most, no cycles).
#[derive(Debug, Clone)]
pub struct Hierarchy {
    pub parent: Vec<Option<usize>>,
    /// Every node, parents before children.
    pub topo: Vec<usize>,
    /// The default scene's nodes in depth-first pre-order, children in order (three.js's
    /// `traverse` order, so the order of meshes in its caches).
    pub scene_order: Vec<usize>,
}

impl Hierarchy {
    pub fn new(root: &Root, path: &Path) -> Result<Self> {
        let n = root.nodes.len();
        let mut parent = vec![None; n];
        for (p, node) in root.nodes.iter().enumerate() {
            for &c in &node.children {
                if c >= n {
                    return Err(Error::input(
                        path,
                        format!("node {p}: child {c} does not exist"),
                    ));
                }
                if let Some(q) = parent[c] {
                    return Err(Error::input(
                        path,
                        format!("node {c} has two parents ({q} and {p})"),
                    ));
                }
                parent[c] = Some(p);
            }
        }
        let preorder = |starts: &[usize]| {
            let mut out = Vec::new();
            let mut stack: Vec<usize> = starts.iter().rev().copied().collect();
            while let Some(v) = stack.pop() {
                out.push(v);
                stack.extend(root.nodes[v].children.iter().rev());
            }
            out
        };
        let roots: Vec<usize> = (0..n).filter(|&i| parent[i].is_none()).collect();
        let topo = preorder(&roots);
        if topo.len() != n {
            return Err(Error::input(path, "the node hierarchy has a cycle"));
        }
        if root.scenes.is_empty() {
            return Err(Error::input(path, "the document has no scene"));
        }
        let si = root.scene.unwrap_or(0);
        let scene = root
            .scenes
            .get(si)
            .ok_or_else(|| Error::input(path, format!("default scene {si} does not exist")))?;
        for &s in &scene.nodes {
            if s >= n || parent[s].is_some() {
                return Err(Error::input(
                    path,
                    format!("scene {si}: node {s} does not exist or is not a root"),
                ));
            }
        }
        Ok(Self {
            parent,
            topo,
            scene_order: preorder(&scene.nodes),
        })
    }

    /// Whether `node` is `anc` or below it.
    pub fn is_under(&self, mut node: usize, anc: usize) -> bool {
        loop {
            if node == anc {
                return true;
            }
            match self.parent[node] {
                Some(p) => node = p,
                None => return false,
            }
        }
    }
}

/// Every node's local transform and morph weights at one time.
#[derive(Debug, Clone)]
pub struct Pose {
    pub translation: Vec<[f64; 3]>,
    pub rotation: Vec<[f64; 4]>,
    pub scale: Vec<[f64; 3]>,
    /// Nodes given by `matrix` (never animated).
    pub matrix: Vec<Option<Matrix4<f64>>>,
    /// Morph weights of the node's mesh (empty without targets).
    pub weights: Vec<Vec<f64>>,
}

impl Pose {
    /// The document's own pose. `targets_of(node)`: morph targets of the node's mesh.
    /// Default weights: node.weights, else mesh.weights, else zeros.
    pub fn rest(
        root: &Root,
        path: &Path,
        targets_of: impl Fn(usize) -> Option<usize>,
    ) -> Result<Self> {
        let n = root.nodes.len();
        let mut pose = Pose {
            translation: Vec::with_capacity(n),
            rotation: Vec::with_capacity(n),
            scale: Vec::with_capacity(n),
            matrix: Vec::with_capacity(n),
            weights: Vec::with_capacity(n),
        };
        for (i, node) in root.nodes.iter().enumerate() {
            pose.translation.push(node.translation.unwrap_or([0.0; 3]));
            pose.rotation
                .push(node.rotation.unwrap_or([0.0, 0.0, 0.0, 1.0]));
            pose.scale.push(node.scale.unwrap_or([1.0; 3]));
            pose.matrix
                .push(node.matrix.map(|m| Matrix4::from_column_slice(&m)));
            let k = targets_of(i).unwrap_or(0);
            let mesh_w = node
                .mesh
                .and_then(|m| root.meshes.get(m))
                .and_then(|m| m.weights.clone());
            let w = node
                .weights
                .clone()
                .or(mesh_w)
                .unwrap_or_else(|| vec![0.0; k]);
            if w.len() != k {
                return Err(Error::input(
                    path,
                    format!(
                        "node {i}: {} default morph weights for {k} targets",
                        w.len()
                    ),
                ));
            }
            pose.weights.push(w);
        }
        let all_finite = pose
            .translation
            .iter()
            .flatten()
            .chain(pose.rotation.iter().flatten())
            .chain(pose.scale.iter().flatten())
            .chain(pose.weights.iter().flatten())
            .chain(pose.matrix.iter().flatten().flat_map(|m| m.iter()))
            .all(|v| v.is_finite());
        if !all_finite {
            return Err(Error::input(
                path,
                "a node transform or weight is not finite",
            ));
        }
        Ok(pose)
    }

    /// Overwrites the properties `clip` animates with their values at time t.
    pub fn apply(&mut self, clip: &Clip, t: f64) {
        for tr in &clip.tracks {
            let n = tr.node;
            match tr.property {
                Property::Translation => tr.sample(t, &mut self.translation[n]),
                Property::Rotation => tr.sample(t, &mut self.rotation[n]),
                Property::Scale => tr.sample(t, &mut self.scale[n]),
                Property::Weights => tr.sample(t, &mut self.weights[n]),
            }
        }
    }

    /// The local matrix of node i: its matrix, or T·R·S (three.js's `Matrix4.compose`, which
    /// assumes a unit quaternion).
    pub fn local(&self, i: usize) -> Matrix4<f64> {
        if let Some(m) = self.matrix[i] {
            return m;
        }
        let [x, y, z, w] = self.rotation[i];
        let [sx, sy, sz] = self.scale[i];
        let [tx, ty, tz] = self.translation[i];
        let (x2, y2, z2) = (x + x, y + y, z + z);
        let (xx, xy, xz) = (x * x2, x * y2, x * z2);
        let (yy, yz, zz) = (y * y2, y * z2, z * z2);
        let (wx, wy, wz) = (w * x2, w * y2, w * z2);
        Matrix4::new(
            (1.0 - (yy + zz)) * sx,
            (xy - wz) * sy,
            (xz + wy) * sz,
            tx,
            (xy + wz) * sx,
            (1.0 - (xx + zz)) * sy,
            (yz - wx) * sz,
            ty,
            (xz - wy) * sx,
            (yz + wx) * sy,
            (1.0 - (xx + yy)) * sz,
            tz,
            0.0,
            0.0,
            0.0,
            1.0,
        )
    }

    /// World matrices of every node.
    pub fn world(&self, h: &Hierarchy) -> Vec<Matrix4<f64>> {
        let mut out = vec![Matrix4::identity(); h.parent.len()];
        for &i in &h.topo {
            let local = self.local(i);
            out[i] = match h.parent[i] {
                Some(p) => out[p] * local,
                None => local,
            };
        }
        out
    }
}
