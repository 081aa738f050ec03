//! Compressed glTF in: EXT_meshopt_compression views (every mode and filter, made here with
//! meshoptimizer's encoder) and KHR_draco_mesh_compression primitives (a gltf-transform file)
//! read as the plain file does, and `compress` writes the meshes it converts uncompressed while
//! keeping what it does not convert compressed, with the extension lists right.

use serde_json::{json, Value};
use skinfit_cli::io::gltf::accessor::Accessors;
use skinfit_cli::io::gltf::doc::GltfFile;
use skinfit_cli::io::gltf::read::read_gltf;
use skinfit_cli::io::ReadOptions;
use std::path::{Path, PathBuf};

mod common;
use common::{s, skinfit, Gltf};

/// A 4×4 grid with two morph targets animated over 5 keys, and (with `statue`) a second,
/// static node showing a mesh of its own.
fn grid(statue: bool) -> Gltf {
    let n = 4;
    let mut d = Gltf::default();
    let (mut pos, mut bump, mut shear) = (Vec::new(), Vec::new(), Vec::new());
    for y in 0..n {
        for x in 0..n {
            let (u, v) = (x as f32 / 3.0, y as f32 / 3.0);
            pos.extend([u, v, 0.0]);
            bump.extend([0.0, 0.0, (u * 3.1).sin() * 0.3]);
            shear.extend([v * 0.5, 0.0, 0.0]);
        }
    }
    let mut tri = Vec::new();
    for y in 0..n - 1 {
        for x in 0..n - 1 {
            let i = (y * n + x) as u32;
            tri.extend([i, i + 1, i + 4, i + 1, i + 5, i + 4]);
        }
    }
    let p = d.floats_with_bounds(&pos, "VEC3");
    let t0 = d.floats(&bump, "VEC3");
    let t1 = d.floats(&shear, "VEC3");
    let idx = d.indices_u32(&tri);
    let keys = d.floats(&[0.0, 0.25, 0.5, 0.75, 1.0], "SCALAR");
    let w: Vec<f32> = (0..5)
        .flat_map(|k| [(k as f32 * 0.7).sin() * 0.5 + 0.5, k as f32 / 4.0])
        .collect();
    let out = d.floats(&w, "SCALAR");
    d.json["meshes"] = json!([{"weights": [0.0, 0.0], "primitives": [{
        "attributes": {"POSITION": p}, "indices": idx,
        "targets": [{"POSITION": t0}, {"POSITION": t1}]}]}]);
    d.json["nodes"] = json!([{"mesh": 0, "name": "grid"}]);
    d.json["scenes"] = json!([{"nodes": [0]}]);
    d.json["animations"] = json!([{"samplers": [{"input": keys, "output": out}],
        "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    if statue {
        let sp = d.floats_with_bounds(&[0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 1.0, 1.0], "VEC3");
        d.push(
            "meshes",
            json!({"primitives": [{"attributes": {"POSITION": sp}}]}),
        );
        d.push("nodes", json!({"mesh": 1, "name": "statue"}));
        d.json["scenes"][0]["nodes"] = json!([0, 1]);
    }
    d
}

/// Compresses the grid's every view (POSITION, targets, indices, keys, weights).
fn compress_all(d: &mut Gltf) {
    for (a, stride, mode) in [
        (0, 12, "ATTRIBUTES"),
        (1, 12, "ATTRIBUTES"),
        (2, 12, "ATTRIBUTES"),
        (3, 4, "TRIANGLES"),
        (4, 4, "ATTRIBUTES"),
        (5, 4, "ATTRIBUTES"),
    ] {
        let v = d.view_of(a);
        d.meshopt_view(v, stride, mode, None);
    }
}

fn frames(path: &Path) -> Vec<[f32; 3]> {
    read_gltf(path, &ReadOptions::default())
        .unwrap()
        .world_frames()
}

#[test]
fn meshopt_views_read_as_the_plain_file() {
    let dir = tempfile::tempdir().unwrap();
    let plain = grid(false);
    let mut packed = plain.clone();
    compress_all(&mut packed);
    let a = plain.write_glb(dir.path(), "plain.glb");
    let b = packed.write_glb(dir.path(), "packed.glb");
    let c = packed.write_data_uri(dir.path(), "packed.gltf");
    let want = frames(&a);
    assert_eq!(want.len(), 16 * 5);
    assert_eq!(frames(&b), want);
    assert_eq!(frames(&c), want);
    let doc = GltfFile::load(&b).unwrap();
    assert_eq!(doc.decoded.meshopt_views.len(), 6);
    assert!(doc.buffers[1].is_empty(), "the fallback buffer has no data");
}

/// An accessor of `count` VEC4 elements of `ctype` (normalized) over `bytes` in its own
/// view with `stride`.
fn vec4(d: &mut Gltf, bytes: &[u8], ctype: u32, count: usize, stride: usize) -> usize {
    let v = d.view(bytes, Some(stride));
    d.push(
        "accessors",
        json!({"bufferView": v, "componentType": ctype, "type": "VEC4", "count": count,
            "normalized": ctype != 5126}),
    )
}

#[test]
fn meshopt_filters_decode_to_the_encoded_values() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = grid(false);
    let count = 40;
    let unit: Vec<[f32; 4]> = (0..count)
        .map(|i| {
            let (a, b) = (i as f32 * 0.37, i as f32 * 0.11 - 2.0);
            [a.cos() * b.cos(), a.sin() * b.cos(), b.sin(), 0.0]
        })
        .collect();
    let quats: Vec<[f32; 4]> = (0..count)
        .map(|i| {
            let (h, ax) = (i as f32 * 0.05, unit[i]);
            [ax[0] * h.sin(), ax[1] * h.sin(), ax[2] * h.sin(), h.cos()]
        })
        .collect();
    let floats: Vec<[f32; 4]> = (0..count)
        .map(|i| {
            [
                i as f32 * 1e-3,
                -(i as f32) * 7.5,
                1e5 / (1.0 + i as f32),
                0.5,
            ]
        })
        .collect();

    let oct = meshopt::encoding::encode_filter_oct::<i8>(&unit, 8);
    let oct: Vec<u8> = oct.iter().flatten().map(|&c| c as u8).collect();
    let quat = meshopt::encoding::encode_filter_quat(&quats, 12);
    let quat: Vec<u8> = quat
        .iter()
        .flatten()
        .flat_map(|c| c.to_le_bytes())
        .collect();
    let exp = meshopt::encoding::encode_filter_exp(
        &floats,
        18,
        meshopt::encoding::EncodeExpMode::Separate,
    );
    let exp: Vec<u8> = exp.iter().flatten().flat_map(|c| c.to_le_bytes()).collect();
    let a_oct = vec4(&mut d, &oct, 5120, count, 4);
    let a_quat = vec4(&mut d, &quat, 5122, count, 8);
    let a_exp = vec4(&mut d, &exp, 5126, count, 16);
    for (a, stride, filter) in [
        (a_oct, 4, "OCTAHEDRAL"),
        (a_quat, 8, "QUATERNION"),
        (a_exp, 16, "EXPONENTIAL"),
    ] {
        let v = d.view_of(a);
        d.meshopt_view(v, stride, "ATTRIBUTES", Some(filter));
    }
    let doc = d.into_file(dir.path(), "filters.glb");
    let acc = Accessors::new(&doc);
    let read = |a: usize| acc.read(a, "test").unwrap();
    let (o, q, e) = (read(a_oct), read(a_quat), read(a_exp));
    for i in 0..count {
        let (oi, qi, ei) = (o.element(i), q.element(i), e.element(i));
        let len = (oi[0] * oi[0] + oi[1] * oi[1] + oi[2] * oi[2]).sqrt();
        for c in 0..3 {
            assert!(
                (oi[c] / len - unit[i][c] as f64).abs() < 0.03,
                "oct {i}: {oi:?}"
            );
        }
        let same: f64 = (0..4).map(|c| (qi[c] - quats[i][c] as f64).abs()).sum();
        let flip: f64 = (0..4).map(|c| (qi[c] + quats[i][c] as f64).abs()).sum();
        assert!(same.min(flip) < 4e-3, "quat {i}: {qi:?} vs {:?}", quats[i]);
        for c in 0..4 {
            let want = floats[i][c] as f64;
            assert!(
                (ei[c] - want).abs() <= 1e-4 * want.abs().max(1e-3),
                "exp {i}: {ei:?}"
            );
        }
    }
}

fn glb_json(path: &Path) -> Value {
    GltfFile::load(path).unwrap().json().clone()
}

fn names(v: &Value) -> Vec<&str> {
    v.as_array()
        .map(|a| a.iter().filter_map(Value::as_str).collect())
        .unwrap_or_default()
}

#[test]
fn compress_writes_converted_meshes_plain_and_keeps_the_rest_compressed() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = grid(true);
    compress_all(&mut d);
    let statue_view = d.view_of(6);
    d.meshopt_view(statue_view, 12, "ATTRIBUTES", None);
    let input = d.write_glb(dir.path(), "in.glb");
    let out = dir.path().join("out.glb");
    let r = skinfit(&["compress", s(&input), s(&out), "--bones", "2", "-q"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let j = glb_json(&out);
    // the statue keeps its compressed POSITION, so the extension stays required
    assert!(names(&j["extensionsRequired"]).contains(&"EXT_meshopt_compression"));
    assert!(names(&j["extensionsUsed"]).contains(&"EXT_meshopt_compression"));
    let views = j["bufferViews"].as_array().unwrap();
    let compressed: Vec<usize> = (0..views.len())
        .filter(|&k| {
            views[k]
                .pointer("/extensions/EXT_meshopt_compression")
                .is_some()
        })
        .collect();
    assert_eq!(compressed.len(), 1, "{views:?}");
    assert_eq!(j["buffers"].as_array().unwrap().len(), 2);
    assert_eq!(
        j["buffers"][1]["extensions"]["EXT_meshopt_compression"]["fallback"],
        json!(true)
    );
    let doc = GltfFile::load(&out).unwrap();
    let acc = Accessors::new(&doc);
    for (mi, mesh) in j["meshes"].as_array().unwrap().iter().enumerate() {
        let p = mesh["primitives"][0]["attributes"]["POSITION"]
            .as_u64()
            .unwrap() as usize;
        let view = j["accessors"][p]["bufferView"].as_u64().unwrap() as usize;
        let values = acc.read(p, "POSITION").unwrap().values;
        if compressed.contains(&view) {
            assert_eq!(
                values,
                [0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 0.0, 1.0, 1.0],
                "mesh {mi}"
            );
        } else {
            assert_eq!(values.len(), 16 * 3, "mesh {mi} is the skinned grid");
        }
    }

    // with nothing left compressed the extension and its fallback buffer go
    let mut d = grid(false);
    compress_all(&mut d);
    let input = d.write_glb(dir.path(), "all.glb");
    let out = dir.path().join("all_out.gltf");
    let r = skinfit(&["compress", s(&input), s(&out), "--bones", "2", "-q"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let j: Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert!(j.get("extensionsUsed").is_none(), "{}", j["extensionsUsed"]);
    assert!(j.get("extensionsRequired").is_none());
    assert_eq!(j["buffers"].as_array().unwrap().len(), 1);
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

#[test]
fn draco_primitives_read_as_the_plain_file_and_compress_drops_the_extension() {
    let draco = fixture("RiggedSimple-draco.glb");
    let plain = common::samples().join("RiggedSimple/RiggedSimple.glb");
    let opts = ReadOptions::default();
    let (a, b) = (
        read_gltf(&plain, &opts).unwrap(),
        read_gltf(&draco, &opts).unwrap(),
    );
    assert_eq!(a.num_vertices(), b.num_vertices());
    assert_eq!(a.num_frames(), b.num_frames());
    // Draco quantizes positions (gltf-transform: 14 bits) and orders the points its own way:
    // every frame's vertices match some plain vertex within the quantization step
    let (fa, fb) = (a.world_frames(), b.world_frames());
    let n = a.num_vertices();
    for (pa, pb) in fa.chunks(n).zip(fb.chunks(n)) {
        for v in pb {
            let near = pa
                .iter()
                .map(|w| (0..3).map(|c| (v[c] - w[c]).powi(2)).sum::<f32>().sqrt())
                .fold(f32::INFINITY, f32::min);
            assert!(near < 2e-3, "{v:?} is {near} from the plain frame");
        }
    }
    let doc = GltfFile::load(&draco).unwrap();
    assert_eq!(doc.decoded.draco_primitives.len(), 1);
    assert!(doc.decoded.draco_accessors.len() >= 5);

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.glb");
    let r = skinfit(&["compress", s(&draco), s(&out), "--bones", "2", "-q"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let j = glb_json(&out);
    assert!(
        j.get("extensionsRequired").is_none(),
        "{}",
        j["extensionsRequired"]
    );
    assert!(!j.to_string().contains("KHR_draco_mesh_compression"));
    // every attribute of the written primitive reads
    let doc = GltfFile::load(&out).unwrap();
    let acc = Accessors::new(&doc);
    for mesh in j["meshes"].as_array().unwrap() {
        let prim = &mesh["primitives"][0];
        for (name, a) in prim["attributes"].as_object().unwrap() {
            let d = acc.read(a.as_u64().unwrap() as usize, name).unwrap();
            assert_eq!(d.count, n, "{name}");
        }
        let i = prim["indices"].as_u64().unwrap() as usize;
        acc.read_indices(i, "indices", "SCALAR", n).unwrap();
    }
}

/// A few thousand corruptions (truncations, flipped bytes) of compressed files: loading and
/// reading each returns Ok or Err, never panics (a deterministic, bounded cousin of the
/// `compressed` fuzz target).
#[test]
fn corrupted_compressed_data_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let mut meshopt = grid(false);
    compress_all(&mut meshopt);
    let inputs = [
        meshopt.glb(),
        std::fs::read(fixture("RiggedSimple-draco.glb")).unwrap(),
    ];
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let path = dir.path().join("x.glb");
    for bytes in &inputs {
        let (json, bin) = common::glb_chunks(bytes);
        for k in 0..1500 {
            let mut b = bin.clone();
            if k % 3 == 0 {
                b.truncate(next() as usize % b.len().max(1));
            }
            for _ in 0..1 + next() % 4 {
                let i = next() as usize % b.len().max(1);
                if let Some(x) = b.get_mut(i) {
                    *x ^= 1 << (next() % 8);
                }
            }
            let mut j = json.clone();
            j["buffers"][0]["byteLength"] = json!(b.len());
            let declared = j["buffers"].as_array().unwrap().len();
            let mut buffers = vec![b];
            buffers.resize(declared, Vec::new());
            let Ok(doc) = GltfFile::new(j, buffers, path.clone()) else {
                continue;
            };
            let _ = skinfit_cli::io::gltf::read::read_document(doc, &ReadOptions::default());
        }
    }
}

#[test]
fn inspect_lists_the_extensions_and_what_uses_them() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = grid(false);
    compress_all(&mut d);
    let input = d.write_glb(dir.path(), "packed.glb");
    let r = skinfit(&["inspect", s(&input)]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(text.contains("1 extension used (1 required)"), "{text}");
    assert!(
        text.contains("EXT_meshopt_compression (required): 6 buffer views, 1 buffer; meshopt"),
        "{text}"
    );
    let r = skinfit(&["inspect", s(&fixture("RiggedSimple-draco.glb"))]);
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(
        text.contains("KHR_draco_mesh_compression (required): 1 mesh primitive; Draco"),
        "{text}"
    );
}

#[test]
fn textures_and_material_extensions_pass_through_a_compressed_input() {
    let dir = tempfile::tempdir().unwrap();
    let mut d = grid(false);
    compress_all(&mut d);
    let ktx2 = b"\xABKTX 20\xBB\r\n\x1A\n not a real texture".to_vec();
    let image = d.view(&ktx2, None);
    d.json["images"] = json!([{"bufferView": image, "mimeType": "image/ktx2"}]);
    d.json["textures"] = json!([{"extensions": {"KHR_texture_basisu": {"source": 0}}}]);
    d.json["materials"] = json!([{"emissiveTexture": {"index": 0},
        "extensions": {"KHR_materials_emissive_strength": {"emissiveStrength": 4.0}}}]);
    d.json["meshes"][0]["primitives"][0]["material"] = json!(0);
    for key in ["extensionsUsed", "extensionsRequired"] {
        d.json[key]
            .as_array_mut()
            .unwrap()
            .push(json!("KHR_texture_basisu"));
    }
    d.json["extensionsUsed"]
        .as_array_mut()
        .unwrap()
        .push(json!("KHR_materials_emissive_strength"));
    let input = d.write_glb(dir.path(), "in.glb");
    let out = dir.path().join("out.glb");
    let r = skinfit(&["compress", s(&input), s(&out), "--bones", "2", "-q"]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let doc = GltfFile::load(&out).unwrap();
    let j = doc.json();
    assert_eq!(
        names(&j["extensionsUsed"]),
        ["KHR_texture_basisu", "KHR_materials_emissive_strength"]
    );
    assert_eq!(names(&j["extensionsRequired"]), ["KHR_texture_basisu"]);
    assert_eq!(j["textures"], d.json["textures"]);
    assert_eq!(j["materials"], d.json["materials"]);
    assert_eq!(j["meshes"][0]["primitives"][0]["material"], json!(0));
    let v = &j["bufferViews"][j["images"][0]["bufferView"].as_u64().unwrap() as usize];
    let off = v["byteOffset"].as_u64().unwrap_or(0) as usize;
    assert_eq!(&doc.buffers[0][off..off + ktx2.len()], &ktx2[..]);
}
