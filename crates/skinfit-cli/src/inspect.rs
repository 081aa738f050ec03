//! `skinfit inspect`: what an input holds and what `compress` would make of it.

use crate::error::Result;
use crate::io::gltf::accessor::Accessors;
use crate::io::gltf::scene::Hierarchy;
use crate::io::meshseq;
use crate::io::obj::ObjMesh;
use crate::io::source::{SkeletonParent, Source};
use crate::io::{self, InputKind, ReadOptions};
use crate::report::Bandwidth;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

/// The inspection text for `input` read with `opts`; the bandwidth is estimated for `bones`
/// bones a skeleton.
pub fn inspect(input: &Path, opts: &ReadOptions, bones: usize) -> Result<String> {
    let paths = &[input.to_path_buf()];
    let src = io::read_source(paths, opts)?;
    let mut s = String::new();
    let _ = writeln!(s, "{}", input.display());
    let kind = io::input_kind(input)?;
    match kind {
        InputKind::Gltf => document_summary(&src, &mut s)?,
        InputKind::PointCache => {
            // the header only: the data was read into `src`
            let cache = meshseq::read_pc2_header(input)?;
            let _ = writeln!(
                s,
                "point cache: {} × {}, start frame {}, sample rate {}",
                count(cache.points, "point", "points"),
                count(cache.samples, "sample", "samples"),
                cache.start_frame,
                cache.sample_rate
            );
            if let Some(mesh) = &opts.mesh {
                let obj = ObjMesh::read(mesh)?;
                let _ = writeln!(s, "rest mesh {}: {}", mesh.display(), obj_summary(&obj));
            }
        }
        InputKind::ObjSequence => {
            let files = meshseq::sequence_files(paths)?;
            let obj = ObjMesh::read(&files[0])?;
            let _ = writeln!(
                s,
                "OBJ sequence: {} ({} .. {}), each {}",
                count(files.len(), "file", "files"),
                meshseq::file_name(&files[0]),
                files
                    .last()
                    .map(|f| meshseq::file_name(f))
                    .unwrap_or_default(),
                obj_summary(&obj)
            );
        }
    }
    conversion_summary(&src, kind, bones, &mut s);
    Ok(s)
}

/// "1 frame", "2 frames".
fn count(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

fn obj_summary(obj: &ObjMesh) -> String {
    let has = |n: usize, what: &str| {
        if n > 0 {
            what.to_string()
        } else {
            format!("no {what}")
        }
    };
    format!(
        "{}, {} ({}), {}, {}",
        count(obj.positions.len(), "vertex", "vertices"),
        count(obj.faces.len(), "face", "faces"),
        count(obj.triangles.len(), "triangle", "triangles"),
        has(obj.texcoords.len(), "UVs"),
        has(obj.normals.len(), "normals")
    )
}

/// Scenes, meshes (and what becomes of each instance), skins and animations of a glTF.
/// What skinfit does with each extension it may meet.
fn extension_purpose(name: &str) -> &'static str {
    match name {
        "EXT_meshopt_compression" => {
            "meshopt-compressed vertex, index and animation data: decoded when read; the meshes \
             compress converts are written uncompressed, the rest stay compressed"
        }
        "KHR_draco_mesh_compression" => {
            "Draco-compressed primitives: decoded when read; the primitives compress converts \
             are written uncompressed, the rest stay compressed"
        }
        "KHR_mesh_quantization" => "integer vertex attributes: read as the floats they stand for",
        "KHR_texture_basisu" => "KTX2 (Basis Universal) textures: kept as they are",
        "EXT_texture_webp" | "EXT_texture_avif" => "textures: kept as they are",
        "KHR_texture_transform" => "texture coordinate transforms: kept as they are",
        "EXT_mesh_gpu_instancing" => "instanced meshes: kept as they are",
        n if n.starts_with("KHR_materials_") => "material properties: kept as they are",
        "KHR_meshopt_compression" => "meshopt compression (KHR): not supported",
        _ => "kept as it is",
    }
}

/// Every object of `v` (at any depth) whose `extensions` holds `name`, counted by where it
/// is: the top-level array it is under ("bufferViews", "meshes", …) or "" for the root.
fn extension_users(v: &Value, name: &str, under: &str, out: &mut BTreeMap<String, usize>) {
    match v {
        Value::Object(map) => {
            if map
                .get("extensions")
                .and_then(Value::as_object)
                .is_some_and(|e| e.contains_key(name))
            {
                *out.entry(under.to_string()).or_default() += 1;
            }
            for (k, child) in map {
                if k != "extensions" {
                    extension_users(child, name, under, out);
                }
            }
        }
        Value::Array(items) => items
            .iter()
            .for_each(|c| extension_users(c, name, under, out)),
        _ => {}
    }
}

/// The extensions the document uses: required or not, which objects use each, and what
/// skinfit does with it.
fn extensions_summary(json: &Value, s: &mut String) {
    let names = |key: &str| -> Vec<String> {
        json.get(key)
            .and_then(Value::as_array)
            .map(|a| {
                a.iter()
                    .filter_map(|e| e.as_str().map(str::to_string))
                    .collect()
            })
            .unwrap_or_default()
    };
    let used = names("extensionsUsed");
    let required = names("extensionsRequired");
    if used.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "{} used ({} required)",
        count(used.len(), "extension", "extensions"),
        required.len()
    );
    for name in &used {
        let mut users = BTreeMap::new();
        if let Some(root) = json.as_object() {
            if root
                .get("extensions")
                .and_then(Value::as_object)
                .is_some_and(|e| e.contains_key(name))
            {
                users.insert("the document".to_string(), 1);
            }
            for (k, v) in root {
                if k != "extensions" {
                    extension_users(v, name, k, &mut users);
                }
            }
        }
        let what = |key: &str, n: usize| match key {
            "meshes" => count(n, "mesh primitive", "mesh primitives"),
            "bufferViews" => count(n, "buffer view", "buffer views"),
            "buffers" => count(n, "buffer", "buffers"),
            "materials" => count(n, "material", "materials"),
            "textures" => count(n, "texture", "textures"),
            "images" => count(n, "image", "images"),
            "nodes" => count(n, "node", "nodes"),
            "accessors" => count(n, "accessor", "accessors"),
            "the document" => key.to_string(),
            _ => format!("{n} in {key}"),
        };
        let by: Vec<String> = users.iter().map(|(k, &n)| what(k, n)).collect();
        let _ = writeln!(
            s,
            "  {name}{}: {}; {}",
            if required.contains(name) {
                " (required)"
            } else {
                ""
            },
            if by.is_empty() {
                "declared for the whole document".to_string()
            } else {
                by.join(", ")
            },
            extension_purpose(name)
        );
    }
}

fn document_summary(src: &Source, s: &mut String) -> Result<()> {
    let json = src.doc.json();
    let root = src.doc.root();
    let hierarchy = Hierarchy::new(root, &src.doc.path)?;
    let list = |key: &str| {
        json.get(key)
            .and_then(Value::as_array)
            .cloned()
            .unwrap_or_default()
    };
    let name = |v: &Value| {
        v.get("name")
            .and_then(Value::as_str)
            .map(|n| format!(" \"{n}\""))
            .unwrap_or_default()
    };
    let acc = Accessors::new(&src.doc);
    let acc_count = |i: Option<u64>| {
        i.and_then(|i| root.accessors.get(i as usize))
            .map_or(0, |a| a.count as usize)
    };
    let scenes = list("scenes");
    let default_scene = root.scene.unwrap_or(0);
    let _ = writeln!(
        s,
        "{}; the default, {default_scene}, is read{}",
        count(scenes.len(), "scene", "scenes"),
        if scenes.len() > 1 {
            " (the others are not fitted)"
        } else {
            ""
        }
    );
    for (i, scene) in scenes.iter().enumerate() {
        let roots = scene["nodes"].as_array().map_or(0, Vec::len);
        let _ = writeln!(
            s,
            "  scene {i}{}: {}",
            name(scene),
            count(roots, "root node", "root nodes")
        );
    }

    extensions_summary(json, s);

    // What becomes of each node with a mesh: fitted as a group, static, or outside the scene.
    let fitted: BTreeMap<usize, &str> = src
        .groups
        .iter()
        .flat_map(|g| g.parts.iter().map(move |p| (p.node, g.name.as_str())))
        .collect();
    let in_scene: std::collections::HashSet<usize> =
        hierarchy.scene_order.iter().copied().collect();
    let meshes = list("meshes");
    let _ = writeln!(s, "{}", count(meshes.len(), "mesh", "meshes"));
    for (m, mesh) in meshes.iter().enumerate() {
        let prims = mesh["primitives"].as_array().cloned().unwrap_or_default();
        let vertices: usize = prims
            .iter()
            .map(|p| acc_count(p["attributes"]["POSITION"].as_u64()))
            .sum();
        let targets = prims
            .iter()
            .map(|p| p["targets"].as_array().map_or(0, Vec::len))
            .max()
            .unwrap_or(0);
        let skinned = prims
            .iter()
            .any(|p| p["attributes"].get("JOINTS_0").is_some());
        let _ = writeln!(
            s,
            "  mesh {m}{}: {}, {}, {}{}",
            name(mesh),
            count(prims.len(), "primitive", "primitives"),
            count(vertices, "vertex", "vertices"),
            count(targets, "morph target", "morph targets"),
            if skinned { ", skinned" } else { "" }
        );
        let mut by_fate: Vec<(String, Vec<usize>)> = Vec::new();
        for (n, node) in root.nodes.iter().enumerate() {
            if node.mesh != Some(m) {
                continue;
            }
            let fate = match fitted.get(&n) {
                Some(g) => format!("fitted as \"{g}\""),
                None if in_scene.contains(&n) => "static, written as it is".into(),
                None => "not in the default scene".into(),
            };
            match by_fate.iter_mut().find(|(f, _)| *f == fate) {
                Some((_, nodes)) => nodes.push(n),
                None => by_fate.push((fate, vec![n])),
            }
        }
        if by_fate.is_empty() {
            let _ = writeln!(s, "    on no node");
        }
        for (fate, nodes) in by_fate {
            let ids: Vec<String> = nodes.iter().map(usize::to_string).collect();
            let label = if nodes.len() == 1 { "node" } else { "nodes" };
            let _ = writeln!(s, "    {label} {}: {fate}", ids.join(", "));
        }
    }
    let skins = list("skins");
    let _ = writeln!(s, "{}", count(skins.len(), "skin", "skins"));
    for (k, skin) in skins.iter().enumerate() {
        let joints = skin["joints"].as_array().map_or(0, Vec::len);
        let _ = writeln!(
            s,
            "  skin {k}{}: {}",
            name(skin),
            count(joints, "joint", "joints")
        );
        joint_tree(json, skin, s);
    }
    let animations = list("animations");
    let _ = writeln!(s, "{}", count(animations.len(), "animation", "animations"));
    for (a, anim) in animations.iter().enumerate() {
        let samplers = anim["samplers"].as_array().cloned().unwrap_or_default();
        let keys = samplers
            .iter()
            .map(|x| acc_count(x["input"].as_u64()))
            .max()
            .unwrap_or(0);
        // The last key time (from the data: an accessor's "max" may be missing).
        let duration = samplers
            .iter()
            .filter_map(|x| acc.read(x["input"].as_u64()? as usize, "time").ok())
            .flat_map(|d| d.values)
            .fold(0.0, f64::max);
        let channels = anim["channels"].as_array().map_or(0, Vec::len);
        let _ = writeln!(
            s,
            "  animation {a}{}: {}, {} (most in one sampler), {duration:.3} s",
            name(anim),
            count(channels, "channel", "channels"),
            count(keys, "key", "keys")
        );
    }
    Ok(())
}

/// A skin's joint hierarchy, when some joint hangs from another: the parent of each joint
/// (by its place in the skin's list, – for a root), the bone lengths (the length of each
/// non-root joint's rest translation) and how many joints have a translation track.
fn joint_tree(json: &Value, skin: &Value, s: &mut String) {
    let joints: Vec<usize> = skin["joints"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|j| j.as_u64())
                .map(|j| j as usize)
                .collect()
        })
        .unwrap_or_default();
    let nodes = json["nodes"].as_array().cloned().unwrap_or_default();
    let mut parent_node = BTreeMap::new();
    for (n, node) in nodes.iter().enumerate() {
        for c in node["children"].as_array().into_iter().flatten() {
            if let Some(c) = c.as_u64() {
                parent_node.insert(c as usize, n);
            }
        }
    }
    let place: BTreeMap<usize, usize> = joints.iter().enumerate().map(|(k, &j)| (j, k)).collect();
    let parents: Vec<Option<usize>> = joints
        .iter()
        .map(|j| parent_node.get(j).and_then(|p| place.get(p)).copied())
        .collect();
    if parents.iter().all(Option::is_none) {
        return;
    }
    let length = |j: usize| {
        nodes
            .get(j)
            .and_then(|n| n["translation"].as_array())
            .map_or(0.0, |t| {
                t.iter()
                    .filter_map(Value::as_f64)
                    .map(|x| x * x)
                    .sum::<f64>()
                    .sqrt()
            })
    };
    let moving: std::collections::HashSet<usize> = json["animations"]
        .as_array()
        .into_iter()
        .flatten()
        .flat_map(|a| a["channels"].as_array().cloned().unwrap_or_default())
        .filter(|c| c["target"]["path"] == "translation")
        .filter_map(|c| c["target"]["node"].as_u64().map(|n| n as usize))
        .collect();
    let roots = parents.iter().filter(|p| p.is_none()).count();
    let list: Vec<String> = parents
        .iter()
        .map(|p| p.map_or("–".into(), |p| p.to_string()))
        .collect();
    let lengths: Vec<String> = joints
        .iter()
        .zip(&parents)
        .map(|(&j, p)| p.map_or("–".into(), |_| format!("{:.4}", length(j))))
        .collect();
    let tracked = joints.iter().filter(|j| moving.contains(j)).count();
    let _ = writeln!(
        s,
        "    a tree with {}; parents {}\n    bone lengths {}\n    {} of {} joints have a translation track",
        count(roots, "root", "roots"),
        list.join(" "),
        lengths.join(" "),
        tracked,
        joints.len()
    );
}

/// The groups `compress` would fit, their clips, and the bandwidth it would save.
fn conversion_summary(src: &Source, kind: InputKind, bones: usize, s: &mut String) {
    let frames: usize = src.num_frames();
    let _ = writeln!(s, "clips (sampled):");
    for c in &src.clips {
        let (t0, t1) = (
            c.times.first().copied().unwrap_or(0.0),
            c.times.last().copied().unwrap_or(0.0),
        );
        let _ = writeln!(
            s,
            "  \"{}\": {}, {t0:.3} s .. {t1:.3} s",
            c.name,
            count(c.times.len(), "frame", "frames")
        );
    }
    let _ = writeln!(s, "compress would convert:");
    for g in &src.groups {
        let what = match (kind, &g.rig, g.parent) {
            (InputKind::PointCache, ..) => "point cache on the rest mesh".to_string(),
            (InputKind::ObjSequence, ..) => "OBJ frames".to_string(),
            (_, Some(_), _) => "skinned, re-fitted; skeleton at the scene root".to_string(),
            (_, None, SkeletonParent::World) => {
                "morph animation; skeleton at the scene root".to_string()
            }
            (_, None, SkeletonParent::Node(n)) => {
                format!("morph animation; skeleton under node {n}")
            }
        };
        // Parts in order, one entry per (mesh, node) with its primitive count.
        let mut parts: Vec<(usize, usize, usize)> = Vec::new();
        for p in &g.parts {
            match parts.last_mut() {
                Some((m, n, k)) if *m == p.mesh && *n == p.node => *k += 1,
                _ => parts.push((p.mesh, p.node, 1)),
            }
        }
        let parts: Vec<String> = parts
            .iter()
            .map(|&(m, n, k)| {
                format!(
                    "mesh {m} on node {n} ({})",
                    count(k, "primitive", "primitives")
                )
            })
            .collect();
        let from = if kind == InputKind::Gltf {
            format!(" from {}", parts.join(", "))
        } else {
            String::new()
        };
        let _ = writeln!(
            s,
            "  \"{}\": {} × {} ({what}){from}",
            g.name,
            count(g.animation.num_vertices(), "vertex", "vertices"),
            count(frames, "frame", "frames")
        );
    }
    let b = Bandwidth::new(src.num_vertices(), bones * src.groups.len());
    let _ = writeln!(
        s,
        "bandwidth with {bones} bones a skeleton: 3N = {} → 12B = {} floats a frame, {} → {} bit/s at 24 fps ({})",
        b.mesh_floats_per_frame, b.skin_floats_per_frame, b.mesh_bits_per_second, b.skin_bits_per_second,
        if b.ratio >= 1.0 {
            format!("{:.1}× less", b.ratio)
        } else {
            format!("{:.1}× more: too few vertices for bones to pay", 1.0 / b.ratio)
        }
    );
}
