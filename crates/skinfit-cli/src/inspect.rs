//! `skinfit inspect`: what an input holds and what `compress` would make of it.

use crate::cli::InspectArgs;
use crate::error::Result;
use crate::input::{self, InputKind};
use crate::report::Bandwidth;
use crate::source::{SkeletonParent, Source};
use serde_json::Value;
use std::fmt::Write as _;

/// The inspection text for `args.input`.
pub fn inspect(args: &InspectArgs) -> Result<String> {
    let src = input::read_source(std::slice::from_ref(&args.input), &args.read)?;
    let mut s = String::new();
    let _ = writeln!(s, "{}", args.input.display());
    if input::input_kind(&args.input)? == InputKind::Gltf {
        document_summary(&src.doc.json, &mut s);
    }
    conversion_summary(&src, args.bones, &mut s);
    Ok(s)
}

/// Scenes, meshes, skins and animations of a glTF document.
fn document_summary(json: &Value, s: &mut String) {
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
    let accessors = list("accessors");
    let count = |i: Option<u64>| {
        i.and_then(|i| accessors.get(i as usize))
            .and_then(|a| a["count"].as_u64())
            .unwrap_or(0)
    };
    let scenes = list("scenes");
    let default_scene = json.get("scene").and_then(Value::as_u64).unwrap_or(0);
    let _ = writeln!(s, "scenes: {} (default {default_scene})", scenes.len());
    let _ = writeln!(s, "meshes: {}", list("meshes").len());
    for (m, mesh) in list("meshes").iter().enumerate() {
        let prims = mesh["primitives"].as_array().cloned().unwrap_or_default();
        let vertices: u64 = prims
            .iter()
            .map(|p| count(p["attributes"]["POSITION"].as_u64()))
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
            "  mesh {m}{}: {} primitives, {vertices} vertices, {targets} morph targets{}",
            name(mesh),
            prims.len(),
            if skinned { ", skinned" } else { "" }
        );
    }
    for (k, skin) in list("skins").iter().enumerate() {
        let joints = skin["joints"].as_array().map_or(0, Vec::len);
        let _ = writeln!(s, "  skin {k}{}: {joints} joints", name(skin));
    }
    let _ = writeln!(s, "animations: {}", list("animations").len());
    for (a, anim) in list("animations").iter().enumerate() {
        let samplers = anim["samplers"].as_array().cloned().unwrap_or_default();
        let keys = samplers
            .iter()
            .map(|x| count(x["input"].as_u64()))
            .max()
            .unwrap_or(0);
        let duration = samplers
            .iter()
            .filter_map(|x| accessors.get(x["input"].as_u64()? as usize)?["max"][0].as_f64())
            .fold(0.0, f64::max);
        let channels = anim["channels"].as_array().map_or(0, Vec::len);
        let _ = writeln!(
            s,
            "  animation {a}{}: {channels} channels, {keys} keys, {duration:.3} s",
            name(anim)
        );
    }
}

/// The groups `compress` would fit, their clips, and the bandwidth it would save.
fn conversion_summary(src: &Source, bones: usize, s: &mut String) {
    let frames: usize = src.clips.iter().map(|c| c.times.len()).sum();
    let _ = writeln!(s, "clips (sampled):");
    for c in &src.clips {
        let (t0, t1) = (
            c.times.first().copied().unwrap_or(0.0),
            c.times.last().copied().unwrap_or(0.0),
        );
        let _ = writeln!(
            s,
            "  \"{}\": {} frames, {t0:.3} s .. {t1:.3} s",
            c.name,
            c.times.len()
        );
    }
    let _ = writeln!(s, "compress would convert:");
    for g in &src.groups {
        let parts: Vec<String> = g
            .parts
            .iter()
            .map(|p| {
                format!(
                    "mesh {} primitive {} on node {}",
                    p.mesh, p.primitive, p.node
                )
            })
            .collect();
        let kind = if g.rig.is_some() {
            "skinned, re-fitted"
        } else {
            "morph / vertex animation"
        };
        let space = match g.parent {
            SkeletonParent::Node(n) => format!("skeleton under node {n}"),
            SkeletonParent::World => "skeleton at the scene root".into(),
        };
        let _ = writeln!(
            s,
            "  \"{}\": {} vertices × {frames} frames ({kind}; {space}) from {}",
            g.name,
            g.animation.num_vertices(),
            parts.join(", ")
        );
    }
    let b = Bandwidth::new(src.num_vertices(), bones * src.groups.len());
    let gain = if b.ratio >= 1.0 || b.ratio <= 0.0 {
        format!("{:.1}× less", b.ratio)
    } else {
        format!(
            "{:.1}× more: too few vertices for {bones} bones",
            1.0 / b.ratio
        )
    };
    let _ = writeln!(
        s,
        "bandwidth with {bones} bones a skeleton: {} → {} floats a frame, {} → {} bit/s at 24 fps ({gain})",
        b.mesh_floats_per_frame, b.skin_floats_per_frame, b.mesh_bits_per_second, b.skin_bits_per_second
    );
}
