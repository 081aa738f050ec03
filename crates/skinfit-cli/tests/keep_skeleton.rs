//! `compress --keep-skeleton` on a skinned character with morph targets made here:
//! RiggedSimple (2 joints, the second animated) with two morph targets, each translating a
//! ring of vertices bound wholly to one joint (so each is exactly one rigid part), their
//! weights animated over the clip.

mod common;

use common::{glb_chunks, s, samples, skinfit, Gltf};
use serde_json::{json, Value};
use skinfit_cli::io::gltf::accessor::Accessors;
use skinfit_cli::io::gltf::doc::GltfFile;
use skinfit_cli::io::gltf::read::read_gltf;
use skinfit_cli::io::ReadOptions;
use std::path::{Path, PathBuf};

/// The morph targets' parts: (joint, vertices).
struct Parts {
    parts: Vec<(u32, Vec<usize>)>,
}

impl Parts {
    fn moved(&self, i: usize) -> bool {
        self.parts.iter().any(|(_, v)| v.contains(&i))
    }
}

/// Accessor `a` of a document as f64 values.
fn values(doc: &GltfFile, a: usize) -> Vec<f64> {
    Accessors::new(doc).read(a, "test").unwrap().values
}

fn load(path: &Path) -> GltfFile {
    GltfFile::load(path).unwrap()
}

/// RiggedSimple with two animated morph targets (see the module doc); `weightless`: one
/// morphed vertex gets all-zero skin weights; `second_clip`: a copy of the clip with other
/// morph weights follows it.
fn morphed_rigged_simple(dir: &Path, weightless: bool, second_clip: bool) -> (PathBuf, Parts) {
    let input = samples().join("RiggedSimple/RiggedSimple.glb");
    let (json, bin) = glb_chunks(&std::fs::read(&input).unwrap());
    let doc = load(&input);
    let prim = json["meshes"][0]["primitives"][0].clone();
    let attr = |name: &str| prim["attributes"][name].as_u64().unwrap() as usize;
    let pos = values(&doc, attr("POSITION"));
    let joints = values(&doc, attr("JOINTS_0"));
    let mut weights = values(&doc, attr("WEIGHTS_0"));
    let n = pos.len() / 3;
    // the cylinder's axis: the coordinate of largest extent
    let extent = |c: usize| {
        let x = (0..n).map(|i| pos[3 * i + c]);
        x.clone().fold(f64::MIN, f64::max) - x.fold(f64::MAX, f64::min)
    };
    let axis = (0..3)
        .max_by(|&a, &b| extent(a).total_cmp(&extent(b)))
        .unwrap();
    let along = |i: usize| pos[3 * i + axis];
    let lo = (0..n).map(along).fold(f64::MAX, f64::min);
    let len = extent(axis);
    let wholly_on = |i: usize, j: u32| {
        (0..4).any(|c| joints[4 * i + c] as u32 == j && weights[4 * i + c] == 1.0)
    };
    let part = |j: u32, from: f64, to: f64| -> (u32, Vec<usize>) {
        let v: Vec<usize> = (0..n)
            .filter(|&i| wholly_on(i, j) && (from..to).contains(&((along(i) - lo) / len)))
            .collect();
        assert!(v.len() >= 8, "part on joint {j}: {} vertices", v.len());
        (j, v)
    };
    let parts = Parts {
        parts: vec![part(0, 0.0, 0.2), part(1, 0.8, 1.01)],
    };

    let mut g = Gltf { json, bin };
    // the sample's views are kept as they are: new data goes after them
    let shifts = [[0.1 * len, 0.0, 0.0], [0.0, 0.05 * len, -0.05 * len]];
    let mut targets = Vec::new();
    for ((_, verts), t) in parts.parts.iter().zip(shifts) {
        let mut d = vec![0f32; 3 * n];
        for &i in verts {
            for c in 0..3 {
                d[3 * i + c] = t[c] as f32;
            }
        }
        let a = g.floats_with_bounds(&d, "VEC3");
        targets.push(json!({"POSITION": a}));
    }
    g.json["meshes"][0]["primitives"][0]["targets"] = Value::Array(targets);
    g.json["meshes"][0]["weights"] = json!([0.0, 0.0]);
    if weightless {
        let i = parts.parts[0].1[0];
        weights[4 * i..4 * i + 4].iter_mut().for_each(|w| *w = 0.0);
        let w: Vec<f32> = weights.iter().map(|&x| x as f32).collect();
        let a = g.floats(&w, "VEC4");
        g.json["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"] = json!(a);
    }
    if second_clip {
        let mut copy = g.json["animations"][0].clone();
        copy["name"] = json!("again");
        g.json["animations"].as_array_mut().unwrap().push(copy);
    }
    // weights over each clip's own key times
    let input = g.json["animations"][0]["samplers"][0]["input"]
        .as_u64()
        .unwrap() as usize;
    let times = values(&doc, input);
    for (c, speed) in [(0, 0.3), (1, 0.7)]
        .into_iter()
        .take(1 + second_clip as usize)
    {
        let mu: Vec<f32> = (0..times.len())
            .flat_map(|p| {
                let x = p as f64 * speed;
                [x.sin().abs() as f32, (0.5 + 0.5 * (1.7 * x).cos()) as f32]
            })
            .collect();
        let out = g.floats(&mu, "SCALAR");
        let anim = &mut g.json["animations"][c];
        let sampler = anim["samplers"].as_array().unwrap().len();
        anim["samplers"]
            .as_array_mut()
            .unwrap()
            .push(json!({"input": input, "output": out, "interpolation": "LINEAR"}));
        anim["channels"]
            .as_array_mut()
            .unwrap()
            .push(json!({"sampler": sampler, "target": {"node": 2, "path": "weights"}}));
    }
    (g.write_glb(dir, "morphed.glb"), parts)
}

/// The written file's rig against the input's: the same nodes (a new child aside, skinned
/// mesh leaves moved to the scene root), joints and inverse bind matrices first, the same
/// samples on every input track.
fn assert_rig_kept(input: &GltfFile, output: &GltfFile, added: usize) {
    let (ij, oj) = (input.json(), output.json());
    let in_nodes = ij["nodes"].as_array().unwrap();
    let out_nodes = oj["nodes"].as_array().unwrap();
    assert_eq!(out_nodes.len(), in_nodes.len() + added);
    let skinned_leaf = |c: &Value| {
        let n = &in_nodes[c.as_u64().unwrap() as usize];
        n.get("skin").is_some() && n.get("children").is_none()
    };
    let roots = &oj["scenes"][0]["nodes"];
    for (a, b) in in_nodes.iter().zip(out_nodes) {
        let strip = |n: &Value| {
            let mut n = n.clone();
            n.as_object_mut().unwrap().remove("children");
            n
        };
        assert_eq!(strip(a), strip(b));
        let children = |n: &Value| n["children"].as_array().cloned().unwrap_or_default();
        let (stay, moved): (Vec<Value>, Vec<Value>) =
            children(a).into_iter().partition(|c| !skinned_leaf(c));
        assert_eq!(stay, children(b)[..stay.len()]);
        for m in moved {
            assert!(
                !children(b).contains(&m),
                "skinned leaf {m} still below a node"
            );
            assert!(roots.as_array().unwrap().contains(&m), "{m} is not a root");
        }
    }
    let (is, os) = (&ij["skins"][0], &oj["skins"][0]);
    let in_joints = is["joints"].as_array().unwrap();
    assert_eq!(
        in_joints[..],
        os["joints"].as_array().unwrap()[..in_joints.len()]
    );
    let ibm =
        |d: &GltfFile, s: &Value| values(d, s["inverseBindMatrices"].as_u64().unwrap() as usize);
    let (a, b) = (ibm(input, is), ibm(output, os));
    assert_eq!(a[..], b[..a.len()]);
    assert_eq!(b.len(), 16 * (in_joints.len() + added));
    assert_tracks_kept(input, output, added);
}

/// Every clip of `output` has the input's tracks (those not on morph weights) with the same
/// samples, and a translation and a rotation track for each of the `added` new joints.
fn assert_tracks_kept(input: &GltfFile, output: &GltfFile, added: usize) {
    let new_nodes = input.json()["nodes"].as_array().unwrap().len() as u64;
    let tracks = |d: &GltfFile, a: usize| -> Vec<(u64, String, Vec<f64>, Vec<f64>)> {
        let anim = &d.json()["animations"][a];
        let mut t: Vec<_> = anim["channels"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|c| c["target"]["path"] != "weights")
            .map(|c| {
                let smp = &anim["samplers"][c["sampler"].as_u64().unwrap() as usize];
                let acc = |k: &str| values(d, smp[k].as_u64().unwrap() as usize);
                (
                    c["target"]["node"].as_u64().unwrap(),
                    c["target"]["path"].as_str().unwrap().to_string(),
                    acc("input"),
                    acc("output"),
                )
            })
            .collect();
        t.sort_by(|a, b| (a.0, &a.1).cmp(&(b.0, &b.1)));
        t
    };
    let clips = input.json()["animations"].as_array().unwrap().len();
    assert_eq!(output.json()["animations"].as_array().unwrap().len(), clips);
    for a in 0..clips {
        let (ti, to) = (tracks(input, a), tracks(output, a));
        let kept: Vec<_> = to.iter().filter(|t| t.0 < new_nodes).cloned().collect();
        assert_eq!(ti, kept, "clip {a}");
        assert_eq!(
            to.len() - kept.len(),
            2 * added,
            "clip {a}: a translation and a rotation track each"
        );
    }
}

#[test]
fn morph_parts_become_joints_on_the_kept_rig() {
    let dir = tempfile::tempdir().unwrap();
    let (input, parts) = morphed_rigged_simple(dir.path(), false, false);
    let output = dir.path().join("out.glb");
    let report = dir.path().join("r.json");
    let out = skinfit(&[
        "compress",
        s(&input),
        s(&output),
        "--keep-skeleton",
        "--bones",
        "2",
        "--report",
        s(&report),
        "--quiet",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r = common::report(&report);
    let k = &r["keep_skeleton"];
    assert_eq!(k["kept_joints"], 2);
    assert_eq!(k["added_joints"], 2);
    assert_eq!(r["max_influences"], 4, "K is 4 whatever the joints added");
    let (error, dropped) = (
        r["error"]["rms"].as_f64().unwrap(),
        k["dropped_morphs_error"]["rms"].as_f64().unwrap(),
    );
    assert!(dropped > 1e-3, "the morphs move the mesh: {dropped}");
    assert!(
        error <= 1e-3 * dropped,
        "written {error} against dropping the morphs {dropped}"
    );

    let (before, after) = (load(&input), load(&output));
    assert_rig_kept(&before, &after, 2);
    let mesh = &after.json()["meshes"][0];
    assert!(mesh["primitives"][0].get("targets").is_none());
    assert!(mesh.get("weights").is_none());
    // each new joint hangs under the joint its part is bound to
    let nodes = after.json()["nodes"].as_array().unwrap();
    let skin_joints: Vec<u64> = after.json()["skins"][0]["joints"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j.as_u64().unwrap())
        .collect();
    for &new in &skin_joints[2..] {
        let parent = nodes
            .iter()
            .position(|n| {
                n["children"]
                    .as_array()
                    .is_some_and(|c| c.contains(&json!(new)))
            })
            .unwrap() as u64;
        assert!(skin_joints[..2].contains(&parent));
    }

    // weights off the morphed vertices exactly as read from the input
    let read = |p: &Path| read_gltf(p, &ReadOptions::default()).unwrap();
    let (a, b) = (read(&input), read(&output));
    let (wa, wb) = (
        &a.groups[0].rig.as_ref().unwrap().skinning.weights,
        &b.groups[0].rig.as_ref().unwrap().skinning.weights,
    );
    let nonzero = |w: &skinfit_core::Weights, i: usize| -> Vec<(usize, f64)> {
        w.vertex(i).filter(|p| p.1 > 0.0).collect()
    };
    let mut moved_to_new = 0;
    for i in 0..wa.num_vertices() {
        if parts.moved(i) {
            moved_to_new += nonzero(wb, i).iter().any(|p| p.0 >= 2) as usize;
        } else {
            assert_eq!(nonzero(wa, i), nonzero(wb, i), "vertex {i}");
        }
    }
    assert!(moved_to_new > 0);
}

/// Runs `compress --keep-skeleton` with `flags` and returns its JSON report.
fn keep(input: &Path, output: &Path, flags: &[&str]) -> Value {
    let report = output.with_extension("json");
    let mut args = vec![
        "compress",
        s(input),
        s(output),
        "--keep-skeleton",
        "--quiet",
    ];
    args.extend_from_slice(&["--report", s(&report)]);
    args.extend_from_slice(flags);
    let out = skinfit(&args);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    common::report(&report)
}

/// The written RMS error and that of dropping the morphs.
fn errors(r: &Value) -> (f64, f64) {
    (
        r["error"]["rms"].as_f64().unwrap(),
        r["keep_skeleton"]["dropped_morphs_error"]["rms"]
            .as_f64()
            .unwrap(),
    )
}

#[test]
fn every_clip_moves_the_same_added_joints() {
    let dir = tempfile::tempdir().unwrap();
    let (input, _) = morphed_rigged_simple(dir.path(), false, true);
    let output = dir.path().join("out.glb");
    let r = keep(&input, &output, &["--bones", "2"]);
    assert_eq!(r["frames"], 100, "both clips are read");
    let (error, dropped) = errors(&r);
    assert!(
        error <= 1e-3 * dropped,
        "written {error} against dropping the morphs {dropped}"
    );
    let doc = load(&output);
    let joints = doc.json()["skins"][0]["joints"].clone();
    let new: Vec<&Value> = joints.as_array().unwrap()[2..].iter().collect();
    for anim in doc.json()["animations"].as_array().unwrap() {
        let targets: Vec<(Value, Value)> = anim["channels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| (c["target"]["node"].clone(), c["target"]["path"].clone()))
            .collect();
        for n in &new {
            for path in ["translation", "rotation"] {
                assert!(
                    targets.contains(&((*n).clone(), json!(path))),
                    "{}",
                    anim["name"]
                );
            }
        }
        assert!(!targets.iter().any(|t| t.1 == "weights"));
    }
}

#[test]
fn an_error_target_chooses_the_number_of_joints() {
    let dir = tempfile::tempdir().unwrap();
    let (input, _) = morphed_rigged_simple(dir.path(), false, false);
    let output = dir.path().join("out.glb");
    // one joint cannot move both parts: the search needs the second
    let r = keep(&input, &output, &["--max-error", "0.0001"]);
    assert_eq!(r["keep_skeleton"]["added_joints"], 2);
    assert_eq!(r["search"]["met"], true);
    assert!(errors(&r).0 <= 1e-4);
}

#[test]
fn keep_skeleton_refuses_what_it_cannot_keep() {
    let dir = tempfile::tempdir().unwrap();
    let (weightless, _) = morphed_rigged_simple(dir.path(), true, false);
    let cases: [(PathBuf, &[&str], &str); 4] = [
        (
            samples().join("AnimatedMorphCube/AnimatedMorphCube.gltf"),
            &[],
            "has no skin",
        ),
        (
            samples().join("RiggedSimple/RiggedSimple.glb"),
            &[],
            "needs animated morph targets",
        ),
        (weightless, &[], "no skin weights"),
        (
            samples().join("RiggedSimple/RiggedSimple.glb"),
            &["--init", "given-bones"],
            "drop --init given-bones",
        ),
    ];
    for (k, (input, extra, message)) in cases.iter().enumerate() {
        let output = dir.path().join(format!("bad{k}.glb"));
        let mut args = vec![
            "compress",
            s(input),
            s(&output),
            "--keep-skeleton",
            "--quiet",
        ];
        args.extend_from_slice(extra);
        let out = skinfit(&args);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{input:?}: {stderr}");
        assert!(stderr.contains(message), "{input:?}: {stderr}");
        assert!(!output.exists());
    }
}

/// The shipped RobotExpressive with its face expressions animated in every clip: angry, then
/// surprised, then sad, each a sine bump over a third of the clip (its clips keep the morph
/// weights at 0).
fn expressive_robot(dir: &Path) -> PathBuf {
    let input = samples().join("RobotExpressive/RobotExpressive.glb");
    let doc = load(&input);
    let (json, bin) = glb_chunks(&std::fs::read(&input).unwrap());
    let mut g = Gltf { json, bin };
    let anims = g.json["animations"].as_array().unwrap().len();
    for a in 0..anims {
        let channels = g.json["animations"][a]["channels"]
            .as_array()
            .unwrap()
            .clone();
        for ch in channels.iter().filter(|c| c["target"]["path"] == "weights") {
            let smp = ch["sampler"].as_u64().unwrap() as usize;
            let input = g.json["animations"][a]["samplers"][smp]["input"]
                .as_u64()
                .unwrap();
            let times = values(&doc, input as usize);
            let end = times.last().copied().unwrap_or(1.0).max(1e-6);
            let bump = |u: f64, from: f64| {
                (std::f64::consts::PI * ((u - from) * 3.0).clamp(0.0, 1.0)).sin()
            };
            let mu: Vec<f32> = times
                .iter()
                .flat_map(|t| [0.0, 1.0 / 3.0, 2.0 / 3.0].map(|from| bump(t / end, from) as f32))
                .collect();
            let out = g.floats(&mu, "SCALAR");
            g.json["animations"][a]["samplers"][smp]["output"] = json!(out);
        }
    }
    // the sample's accessors and views stay where they are: new ones follow them
    g.write_glb(dir, "expressive.glb")
}

#[test]
fn a_real_face_keeps_its_robot() {
    let dir = tempfile::tempdir().unwrap();
    let input = expressive_robot(dir.path());
    let output = dir.path().join("out.glb");
    let r = keep(&input, &output, &["--bones", "6"]);
    let (error, dropped) = errors(&r);
    assert!(dropped > 0.01, "the expressions move the face: {dropped}");
    assert!(
        error <= 0.1 * dropped,
        "written {error} against dropping the morphs {dropped}"
    );
    assert_eq!(r["keep_skeleton"]["added_joints"], 6);

    let (before, after) = (load(&input), load(&output));
    assert_tracks_kept(&before, &after, 6);
    let (bj, aj) = (before.json(), after.json());
    // every node stays (the face's node hands its mesh to a new root node of its name)
    let in_nodes = bj["nodes"].as_array().unwrap();
    let out_nodes = aj["nodes"].as_array().unwrap();
    assert_eq!(out_nodes.len(), in_nodes.len() + 6 + 1);
    for (a, b) in in_nodes.iter().zip(out_nodes) {
        for key in ["name", "translation", "rotation", "scale", "matrix", "skin"] {
            assert_eq!(a.get(key), b.get(key), "{key} of {}", a["name"]);
        }
    }
    // the faces' nodes handed their mesh to new root nodes of their names
    let lost: Vec<&Value> = in_nodes
        .iter()
        .zip(out_nodes)
        .filter(|(a, b)| a.get("mesh").is_some() && b.get("mesh").is_none())
        .map(|(a, _)| &a["name"])
        .collect();
    assert_eq!(lost.len(), 1);
    let holder = &out_nodes[out_nodes.len() - 1];
    assert_eq!(&holder["name"], lost[0]);
    let scene_roots = aj["scenes"][0]["nodes"].as_array().unwrap();
    assert!(scene_roots.contains(&json!(out_nodes.len() - 1)));
    // and every skinned mesh (the hands too) is on a root node, where glTF wants it
    for (i, n) in out_nodes.iter().enumerate() {
        if n.get("skin").is_some() {
            assert!(
                scene_roots.contains(&json!(i)),
                "skinned {} is not a root",
                n["name"]
            );
        }
    }
    // the input's skins (the hands) as they were, and one new one for the face
    let skins = |j: &Value| j["skins"].as_array().unwrap().clone();
    assert_eq!(skins(aj).len(), skins(bj).len() + 1);
    for (a, b) in skins(bj).iter().zip(skins(aj)) {
        assert_eq!(
            (&a["joints"], &a["skeleton"]),
            (&b["joints"], &b["skeleton"])
        );
        let ibm = |d: &GltfFile, s: &Value| {
            values(d, s["inverseBindMatrices"].as_u64().unwrap() as usize)
        };
        assert_eq!(ibm(&before, a), ibm(&after, &b));
    }
    let weights_channels = aj["animations"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|a| a["channels"].as_array().unwrap().clone())
        .filter(|c| c["target"]["path"] == "weights")
        .count();
    assert!(weights_channels < 42, "the face's weights channels go");
}

#[test]
fn meshes_sharing_a_skin_each_add_their_joints_to_it() {
    let dir = tempfile::tempdir().unwrap();
    let (one, _) = morphed_rigged_simple(dir.path(), false, false);
    // a second mesh like the first on the same skin, its morphs driven by the same curve
    let (json, bin) = glb_chunks(&std::fs::read(&one).unwrap());
    let mut g = Gltf { json, bin };
    let mesh = g.json["meshes"][0].clone();
    let m = g.push("meshes", mesh);
    let node = g.push("nodes", json!({"name": "Twin", "mesh": m, "skin": 0}));
    g.json["nodes"][1]["children"]
        .as_array_mut()
        .unwrap()
        .push(json!(node));
    let anim = &mut g.json["animations"][0];
    let morph = anim["channels"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["target"]["path"] == "weights")
        .unwrap()
        .clone();
    let mut twin = morph;
    twin["target"]["node"] = json!(node);
    anim["channels"].as_array_mut().unwrap().push(twin);
    let input = g.write_glb(dir.path(), "twins.glb");

    let output = dir.path().join("out.glb");
    let r = keep(&input, &output, &["--bones", "2"]);
    assert_eq!(r["keep_skeleton"]["added_joints"], 4);
    let (error, dropped) = errors(&r);
    assert!(
        error <= 1e-3 * dropped,
        "written {error} against dropping the morphs {dropped}"
    );
    let doc = load(&output);
    assert_eq!(doc.json()["skins"].as_array().unwrap().len(), 1);
    assert_eq!(
        doc.json()["skins"][0]["joints"].as_array().unwrap().len(),
        6
    );
}

#[test]
fn the_file_is_the_same_for_any_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let input = expressive_robot(dir.path());
    let written: Vec<Vec<u8>> = ["1", "2"]
        .iter()
        .map(|threads| {
            let output = dir.path().join(format!("out{threads}.glb"));
            keep(&input, &output, &["--bones", "3", "--threads", threads]);
            std::fs::read(&output).unwrap()
        })
        .collect();
    assert!(written[0] == written[1]);
}
