//! Writes `--keep-skeleton`: the input document with its rig untouched and a few joints added
//! for what its morph targets did.
//!
//! For each converted group (a skinned mesh whose morph targets were fitted by
//! [`skinfit_core::extra_joints`]; or a morph mesh on a node below a joint, whose node then
//! becomes the one locked joint of a new skin, IBM the identity, the mesh moving to a new root
//! node of the same name):
//! - every node, joint, inverse bind matrix and animation channel of the input stays; new
//!   joint c is appended as a child of its parent joint π with rest translation oᶜ (its
//!   cluster's centre in π's bind frame), IBM_c = Trans(−oᶜ)·IBM_π, and per clip a translation
//!   and rotation track of its local transform Y_cᵖ·Trans(oᶜ);
//! - the skin's `joints` get the new joints at the end and a new IBM accessor (the old
//!   values, then the new);
//! - the mesh loses its morph targets, default weights and target names, and the node's
//!   `weights` channels go; JOINTS_n/WEIGHTS_n are rewritten: vertices no morph moves get the
//!   input's own slots copied, the others the fitted weights. POSITION stays unless the mesh's
//!   default morph weights shaped the rest pose (then the rest pose is written, mapped back
//!   into the mesh's stored space).
//!
//! Skinned mesh nodes that are leaves below another node (the converted ones and the input's
//! others) move to the scene root, where glTF wants them; nothing plays differently.

use crate::error::{Error, Result};
use crate::io::gltf::accessor::Accessors;
use crate::io::gltf::compressed::KHR_DRACO;
use crate::io::gltf::pack::{array, array_mut, index};
use crate::io::gltf::write::{
    drop_empty_animations, remove_channels, remove_target_names, skinned_leaves_to_root, Format,
    Writer, ARRAY_BUFFER, UNSIGNED_BYTE, UNSIGNED_SHORT,
};
use crate::io::source::{AnimatedGroup, Source};
use nalgebra::{Matrix4, Rotation3, Translation3, UnitQuaternion};
use serde_json::{json, Value};
use skinfit_core::extra_joints::ExtraJoints;
use std::collections::BTreeMap;

/// One group to convert: `src.groups[group]` and its fitted joints.
pub struct KeptGroup<'a> {
    pub group: usize,
    pub fit: &'a ExtraJoints,
}

/// The mesh node of a group: its node, mesh and skin (None: a morph mesh on a node below a
/// joint, which becomes a joint itself), checked.
pub struct KeptTarget {
    pub node: usize,
    pub mesh: usize,
    pub skin: Option<usize>,
}

/// Where group `g` lives in the document, or why `--keep-skeleton` cannot rewrite it: one
/// node (skinned when `g` has a rig), its mesh shown by no other node, no Draco-compressed
/// primitive.
pub fn target_of(src: &Source, g: &AnimatedGroup) -> Result<KeptTarget> {
    let json = src.doc.json();
    let usage = |m: String| Err(Error::Usage(format!("--keep-skeleton: {}: {m}", g.name)));
    let node = g.parts[0].node;
    if g.parts.iter().any(|p| p.node != node) {
        return usage("meshes merged onto one skeleton cannot keep theirs (drop --merge)".into());
    }
    let n = &array(json, "nodes")[node];
    let (Some(mesh), skin) = (index(n.get("mesh")), index(n.get("skin"))) else {
        return Err(Error::Internal(format!(
            "{}: node {node} has no mesh",
            g.name
        )));
    };
    if skin.is_some() != g.rig.is_some() {
        return usage("the mesh's skin was not read".into());
    }
    let users = array(json, "nodes")
        .iter()
        .filter(|n| index(n.get("mesh")) == Some(mesh))
        .count();
    if users > 1 {
        return usage(format!(
            "mesh {mesh} is shown by {users} nodes; its morph targets cannot go from one alone"
        ));
    }
    let draco = array(&array(json, "meshes")[mesh], "primitives")
        .iter()
        .any(|p| p.pointer(&format!("/extensions/{KHR_DRACO}")).is_some());
    if draco {
        return usage(format!(
            "mesh {mesh} is Draco-compressed; decompress it first (e.g. gltf-transform copy)"
        ));
    }
    Ok(KeptTarget { node, mesh, skin })
}

/// The whole output file: `src` with the groups of `kept` converted.
pub fn write_kept(src: &Source, kept: &[KeptGroup], format: Format) -> Result<Vec<u8>> {
    let mut w = Writer::new(src)?;
    let mut skins = SkinEdits::new();
    for k in kept {
        let group = &src.groups[k.group];
        let target = target_of(src, group)?;
        convert(&mut w, &mut skins, group, k.fit, &target)?;
        let node = target.node;
        remove_channels(&mut w.json, |n, path| n == node && path == "weights");
    }
    for (s, (joints, ibms)) in skins {
        let ibm: Vec<f32> = ibms.iter().flat_map(mat_f32).collect();
        let ibm = w.add_floats(&ibm, "MAT4", 16, None, false);
        let skin = &mut array_mut(&mut w.json, "skins")[s];
        skin["inverseBindMatrices"] = Value::from(ibm);
        skin["joints"] = joints.into_iter().map(Value::from).collect();
    }
    skinned_leaves_to_root(&mut w.json);
    drop_empty_animations(&mut w.json);
    w.finish(format)
}

/// The input skins that get joints: skin → its joints and inverse bind matrices so far (the
/// input's, then those added by each converted mesh in turn).
type SkinEdits = BTreeMap<usize, (Vec<usize>, Vec<Matrix4<f64>>)>;

/// f32 values of a 4×4 matrix, column-major as glTF stores it.
fn mat_f32(m: &Matrix4<f64>) -> Vec<f32> {
    m.as_slice().iter().map(|&x| x as f32).collect()
}

fn convert(
    w: &mut Writer,
    skins: &mut SkinEdits,
    group: &AnimatedGroup,
    fit: &ExtraJoints,
    t: &KeptTarget,
) -> Result<()> {
    // the locked joints: the rig's, or the mesh node itself (its IBM the identity)
    let (joint_nodes, ibms) = match &group.rig {
        Some(rig) => (rig.joints.clone(), rig.detail.inverse_bind.clone()),
        None => (vec![t.node], vec![Matrix4::identity()]),
    };
    let nj = joint_nodes.len();
    let nb = fit.parents.len();
    if fit.skinning.num_bones != nj + nb || ibms.len() != nj {
        return Err(Error::Internal(format!(
            "{}: the fitted joints do not match the rig",
            group.name
        )));
    }
    // the new joint nodes under their parents
    let mut new_nodes = Vec::with_capacity(nb);
    for c in 0..nb {
        let parent = joint_nodes[fit.parents[c]];
        let parent_name = w.node(parent)?.get("name").and_then(Value::as_str);
        let name = match parent_name {
            Some(p) => format!("{p}_morph{c}"),
            None => format!("joint{parent}_morph{c}"),
        };
        let o = fit.origins[c];
        // f32 like the IBM computed from it
        let rest = [o.x, o.y, o.z].map(|x| x as f32 as f64);
        let node = w.add_node(json!({"name": name, "translation": rest}));
        array_mut(&mut array_mut(&mut w.json, "nodes")[parent], "children").push(Value::from(node));
        new_nodes.push(node);
    }
    let added: Vec<Matrix4<f64>> = (0..nb)
        .map(|c| {
            let o = fit.origins[c];
            Translation3::new(-o.x, -o.y, -o.z).to_homogeneous() * ibms[fit.parents[c]]
        })
        .collect();
    // where the added joints go in the skin
    let offset = match t.skin {
        Some(s) => {
            let (joints, matrices) = skins.entry(s).or_insert((joint_nodes, ibms));
            let offset = joints.len();
            joints.extend(&new_nodes);
            matrices.extend(added);
            offset
        }
        None => {
            // a new skin, and the mesh on a new root node (a skinned mesh's node transform is
            // ignored, and the validator asks for skinned meshes at the root)
            let ibm: Vec<f32> = ibms.iter().chain(&added).flat_map(mat_f32).collect();
            let ibm = w.add_floats(&ibm, "MAT4", 16, None, false);
            let joints: Vec<Value> = joint_nodes
                .iter()
                .chain(&new_nodes)
                .map(|&n| Value::from(n))
                .collect();
            let skins = array_mut(&mut w.json, "skins");
            skins.push(json!({"inverseBindMatrices": ibm, "joints": joints, "skeleton": t.node}));
            let skin = skins.len() - 1;
            let mut holder = json!({"mesh": t.mesh, "skin": skin});
            if let Some(name) = w.node(t.node)?.get("name") {
                holder["name"] = name.clone();
            }
            let holder = w.add_node(holder);
            let scene = index(w.json.get("scene")).unwrap_or(0);
            w.add_to_scenes(holder, &[scene]);
            let node = array_mut(&mut w.json, "nodes")[t.node]
                .as_object_mut()
                .unwrap();
            node.remove("mesh");
            nj
        }
    };
    animate(w, fit, &new_nodes)?;
    rewrite_mesh(w, group, fit, t, offset)
}

/// Per clip, a translation and a rotation track of each new joint: T_cᵖ = Y_cᵖ·Trans(oᶜ).
fn animate(w: &mut Writer, fit: &ExtraJoints, joints: &[usize]) -> Result<()> {
    let nb = joints.len();
    let mut start = 0;
    for clip in &w.src.clips {
        let frames = start..start + clip.times.len();
        start = frames.end;
        let anim = clip
            .animation
            .ok_or_else(|| Error::Internal(format!("clip {} has no animation", clip.name)))?;
        let times: Vec<f32> = clip.times.iter().map(|&t| t as f32).collect();
        let input = w.add_floats(&times, "SCALAR", 1, None, true);
        for (c, &joint) in joints.iter().enumerate() {
            let mut translations = Vec::with_capacity(3 * frames.len());
            let mut rotations = Vec::with_capacity(4 * frames.len());
            let mut last: Option<UnitQuaternion<f64>> = None;
            for p in frames.clone() {
                let y = &fit.motions[p * nb + c];
                let t = y.m * fit.origins[c] + y.t;
                translations.extend([t.x as f32, t.y as f32, t.z as f32]);
                let mut q =
                    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(y.m));
                // the same hemisphere as the previous key: interpolation takes the short way
                if last.is_some_and(|l| l.coords.dot(&q.coords) < 0.0) {
                    q = UnitQuaternion::new_unchecked(-q.into_inner());
                }
                last = Some(q);
                rotations.extend(q.coords.iter().map(|&x| x as f32));
            }
            for (path, ty, width, values) in [
                ("translation", "VEC3", 3, translations),
                ("rotation", "VEC4", 4, rotations),
            ] {
                let output = w.add_floats(&values, ty, width, None, false);
                let a = &mut array_mut(&mut w.json, "animations")[anim];
                let samplers = array_mut(a, "samplers");
                samplers.push(json!({"input": input, "output": output, "interpolation": "LINEAR"}));
                let sampler = samplers.len() - 1;
                array_mut(a, "channels").push(json!({
                    "sampler": sampler,
                    "target": {"node": joint, "path": path},
                }));
            }
        }
    }
    Ok(())
}

/// The mesh without morph targets, with the rewritten JOINTS_n/WEIGHTS_n (see the module doc);
/// the added joints are the skin's joints from `offset` on.
fn rewrite_mesh(
    w: &mut Writer,
    group: &AnimatedGroup,
    fit: &ExtraJoints,
    t: &KeptTarget,
    offset: usize,
) -> Result<()> {
    let rest_map = group.rig.as_ref().and_then(|r| r.detail.rest_map);
    let locked = fit.skinning.num_bones - fit.parents.len();
    let slot = |b: usize| if b < locked { b } else { offset + b - locked } as u32;
    let json = w.src.doc.json();
    let mesh = array(json, "meshes")[t.mesh].clone();
    let shaped = |v: Option<&Value>| {
        v.and_then(Value::as_array)
            .is_some_and(|ws| ws.iter().any(|x| x.as_f64() != Some(0.0)))
    };
    // a morph mesh's rest pose is its first frame: always written
    let rest_shaped = group.rig.is_none()
        || shaped(mesh.get("weights"))
        || shaped(array(json, "nodes")[t.node].get("weights"));
    // no input weights on a morph mesh: the fit's (wholly on the node's joint off the morphs)
    let morphed = |i: usize| group.rig.as_ref().is_none_or(|r| r.detail.morphed[i]);
    let acc = Accessors::new(&w.src.doc);
    let k_fit = fit.skinning.weights.max_influences;
    let mut primitives = Vec::new();
    for part in &group.parts {
        let mut prim = array(&mesh, "primitives")
            .get(part.primitive)
            .cloned()
            .ok_or_else(|| {
                w.bad(format!(
                    "mesh {} has no primitive {}",
                    t.mesh, part.primitive
                ))
            })?;
        let where_ = format!("mesh {} primitive {}", t.mesh, part.primitive);
        // the input's own slots, set by set
        let mut input_sets: Vec<(Vec<u32>, Vec<f64>)> = Vec::new();
        for s in 0.. {
            let (Some(j), Some(wt)) = (
                index(prim.pointer(&format!("/attributes/JOINTS_{s}"))),
                index(prim.pointer(&format!("/attributes/WEIGHTS_{s}"))),
            ) else {
                break;
            };
            let what = format!("JOINTS_{s} of {where_}");
            let js = acc.read_indices(j, &what, "VEC4", locked)?;
            let ws = acc.read_kind(wt, &format!("WEIGHTS_{s} of {where_}"), "VEC4")?;
            input_sets.push((js, ws.values));
        }
        let moved_slots = k_fit.min(8).div_ceil(4);
        let sets = input_sets.len().max(moved_slots).max(1);
        let slots = 4 * sets;
        let mut js = vec![0u32; part.count * slots];
        let mut ws = vec![0f32; part.count * slots];
        for v in 0..part.count {
            let i = part.offset + v;
            let out = v * slots..(v + 1) * slots;
            if morphed(i) {
                let mut pairs: Vec<(u32, f32)> = fit
                    .skinning
                    .weights
                    .vertex(i)
                    .filter(|p| p.1 > 0.0)
                    .map(|(b, x)| (slot(b), x as f32))
                    .collect();
                // the largest takes what f32 rounding leaves, so the weights sum to 1
                let rest: f32 = pairs.iter().skip(1).map(|p| p.1).sum();
                if let Some(first) = pairs.first_mut() {
                    first.1 = 1.0 - rest;
                }
                for (s, (b, x)) in out.clone().zip(pairs) {
                    js[s] = b;
                    ws[s] = x;
                }
            } else {
                for (set, (ij, iw)) in input_sets.iter().enumerate() {
                    for c in 0..4 {
                        js[out.start + 4 * set + c] = ij[4 * v + c];
                        ws[out.start + 4 * set + c] = iw[4 * v + c] as f32;
                    }
                }
            }
        }
        let attrs = prim
            .get_mut("attributes")
            .and_then(Value::as_object_mut)
            .ok_or_else(|| Error::Internal(format!("{where_} has no attributes")))?;
        attrs.retain(|name, _| !name.starts_with("JOINTS_") && !name.starts_with("WEIGHTS_"));
        let wide = offset + fit.parents.len() > 256;
        for set in 0..sets {
            let of_set =
                || (0..part.count).flat_map(move |v| (0..4).map(move |c| v * slots + 4 * set + c));
            let jset: Vec<u32> = of_set().map(|s| js[s]).collect();
            let wset: Vec<f32> = of_set().map(|s| ws[s]).collect();
            let bytes: Vec<u8> = if wide {
                jset.iter()
                    .flat_map(|&j| (j as u16).to_le_bytes())
                    .collect()
            } else {
                jset.iter().map(|&j| j as u8).collect()
            };
            let view = w.add_view(&bytes, Some(ARRAY_BUFFER));
            let component = if wide { UNSIGNED_SHORT } else { UNSIGNED_BYTE };
            let ja = w.add_accessor(view, 0, component, "VEC4", part.count);
            let wa = w.add_floats(&wset, "VEC4", 4, Some(ARRAY_BUFFER), false);
            let attrs = prim["attributes"].as_object_mut().unwrap();
            attrs.insert(format!("JOINTS_{set}"), Value::from(ja));
            attrs.insert(format!("WEIGHTS_{set}"), Value::from(wa));
        }
        if rest_shaped {
            // the stored mesh: M⁻¹ × the rest pose
            let to_stored = rest_map
                .and_then(|m| m.try_inverse())
                .unwrap_or_else(Matrix4::identity);
            let rest: Vec<f32> = group.animation.rest[part.offset..part.offset + part.count]
                .iter()
                .map(|v| (to_stored * v.push(1.0)).xyz())
                .flat_map(|v| [v.x as f32, v.y as f32, v.z as f32])
                .collect();
            let position = w.add_floats(&rest, "VEC3", 3, Some(ARRAY_BUFFER), true);
            prim["attributes"]["POSITION"] = Value::from(position);
        }
        prim.as_object_mut().unwrap().remove("targets");
        primitives.push(prim);
    }
    let all = array(&mesh, "primitives").len();
    if primitives.len() != all {
        return Err(Error::Internal(format!(
            "{}: {} of the {all} primitives of mesh {} were read",
            group.name,
            primitives.len(),
            t.mesh
        )));
    }
    let out = &mut array_mut(&mut w.json, "meshes")[t.mesh];
    out["primitives"] = Value::Array(primitives);
    out.as_object_mut().unwrap().remove("weights");
    remove_target_names(out);
    let node = &mut array_mut(&mut w.json, "nodes")[t.node];
    node.as_object_mut().unwrap().remove("weights");
    remove_target_names(node);
    Ok(())
}
