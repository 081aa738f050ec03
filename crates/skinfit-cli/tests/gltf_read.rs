//! The glTF reader on small documents built here: interpolation modes, hierarchy, skins,
//! sparse and quantized accessors, buffer sources, and malformed input (errors, no panics).

use serde_json::{json, Value};
use skinfit_cli::io::gltf::accessor::Accessors;
use skinfit_cli::io::gltf::doc::GltfFile;
use skinfit_cli::io::gltf::read::read_gltf;
use skinfit_cli::io::source::SkeletonParent;
use skinfit_cli::io::ReadOptions;
use std::path::Path;

mod common;
use common::Gltf as Doc;

const TRI: [f32; 9] = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0];

/// A triangle with two POSITION morph targets (+x and +y·2 on every vertex) on node 1, a
/// child of node 0 (translated by (0, 0, 5)), weights animated by `interp` with keys at
/// 0, 1, 2 s: (0,0), (1,0.5), (0,1) (CUBICSPLINE: those values with tangents `tangent`).
fn morph_doc(interp: &str, tangent: f32) -> Doc {
    let mut d = Doc::default();
    let pos = d.floats(&TRI, "VEC3");
    let t0 = d.floats(&[1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0], "VEC3");
    let t1 = d.floats(&[0.0, 2.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0, 0.0], "VEC3");
    let idx = d.indices_u16(&[0, 1, 2]);
    let keys = d.floats(&[0.0, 1.0, 2.0], "SCALAR");
    let vals: Vec<f32> = [[0.0, 0.0], [1.0, 0.5], [0.0, 1.0]]
        .iter()
        .flat_map(|v| {
            if interp == "CUBICSPLINE" {
                vec![tangent, tangent, v[0], v[1], tangent, tangent]
            } else {
                v.to_vec()
            }
        })
        .collect();
    let out = d.floats(&vals, "SCALAR");
    d.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos}, "indices": idx,
        "targets": [{"POSITION": t0}, {"POSITION": t1}]}], "weights": [0.0, 0.0]}]);
    d.json["nodes"] =
        json!([{"children": [1], "translation": [0.0, 0.0, 5.0]}, {"mesh": 0, "name": "tri"}]);
    d.json["scenes"] = json!([{"nodes": [0]}]);
    d.json["animations"] = json!([{"name": "w", "samplers": [{"input": keys, "output": out, "interpolation": interp}],
        "channels": [{"sampler": 0, "target": {"node": 1, "path": "weights"}}]}]);
    d
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-6
}

/// Vertex 0 of every frame, world space.
fn vertex0(path: &Path, opts: &ReadOptions) -> Vec<[f32; 3]> {
    let s = read_gltf(path, opts).unwrap();
    let n = s.num_vertices();
    s.world_frames().chunks(n).map(|f| f[0]).collect()
}

#[test]
fn morph_weights_linear_step_cubic() {
    let dir = tempfile::tempdir().unwrap();
    let fps = ReadOptions {
        fps: Some(2.0),
        ..Default::default()
    };
    // world = (w0, 2·w1, 5) for vertex 0.
    let lin = vertex0(
        &morph_doc("LINEAR", 0.0).write_glb(dir.path(), "lin.glb"),
        &fps,
    );
    let expect_lin = [(0.0, 0.0), (0.5, 0.25), (1.0, 0.5), (0.5, 0.75), (0.0, 1.0)];
    assert_eq!(lin.len(), 5);
    for (v, (w0, w1)) in lin.iter().zip(expect_lin) {
        assert!(
            close(v[0] as f64, w0) && close(v[1] as f64, 2.0 * w1) && close(v[2] as f64, 5.0),
            "{v:?}"
        );
    }
    let step = vertex0(
        &morph_doc("STEP", 0.0).write_glb(dir.path(), "step.glb"),
        &fps,
    );
    let expect_step = [(0.0, 0.0), (0.0, 0.0), (1.0, 0.5), (1.0, 0.5), (0.0, 1.0)];
    for (v, (w0, w1)) in step.iter().zip(expect_step) {
        assert!(
            close(v[0] as f64, w0) && close(v[1] as f64, 2.0 * w1),
            "{v:?}"
        );
    }
    // Hermite with all tangents 1: at u = 0.5 between keys 0 and 1 (Δt = 1),
    // w = 0.5·(v0 + v1) + 0.125·(b0 − a1)·Δt = 0.5·v0 + 0.5·v1 (b0 = a1).
    let cubic = vertex0(
        &morph_doc("CUBICSPLINE", 1.0).write_glb(dir.path(), "cubic.glb"),
        &fps,
    );
    assert!(
        close(cubic[1][0] as f64, 0.5) && close(cubic[1][1] as f64, 0.5),
        "{:?}",
        cubic[1]
    );
    assert!(close(cubic[2][0] as f64, 1.0) && close(cubic[4][1] as f64, 2.0));
    // Zero tangents at u = 0.25: s = 3u² − 2u³ = 0.15625 of the way.
    let cubic0 = vertex0(
        &morph_doc("CUBICSPLINE", 0.0).write_glb(dir.path(), "cubic0.glb"),
        &ReadOptions {
            fps: Some(4.0),
            ..Default::default()
        },
    );
    assert!(close(cubic0[1][0] as f64, 0.15625), "{:?}", cubic0[1]);
}

#[test]
fn morph_group_is_local_with_node_parent() {
    let dir = tempfile::tempdir().unwrap();
    let s = read_gltf(
        &morph_doc("LINEAR", 0.0).write_glb(dir.path(), "m.glb"),
        &ReadOptions::default(),
    )
    .unwrap();
    assert_eq!(s.groups.len(), 1);
    let g = &s.groups[0];
    assert_eq!(g.parent, SkeletonParent::Node(1));
    assert_eq!(s.clips[0].times, vec![0.0, 1.0, 2.0]);
    // Local frames exclude the parent's translation; to_world adds it.
    assert_eq!(g.animation.frame(1)[0], [1.0, 1.0, 0.0]);
    assert!(close(g.to_world[1][(2, 3)], 5.0));
    assert_eq!(g.animation.rest[1].x, 1.0);
    assert_eq!(g.animation.triangles, vec![[0, 1, 2]]);
    // merge: world space.
    let m = read_gltf(
        &morph_doc("LINEAR", 0.0).write_glb(dir.path(), "m2.glb"),
        &ReadOptions {
            merge: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(m.groups[0].parent, SkeletonParent::World);
    assert_eq!(m.groups[0].animation.frame(1)[0], [1.0, 1.0, 5.0]);
    assert_eq!(m.world_frames(), s.world_frames());
}

/// Two joints: node 1 (root joint at the origin, translation animated) and node 2 (child at
/// x = 1, rotation about z animated by `interp` from identity to 90°, keys at 0 and 1 s).
/// The mesh node 0 has a translation, which skinning ignores. Vertex 0 at (2,0,0) is fully
/// on joint 1, vertex 1 at (0,0,0) on joint 0, vertex 2 at (1,1,0) half and half.
fn skin_doc(interp: &str) -> Doc {
    let mut d = Doc::default();
    let pos = d.floats(&[2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 0.0], "VEC3");
    let joints = d.accessor(&[1, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0], 5121, "VEC4", 3);
    // Weights as normalized u8 (KHR_mesh_quantization style): 255 = 1, 128+127.
    let weights = d.accessor_normalized(
        &[255, 0, 0, 0, 255, 0, 0, 0, 128, 127, 0, 0],
        5121,
        "VEC4",
        3,
    );
    let mut ibm = vec![0f32; 32];
    for j in 0..2 {
        for k in 0..4 {
            ibm[16 * j + 5 * k] = 1.0;
        }
    }
    ibm[16 + 12] = -1.0; // joint 1 bind global = T(1,0,0)
    let ibm = d.floats(&ibm, "MAT4");
    let keys = d.floats(&[0.0, 1.0], "SCALAR");
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let rot = if interp == "CUBICSPLINE" {
        let z = [0.0f32; 4];
        [z, [0.0, 0.0, 0.0, 1.0], z, z, [0.0, 0.0, h, h], z].concat()
    } else {
        vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, h, h]
    };
    let rot = d.floats(&rot, "VEC4");
    let tr = d.floats(&[0.0, 0.0, 0.0, 0.0, 0.0, 3.0], "VEC3");
    d.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": joints, "WEIGHTS_0": weights}}]}]);
    d.json["skins"] = json!([{"joints": [1, 2], "inverseBindMatrices": ibm}]);
    d.json["nodes"] = json!([{"mesh": 0, "skin": 0, "translation": [10.0, 0.0, 0.0]}, {"children": [2]}, {"translation": [1.0, 0.0, 0.0]}]);
    d.json["scenes"] = json!([{"nodes": [0, 1]}]);
    d.json["animations"] = json!([{"samplers": [{"input": keys, "output": rot, "interpolation": interp}, {"input": keys, "output": tr}],
        "channels": [{"sampler": 0, "target": {"node": 2, "path": "rotation"}}, {"sampler": 1, "target": {"node": 1, "path": "translation"}}]}]);
    d
}

#[test]
fn skinned_rotation_linear_step_cubic() {
    let dir = tempfile::tempdir().unwrap();
    let opts = ReadOptions {
        fps: Some(4.0),
        ..Default::default()
    };
    for interp in ["LINEAR", "STEP", "CUBICSPLINE"] {
        let s = read_gltf(&skin_doc(interp).write_glb(dir.path(), "s.glb"), &opts).unwrap();
        assert_eq!(s.clips[0].name, "animation_0");
        let g = &s.groups[0];
        assert_eq!(g.parent, SkeletonParent::World);
        assert_eq!(g.animation.num_frames(), 5);
        for p in 0..5 {
            let u = p as f64 / 4.0;
            let theta = match interp {
                "LINEAR" => u * std::f64::consts::FRAC_PI_2,
                "STEP" if p < 4 => 0.0,
                "STEP" => std::f64::consts::FRAC_PI_2,
                _ => {
                    // normalize((1 − s)·q0 + s·q1), s = 3u² − 2u³ (zero tangents).
                    let s = 3.0 * u * u - 2.0 * u * u * u;
                    let h = std::f64::consts::FRAC_1_SQRT_2;
                    let (z, w) = (s * h, 1.0 - s + s * h);
                    2.0 * z.atan2(w)
                }
            };
            let tz = 3.0 * u;
            let v = g.animation.frame(p);
            let want0 = [1.0 + theta.cos(), theta.sin(), tz];
            for c in 0..3 {
                assert!(
                    close(v[0][c] as f64, want0[c]),
                    "{interp} frame {p}: {:?} vs {want0:?}",
                    v[0]
                );
            }
            assert!(close(v[1][2] as f64, tz) && close(v[1][0] as f64, 0.0));
            // vertex 2: 128/255 on joint 0, giving (1, 1); 127/255 on joint 1, giving
            // T(1,0,0)·R(θ)·(0, 1, 0) = (1 − sin θ, cos θ).
            let (w0, w1) = (128.0 / 255.0, 127.0 / 255.0);
            let x = w0 + w1 * (1.0 - theta.sin());
            let y = w0 + w1 * theta.cos();
            assert!(
                close(v[2][0] as f64, x) && close(v[2][1] as f64, y),
                "{interp} {p}: {:?}",
                v[2]
            );
        }
        // The rig reproduces the frames: Σ w S_j rest.
        let rig = g.rig.as_ref().unwrap();
        assert_eq!(rig.joints, vec![1, 2]);
        let again = rig.skinning.deform_all(&g.animation.rest);
        for (a, b) in again.iter().zip(&g.animation.frames) {
            assert!((0..3).all(|c| (a[c] - b[c]).abs() < 1e-6));
        }
    }
}

#[test]
fn the_rig_reproduces_the_frames_under_a_moved_skeleton_root() {
    // The skeleton hangs under node 3, turned and moved at rest while the inverse bind
    // matrices stay those of the skeleton at the origin (as CesiumMan's Z-up root does):
    // every joint then maps the stored mesh by one matrix M at rest, the rest shape is the
    // mesh mapped by M, and the input's own bones must map that rest shape to each frame.
    let dir = tempfile::tempdir().unwrap();
    let mut d = skin_doc("LINEAR");
    d.json["nodes"]
        .as_array_mut()
        .unwrap()
        .push(json!({"children": [1], "translation": [0.0, 5.0, 0.0], "rotation": [0.0, 0.0, 0.38268343, 0.9238795]}));
    d.json["scenes"] = json!([{"nodes": [0, 3]}]);
    let opts = ReadOptions {
        fps: Some(4.0),
        ..Default::default()
    };
    let s = read_gltf(&d.write_glb(dir.path(), "moved.glb"), &opts).unwrap();
    let g = &s.groups[0];
    // the rest shape is the mesh where the skeleton holds it: vertex 1 (on joint 0) at M·0
    let r1 = g.animation.rest[1];
    assert!((r1.x).abs() < 1e-6 && (r1.y - 5.0).abs() < 1e-6, "{r1:?}");
    let rig = g.rig.as_ref().unwrap();
    let again = rig.skinning.deform_all(&g.animation.rest);
    for (a, b) in again.iter().zip(&g.animation.frames) {
        assert!((0..3).all(|c| (a[c] - b[c]).abs() < 1e-5), "{a:?} vs {b:?}");
    }
}

#[test]
fn sparse_and_quantized_accessors() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = Doc::default();
    // i8 normalized VEC3 with byteStride 4: (−128 → −1, 127 → 1, 0).
    let v = d.view(&[0x80, 0x7f, 0x00, 0xee, 0x40, 0xc0, 0x00, 0xee], Some(4));
    let a_i8 = d.push("accessors", json!({"bufferView": v, "componentType": 5120, "normalized": true, "type": "VEC3", "count": 2}));
    let a_u16n = d.accessor_normalized(&[0xff, 0xff, 0x00, 0x00], 5123, "VEC2", 1);
    let a_i16n = d.accessor_normalized(&[0x00, 0x80, 0xff, 0x7f], 5122, "VEC2", 1);
    let a_u32 = d.accessor(&70000u32.to_le_bytes(), 5125, "SCALAR", 1);
    // MAT2 of i8: each column padded to 4 bytes.
    let a_mat2 = d.accessor(&[1, 2, 0, 0, 3, 4, 0, 0], 5120, "MAT2", 1);
    // Sparse without bufferView: zeros with element 2 = (7, 8, 9).
    let si = d.view(&2u16.to_le_bytes(), None);
    let sv = d.view(
        &[7f32, 8.0, 9.0]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect::<Vec<_>>(),
        None,
    );
    let a_sparse = d.push("accessors", json!({"componentType": 5126, "type": "VEC3", "count": 3,
        "sparse": {"count": 1, "indices": {"bufferView": si, "componentType": 5123}, "values": {"bufferView": sv}}}));
    let base = d.floats(&[1.0; 9], "VEC3");
    let a_sparse_on_base = d.push("accessors", json!({"bufferView": d.json["accessors"][base]["bufferView"], "componentType": 5126, "type": "VEC3", "count": 3,
        "sparse": {"count": 1, "indices": {"bufferView": si, "componentType": 5123}, "values": {"bufferView": sv}}}));
    let path = d.write_glb(dir.path(), "acc.glb");
    let file = GltfFile::load(&path).unwrap();
    let acc = Accessors::new(&file);
    let r = |i: usize| acc.read(i, "test").unwrap().values;
    assert_eq!(
        r(a_i8),
        vec![-1.0, 1.0, 0.0, 64.0 / 127.0, -64.0 / 127.0, 0.0]
    );
    assert_eq!(r(a_u16n), vec![1.0, 0.0]);
    assert_eq!(r(a_i16n), vec![-1.0, 1.0]);
    assert_eq!(r(a_u32), vec![70000.0]);
    assert_eq!(r(a_mat2), vec![1.0, 2.0, 3.0, 4.0]);
    assert_eq!(
        r(a_sparse),
        vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 7.0, 8.0, 9.0]
    );
    assert_eq!(
        r(a_sparse_on_base),
        vec![1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 7.0, 8.0, 9.0]
    );
}

#[test]
fn sparse_morph_target_and_quantized_weights() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = Doc::default();
    let pos = d.floats(&TRI, "VEC3");
    let si = d.view(&[1u8], None);
    let sv = d.view(
        &[0f32, 0.0, 4.0]
            .iter()
            .flat_map(|x| x.to_le_bytes())
            .collect::<Vec<_>>(),
        None,
    );
    let target = d.push("accessors", json!({"componentType": 5126, "type": "VEC3", "count": 3,
        "sparse": {"count": 1, "indices": {"bufferView": si, "componentType": 5121}, "values": {"bufferView": sv}}}));
    let keys = d.floats(&[0.0, 1.0], "SCALAR");
    let out = d.accessor_normalized(&[0, 255], 5121, "SCALAR", 2);
    d.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": target}]}]}]);
    d.json["nodes"] = json!([{"mesh": 0}]);
    d.json["scenes"] = json!([{"nodes": [0]}]);
    d.json["animations"] = json!([{"samplers": [{"input": keys, "output": out}], "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    let s = read_gltf(&d.write_glb(dir.path(), "sp.glb"), &ReadOptions::default()).unwrap();
    let f = s.world_frames();
    assert_eq!(
        &f[3..6],
        &[[0.0, 0.0, 0.0], [1.0, 0.0, 4.0], [0.0, 1.0, 0.0]]
    );
    // implicit indices
    assert_eq!(s.groups[0].animation.triangles, vec![[0, 1, 2]]);
}

#[test]
fn buffers_from_data_uri_and_external_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = morph_doc("LINEAR", 0.0);
    let glb = read_gltf(&d.write_glb(dir.path(), "a.glb"), &ReadOptions::default())
        .unwrap()
        .world_frames();
    let uri = read_gltf(
        &d.write_data_uri(dir.path(), "b.gltf"),
        &ReadOptions::default(),
    )
    .unwrap()
    .world_frames();
    let ext = read_gltf(
        &d.write_external(dir.path(), "c.gltf", "my data.bin"),
        &ReadOptions::default(),
    )
    .unwrap()
    .world_frames();
    assert_eq!(glb, uri);
    assert_eq!(glb, ext);
}

#[test]
fn clips_concatenate_and_select() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = morph_doc("LINEAR", 0.0);
    let keys = d.floats(&[0.0, 0.5], "SCALAR");
    let out = d.floats(&[0.0, 1.0, 1.0, 1.0], "SCALAR");
    let anims = d.json["animations"].as_array_mut().unwrap();
    anims.push(json!({"name": "second", "samplers": [{"input": keys, "output": out}], "channels": [{"sampler": 0, "target": {"node": 1, "path": "weights"}}]}));
    let path = d.write_glb(dir.path(), "two.glb");
    let s = read_gltf(&path, &ReadOptions::default()).unwrap();
    let names: Vec<&str> = s.clips.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["w", "second"]);
    let a = &s.groups[0].animation;
    assert_eq!(a.num_frames(), 5);
    assert_eq!((a.clips[1].name.as_str(), a.clips[1].start), ("second", 3));
    assert_eq!(a.frame(4)[0], [1.0, 2.0, 0.0]);
    let one = read_gltf(
        &path,
        &ReadOptions {
            clip: Some("second".into()),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(one.clips.len(), 1);
    assert_eq!(one.clips[0].animation, Some(1));
    // frame 0 of the second clip is the rest
    assert_eq!(one.groups[0].animation.rest[0].y, 2.0);
    let err = read_gltf(
        &path,
        &ReadOptions {
            clip: Some("nope".into()),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("w, second"), "{err}");
}

/// The error message of reading `d` (as .glb), which must fail.
fn fails(d: &Doc, dir: &Path) -> String {
    read_gltf(&d.write_glb(dir, "bad.glb"), &ReadOptions::default())
        .unwrap_err()
        .to_string()
}

#[test]
fn malformed_documents_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let dir = dir.path();
    let good = morph_doc("LINEAR", 0.0);
    let bytes = good.glb();
    let write = |name: &str, b: &[u8]| {
        let p = dir.join(name);
        std::fs::write(&p, b).unwrap();
        read_gltf(&p, &ReadOptions::default())
            .unwrap_err()
            .to_string()
    };
    assert!(write("t.glb", &bytes[..bytes.len() - 7]).contains("truncated"));
    assert!(write("t2.glb", &bytes[..5]).contains("truncated"));
    let mut magic = bytes.clone();
    magic[0] = b'x';
    assert!(write("m.glb", &magic).contains("magic"));
    let mut lying = bytes.clone();
    lying[12..16].copy_from_slice(&100000u32.to_le_bytes());
    assert!(write("l.glb", &lying).contains("runs past"));
    assert!(write("j.gltf", b"{\"asset\": ").contains("invalid JSON"));

    let mut d = morph_doc("LINEAR", 0.0);
    d.json["accessors"][0]["byteOffset"] = json!(4096);
    let e = fails(&d, dir);
    assert!(
        e.contains("accessor 0 (POSITION of mesh 0 primitive 0)") && e.contains("exceed"),
        "{e}"
    );

    let mut d = morph_doc("LINEAR", 0.0);
    d.json["bufferViews"][0]["byteLength"] = json!(1 << 20);
    assert!(fails(&d, dir).contains("exceeds buffer 0"));

    let mut d = morph_doc("LINEAR", 0.0);
    let idx = d.indices_u16(&[0, 1, 3]);
    d.json["meshes"][0]["primitives"][0]["indices"] = json!(idx);
    assert!(fails(&d, dir).contains("not below 3"));

    let mut d = morph_doc("LINEAR", 0.0);
    let out = d.floats(&[0.0, 1.0, 2.0], "SCALAR");
    d.json["animations"][0]["samplers"][0]["output"] = json!(out);
    assert!(fails(&d, dir).contains("input/output length mismatch"));

    let mut d = morph_doc("LINEAR", 0.0);
    let keys = d.floats(&[0.0, 1.0, 1.0], "SCALAR");
    d.json["animations"][0]["samplers"][0]["input"] = json!(keys);
    assert!(fails(&d, dir).contains("not increasing"));

    let mut d = morph_doc("LINEAR", 0.0);
    let pos = d.floats(&[f32::NAN, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0], "VEC3");
    d.json["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(pos);
    assert!(fails(&d, dir).contains("not finite"));

    let mut d = morph_doc("LINEAR", 0.0);
    d.json["accessors"][0]["count"] = json!(0);
    assert!(fails(&d, dir).contains("count is 0"));

    let mut d = morph_doc("LINEAR", 0.0);
    d.json["accessors"][0]["count"] = json!(1u64 << 40);
    d.json["accessors"][0]
        .as_object_mut()
        .unwrap()
        .remove("bufferView");
    assert!(fails(&d, dir).contains("exceeds the limit"));

    let mut d = morph_doc("LINEAR", 0.0);
    d.json.as_object_mut().unwrap().remove("animations");
    assert!(fails(&d, dir).contains("no animation"));

    // 2 s at 1e9 fps: refused before any frame time is made.
    let p = morph_doc("LINEAR", 0.0).write_glb(dir, "fps.glb");
    let opts = ReadOptions {
        fps: Some(1e9),
        ..Default::default()
    };
    let e = read_gltf(&p, &opts).unwrap_err().to_string();
    assert!(e.contains("too many frames"), "{e}");

    let mut d = morph_doc("LINEAR", 0.0);
    d.json["nodes"][0]["children"] = json!([0]);
    assert!(!fails(&d, dir).is_empty());

    let mut d = morph_doc("LINEAR", 0.0);
    d.json["meshes"][0]["primitives"][0]["mode"] = json!(1);
    assert!(fails(&d, dir).contains("only TRIANGLES"));

    let mut d = skin_doc("LINEAR");
    d.json["skins"][0]["joints"] = json!([1]);
    assert!(fails(&d, dir).contains("not below 1"));

    // buffers: missing external file, bad base64
    let p = good.write_external(dir, "ext.gltf", "gone.bin");
    std::fs::remove_file(dir.join("gone.bin")).unwrap();
    let e = read_gltf(&p, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("gone.bin"), "{e}");
    let mut j = good.json_with_buffer(None);
    j["buffers"][0]["uri"] = json!("data:application/octet-stream;base64,@@@@");
    assert!(write("b64.gltf", &serde_json::to_vec(&j).unwrap()).contains("base64"));
}

#[test]
fn instances_are_groups_in_scene_order_and_merge() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = morph_doc("LINEAR", 0.0);
    // node 2: a second, animated instance at y = 10 (before node 0 in the scene);
    // node 3: a static instance, which passes through.
    d.json["nodes"].as_array_mut().unwrap().extend([
        json!({"mesh": 0, "translation": [0.0, 10.0, 0.0]}),
        json!({"mesh": 0}),
    ]);
    d.json["scenes"] = json!([{"nodes": [2, 0, 3]}]);
    d.json["animations"][0]["channels"]
        .as_array_mut()
        .unwrap()
        .push(json!({"sampler": 0, "target": {"node": 2, "path": "weights"}}));
    let path = d.write_glb(dir.path(), "inst.glb");
    let s = read_gltf(&path, &ReadOptions::default()).unwrap();
    let nodes: Vec<SkeletonParent> = s.groups.iter().map(|g| g.parent).collect();
    assert_eq!(nodes, [SkeletonParent::Node(2), SkeletonParent::Node(1)]);
    let f = s.world_frames();
    assert_eq!(f.len(), 3 * 6);
    assert_eq!(f[6], [1.0, 11.0, 0.0]); // frame 1, instance at node 2, vertex 0
    assert_eq!(f[9], [1.0, 1.0, 5.0]); // frame 1, instance at node 1, vertex 0
    let m = read_gltf(
        &path,
        &ReadOptions {
            merge: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(m.groups.len(), 1);
    let g = &m.groups[0];
    assert_eq!(g.parent, SkeletonParent::World);
    assert_eq!(
        g.parts
            .iter()
            .map(|p| (p.node, p.offset))
            .collect::<Vec<_>>(),
        [(2, 0), (1, 3)]
    );
    assert_eq!(g.animation.triangles, vec![[0, 1, 2], [3, 4, 5]]);
    assert_eq!(m.world_frames(), f);
}

/// Paths (object keys / array indices) of every number in `v`.
fn number_paths(v: &Value, at: &mut Vec<Value>, out: &mut Vec<Vec<Value>>) {
    match v {
        Value::Number(_) => out.push(at.clone()),
        Value::Array(a) => a.iter().enumerate().for_each(|(i, x)| {
            at.push(json!(i));
            number_paths(x, at, out);
            at.pop();
        }),
        Value::Object(o) => o.iter().for_each(|(k, x)| {
            at.push(json!(k));
            number_paths(x, at, out);
            at.pop();
        }),
        _ => {}
    }
}

/// Every number of two small documents replaced in turn by odd values: each read returns
/// (Ok or Err) and never panics.
#[test]
fn corrupted_numbers_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let replacements = [
        json!(0),
        json!(3),
        json!(-1),
        json!(4294967296u64),
        json!(1e300),
    ];
    let mut reads = 0;
    for base in [morph_doc("CUBICSPLINE", 1.0), skin_doc("LINEAR")] {
        let mut paths = Vec::new();
        number_paths(&base.json, &mut Vec::new(), &mut paths);
        for p in &paths {
            for r in &replacements {
                let mut d = Doc {
                    json: base.json.clone(),
                    bin: base.bin.clone(),
                };
                let mut slot = &mut d.json;
                for k in p {
                    slot = match k {
                        Value::String(s) => &mut slot[s.as_str()],
                        _ => &mut slot[k.as_u64().unwrap() as usize],
                    };
                }
                *slot = r.clone();
                let file = d.write_glb(dir.path(), "c.glb");
                let outcome = std::panic::catch_unwind(|| {
                    read_gltf(&file, &ReadOptions::default()).map(|s| s.world_frames().len())
                });
                assert!(outcome.is_ok(), "panic with {p:?} = {r}");
                reads += 1;
            }
        }
    }
    assert!(reads > 500);
}

/// One joint (node 1, identity bind) carrying a triangle with vertex 0 at (1, 1, 0), keys at 0 and 2 s (Δt = 2):
/// translation CUBICSPLINE (0,0,0) → (4,0,0), out-tangent of key 0 (3,0,0) and in-tangent of
/// key 1 (−1,0,0); scale 1 → 3 by `scale_interp` (CUBICSPLINE: zero tangents); rotation
/// LINEAR identity → 90° about z as normalized i16 (KHR_mesh_quantization animation output).
fn trs_doc(scale_interp: &str) -> Doc {
    let mut d = Doc::default();
    let pos = d.floats(&[1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0], "VEC3");
    let joints = d.accessor(&[0; 12], 5121, "VEC4", 3);
    let weights = d.floats(&[[1.0, 0.0, 0.0, 0.0]; 3].concat(), "VEC4");
    let keys = d.floats(&[0.0, 2.0], "SCALAR");
    let z = [0.0f32; 3];
    let tr = d.floats(
        &[z, z, [3.0, 0.0, 0.0], [-1.0, 0.0, 0.0], [4.0, 0.0, 0.0], z].concat(),
        "VEC3",
    );
    let scale = if scale_interp == "CUBICSPLINE" {
        [z, [1.0; 3], z, z, [3.0; 3], z].concat()
    } else {
        [[1.0; 3], [3.0; 3]].concat()
    };
    let scale = d.floats(&scale, "VEC3");
    let rot: Vec<u8> = [0i16, 0, 0, 32767, 0, 0, 23170, 23170]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let rot = d.accessor_normalized(&rot, 5122, "VEC4", 2);
    d.json["extensionsUsed"] = json!(["KHR_mesh_quantization"]);
    d.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": joints, "WEIGHTS_0": weights}}]}]);
    d.json["skins"] = json!([{"joints": [1]}]);
    d.json["nodes"] = json!([{"mesh": 0, "skin": 0}, {}]);
    d.json["scenes"] = json!([{"nodes": [0, 1]}]);
    d.json["animations"] = json!([{"samplers": [
            {"input": keys, "output": tr, "interpolation": "CUBICSPLINE"},
            {"input": keys, "output": scale, "interpolation": scale_interp},
            {"input": keys, "output": rot}],
        "channels": [{"sampler": 0, "target": {"node": 1, "path": "translation"}},
            {"sampler": 1, "target": {"node": 1, "path": "scale"}},
            {"sampler": 2, "target": {"node": 1, "path": "rotation"}}]}]);
    d
}

#[test]
fn translation_scale_rotation_in_every_mode() {
    let dir = tempfile::tempdir().unwrap();
    let opts = ReadOptions {
        fps: Some(4.0),
        ..Default::default()
    };
    for interp in ["LINEAR", "STEP", "CUBICSPLINE"] {
        let path = trs_doc(interp).write_glb(dir.path(), "trs.glb");
        let v = vertex0(&path, &opts);
        assert_eq!(v.len(), 9, "{interp}");
        for (p, got) in v.iter().enumerate() {
            let u = p as f64 / 8.0;
            let dt = 2.0;
            // Hermite: (2u³−3u²+1)·0 + (u³−2u²+u)·Δt·3 + (−2u³+3u²)·4 + (u³−u²)·Δt·(−1).
            let (h10, h01, h11) = (
                u * u * u - 2.0 * u * u + u,
                3.0 * u * u - 2.0 * u * u * u,
                u * u * u - u * u,
            );
            let tx = h10 * dt * 3.0 + h01 * 4.0 - h11 * dt;
            let s = match interp {
                "LINEAR" => 1.0 + 2.0 * u,
                "STEP" if p < 8 => 1.0,
                "STEP" => 3.0,
                _ => 1.0 + 2.0 * h01,
            };
            // Slerp at the same angular rate: θ = u·90°. The i16 key 23170/32767 is 7e-6
            // off sin 45° (|q|² = 1 + 2e-5, not renormalised, as in three.js): with s = 3
            // that leaves errors up to ~1.2e-4, well below what a wrong mode gives.
            let theta = u * std::f64::consts::FRAC_PI_2;
            // v' = t + R(θ)·s·(1, 1, 0).
            let want = [
                tx + s * (theta.cos() - theta.sin()),
                s * (theta.sin() + theta.cos()),
                0.0,
            ];
            for c in 0..3 {
                assert!(
                    (got[c] as f64 - want[c]).abs() < 3e-4,
                    "{interp} frame {p}: {got:?} vs {want:?}"
                );
            }
        }
    }
}

/// KHR_mesh_quantization geometry: POSITION as u16 integers (stride 8), the morph target as
/// normalized i8 (stride 4), and the node's scale and translation dequantizing both.
#[test]
fn quantized_mesh_positions_and_targets() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = Doc::default();
    let mut pos = Vec::new();
    for v in [[0u16, 0, 0], [100, 0, 0], [0, 200, 0]] {
        pos.extend(v.iter().flat_map(|c| c.to_le_bytes()));
        pos.extend([0, 0]);
    }
    let pv = d.view(&pos, Some(8));
    let pos = d.push(
        "accessors",
        json!({"bufferView": pv, "componentType": 5123, "type": "VEC3", "count": 3,
        "min": [0, 0, 0], "max": [100, 200, 0]}),
    );
    // Target: (127, 0, −127) → (1, 0, −1) on vertex 0 only.
    let tv = d.view(&[127, 0, 0x81, 0, 0, 0, 0, 0, 0, 0, 0, 0], Some(4));
    let target = d.push(
        "accessors",
        json!({"bufferView": tv, "componentType": 5120, "normalized": true,
        "type": "VEC3", "count": 3}),
    );
    let keys = d.floats(&[0.0, 1.0], "SCALAR");
    let out = d.floats(&[0.0, 1.0], "SCALAR");
    d.json["extensionsUsed"] = json!(["KHR_mesh_quantization"]);
    d.json["extensionsRequired"] = json!(["KHR_mesh_quantization"]);
    d.json["meshes"] = json!([{"primitives": [{"attributes": {"POSITION": pos}, "targets": [{"POSITION": target}]}]}]);
    d.json["nodes"] =
        json!([{"mesh": 0, "scale": [0.01, 0.01, 0.01], "translation": [0.0, 0.0, 1.0]}]);
    d.json["scenes"] = json!([{"nodes": [0]}]);
    d.json["animations"] = json!([{"samplers": [{"input": keys, "output": out}],
        "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    let s = read_gltf(&d.write_glb(dir.path(), "q.glb"), &ReadOptions::default()).unwrap();
    let f = s.world_frames();
    // world = (0, 0, 1) + 0.01·(base + w·target).
    let want = [
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 1.0],
        [0.0, 2.0, 1.0],
        [0.01, 0.0, 0.99],
        [1.0, 0.0, 1.0],
        [0.0, 2.0, 1.0],
    ];
    assert_eq!(f.len(), want.len());
    for (g, w) in f.iter().zip(want) {
        assert!((0..3).all(|c| (g[c] as f64 - w[c]).abs() < 1e-6), "{f:?}");
    }
}

/// The report's input size counts a .gltf's external buffer and images too.
#[test]
fn input_size_counts_external_files() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = morph_doc("LINEAR", 0.0);
    d.json["images"] = json!([{"uri": "tex%201.png"}, {"uri": "tex%201.png"}]);
    std::fs::write(dir.path().join("tex 1.png"), [0u8; 1000]).unwrap();
    let gltf = d.write_external(dir.path(), "m.gltf", "m.bin");
    let want = std::fs::metadata(&gltf).unwrap().len() + d.bin.len() as u64 + 1000;
    let src = read_gltf(&gltf, &ReadOptions::default()).unwrap();
    assert_eq!(
        skinfit_cli::io::input_bytes(&[gltf], &ReadOptions::default(), &src),
        want
    );
}

/// `inspect` says what becomes of every instance: fitted (by group), static, or outside the
/// default scene, with counts and the bandwidth 3N → 12B.
#[test]
fn inspect_names_each_instance_and_scene() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = morph_doc("LINEAR", 0.0);
    d.json["nodes"].as_array_mut().unwrap().extend([
        json!({"mesh": 0, "translation": [0.0, 10.0, 0.0]}),
        json!({"mesh": 0}),
        json!({"mesh": 0, "name": "elsewhere"}),
    ]);
    d.json["scenes"] = json!([{"nodes": [2, 0, 3]}, {"name": "other", "nodes": [4]}]);
    d.json["animations"][0]["channels"]
        .as_array_mut()
        .unwrap()
        .push(json!({"sampler": 0, "target": {"node": 2, "path": "weights"}}));
    let input = d.write_glb(dir.path(), "inst.glb");
    let text = skinfit_cli::inspect::inspect(&input, &ReadOptions::default(), 2).unwrap();
    // compress warns of the same.
    let src = read_gltf(&input, &ReadOptions::default()).unwrap();
    assert_eq!(
        skinfit_cli::io::gltf::read::scene_notes(&src),
        [
            "only the default scene (0) is fitted; the other 1 scene(s) are written as they are",
            "node 3 shows mesh 0 without animation: it keeps the original mesh",
            "node 4 shows mesh 0 without animation: it keeps the original mesh",
        ]
    );
    for line in [
        "2 scenes; the default, 0, is read (the others are not fitted)",
        "  scene 1 \"other\": 1 root node",
        "  mesh 0: 1 primitive, 3 vertices, 2 morph targets",
        "    node 1: fitted as \"tri\"",
        "    node 2: fitted as \"mesh0_node2\"",
        "    node 3: static, written as it is",
        "    node 4: not in the default scene",
        "  animation 0 \"w\": 2 channels, 3 keys (most in one sampler), 2.000 s",
        "  \"w\": 3 frames, 0.000 s .. 2.000 s",
        // Two groups of 3 vertices, 2 bones each: 3·6 → 12·4 floats.
        "3N = 18 → 12B = 48 floats a frame",
        "2.7× more: too few vertices for bones to pay",
    ] {
        assert!(text.contains(line), "missing {line:?} in\n{text}");
    }
}

/// A morph mesh under a parent whose rotation is animated (keys at 0 and 2 s, 0 → 90° about
/// z): local frames hold only the morph, `to_world` the parent's motion per frame.
#[test]
fn morph_mesh_under_an_animated_parent() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = morph_doc("LINEAR", 0.0);
    let keys = d.floats(&[0.0, 2.0], "SCALAR");
    let h = std::f32::consts::FRAC_1_SQRT_2;
    let rot = d.floats(&[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, h, h], "VEC4");
    d.json["animations"][0]["samplers"]
        .as_array_mut()
        .unwrap()
        .push(json!({"input": keys, "output": rot}));
    d.json["animations"][0]["channels"]
        .as_array_mut()
        .unwrap()
        .push(json!({"sampler": 1, "target": {"node": 0, "path": "rotation"}}));
    let s = read_gltf(&d.write_glb(dir.path(), "p.glb"), &ReadOptions::default()).unwrap();
    let g = &s.groups[0];
    assert_eq!(g.parent, SkeletonParent::Node(1));
    // Key times 0, 1, 2: at t = 1 the parent is at 45°; vertex 0 is (w0, 2·w1) = (1, 1) locally.
    assert_eq!(g.animation.frame(1)[0], [1.0, 1.0, 0.0]);
    let w = g.world_frame(1)[0];
    // R(45°)·(1, 1, 0) + (0, 0, 5) = (0, √2, 5).
    let want = [0.0, std::f64::consts::SQRT_2, 5.0];
    assert!((0..3).all(|c| close(w[c] as f64, want[c])), "{w:?}");
    // At t = 2 (90°), vertex 0 = (0, 2) locally → (−2, 0, 5).
    let w = g.world_frame(2)[0];
    assert!(close(w[0] as f64, -2.0) && close(w[1] as f64, 0.0), "{w:?}");
}
