//! Writes a `Source` and its fitted skinnings as a skinned glTF (.glb or .gltf).
//!
//! The input document is edited in place, so whatever is not converted stays as it was
//! (materials, textures, UVs, normals, other nodes and animations, extensions, extras):
//! - each converted primitive loses its morph targets and gets the rest pose as POSITION
//!   plus JOINTS_0/WEIGHTS_0 (and JOINTS_1/WEIGHTS_1 past 4 influences);
//! - each group gets a skin whose B joints hang under one skeleton root (the mesh's node, or
//!   a new node at the scene root for world-space fits, see [`SkeletonParent`]); the skinned
//!   mesh moves to a new node at the scene root;
//! - every clip gets a translation + rotation (+ scale for affine bones) channel per joint,
//!   replacing the morph weights channels (and, for skinned input, the old skeleton).
//!
//! The joint math is in [`crate::io::gltf::joints`], the clean-up and packing in
//! [`crate::io::gltf::pack`].

use crate::error::{Error, Result};
use crate::io::gltf::accessor::Accessors;
use crate::io::gltf::compressed::{EXT_MESHOPT, KHR_DRACO};
use crate::io::gltf::joints::{JointTrack, SkeletonPose};
use crate::io::gltf::pack::{array, array_mut, index, pack};
use crate::io::source::{AnimatedGroup, SkeletonParent, Source};
use serde_json::{json, Map, Value};
use skinfit_core::skinning::canonical_order;
use skinfit_core::{Skeleton, Skinning};
use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;

pub use crate::io::gltf::pack::Format;

const FLOAT: u32 = 5126;
pub(super) const UNSIGNED_BYTE: u32 = 5121;
pub(super) const UNSIGNED_SHORT: u32 = 5123;
pub(super) const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

/// The whole output file for `src` skinned by `fits` (`fits[g]` for `src.groups[g]`).
pub fn write_skinned(src: &Source, fits: &[Skinning], format: Format) -> Result<Vec<u8>> {
    write_rigged(src, fits, &vec![None; fits.len()], format)
}

/// [`write_skinned`], the groups with a skeleton (`skeletons[g]`, a fit under its joint
/// constraint) written as a rig: joints in its hierarchy, rotation tracks below the root.
pub fn write_rigged(
    src: &Source,
    fits: &[Skinning],
    skeletons: &[Option<Skeleton>],
    format: Format,
) -> Result<Vec<u8>> {
    check(src, fits)?;
    if skeletons.len() != fits.len()
        || fits
            .iter()
            .zip(skeletons)
            .any(|(f, s)| s.as_ref().is_some_and(|s| s.num_bones() != f.num_bones))
    {
        return Err(Error::Internal(
            "the skeletons do not match the fits".into(),
        ));
    }
    let mut w = Writer::new(src)?;
    let poses: Vec<SkeletonPose> = src
        .groups
        .iter()
        .zip(fits)
        .zip(skeletons)
        .map(|((g, fit), sk)| match sk {
            Some(sk) => SkeletonPose::rig(fit, sk),
            None => SkeletonPose::new(&g.animation.rest, fit),
        })
        .collect();
    let scenes_before = SceneMembership::new(&w.json);
    for (g, group) in src.groups.iter().enumerate() {
        w.convert_group(group, &fits[g], &poses[g], &scenes_before)?;
    }
    let emptied = w.detach_converted_meshes()?;
    w.animate(&poses)?;
    remove_channels(&mut w.json, |node, path| {
        path == "weights" && emptied.contains(&node)
    });
    w.remove_old_skeletons(&emptied);
    let touched = w.touched_meshes();
    drop_unused(&mut w.json, "meshes", "mesh", &touched);
    drop_empty_animations(&mut w.json);

    w.finish(format)
}

/// Checks that the fits, the groups and the clips agree, before anything is written.
fn check(src: &Source, fits: &[Skinning]) -> Result<()> {
    let internal = |m: String| Err(Error::Internal(m));
    if fits.len() != src.groups.len() {
        return internal(format!(
            "{} fits for {} animated groups",
            fits.len(),
            src.groups.len()
        ));
    }
    let frames: usize = src.num_frames();
    for (g, (group, fit)) in src.groups.iter().zip(fits).enumerate() {
        let n = group.animation.num_vertices();
        let name = &group.name;
        if let Err(problem) = fit.validate(n, frames) {
            return internal(format!("group {g} ({name}): {problem}"));
        }
        if fit.num_bones > 65536 {
            return Err(Error::Usage(format!(
                "glTF output takes at most 65536 bones, the fit has {}",
                fit.num_bones
            )));
        }
        for part in &group.parts {
            if part.offset + part.count > n {
                return internal(format!(
                    "group {g} ({name}): part of node {} exceeds the {n} vertices",
                    part.node
                ));
            }
        }
        if group.animation.num_frames() != frames {
            return internal(format!(
                "group {g} ({name}): {} frames, the clips have {frames}",
                group.animation.num_frames()
            ));
        }
    }
    for clip in &src.clips {
        let increasing = clip.times.windows(2).all(|t| (t[0] as f32) < (t[1] as f32));
        if !increasing || !clip.times.iter().all(|t| t.is_finite()) {
            return Err(Error::input(
                &src.doc.path,
                format!("clip {}: sample times are not increasing", clip.name),
            ));
        }
    }
    Ok(())
}

/// Which scenes show each node (through its root ancestor), from the document as read.
struct SceneMembership {
    scenes_of: BTreeMap<usize, Vec<usize>>,
    /// The scene new nodes go to when the original node is in none.
    default_scene: Option<usize>,
}

impl SceneMembership {
    fn new(json: &Value) -> Self {
        let nodes = array(json, "nodes");
        let mut scenes_of: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (s, scene) in array(json, "scenes").iter().enumerate() {
            let mut stack: Vec<usize> = array(scene, "nodes")
                .iter()
                .filter_map(|v| index(Some(v)))
                .collect();
            let mut seen = BTreeSet::new();
            while let Some(n) = stack.pop() {
                if n >= nodes.len() || !seen.insert(n) {
                    continue;
                }
                scenes_of.entry(n).or_default().push(s);
                stack.extend(
                    array(&nodes[n], "children")
                        .iter()
                        .filter_map(|v| index(Some(v))),
                );
            }
        }
        let default_scene =
            index(json.get("scene")).or_else(|| (!array(json, "scenes").is_empty()).then_some(0));
        Self {
            scenes_of,
            default_scene,
        }
    }

    /// The scenes a new root node beside `node` belongs to.
    fn beside(&self, node: usize) -> Vec<usize> {
        match self.scenes_of.get(&node) {
            Some(s) => s.clone(),
            None => self.default_scene.into_iter().collect(),
        }
    }
}

/// The document being edited, and the new binary data (one extra buffer, `bin_buffer`).
pub(super) struct Writer<'a> {
    pub(super) src: &'a Source,
    pub(super) json: Value,
    bin: Vec<u8>,
    bin_buffer: usize,
    /// Node → primitives of its mesh that moved to a skinned mesh.
    converted: BTreeMap<usize, BTreeSet<usize>>,
    /// Nodes this writer added (never removed as part of an old skeleton).
    new_nodes: BTreeSet<usize>,
    /// The joint nodes of each group.
    group_joints: Vec<Vec<usize>>,
}

impl<'a> Writer<'a> {
    /// A writer editing a copy of `src`'s document.
    pub(super) fn new(src: &'a Source) -> Result<Self> {
        let w = Writer {
            src,
            json: src.doc.json().clone(),
            bin: Vec::new(),
            bin_buffer: src.doc.buffers.len(),
            converted: BTreeMap::new(),
            new_nodes: BTreeSet::new(),
            group_joints: Vec::new(),
        };
        if !w.json.is_object() {
            return Err(w.bad("the document is not a JSON object"));
        }
        Ok(w)
    }

    /// The edited document packed as `format`.
    pub(super) fn finish(mut self, format: Format) -> Result<Vec<u8>> {
        self.decompress_optional_meshopt();
        let mut buffers: Vec<&[u8]> = self.src.doc.buffers.iter().map(Vec::as_slice).collect();
        buffers.push(&self.bin);
        pack(self.json, &buffers, &self.src.doc.path, format)
    }

    pub(super) fn bad(&self, problem: impl Into<String>) -> Error {
        Error::input(&self.src.doc.path, problem)
    }

    /// Appends `data` as a buffer view of the new buffer; returns its index.
    pub(super) fn add_view(&mut self, data: &[u8], target: Option<u32>) -> usize {
        self.bin.resize(self.bin.len().div_ceil(4) * 4, 0);
        let mut view = json!({
            "buffer": self.bin_buffer,
            "byteOffset": self.bin.len(),
            "byteLength": data.len(),
        });
        if let Some(t) = target {
            view["target"] = Value::from(t);
        }
        self.bin.extend_from_slice(data);
        let views = array_mut(&mut self.json, "bufferViews");
        views.push(view);
        views.len() - 1
    }

    /// Appends an accessor over `view` from `offset`; returns its index.
    pub(super) fn add_accessor(
        &mut self,
        view: usize,
        offset: usize,
        component: u32,
        ty: &str,
        count: usize,
    ) -> usize {
        let mut acc = json!({
            "bufferView": view,
            "componentType": component,
            "count": count,
            "type": ty,
        });
        if offset > 0 {
            acc["byteOffset"] = Value::from(offset);
        }
        let accessors = array_mut(&mut self.json, "accessors");
        accessors.push(acc);
        accessors.len() - 1
    }

    /// A float accessor over its own view, with min/max when `bounds`.
    pub(super) fn add_floats(
        &mut self,
        values: &[f32],
        ty: &str,
        width: usize,
        target: Option<u32>,
        bounds: bool,
    ) -> usize {
        let view = self.add_view(&f32_bytes(values), target);
        let a = self.add_accessor(view, 0, FLOAT, ty, values.len() / width);
        if bounds {
            let (lo, hi) = min_max(values, width);
            let acc = &mut array_mut(&mut self.json, "accessors")[a];
            acc["min"] = Value::from(lo);
            acc["max"] = Value::from(hi);
        }
        a
    }

    pub(super) fn add_node(&mut self, node: Value) -> usize {
        let nodes = array_mut(&mut self.json, "nodes");
        nodes.push(node);
        let n = nodes.len() - 1;
        self.new_nodes.insert(n);
        n
    }

    pub(super) fn add_to_scenes(&mut self, node: usize, scenes: &[usize]) {
        for &s in scenes {
            if let Some(scene) = array_mut(&mut self.json, "scenes").get_mut(s) {
                array_mut(scene, "nodes").push(Value::from(node));
            }
        }
    }

    pub(super) fn node(&self, n: usize) -> Result<&Value> {
        array(&self.json, "nodes")
            .get(n)
            .ok_or_else(|| self.bad(format!("node {n} does not exist")))
    }

    /// Skeleton, skin and skinned meshes of one group.
    fn convert_group(
        &mut self,
        group: &AnimatedGroup,
        fit: &Skinning,
        pose: &SkeletonPose,
        scenes: &SceneMembership,
    ) -> Result<()> {
        let first_node =
            group.parts.first().map(|p| p.node).ok_or_else(|| {
                Error::Internal(format!("group {} has no mesh parts", group.name))
            })?;
        let root = match group.parent {
            SkeletonParent::Node(n) => {
                self.node(n)?;
                n
            }
            SkeletonParent::World => {
                let root = self.add_node(json!({"name": format!("{}_skeleton", group.name)}));
                self.add_to_scenes(root, &scenes.beside(first_node));
                root
            }
        };
        let mut joints = Vec::with_capacity(fit.num_bones);
        for (b, t) in pose.rest_translations.iter().enumerate() {
            let mut node = json!({
                "name": format!("{}_bone{b}", group.name),
                "translation": t.map(|x| x as f64),
            });
            if let Some(r) = &pose.rest_rotations {
                node["rotation"] = json!(r[b].map(|x| x as f64));
            }
            let j = self.add_node(node);
            joints.push(j);
        }
        for (b, &j) in joints.iter().enumerate() {
            let parent = pose.parents[b].map_or(root, |q| joints[q]);
            let parent_node = &mut array_mut(&mut self.json, "nodes")[parent];
            array_mut(parent_node, "children").push(Value::from(j));
        }

        let ibm: Vec<f32> = (0..fit.num_bones)
            .flat_map(|b| pose.inverse_bind(b))
            .collect();
        let ibm = self.add_floats(&ibm, "MAT4", 16, None, false);
        let skins = array_mut(&mut self.json, "skins");
        skins.push(json!({
            "name": group.name,
            "inverseBindMatrices": ibm,
            "skeleton": root,
            "joints": joints,
        }));
        let skin = skins.len() - 1;
        self.group_joints.push(joints);

        // One skinned mesh per original node, its primitives in the order of the parts.
        let mut by_node: Vec<(usize, Vec<usize>)> = Vec::new();
        for (k, part) in group.parts.iter().enumerate() {
            match by_node.iter_mut().find(|(n, _)| *n == part.node) {
                Some((_, parts)) => parts.push(k),
                None => by_node.push((part.node, vec![k])),
            }
        }
        for (node, parts) in by_node {
            let mesh_index = index(self.node(node)?.get("mesh"));
            let part_mesh = group.parts[parts[0]].mesh;
            if mesh_index != Some(part_mesh) {
                return Err(Error::Internal(format!(
                    "group {}: node {node} does not hold mesh {part_mesh}",
                    group.name
                )));
            }
            let mesh = array(&self.json, "meshes")
                .get(part_mesh)
                .cloned()
                .ok_or_else(|| self.bad(format!("mesh {part_mesh} does not exist")))?;
            let mut primitives = Vec::new();
            for &k in &parts {
                let part = &group.parts[k];
                let prim = array(&mesh, "primitives")
                    .get(part.primitive)
                    .cloned()
                    .ok_or_else(|| {
                        self.bad(format!(
                            "mesh {part_mesh} has no primitive {}",
                            part.primitive
                        ))
                    })?;
                primitives.push(self.skin_primitive(prim, group, fit, k)?);
                self.converted
                    .entry(node)
                    .or_default()
                    .insert(part.primitive);
            }
            let mut skinned = Map::new();
            if let Some(name) = mesh.get("name") {
                skinned.insert("name".into(), name.clone());
            }
            skinned.insert("primitives".into(), Value::Array(primitives));
            for key in ["extensions", "extras"] {
                if let Some(v) = mesh.get(key) {
                    skinned.insert(key.into(), v.clone());
                }
            }
            let mut skinned = Value::Object(skinned);
            remove_target_names(&mut skinned);
            let meshes = array_mut(&mut self.json, "meshes");
            meshes.push(skinned);
            let new_mesh = meshes.len() - 1;
            let mut holder = json!({"mesh": new_mesh, "skin": skin});
            if let Some(name) = self.node(node)?.get("name") {
                holder["name"] = name.clone();
            }
            let holder = self.add_node(holder);
            self.add_to_scenes(holder, &scenes.beside(node));
        }
        Ok(())
    }

    /// A copy of `prim` as part `k` of `group`: no morph targets, the rest pose as POSITION,
    /// the fit's weights as JOINTS_n/WEIGHTS_n.
    fn skin_primitive(
        &mut self,
        mut prim: Value,
        group: &AnimatedGroup,
        fit: &Skinning,
        k: usize,
    ) -> Result<Value> {
        let part = &group.parts[k];
        let where_ = format!("mesh {} primitive {}", part.mesh, part.primitive);
        // A Draco primitive is written uncompressed: its decoded accessors are copied out below.
        if let Some(Value::Object(ext)) = prim.get_mut("extensions") {
            ext.remove(KHR_DRACO);
            if ext.is_empty() {
                prim.as_object_mut().unwrap().remove("extensions");
            }
        }
        let Some(attrs) = prim.get("attributes").and_then(Value::as_object) else {
            return Err(self.bad(format!("{where_} has no attributes")));
        };
        let count = index(attrs.get("POSITION"))
            .and_then(|a| array(&self.json, "accessors").get(a))
            .and_then(|a| index(a.get("count")));
        if count != Some(part.count) {
            return Err(Error::Internal(format!(
                "{where_}: POSITION has {count:?} vertices, the part {}",
                part.count
            )));
        }
        let range = part.offset..part.offset + part.count;
        let rest: Vec<f32> = group.animation.rest[range.clone()]
            .iter()
            .flat_map(|v| [v.x as f32, v.y as f32, v.z as f32])
            .collect();
        let position = self.add_floats(&rest, "VEC3", 3, Some(ARRAY_BUFFER), true);

        let slots = if fit.weights.max_influences <= 4 {
            4
        } else {
            8
        };
        let (joints, weights) = vertex_influences(fit, range, slots)
            .map_err(|i| Error::Internal(format!("{where_}: vertex {i} has no weight")))?;
        let wide = fit.num_bones > 256;
        let mut attributes: Map<String, Value> = prim["attributes"]
            .as_object()
            .unwrap()
            .iter()
            .filter(|(name, _)| !name.starts_with("JOINTS_") && !name.starts_with("WEIGHTS_"))
            .map(|(n, v)| (n.clone(), v.clone()))
            .collect();
        attributes.insert("POSITION".into(), Value::from(position));
        // what the primitive keeps from compressed storage is written out uncompressed
        for (name, a) in attributes.iter_mut() {
            if let Some(i) = index(Some(a)).filter(|&i| self.is_decoded(i)) {
                *a = Value::from(self.copy_accessor(i, &format!("{name} of {where_}"), false)?);
            }
        }
        if let Some(i) = index(prim.get("indices")).filter(|&i| self.is_decoded(i)) {
            prim["indices"] =
                Value::from(self.copy_accessor(i, &format!("indices of {where_}"), true)?);
        }
        for set in 0..slots / 4 {
            let js = slot_set(&joints, slots, set);
            let ws = slot_set(&weights, slots, set);
            let bytes: Vec<u8> = if wide {
                js.iter().flat_map(|&j| (j as u16).to_le_bytes()).collect()
            } else {
                js.iter().map(|&j| j as u8).collect()
            };
            let view = self.add_view(&bytes, Some(ARRAY_BUFFER));
            let component = if wide { UNSIGNED_SHORT } else { UNSIGNED_BYTE };
            let ja = self.add_accessor(view, 0, component, "VEC4", part.count);
            let wa = self.add_floats(&ws, "VEC4", 4, Some(ARRAY_BUFFER), false);
            attributes.insert(format!("JOINTS_{set}"), Value::from(ja));
            attributes.insert(format!("WEIGHTS_{set}"), Value::from(wa));
        }
        let obj = prim.as_object_mut().unwrap();
        obj.insert("attributes".into(), Value::Object(attributes));
        obj.remove("targets");
        Ok(prim)
    }

    /// Where EXT_meshopt_compression is not required, its views are written decoded (their
    /// fallback data are not kept); where it is, [`pack`] keeps them compressed.
    fn decompress_optional_meshopt(&mut self) {
        let doc = &self.src.doc;
        let required = array(doc.json(), "extensionsRequired")
            .iter()
            .any(|e| e.as_str() == Some(EXT_MESHOPT));
        if required {
            return;
        }
        for &k in &doc.decoded.meshopt_views {
            let (Some(bv), Some(Value::Object(view))) = (
                doc.root().buffer_views.get(k),
                array_mut(&mut self.json, "bufferViews").get_mut(k),
            ) else {
                continue;
            };
            view.insert("buffer".into(), Value::from(bv.buffer));
            view.insert("byteOffset".into(), Value::from(bv.byte_offset));
            view.insert("byteLength".into(), Value::from(bv.byte_length));
            if let Some(Value::Object(ext)) = view.get_mut("extensions") {
                ext.remove(EXT_MESHOPT);
                if ext.is_empty() {
                    view.remove("extensions");
                }
            }
        }
    }

    /// Whether input accessor `a` reads from decoded meshopt or Draco data.
    fn is_decoded(&self, a: usize) -> bool {
        self.src
            .doc
            .decoded
            .accessor_is_decoded(self.src.doc.json(), a)
    }

    /// A plain copy of input accessor `a` (its decoded bytes in a view of their own, vertex
    /// elements padded to 4 bytes); returns the new accessor.
    fn copy_accessor(&mut self, a: usize, what: &str, indices: bool) -> Result<usize> {
        let acc = Accessors::new(&self.src.doc);
        let (bytes, stride) = acc.element_bytes(a, what, if indices { 1 } else { 4 })?;
        let mut copy = array(self.src.doc.json(), "accessors")
            .get(a)
            .cloned()
            .ok_or_else(|| self.bad(format!("accessor {a} does not exist")))?;
        let target = if indices {
            ELEMENT_ARRAY_BUFFER
        } else {
            ARRAY_BUFFER
        };
        let view = self.add_view(&bytes, Some(target));
        let elem = stride_of(&copy);
        if !indices && elem.is_some_and(|e| e != stride) {
            array_mut(&mut self.json, "bufferViews")[view]["byteStride"] = Value::from(stride);
        }
        let obj = copy
            .as_object_mut()
            .ok_or_else(|| self.bad(format!("accessor {a} is not an object")))?;
        obj.insert("bufferView".into(), Value::from(view));
        obj.remove("byteOffset");
        let accessors = array_mut(&mut self.json, "accessors");
        accessors.push(copy);
        Ok(accessors.len() - 1)
    }

    /// Takes the converted primitives off their original nodes: a node keeps a mesh of its
    /// remaining primitives, or loses `mesh`, `weights` and `skin`. Returns the nodes that lost
    /// their mesh.
    fn detach_converted_meshes(&mut self) -> Result<BTreeSet<usize>> {
        let mut emptied = BTreeSet::new();
        for (&node, prims) in &self.converted.clone() {
            let m = index(self.node(node)?.get("mesh")).unwrap();
            let mesh = array(&self.json, "meshes")[m].clone();
            let left: Vec<Value> = array(&mesh, "primitives")
                .iter()
                .enumerate()
                .filter(|(p, _)| !prims.contains(p))
                .map(|(_, v)| v.clone())
                .collect();
            if left.is_empty() {
                let n = array_mut(&mut self.json, "nodes")[node]
                    .as_object_mut()
                    .unwrap();
                n.remove("mesh");
                n.remove("weights");
                n.remove("skin");
                emptied.insert(node);
                let mut n = Value::Object(std::mem::take(n));
                remove_target_names(&mut n);
                array_mut(&mut self.json, "nodes")[node] = n;
            } else {
                let mut rest = mesh;
                rest["primitives"] = Value::Array(left);
                let meshes = array_mut(&mut self.json, "meshes");
                meshes.push(rest);
                let idx = meshes.len() - 1;
                array_mut(&mut self.json, "nodes")[node]["mesh"] = Value::from(idx);
            }
        }
        Ok(emptied)
    }

    /// The meshes the converted nodes held (dropped when nothing uses them any more).
    fn touched_meshes(&self) -> BTreeSet<usize> {
        self.src
            .groups
            .iter()
            .flat_map(|g| g.parts.iter().map(|p| p.mesh))
            .collect()
    }

    /// Adds every joint's channels to each clip's animation (a new one for point caches).
    fn animate(&mut self, poses: &[SkeletonPose]) -> Result<()> {
        let mut start = 0;
        for clip in &self.src.clips {
            let frames = start..start + clip.times.len();
            start = frames.end;
            let anim = match clip.animation {
                Some(a) if a < array(&self.json, "animations").len() => a,
                Some(a) => return Err(self.bad(format!("animation {a} does not exist"))),
                None => {
                    let anims = array_mut(&mut self.json, "animations");
                    anims.push(json!({"name": clip.name, "channels": [], "samplers": []}));
                    anims.len() - 1
                }
            };
            let times: Vec<f32> = clip.times.iter().map(|&t| t as f32).collect();
            let input = self.add_floats(&times, "SCALAR", 1, None, true);
            for (g, pose) in poses.iter().enumerate() {
                let joints = self.group_joints[g].clone();
                let n = frames.len();
                // the joints with each kind of track, and their samples
                let kind = |f: &dyn Fn(&JointTrack) -> Option<Vec<f32>>| {
                    let mut with = Vec::new();
                    let mut values = Vec::new();
                    for (b, tr) in pose.tracks.iter().enumerate() {
                        if let Some(v) = f(tr) {
                            with.push(joints[b]);
                            values.extend(v);
                        }
                    }
                    (with, values)
                };
                let window = |v: &[_]| flat_window(v, frames.clone());
                let t = kind(&|tr| tr.translations.as_deref().map(window));
                let r = kind(&|tr| Some(flat_window(&tr.rotations, frames.clone())));
                let s = kind(&|tr| tr.scales.as_deref().map(window));
                let tracks = [
                    ("translation", "VEC3", 3, t),
                    ("rotation", "VEC4", 4, r),
                    ("scale", "VEC3", 3, s),
                ];
                for (path, ty, width, (with, values)) in tracks {
                    if with.is_empty() {
                        continue;
                    }
                    // One view per track kind, an accessor per joint inside it.
                    let view = self.add_view(&f32_bytes(&values), None);
                    for (b, &joint) in with.iter().enumerate() {
                        let output = self.add_accessor(view, b * n * width * 4, FLOAT, ty, n);
                        let a = &mut array_mut(&mut self.json, "animations")[anim];
                        let samplers = array_mut(a, "samplers");
                        samplers.push(
                            json!({"input": input, "output": output, "interpolation": "LINEAR"}),
                        );
                        let sampler = samplers.len() - 1;
                        array_mut(a, "channels").push(json!({
                            "sampler": sampler,
                            "target": {"node": joint, "path": path},
                        }));
                    }
                }
            }
        }
        Ok(())
    }

    /// Removes the joints of skins that lost their last user (with their channels), as far as
    /// nothing else hangs on them (a mesh, camera, extension or a child that is not one of
    /// them), and the emptied mesh nodes of world-space groups when they hold nothing else.
    fn remove_old_skeletons(&mut self, emptied: &BTreeSet<usize>) {
        let used_extensions = array(&self.json, "extensionsUsed");
        if used_extensions
            .iter()
            .any(|e| matches!(e.as_str(), Some("KHR_animation_pointer" | "MSFT_lod")))
        {
            return; // they reference nodes in ways not remapped here
        }
        let skins_before: BTreeSet<usize> = array(self.src.doc.json(), "nodes")
            .iter()
            .filter_map(|n| index(n.get("skin")))
            .collect();
        let skins_after: BTreeSet<usize> = array(&self.json, "nodes")
            .iter()
            .filter_map(|n| index(n.get("skin")))
            .collect();
        let mut candidates: BTreeSet<usize> = BTreeSet::new();
        for &s in skins_before.difference(&skins_after) {
            let skin = &array(&self.json, "skins")[s];
            candidates.extend(array(skin, "joints").iter().filter_map(|v| index(Some(v))));
            candidates.extend(index(skin.get("skeleton")));
        }
        for g in &self.src.groups {
            if g.parent == SkeletonParent::World {
                candidates.extend(
                    g.parts
                        .iter()
                        .map(|p| p.node)
                        .filter(|n| emptied.contains(n)),
                );
            }
        }
        let nodes = array(&self.json, "nodes");
        let held: BTreeSet<usize> = skins_after
            .iter()
            .filter_map(|&s| array(&self.json, "skins").get(s))
            .flat_map(|skin| {
                array(skin, "joints")
                    .iter()
                    .filter_map(|v| index(Some(v)))
                    .chain(index(skin.get("skeleton")))
            })
            .collect();
        let mut removable: BTreeSet<usize> = candidates
            .into_iter()
            .filter(|&n| {
                n < nodes.len()
                    && !self.new_nodes.contains(&n)
                    && !held.contains(&n)
                    && ["mesh", "camera", "skin", "extensions"]
                        .iter()
                        .all(|k| nodes[n].get(k).is_none())
            })
            .collect();
        loop {
            let keep: Vec<usize> = removable
                .iter()
                .copied()
                .filter(|&n| {
                    array(&nodes[n], "children")
                        .iter()
                        .any(|c| !index(Some(c)).is_some_and(|c| removable.contains(&c)))
                })
                .collect();
            if keep.is_empty() {
                break;
            }
            for n in keep {
                removable.remove(&n);
            }
        }
        if !removable.is_empty() {
            remove_nodes(&mut self.json, &removable);
        }
        drop_unused(&mut self.json, "skins", "skin", &skins_before);
    }
}

/// The byte size of one element of a JSON accessor (None when its type is unknown).
fn stride_of(acc: &Value) -> Option<usize> {
    let csize = match acc.get("componentType").and_then(Value::as_u64)? {
        5120 | 5121 => 1,
        5122 | 5123 => 2,
        5125 | 5126 => 4,
        _ => return None,
    };
    let n = match acc.get("type").and_then(Value::as_str)? {
        "SCALAR" => 1,
        "VEC2" => 2,
        "VEC3" => 3,
        "VEC4" => 4,
        _ => return None,
    };
    Some(n * csize)
}

/// Per vertex of `range`: `slots` joint indices and f32 weights, non-zero first, duplicates
/// merged, zero slots on joint 0, the largest weight set so the f32 weights sum to 1 as
/// closely as f32 allows. Err(i) for a vertex without weight.
fn vertex_influences(
    fit: &Skinning,
    range: Range<usize>,
    slots: usize,
) -> std::result::Result<(Vec<u32>, Vec<f32>), usize> {
    let mut joints = Vec::with_capacity(range.len() * slots);
    let mut weights = Vec::with_capacity(range.len() * slots);
    for i in range {
        let mut pairs: Vec<(usize, f64)> = Vec::with_capacity(slots);
        for (b, w) in fit.weights.vertex(i) {
            if w > 0.0 {
                match pairs.iter_mut().find(|(pb, _)| *pb == b) {
                    Some(p) => p.1 += w,
                    None => pairs.push((b, w)),
                }
            }
        }
        pairs.sort_by(canonical_order);
        let total: f64 = pairs.iter().map(|p| p.1).sum();
        if pairs.is_empty() || total <= 0.0 {
            return Err(i);
        }
        let mut w32: Vec<f32> = pairs.iter().map(|p| (p.1 / total) as f32).collect();
        let others: f64 = w32[1..].iter().map(|&w| w as f64).sum();
        w32[0] = (1.0 - others) as f32;
        for s in 0..slots {
            joints.push(pairs.get(s).map_or(0, |p| p.0 as u32));
            weights.push(w32.get(s).copied().unwrap_or(0.0));
        }
    }
    Ok((joints, weights))
}

/// Slots 4·set .. 4·set + 4 of each vertex's `slots` values: the data of JOINTS_set or
/// WEIGHTS_set.
fn slot_set<T: Copy>(values: &[T], slots: usize, set: usize) -> Vec<T> {
    values
        .chunks(slots)
        .flat_map(|c| c[set * 4..set * 4 + 4].iter().copied())
        .collect()
}

/// Drops `extras.targetNames` (and `extras` if that leaves it empty).
pub(super) fn remove_target_names(v: &mut Value) {
    if let Some(Value::Object(extras)) = v.get_mut("extras") {
        extras.remove("targetNames");
        if extras.is_empty() {
            v.as_object_mut().unwrap().remove("extras");
        }
    }
}

/// Removes the channels whose (target node, path) matches.
pub(super) fn remove_channels(json: &mut Value, matches: impl Fn(usize, &str) -> bool) {
    let Some(Value::Array(anims)) = json.get_mut("animations") else {
        return;
    };
    for anim in anims {
        array_mut(anim, "channels").retain(|ch| {
            let node = index(ch.pointer("/target/node"));
            let path = ch
                .pointer("/target/path")
                .and_then(Value::as_str)
                .unwrap_or("");
            !node.is_some_and(|n| matches(n, path))
        });
    }
}

/// Deletes `removed` nodes and renumbers the rest in children, scenes, skins and channels
/// (channels of removed nodes go too).
fn remove_nodes(json: &mut Value, removed: &BTreeSet<usize>) {
    let count = array(json, "nodes").len();
    let mut remap = vec![None; count];
    let mut next = 0;
    for (i, r) in remap.iter_mut().enumerate() {
        if !removed.contains(&i) {
            *r = Some(next);
            next += 1;
        }
    }
    let map_list = |list: &mut Vec<Value>| {
        *list = list
            .iter()
            .filter_map(|v| index(Some(v)).and_then(|i| remap.get(i).copied().flatten()))
            .map(Value::from)
            .collect();
    };
    let nodes = std::mem::take(array_mut(json, "nodes"));
    let mut kept: Vec<Value> = nodes
        .into_iter()
        .enumerate()
        .filter(|(i, _)| !removed.contains(i))
        .map(|(_, n)| n)
        .collect();
    for node in &mut kept {
        if let Some(Value::Array(children)) = node.get_mut("children") {
            map_list(children);
            if children.is_empty() {
                node.as_object_mut().unwrap().remove("children");
            }
        }
    }
    *array_mut(json, "nodes") = kept;
    if let Some(Value::Array(scenes)) = json.get_mut("scenes") {
        for scene in scenes {
            if let Some(Value::Array(list)) = scene.get_mut("nodes") {
                map_list(list);
            }
        }
    }
    if let Some(Value::Array(skins)) = json.get_mut("skins") {
        for skin in skins {
            if let Some(Value::Array(list)) = skin.get_mut("joints") {
                map_list(list);
            }
            let skeleton =
                index(skin.get("skeleton")).and_then(|s| remap.get(s).copied().flatten());
            let obj = skin.as_object_mut().unwrap();
            match skeleton {
                Some(s) => obj.insert("skeleton".into(), Value::from(s)),
                None => obj.remove("skeleton"),
            };
        }
    }
    remove_channels(json, |n, _| remap.get(n).copied().flatten().is_none());
    if let Some(Value::Array(anims)) = json.get_mut("animations") {
        for anim in anims {
            for ch in array_mut(anim, "channels") {
                if let Some(n) = index(ch.pointer("/target/node")) {
                    ch["target"]["node"] = Value::from(remap[n].unwrap());
                }
            }
        }
    }
}

/// Deletes the elements of `json[key]` among `candidates` that no node references through
/// `node_key` any more, renumbering the nodes' references.
fn drop_unused(json: &mut Value, key: &str, node_key: &str, candidates: &BTreeSet<usize>) {
    let len = array(json, key).len();
    let used: BTreeSet<usize> = array(json, "nodes")
        .iter()
        .filter_map(|n| index(n.get(node_key)))
        .collect();
    let drop: BTreeSet<usize> = candidates
        .iter()
        .copied()
        .filter(|i| *i < len && !used.contains(i))
        .collect();
    if drop.is_empty() {
        return;
    }
    let mut remap = vec![0; len];
    let mut next = 0;
    for (i, r) in remap.iter_mut().enumerate() {
        if !drop.contains(&i) {
            *r = next;
            next += 1;
        }
    }
    let items = std::mem::take(array_mut(json, key));
    *array_mut(json, key) = items
        .into_iter()
        .enumerate()
        .filter(|(i, _)| !drop.contains(i))
        .map(|(_, v)| v)
        .collect();
    if array(json, key).is_empty() {
        json.as_object_mut().unwrap().remove(key);
    }
    for node in array_mut(json, "nodes") {
        if let Some(i) = index(node.get(node_key)) {
            node[node_key] = Value::from(remap[i]);
        }
    }
}

/// Moves every skinned mesh node that hangs below another node, has no children and is no
/// skin's joint to the root of the scenes that show it. glTF ignores a skinned mesh's parents
/// (the validator warns of them: NODE_SKINNED_MESH_NON_ROOT), so the file plays as before; a
/// node with children or a joint stays where it is, as moving it would move them.
pub(super) fn skinned_leaves_to_root(json: &mut Value) {
    let scenes = SceneMembership::new(json);
    let joints: BTreeSet<usize> = array(json, "skins")
        .iter()
        .flat_map(|s| array(s, "joints").iter().filter_map(|j| index(Some(j))))
        .collect();
    let nodes = array(json, "nodes");
    let mut parent = BTreeMap::new();
    for (p, n) in nodes.iter().enumerate() {
        for c in array(n, "children").iter().filter_map(|c| index(Some(c))) {
            parent.insert(c, p);
        }
    }
    let moved: Vec<(usize, usize, Vec<usize>)> = nodes
        .iter()
        .enumerate()
        .filter(|(i, n)| {
            n.get("skin").is_some() && array(n, "children").is_empty() && !joints.contains(i)
        })
        .filter_map(|(i, _)| Some((i, *parent.get(&i)?, scenes.beside(i))))
        .collect();
    for (node, from, to) in moved {
        array_mut(&mut array_mut(json, "nodes")[from], "children")
            .retain(|c| index(Some(c)) != Some(node));
        if array(&array(json, "nodes")[from], "children").is_empty() {
            array_mut(json, "nodes")[from]
                .as_object_mut()
                .map(|n| n.remove("children"));
        }
        for s in to {
            if let Some(scene) = array_mut(json, "scenes").get_mut(s) {
                array_mut(scene, "nodes").push(Value::from(node));
            }
        }
    }
}

/// Drops samplers no channel uses and animations left without channels.
pub(super) fn drop_empty_animations(json: &mut Value) {
    let Some(Value::Array(anims)) = json.get_mut("animations") else {
        return;
    };
    for anim in anims.iter_mut() {
        let channels = array(anim, "channels");
        let used: BTreeSet<usize> = channels
            .iter()
            .filter_map(|c| index(c.get("sampler")))
            .collect();
        let samplers = std::mem::take(array_mut(anim, "samplers"));
        let mut remap = vec![0; samplers.len()];
        let mut kept = Vec::new();
        for (i, s) in samplers.into_iter().enumerate() {
            if used.contains(&i) {
                remap[i] = kept.len();
                kept.push(s);
            }
        }
        *array_mut(anim, "samplers") = kept;
        for ch in array_mut(anim, "channels") {
            if let Some(s) = index(ch.get("sampler")) {
                ch["sampler"] = Value::from(remap.get(s).copied().unwrap_or(s));
            }
        }
    }
    anims.retain(|a| !array(a, "channels").is_empty());
    if anims.is_empty() {
        json.as_object_mut().unwrap().remove("animations");
    }
}

/// The samples `frames` of a track, flattened.
fn flat_window<const W: usize>(samples: &[[f32; W]], frames: Range<usize>) -> Vec<f32> {
    samples[frames].iter().flatten().copied().collect()
}

fn f32_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Per-component min and max of `values` taken `width` at a time (as f64 of the f32 values,
/// so they match the data exactly).
fn min_max(values: &[f32], width: usize) -> (Vec<f64>, Vec<f64>) {
    let mut lo = vec![f64::INFINITY; width];
    let mut hi = vec![f64::NEG_INFINITY; width];
    for chunk in values.chunks(width) {
        for (c, &v) in chunk.iter().enumerate() {
            lo[c] = lo[c].min(v as f64);
            hi[c] = hi[c].max(v as f64);
        }
    }
    (lo, hi)
}
