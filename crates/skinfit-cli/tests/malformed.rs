//! Bad input, bad options, faults and limits against the `skinfit` binary: every case must
//! exit with code 2 and one line "skinfit: error: …" naming the file and the problem, never
//! panic, and leave the directory as it was (no output, no temporary file). Plus: a run killed
//! mid-write (SIGKILL, SIGINT) leaves the previous output or none, and a sampling too big for
//! the memory limit is refused before it is allocated.
//!
//! The inputs are generated here from a small valid morph-target glTF and PC2/OBJ files.

use serde_json::{json, Value};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Instant;

mod common;
use common::{s, skinfit, Gltf};
use skinfit_cli::io::meshseq::pc2_bytes;

/// An n×n grid in z = 0 with two morph targets (a bump along z, a shear along x) whose
/// weights are animated over `keys` evenly spaced key times in [0, duration].
fn morph_grid(n: usize, keys: usize, duration: f32) -> Gltf {
    let mut d =
        Gltf::new(json!({"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}]}));
    let mut pos = Vec::new();
    let (mut bump, mut shear) = (Vec::new(), Vec::new());
    for y in 0..n {
        for x in 0..n {
            let (u, v) = (x as f32 / (n - 1) as f32, y as f32 / (n - 1) as f32);
            pos.extend([u, v, 0.0]);
            bump.extend([0.0, 0.0, (u * std::f32::consts::PI).sin() * 0.3]);
            shear.extend([v * 0.5, 0.0, 0.0]);
        }
    }
    let mut tri = Vec::new();
    for y in 0..n - 1 {
        for x in 0..n - 1 {
            let i = (y * n + x) as u32;
            let n = n as u32;
            tri.extend([i, i + 1, i + n, i + 1, i + n + 1, i + n]);
        }
    }
    let pos = d.floats(&pos, "VEC3");
    let t0 = d.floats(&bump, "VEC3");
    let t1 = d.floats(&shear, "VEC3");
    let idx = d.indices_u32(&tri);
    let times: Vec<f32> = (0..keys)
        .map(|k| duration * k as f32 / (keys - 1).max(1) as f32)
        .collect();
    let weights: Vec<f32> = (0..keys)
        .flat_map(|k| {
            let a = k as f32 * 0.7;
            [a.sin() * 0.5 + 0.5, a.cos() * 0.5 + 0.5]
        })
        .collect();
    let input = d.floats(&times, "SCALAR");
    let output = d.floats(&weights, "SCALAR");
    d.json["meshes"] = json!([{"name": "grid", "weights": [0.0, 0.0], "primitives": [{
        "attributes": {"POSITION": pos}, "indices": idx,
        "targets": [{"POSITION": t0}, {"POSITION": t1}]}]}]);
    d.json["nodes"] = json!([{"mesh": 0, "name": "grid"}]);
    d.json["animations"] = json!([{"name": "wave",
        "samplers": [{"input": input, "output": output}],
        "channels": [{"sampler": 0, "target": {"node": 0, "path": "weights"}}]}]);
    d
}

/// The valid document every glTF case breaks: 5×5 vertices, 4 keys.
fn base() -> Gltf {
    morph_grid(5, 4, 1.0)
}

/// A PC2 cache of `frames` (each a list of points).
fn pc2(frames: &[Vec<[f32; 3]>]) -> Vec<u8> {
    pc2_bytes(&frames.concat(), frames[0].len(), 0.0, 1.0).unwrap()
}

/// An OBJ quad (two triangles) moved up by `dy`.
fn quad_obj(dy: f32) -> String {
    format!(
        "v 0 {dy} 0\nv 1 {dy} 0\nv 1 {} 0\nv 0 {} 0\nf 1 2 3\nf 1 3 4\n",
        dy + 1.0,
        dy + 1.0
    )
}

fn quad_frames(count: usize) -> Vec<Vec<[f32; 3]>> {
    (0..count)
        .map(|k| {
            let dy = k as f32 * 0.1;
            vec![
                [0.0, dy, 0.0],
                [1.0, dy, 0.0],
                [1.0, dy + 1.0, 0.0],
                [0.0, dy + 1.0, 0.0],
            ]
        })
        .collect()
}

/// Every file in `dir`, recursively, with its bytes.
fn snapshot(dir: &Path) -> BTreeSet<(PathBuf, Vec<u8>)> {
    let mut out = BTreeSet::new();
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(snapshot(&p));
        } else {
            let bytes = std::fs::read(&p).unwrap();
            out.insert((p, bytes));
        }
    }
    out
}

/// Runs skinfit with `args` in `dir` and checks the failure: exit code 2, one stderr line
/// "skinfit: error: …" containing `names` (the file, or the option) and `fragment`, no panic,
/// and no file written or changed in `dir`.
fn fails(dir: &Path, case: &str, args: &[&str], names: &str, fragment: &str) {
    let before = snapshot(dir);
    let out = skinfit(args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{case}: panicked: {err}");
    assert_eq!(out.status.code(), Some(2), "{case}: {args:?}: {err}");
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "{case}: stderr is not one line: {err}");
    let line = lines[0];
    assert!(line.starts_with("skinfit: error: "), "{case}: {line}");
    assert!(
        line.contains(names),
        "{case}: {line:?} does not name {names:?}"
    );
    assert!(
        line.contains(fragment),
        "{case}: {line:?} does not say {fragment:?}"
    );
    assert!(
        snapshot(dir) == before,
        "{case}: files changed in {}",
        dir.display()
    );
}

/// Runs `fails` for one bad input with each command (bake, inspect, compress).
fn bad_input(dir: &Path, case: &str, input: &Path, extra: &[&str], fragment: &str) {
    let pc2 = dir.join("out.pc2");
    let glb = dir.join("out.glb");
    let name = input.file_name().unwrap().to_str().unwrap();
    for cmd in [
        vec!["bake", s(input), s(&pc2)],
        vec!["inspect", s(input)],
        vec!["compress", s(input), s(&glb), "-q"],
    ] {
        let mut args = cmd.clone();
        args.extend_from_slice(extra);
        fails(dir, &format!("{case} ({})", cmd[0]), &args, name, fragment);
    }
}

/// A corpus case: a file name, its bytes, the expected fragment of the message.
struct Case {
    file: &'static str,
    bytes: Vec<u8>,
    fragment: &'static str,
}

/// Breaks the base document with `edit` and writes it as GLB.
fn glb_case(file: &'static str, fragment: &'static str, edit: impl Fn(&mut Gltf)) -> Case {
    let mut d = base();
    edit(&mut d);
    Case {
        file,
        bytes: d.glb(),
        fragment,
    }
}

/// Makes the grid's primitive Draco-compressed with `stream` as its data (view 6).
fn draco(d: &mut Gltf, stream: Vec<u8>) {
    let v = d.view(&stream, None);
    d.json["meshes"][0]["primitives"][0]["extensions"] =
        json!({"KHR_draco_mesh_compression": {"bufferView": v, "attributes": {"POSITION": 0}}});
    d.json["extensionsUsed"] = json!(["KHR_draco_mesh_compression"]);
    d.json["extensionsRequired"] = json!(["KHR_draco_mesh_compression"]);
}

fn gltf_cases() -> Vec<Case> {
    let good = base().glb();
    let mut cases = vec![
        Case {
            file: "truncated.glb",
            bytes: good[..good.len() - 7].to_vec(),
            fragment: "truncated GLB",
        },
        Case {
            file: "header_only.glb",
            bytes: good[..5].to_vec(),
            fragment: "truncated GLB",
        },
        Case {
            file: "empty.glb",
            bytes: Vec::new(),
            fragment: "not a GLB file",
        },
        Case {
            file: "magic.glb",
            bytes: [b"glTX", &good[4..]].concat(),
            fragment: "magic",
        },
        Case {
            file: "version1.glb",
            bytes: [&good[..4], &1u32.to_le_bytes()[..], &good[8..]].concat(),
            fragment: "GLB version 1",
        },
        Case {
            file: "chunk_lies.glb",
            bytes: [&good[..12], &100_000u32.to_le_bytes()[..], &good[16..]].concat(),
            fragment: "runs past",
        },
        Case {
            file: "total_lies.glb",
            bytes: [&good[..8], &(1u32 << 31).to_le_bytes()[..], &good[12..]].concat(),
            fragment: "header says",
        },
        Case {
            file: "json.gltf",
            bytes: b"{\"asset\": {\"version\": \"2.0\"}, ".to_vec(),
            fragment: "invalid JSON",
        },
        Case {
            file: "empty.gltf",
            bytes: Vec::new(),
            fragment: "invalid JSON",
        },
        Case {
            file: "schema.gltf",
            bytes: br#"{"asset": {"version": "2.0"}, "accessors": 7}"#.to_vec(),
            fragment: "not a glTF 2.0 document",
        },
        Case {
            file: "not_base64.gltf",
            bytes: base().gltf("data:application/octet-stream,AAAA"),
            fragment: "not base64",
        },
        Case {
            file: "bad_base64.gltf",
            bytes: base().gltf("data:application/octet-stream;base64,@@@@"),
            fragment: "bad base64",
        },
        Case {
            file: "missing_bin.gltf",
            bytes: base().gltf("gone.bin"),
            fragment: "gone.bin",
        },
        Case {
            file: "device_bin.gltf",
            bytes: base().gltf("/dev/zero"),
            fragment: "not a regular file",
        },
        Case {
            file: "directory_bin.gltf",
            bytes: base().gltf("."),
            fragment: "not a regular file",
        },
        Case {
            file: "remote.gltf",
            bytes: base().gltf("https://example.com/a.bin"),
            fragment: "remote URI",
        },
    ];
    cases.extend([
        glb_case("accessor_oob.glb", "exceed bufferView", |d| {
            d.json["accessors"][0]["byteOffset"] = json!(4096)
        }),
        glb_case("view_oob.glb", "exceeds buffer 0", |d| {
            d.json["bufferViews"][0]["byteLength"] = json!(1 << 20)
        }),
        glb_case("no_view.glb", "bufferView 99 does not exist", |d| {
            d.json["accessors"][0]["bufferView"] = json!(99)
        }),
        glb_case("index_oob.glb", "not below 25", |d| {
            let i = d.indices_u32(&[0, 1, 25]);
            d.json["meshes"][0]["primitives"][0]["indices"] = json!(i);
        }),
        glb_case("partial_triangle.glb", "do not make whole triangles", |d| {
            let i = d.indices_u32(&[0, 1, 2, 3]);
            d.json["meshes"][0]["primitives"][0]["indices"] = json!(i);
        }),
        glb_case("target_count.glb", "has 3 elements, POSITION has 25", |d| {
            let t = d.floats(&[0.0; 9], "VEC3");
            d.json["meshes"][0]["primitives"][0]["targets"][1]["POSITION"] = json!(t);
        }),
        glb_case(
            "target_prims.glb",
            "different numbers of morph targets",
            |d| {
                let mut p = d.json["meshes"][0]["primitives"][0].clone();
                p["targets"] = json!([p["targets"][0]]);
                d.json["meshes"][0]["primitives"]
                    .as_array_mut()
                    .unwrap()
                    .push(p);
            },
        ),
        glb_case("sampler_lengths.glb", "input/output length mismatch", |d| {
            let out = d.floats(&[0.0; 6], "SCALAR");
            d.json["animations"][0]["samplers"][0]["output"] = json!(out);
        }),
        glb_case("key_order.glb", "not increasing", |d| {
            let keys = d.floats(&[0.0, 0.5, 0.5, 1.0], "SCALAR");
            d.json["animations"][0]["samplers"][0]["input"] = json!(keys);
        }),
        glb_case("key_nan.glb", "not finite", |d| {
            let keys = d.floats(&[0.0, f32::NAN, 0.7, 1.0], "SCALAR");
            d.json["animations"][0]["samplers"][0]["input"] = json!(keys);
        }),
        glb_case("position_nan.glb", "not finite", |d| {
            let mut p = vec![0.0f32; 75];
            p[40] = f32::NAN;
            let a = d.floats(&p, "VEC3");
            d.json["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = json!(a);
        }),
        glb_case("target_inf.glb", "not finite", |d| {
            let mut p = vec![0.0f32; 75];
            p[7] = f32::INFINITY;
            let a = d.floats(&p, "VEC3");
            d.json["meshes"][0]["primitives"][0]["targets"][0]["POSITION"] = json!(a);
        }),
        glb_case("zero_vertices.glb", "count is 0", |d| {
            d.json["accessors"][0]["count"] = json!(0)
        }),
        glb_case("zero_frames.glb", "count is 0", |d| {
            let input = d.json["animations"][0]["samplers"][0]["input"].clone();
            d.json["accessors"][input.as_u64().unwrap() as usize]["count"] = json!(0);
        }),
        glb_case("no_animation.glb", "no animation", |d| {
            d.json.as_object_mut().unwrap().remove("animations");
        }),
        glb_case("no_channels.glb", "no channels", |d| {
            d.json["animations"][0]["channels"] = json!([]);
        }),
        glb_case("weights_no_targets.glb", "no morph targets", |d| {
            d.json["meshes"][0]["primitives"][0]
                .as_object_mut()
                .unwrap()
                .remove("targets");
        }),
        glb_case("huge_count.glb", "exceeds the limit", |d| {
            d.json["accessors"][0]["count"] = json!(1u64 << 32);
        }),
        glb_case("huge_count_no_view.glb", "exceeds the limit", |d| {
            d.json["accessors"][0]["count"] = json!(1u64 << 32);
            d.json["accessors"][0]
                .as_object_mut()
                .unwrap()
                .remove("bufferView");
        }),
        glb_case("dangling_mesh.glb", "mesh does not exist", |d| {
            d.json["nodes"][0]["mesh"] = json!(5)
        }),
        glb_case("cycle.glb", "cycle", |d| {
            d.json["nodes"][0]["children"] = json!([0])
        }),
        glb_case(
            "khr_meshopt.glb",
            "required extension KHR_meshopt_compression",
            |d| d.json["extensionsRequired"] = json!(["KHR_meshopt_compression"]),
        ),
        glb_case(
            "meshopt_truncated.glb",
            "bufferView 0 (EXT_meshopt_compression): truncated or corrupt",
            |d| {
                d.meshopt_view(0, 12, "ATTRIBUTES", None);
                let ext = &mut d.json["bufferViews"][0]["extensions"]["EXT_meshopt_compression"];
                ext["byteLength"] = json!(ext["byteLength"].as_u64().unwrap() / 2);
            },
        ),
        glb_case(
            "meshopt_truncated_indices.glb",
            "bufferView 3 (EXT_meshopt_compression): truncated or corrupt",
            |d| {
                d.meshopt_view(3, 4, "TRIANGLES", None);
                let ext = &mut d.json["bufferViews"][3]["extensions"]["EXT_meshopt_compression"];
                ext["byteLength"] = json!(ext["byteLength"].as_u64().unwrap() - 3);
            },
        ),
        glb_case(
            "meshopt_stride.glb",
            "bufferView 0 (EXT_meshopt_compression): byteStride 8 differs",
            |d| {
                d.meshopt_view(0, 12, "ATTRIBUTES", None);
                d.json["bufferViews"][0]["byteStride"] = json!(12);
                d.json["bufferViews"][0]["extensions"]["EXT_meshopt_compression"]["byteStride"] =
                    json!(8);
            },
        ),
        glb_case(
            "meshopt_odd_stride.glb",
            "bufferView 0 (EXT_meshopt_compression): byteStride 6 is not a multiple of 4",
            |d| {
                d.meshopt_view(0, 12, "ATTRIBUTES", None);
                d.json["bufferViews"][0]["extensions"]["EXT_meshopt_compression"]["byteStride"] =
                    json!(6);
            },
        ),
        glb_case(
            "meshopt_no_fallback.glb",
            "bufferView 0 (EXT_meshopt_compression): its fallback buffer 1 does not exist",
            |d| {
                d.meshopt_view(0, 12, "ATTRIBUTES", None);
                d.json["buffers"] = json!([{}]);
            },
        ),
        glb_case(
            "meshopt_huge_view.glb",
            "bufferView 0 (EXT_meshopt_compression): the view's byteLength 1099511627776 exceeds",
            |d| {
                d.meshopt_view(0, 12, "ATTRIBUTES", None);
                d.json["bufferViews"][0]["byteLength"] = json!(1u64 << 40);
            },
        ),
        glb_case(
            "meshopt_outside.glb",
            "bufferView 0 (EXT_meshopt_compression): compressed range",
            |d| {
                d.meshopt_view(0, 12, "ATTRIBUTES", None);
                d.json["bufferViews"][0]["extensions"]["EXT_meshopt_compression"]["byteOffset"] =
                    json!(1u64 << 40);
            },
        ),
        glb_case(
            "meshopt_fallback_read.glb",
            "exceeds buffer 1 of 0 bytes",
            |d| {
                // a plain view into the data-less fallback buffer
                d.meshopt_view(0, 12, "ATTRIBUTES", None);
                d.json["bufferViews"][1]["buffer"] = json!(1);
            },
        ),
        glb_case(
            "draco_header.glb",
            "mesh 0 primitive 0 (KHR_draco_mesh_compression, bufferView 6): not a Draco stream",
            |d| draco(d, b"DRAC0 is not it".to_vec()),
        ),
        glb_case(
            "draco_corrupt.glb",
            "(KHR_draco_mesh_compression, bufferView 6): the Draco",
            |d| {
                draco(
                    d,
                    b"DRACO\x02\x02\x01\x01\x00\x00\x07\xff\xff\xff\xff\x10".to_vec(),
                )
            },
        ),
        glb_case(
            "draco_truncated.glb",
            "(KHR_draco_mesh_compression, bufferView 6): the Draco",
            |d| {
                let bytes = std::fs::read(
                    Path::new(env!("CARGO_MANIFEST_DIR"))
                        .join("tests/fixtures/RiggedSimple-draco.glb"),
                )
                .unwrap();
                let (json, bin) = common::glb_chunks(&bytes);
                let view = json["meshes"][0]["primitives"][0]["extensions"]
                    ["KHR_draco_mesh_compression"]["bufferView"]
                    .as_u64()
                    .unwrap() as usize;
                let v = &json["bufferViews"][view];
                let off = v["byteOffset"].as_u64().unwrap_or(0) as usize;
                let len = v["byteLength"].as_u64().unwrap() as usize;
                draco(d, bin[off..off + len / 2].to_vec());
            },
        ),
        glb_case("points.glb", "only TRIANGLES", |d| {
            d.json["meshes"][0]["primitives"][0]["mode"] = json!(0)
        }),
    ]);
    cases
}

#[test]
fn malformed_gltf_is_refused_clearly_by_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let cases = gltf_cases();
    assert!(cases.len() >= 25);
    let mut names = BTreeSet::new();
    for c in &cases {
        assert!(names.insert(c.file), "duplicate case {}", c.file);
        let case_dir = dir.path().join(c.file.replace('.', "_"));
        std::fs::create_dir(&case_dir).unwrap();
        let input = case_dir.join(c.file);
        std::fs::write(&input, &c.bytes).unwrap();
        bad_input(&case_dir, c.file, &input, &[], c.fragment);
    }
}

#[test]
fn malformed_point_caches_and_obj_sequences_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let rest = d.join("rest.obj");
    std::fs::write(&rest, quad_obj(0.0)).unwrap();
    let good = pc2(&quad_frames(3));
    let pc2_cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "short_header.pc2",
            good[..20].to_vec(),
            "shorter than the 32-byte PC2 header",
        ),
        (
            "magic.pc2",
            [b"POINTCACHE3\0", &good[12..]].concat(),
            "bad magic",
        ),
        (
            "version.pc2",
            [&good[..12], &2i32.to_le_bytes()[..], &good[16..]].concat(),
            "PC2 version 2",
        ),
        (
            "short_data.pc2",
            good[..good.len() - 4].to_vec(),
            "need 176 bytes",
        ),
        (
            "zero_frames.pc2",
            [&good[..28], &0i32.to_le_bytes()[..]].concat(),
            "nothing to read",
        ),
        (
            "negative_points.pc2",
            [&good[..16], &(-4i32).to_le_bytes()[..], &good[20..]].concat(),
            "nothing to read",
        ),
        (
            "huge.pc2",
            [
                &good[..16],
                &i32::MAX.to_le_bytes()[..],
                &good[20..28],
                &i32::MAX.to_le_bytes()[..],
            ]
            .concat(),
            "the file has",
        ),
        (
            "points_vs_obj.pc2",
            pc2(&[vec![[0.0; 3]; 5]]),
            "rest.obj has 4 vertices",
        ),
    ];
    for (file, bytes, fragment) in pc2_cases {
        let p = d.join(file);
        std::fs::write(&p, bytes).unwrap();
        bad_input(d, file, &p, &["--mesh", s(&rest)], fragment);
        std::fs::remove_file(&p).unwrap();
    }
    // A .pc2 without its rest mesh, and a rest mesh that is not OBJ.
    let p = d.join("cache.pc2");
    std::fs::write(&p, &good).unwrap();
    bad_input(d, "no --mesh", &p, &[], "--mesh REST.obj");
    let bad_rest = d.join("bad_rest.obj");
    std::fs::write(&bad_rest, "v 0 0 zero\n").unwrap();
    fails(
        d,
        "bad rest mesh",
        &["bake", s(&p), s(&d.join("o.pc2")), "--mesh", s(&bad_rest)],
        "bad_rest.obj",
        "bad number",
    );
    std::fs::remove_file(&bad_rest).unwrap();
    std::fs::remove_file(&p).unwrap();

    // OBJ sequences (a directory of frames): changing topology, bad numbers and indices.
    let obj_cases: Vec<(&str, String, &str)> = vec![
        ("topology", quad_obj(0.5) + "v 2 2 2\n", "topology differs"),
        (
            "faces",
            quad_obj(0.5).replace("f 1 3 4", "f 1 2 4"),
            "topology differs",
        ),
        (
            "number",
            quad_obj(0.5).replace("v 1 0.5 0", "v 1 nan 0"),
            "bad number",
        ),
        (
            "index",
            quad_obj(0.5).replace("f 1 3 4", "f 1 3 9"),
            "bad index",
        ),
        ("empty", String::new(), "no vertices"),
    ];
    for (case, second, fragment) in obj_cases {
        let seq = d.join(format!("seq_{case}"));
        std::fs::create_dir(&seq).unwrap();
        std::fs::write(seq.join("f0.obj"), quad_obj(0.0)).unwrap();
        std::fs::write(seq.join("f1.obj"), &second).unwrap();
        bad_input(d, case, &seq, &[], "f1.obj");
        bad_input(d, case, &seq, &[], fragment);
        std::fs::remove_dir_all(&seq).unwrap();
    }
    let empty = d.join("no_frames");
    std::fs::create_dir(&empty).unwrap();
    bad_input(d, "empty directory", &empty, &[], "no .obj files");
    std::fs::remove_dir(&empty).unwrap();

    // Inputs that are not there or not of a known kind.
    let unknown = d.join("mesh.fbx");
    std::fs::write(&unknown, b"FBX").unwrap();
    bad_input(d, "unknown kind", &unknown, &[], "unknown input type");
    std::fs::remove_file(&unknown).unwrap();
    bad_input(d, "missing", &d.join("gone.glb"), &[], "No such file");
}

#[test]
fn bad_options_are_refused_before_writing() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = d.join("grid.glb");
    std::fs::write(&input, base().glb()).unwrap();
    let out = d.join("out.glb");
    let run = |case: &str, extra: &[&str], names: &str, fragment: &str| {
        let mut args = vec!["compress", s(&input), s(&out), "-q"];
        args.extend_from_slice(extra);
        fails(d, case, &args, names, fragment);
    };
    run("B = 0", &["--bones", "0"], "bones", "at least 1");
    run(
        "B > N",
        &["--bones", "26"],
        "bones",
        "26 bones for 25 vertices",
    );
    run(
        "K = 0",
        &["-b", "4", "-k", "0"],
        "max-influences",
        "not in 1..=8",
    );
    run(
        "K > 8",
        &["-b", "10", "-k", "9"],
        "max-influences",
        "not in 1..=8",
    );
    run(
        "K > B",
        &["-b", "2", "-k", "3"],
        "max-influences",
        "only 2 bones",
    );
    run("fps < 0", &["-b", "4", "--fps=-24"], "fps", "positive");
    run("fps = 0", &["-b", "4", "--fps", "0"], "fps", "positive");
    run("fps NaN", &["-b", "4", "--fps", "NaN"], "fps", "positive");
    run(
        "tolerance < 0",
        &["-b", "4", "--tolerance=-1"],
        "tolerance",
        "between 0 and 1",
    );
    run(
        "tolerance = 0",
        &["-b", "4", "--tolerance", "0"],
        "tolerance",
        "between 0 and 1",
    );
    run(
        "ftol < 0",
        &["-b", "4", "--method", "lbfgs", "--ftol=-1"],
        "ftol",
        "between 0 and 1",
    );
    run(
        "tolerance = 1",
        &["-b", "4", "--tolerance", "1"],
        "tolerance",
        "between 0 and 1",
    );
    run(
        "basis tolerance = 2",
        &["-b", "4", "--basis-tolerance", "2"],
        "basis-tolerance",
        "between 0 and 1",
    );
    run(
        "lambda < 0",
        &["-b", "4", "--method", "lbfgs", "--lambda=-1"],
        "lambda",
        "non-negative",
    );
    run(
        "smooth < 0",
        &["-b", "4", "--smooth=-0.5"],
        "smooth",
        "non-negative",
    );
    run(
        "unknown flag",
        &["--bogus"],
        "--bogus",
        "unexpected argument",
    );
    run(
        "bad enum",
        &["--method", "magic"],
        "--method",
        "invalid value 'magic'",
    );
    run(
        "threads = 0",
        &["-b", "4", "-j", "0"],
        "threads",
        "at least 1",
    );
    run(
        "unknown clip",
        &["-b", "4", "--clip", "run"],
        "grid.glb",
        "no animation named \"run\"",
    );
    run(
        "given bones",
        &["-b", "4", "--init", "given-bones"],
        "grid.glb",
        "no skin",
    );
    fails(
        d,
        "not a number",
        &["compress", s(&input), s(&out), "-b", "many"],
        "many",
        "invalid value",
    );
    fails(
        d,
        "no output",
        &["compress", s(&input)],
        "compress",
        "INPUT OUTPUT",
    );
    fails(
        d,
        "no files",
        &["compress"],
        "<FILES>",
        "required arguments were not provided",
    );
    fails(d, "no command", &[], "skinfit", "no command given");
    // Where the output goes.
    fails(
        d,
        "output is input",
        &["compress", s(&input), s(&input), "--force"],
        "grid.glb",
        "is the input",
    );
    let nowhere = d.join("missing/out.glb");
    fails(
        d,
        "no output dir",
        &["compress", s(&input), s(&nowhere), "-b", "4"],
        "missing",
        "does not exist",
    );
    fails(
        d,
        "bake no output dir",
        &["bake", s(&input), s(&d.join("missing/o.pc2"))],
        "missing",
        "does not exist",
    );
    fails(
        d,
        "out-dir missing",
        &["compress", s(&input), "--out-dir", s(&d.join("nope"))],
        "nope",
        "not a directory",
    );
    // A directory that exists but takes no new files (/proc refuses them, even to root).
    let proc_out = Path::new("/proc/skinfit-out.glb");
    fails(
        d,
        "unwritable dir",
        &["compress", s(&input), s(proc_out), "-b", "4"],
        "/proc",
        "cannot be written",
    );
    fails(
        d,
        "bake unwritable dir",
        &["bake", s(&input), "/proc/skinfit-out.pc2"],
        "/proc",
        "cannot be written",
    );
    let report = d.join("missing/r.json");
    fails(
        d,
        "report dir missing",
        &[
            "compress",
            s(&input),
            s(&out),
            "-b",
            "4",
            "--report",
            s(&report),
        ],
        "missing",
        "does not exist",
    );
    let html = Path::new("/proc/skinfit-report.html");
    fails(
        d,
        "html unwritable",
        &[
            "compress",
            s(&input),
            s(&out),
            "-b",
            "4",
            "--report-html",
            s(html),
        ],
        "/proc",
        "cannot be written",
    );
    fails(
        d,
        "bake to glb",
        &["bake", s(&input), s(&out)],
        "out.glb",
        "bake writes .pc2",
    );
    let txt = d.join("out.txt");
    fails(
        d,
        "compress to txt",
        &["compress", s(&input), s(&txt), "-b", "4"],
        "out.txt",
        "",
    );
    std::fs::write(&out, b"keep me").unwrap();
    fails(
        d,
        "output exists",
        &["compress", s(&input), s(&out), "-b", "4"],
        "out.glb",
        "--force",
    );
    assert_eq!(std::fs::read(&out).unwrap(), b"keep me");
}

/// One and two frames are valid input: bones that stay put reproduce one frame exactly.
#[test]
fn one_frame_is_fitted() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = d.join("one.glb");
    std::fs::write(&input, morph_grid(5, 1, 0.0).glb()).unwrap();
    let out = d.join("one_out.glb");
    let json = d.join("one.json");
    let r = skinfit(&[
        "compress",
        s(&input),
        s(&out),
        "-b",
        "4",
        "-q",
        "--report",
        s(&json),
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    let rep: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(rep["frames"], 1);
    assert!(rep["error"]["erms_diag"].as_f64().unwrap() < 1e-3, "{rep}");
}

/// A compress run writing `out` from `input`, its stderr captured.
fn spawn_compress(input: &Path, out: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_skinfit"))
        .args([
            "compress",
            s(input),
            s(out),
            "-b",
            "8",
            "--seed",
            "3",
            "-q",
            "--force",
            "-j",
            "1",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn skinfit")
}

/// The files of `dir` other than `keep`, which may only be temporaries `.skinfit-*.tmp`.
fn assert_only_temporaries(dir: &Path, keep: &[&Path]) -> usize {
    let mut temps = 0;
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let p = e.path();
        if keep.contains(&p.as_path()) {
            continue;
        }
        let name = p.file_name().unwrap().to_string_lossy().into_owned();
        assert!(
            name.starts_with(".skinfit-") && name.ends_with(".tmp"),
            "stray file {name}"
        );
        temps += 1;
    }
    temps
}

/// SIGKILL at several points of a run over an existing output: the target afterwards is the
/// previous file byte for byte, or the complete new output (the run is deterministic), and
/// without a previous file it is absent or complete. No temporary file is left (on Linux the
/// temporary is unnamed; elsewhere a `.skinfit-*.tmp` may survive SIGKILL).
#[test]
fn killed_run_leaves_previous_output_or_none() {
    use std::os::unix::process::ExitStatusExt;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = d.join("big.glb");
    std::fs::write(&input, morph_grid(30, 60, 2.0).glb()).unwrap();
    let out = d.join("big_out.glb");
    let started = Instant::now();
    let status = spawn_compress(&input, &out).wait().unwrap();
    let full = started.elapsed();
    assert!(status.success());
    let reference = std::fs::read(&out).unwrap();
    let previous: Vec<u8> = (0..reference.len() + 1000)
        .map(|i| (i % 251) as u8)
        .collect();
    let mut killed = 0;
    for with_previous in [true, false] {
        for tenth in [1u32, 3, 5, 7, 8, 9, 10, 12] {
            if with_previous {
                std::fs::write(&out, &previous).unwrap();
            } else {
                let _ = std::fs::remove_file(&out);
            }
            let mut child = spawn_compress(&input, &out);
            std::thread::sleep(full * tenth / 10);
            let _ = child.kill();
            let status = child.wait().unwrap();
            if status.signal() == Some(9) {
                killed += 1;
            }
            let at = format!("killed at {tenth}/10 ({status})");
            match std::fs::read(&out) {
                Ok(bytes) => assert!(
                    bytes == reference || (with_previous && bytes == previous),
                    "{at}: the target is neither the previous nor the complete output"
                ),
                Err(_) => assert!(!with_previous, "{at}: previous output lost"),
            }
            let temps = assert_only_temporaries(d, &[&input, &out]);
            if cfg!(target_os = "linux") {
                assert_eq!(temps, 0, "{at}: temporary file left");
            }
        }
    }
    assert!(killed > 0, "no run was killed while working");
}

/// SIGINT at several points: the run stops (exit 130) without a temporary or partial output,
/// saying whether the output was already complete, or it had finished (exit 0, complete
/// output).
#[test]
fn interrupted_run_leaves_no_partial_output_or_temporary() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = d.join("big.glb");
    std::fs::write(&input, morph_grid(30, 60, 2.0).glb()).unwrap();
    let out = d.join("big_out.glb");
    let started = Instant::now();
    assert!(spawn_compress(&input, &out).wait().unwrap().success());
    let full = started.elapsed();
    let reference = std::fs::read(&out).unwrap();
    let mut interrupted = 0;
    for tenth in [1u32, 3, 5, 7, 9, 10, 12] {
        std::fs::remove_file(&out).unwrap_or(());
        let child = spawn_compress(&input, &out);
        std::thread::sleep(full * tenth / 10);
        let _ = Command::new("kill")
            .args(["-INT", &child.id().to_string()])
            .status();
        let result = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&result.stderr);
        let at = format!("interrupted at {tenth}/10: {err}");
        match result.status.code() {
            Some(130) if err.contains("no output written") => {
                interrupted += 1;
                assert!(!out.exists(), "{at}: but the output is there");
            }
            Some(130) => {
                assert!(err.contains("interrupted after writing"), "{at}");
                assert!(
                    std::fs::read(&out).unwrap() == reference,
                    "{at}: output differs"
                );
            }
            Some(0) => assert!(std::fs::read(&out).unwrap() == reference, "{at}"),
            other => panic!("{at}: exit {other:?}"),
        }
        assert_eq!(
            assert_only_temporaries(d, &[&input, &out]),
            0,
            "{at}: temporary left"
        );
    }
    assert!(interrupted > 0, "no run was interrupted");
}

/// A long clip resampled at a high rate: refused with a clear message before the frames are
/// allocated. Run under a 1 GiB address-space limit, a read that allocated the sampling
/// (several GiB) would abort instead of reporting.
#[test]
fn huge_sampling_is_refused_before_allocating() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = d.join("long.glb");
    // 10 000 vertices, two keys 100 s apart.
    std::fs::write(&input, morph_grid(100, 2, 100.0).glb()).unwrap();
    let limited = |args: &str| -> Output {
        Command::new("sh")
            .arg("-c")
            .arg(format!(
                "ulimit -v 1048576 && exec '{}' {args}",
                env!("CARGO_BIN_EXE_skinfit")
            ))
            .output()
            .unwrap()
    };
    let check = |out: Output, fragment: &str| {
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains("long.glb") && err.contains(fragment), "{err}");
    };
    let o = d.join("o.glb");
    let (i, o) = (s(&input), s(&o));
    // 10⁷ frames × 10⁴ vertices: past the reader's fixed cap.
    check(
        limited(&format!("compress {i} {o} --fps 100000")),
        "exceed the limit",
    );
    check(
        limited(&format!("bake {i} {o}.pc2 --fps 100000")),
        "exceed the limit",
    );
    // 10⁴ frames × 10⁴ vertices (about 3 GiB sampled): under the cap, past --max-memory.
    check(
        limited(&format!("compress {i} {o} --fps 100 --max-memory 256")),
        "memory limit",
    );
    check(
        limited(&format!("inspect {i} --fps 100 --max-memory 256")),
        "memory limit",
    );
    assert!(!d.join("o.glb").exists());
}

/// A job that reads within `--max-memory` but whose fit would not fit is refused before
/// fitting, naming the file, the sizes and the limit; a limit that suffices lets it run.
#[test]
fn compress_past_max_memory_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let input = d.join("wide.glb");
    // 10 000 vertices × 2 key frames: about 0.6 MiB to sample, 14 MiB to fit with 20 bones.
    std::fs::write(&input, morph_grid(100, 2, 1.0).glb()).unwrap();
    let out = d.join("wide_out.glb");
    let (i, o) = (s(&input), s(&out));
    let args = |mib: &'static str| ["compress", i, o, "-b", "20", "-q", "--max-memory", mib];
    fails(
        d,
        "1 MiB",
        &args("1"),
        "wide.glb (10000 vertices × 2 frames)",
        "more than the --max-memory limit of 1 MiB",
    );
    let r = skinfit(&args("64"));
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(out.exists());
}

/// Every input a fuzz target crashed or timed out on (tests/fuzz_regressions/gltf_read/),
/// through the binary as the target read it (key times, and resampled at 30 fps with --merge,
/// within its 16 MiB budget): a clean result or a one-line error naming the file, never a
/// panic.
#[test]
fn fuzz_crashes_stay_fixed() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let found = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fuzz_regressions/gltf_read");
    let mut count = 0;
    for e in std::fs::read_dir(&found).unwrap().flatten() {
        let input = d.join(e.file_name());
        std::fs::copy(e.path(), &input).unwrap();
        let name = input.file_name().unwrap().to_str().unwrap();
        for extra in [&[][..], &["--fps", "30", "--merge"][..]] {
            let pc2 = d.join("out.pc2");
            let mut inspect = vec!["inspect", s(&input), "--max-memory", "16"];
            let mut bake = vec!["bake", s(&input), s(&pc2), "--force", "--max-memory", "16"];
            inspect.extend_from_slice(extra);
            bake.extend_from_slice(extra);
            for args in [inspect, bake] {
                let out = skinfit(&args);
                let err = String::from_utf8_lossy(&out.stderr);
                assert!(!err.contains("panicked"), "{args:?}: {err}");
                match out.status.code() {
                    Some(0) => {}
                    Some(2) => assert!(
                        err.lines().count() == 1 && err.contains(name),
                        "{args:?}: {err}"
                    ),
                    other => panic!("{args:?}: exit {other:?}: {err}"),
                }
            }
        }
        count += 1;
    }
    assert!(count > 0, "no regression inputs in {}", found.display());
}

/// Outputs get the permissions of any new file (0666 less the umask), not a temporary's 0600.
#[test]
fn outputs_get_the_usual_permissions() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("grid.glb");
    std::fs::write(&input, base().glb()).unwrap();
    let out = dir.path().join("grid.pc2");
    let r = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "umask 022 && exec '{}' bake '{}' '{}'",
            env!("CARGO_BIN_EXE_skinfit"),
            s(&input),
            s(&out)
        ))
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let mode = std::fs::metadata(&out).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o644, "mode {mode:o}");
}
