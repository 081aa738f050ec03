//! What the tests share: one builder of small glTF documents, and running the binary.
// Each test file compiles this module on its own and uses a part of it.
#![allow(dead_code)]

use serde_json::{json, Value};
use skinfit_cli::io::gltf::doc::GltfFile;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub const FLOAT: u32 = 5126;
pub const UNSIGNED_SHORT: u32 = 5123;
pub const UNSIGNED_INT: u32 = 5125;

/// A glTF document under construction: JSON plus one binary buffer (buffer 0).
#[derive(Debug, Clone)]
pub struct Gltf {
    pub json: Value,
    pub bin: Vec<u8>,
}

impl Default for Gltf {
    fn default() -> Self {
        Self::new(json!({"asset": {"version": "2.0"}, "scene": 0}))
    }
}

impl Gltf {
    /// A document from `json`, with empty `accessors` and `bufferViews` (replacing any).
    pub fn new(mut json: Value) -> Self {
        json["bufferViews"] = json!([]);
        json["accessors"] = json!([]);
        Gltf {
            json,
            bin: Vec::new(),
        }
    }

    /// Appends `v` to the array `key` (created if missing); returns its index.
    pub fn push(&mut self, key: &str, v: Value) -> usize {
        if !self.json[key].is_array() {
            self.json[key] = json!([]);
        }
        let a = self.json[key].as_array_mut().unwrap();
        a.push(v);
        a.len() - 1
    }

    /// A buffer view over `bytes` (4-byte aligned).
    pub fn view(&mut self, bytes: &[u8], stride: Option<usize>) -> usize {
        self.bin.resize(self.bin.len().div_ceil(4) * 4, 0);
        let off = self.bin.len();
        self.bin.extend_from_slice(bytes);
        let mut v = json!({"buffer": 0, "byteOffset": off, "byteLength": bytes.len()});
        if let Some(s) = stride {
            v["byteStride"] = json!(s);
        }
        self.push("bufferViews", v)
    }

    /// An accessor of `count` elements of `kind` over `bytes`, in a new buffer view.
    pub fn accessor(&mut self, bytes: &[u8], ctype: u32, kind: &str, count: usize) -> usize {
        let view = self.view(bytes, None);
        self.push(
            "accessors",
            json!({"bufferView": view, "componentType": ctype, "type": kind, "count": count}),
        )
    }

    /// A float accessor of `kind` (SCALAR, VECn, MAT4).
    pub fn floats(&mut self, data: &[f32], kind: &str) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.accessor(&bytes, FLOAT, kind, data.len() / components(kind))
    }

    /// As [`Gltf::floats`], with the `min` and `max` the spec asks of POSITION.
    pub fn floats_with_bounds(&mut self, data: &[f32], kind: &str) -> usize {
        let a = self.floats(data, kind);
        let width = components(kind);
        let column = |c: usize| data.iter().skip(c).step_by(width).copied();
        let lo: Vec<f32> = (0..width)
            .map(|c| column(c).fold(f32::INFINITY, f32::min))
            .collect();
        let hi: Vec<f32> = (0..width)
            .map(|c| column(c).fold(f32::NEG_INFINITY, f32::max))
            .collect();
        self.json["accessors"][a]["min"] = json!(lo);
        self.json["accessors"][a]["max"] = json!(hi);
        a
    }

    pub fn indices_u16(&mut self, data: &[u16]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.accessor(&bytes, UNSIGNED_SHORT, "SCALAR", data.len())
    }

    pub fn indices_u32(&mut self, data: &[u32]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.accessor(&bytes, UNSIGNED_INT, "SCALAR", data.len())
    }

    /// The JSON with its buffer declared (at `uri`, or the GLB chunk for `None`) as buffer 0;
    /// buffers the JSON already declares past it (a meshopt fallback buffer) are kept.
    pub fn json_with_buffer(&self, uri: Option<String>) -> Value {
        let mut j = self.json.clone();
        let mut first = json!({"byteLength": self.bin.len()});
        if let Some(u) = uri {
            first["uri"] = json!(u);
        }
        let mut list = j["buffers"].as_array().cloned().unwrap_or_default();
        if list.is_empty() {
            list.push(first);
        } else {
            list[0] = first;
        }
        j["buffers"] = Value::Array(list);
        j
    }

    /// Compresses buffer view `view` with EXT_meshopt_compression: "ATTRIBUTES" (elements of
    /// `stride` bytes, already `filter`ed by the caller) or "TRIANGLES" (u32 indices of
    /// `stride` 4). The compressed bytes go to buffer 0, the view to fallback buffer 1 (no
    /// data), and the extension is declared required.
    pub fn meshopt_view(&mut self, view: usize, stride: usize, mode: &str, filter: Option<&str>) {
        let v = self.json["bufferViews"][view].clone();
        let off = v["byteOffset"].as_u64().unwrap_or(0) as usize;
        let len = v["byteLength"].as_u64().unwrap() as usize;
        let data = self.bin[off..off + len].to_vec();
        let count = len / stride;
        let encoded = match mode {
            "TRIANGLES" => {
                let idx: Vec<u32> = data
                    .chunks_exact(4)
                    .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                    .collect();
                let vertices = idx.iter().max().map_or(0, |&m| m as usize + 1);
                meshopt::encoding::encode_index_buffer(&idx, vertices).unwrap()
            }
            _ => {
                // SAFETY: `out` is as large as meshoptimizer's bound for this input.
                unsafe {
                    let bound = meshopt::ffi::meshopt_encodeVertexBufferBound(count, stride);
                    let mut out = vec![0u8; bound];
                    let n = meshopt::ffi::meshopt_encodeVertexBuffer(
                        out.as_mut_ptr(),
                        out.len(),
                        data.as_ptr().cast(),
                        count,
                        stride,
                    );
                    out.truncate(n);
                    out
                }
            }
        };
        self.bin.resize(self.bin.len().div_ceil(4) * 4, 0);
        let at = self.bin.len();
        self.bin.extend_from_slice(&encoded);
        if !self.json["buffers"].is_array() {
            self.json["buffers"] = json!([{}]);
        }
        if self.json["buffers"].as_array().unwrap().len() < 2 {
            self.push(
                "buffers",
                json!({"byteLength": 0, "extensions": {"EXT_meshopt_compression": {"fallback": true}}}),
            );
        }
        let fallback = self.json["buffers"][1]["byteLength"].as_u64().unwrap() as usize;
        let fallback = fallback.div_ceil(4) * 4;
        self.json["buffers"][1]["byteLength"] = json!(fallback + len);
        let mut ext = json!({"buffer": 0, "byteOffset": at, "byteLength": encoded.len(),
            "byteStride": stride, "count": count, "mode": mode});
        if let Some(f) = filter {
            ext["filter"] = json!(f);
        }
        let v = &mut self.json["bufferViews"][view];
        v["buffer"] = json!(1);
        v["byteOffset"] = json!(fallback);
        v["extensions"] = json!({"EXT_meshopt_compression": ext});
        for key in ["extensionsUsed", "extensionsRequired"] {
            if !self.json[key].is_array() {
                self.json[key] = json!([]);
            }
            let list = self.json[key].as_array_mut().unwrap();
            if !list.contains(&json!("EXT_meshopt_compression")) {
                list.push(json!("EXT_meshopt_compression"));
            }
        }
    }

    /// The buffer view of accessor `a`.
    pub fn view_of(&self, a: usize) -> usize {
        self.json["accessors"][a]["bufferView"].as_u64().unwrap() as usize
    }

    /// The document as .glb bytes.
    pub fn glb(&self) -> Vec<u8> {
        let mut js = serde_json::to_vec(&self.json_with_buffer(None)).unwrap();
        js.resize(js.len().div_ceil(4) * 4, b' ');
        let mut bin = self.bin.clone();
        bin.resize(bin.len().div_ceil(4) * 4, 0);
        let mut out = b"glTF".to_vec();
        out.extend_from_slice(&2u32.to_le_bytes());
        out.extend_from_slice(&((12 + 8 + js.len() + 8 + bin.len()) as u32).to_le_bytes());
        out.extend_from_slice(&(js.len() as u32).to_le_bytes());
        out.extend_from_slice(b"JSON");
        out.extend_from_slice(&js);
        out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
        out.extend_from_slice(b"BIN\0");
        out.extend_from_slice(&bin);
        out
    }

    /// The document as .gltf bytes with its buffer at `uri`.
    pub fn gltf(&self, uri: &str) -> Vec<u8> {
        serde_json::to_vec(&self.json_with_buffer(Some(uri.into()))).unwrap()
    }

    /// Writes `dir/name` as .glb.
    pub fn write_glb(&self, dir: &Path, name: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, self.glb()).unwrap();
        p
    }

    /// Writes `dir/name` as a .gltf whose buffer is a base64 data URI.
    pub fn write_data_uri(&self, dir: &Path, name: &str) -> PathBuf {
        use base64::Engine;
        let b64 = base64::engine::general_purpose::STANDARD.encode(&self.bin);
        let p = dir.join(name);
        std::fs::write(
            &p,
            self.gltf(&format!("data:application/octet-stream;base64,{b64}")),
        )
        .unwrap();
        p
    }

    /// Writes `dir/name` as a .gltf with its buffer in the file `bin_name` (URI
    /// percent-encoded).
    pub fn write_external(&self, dir: &Path, name: &str, bin_name: &str) -> PathBuf {
        std::fs::write(dir.join(bin_name), &self.bin).unwrap();
        let p = dir.join(name);
        std::fs::write(&p, self.gltf(&bin_name.replace(' ', "%20"))).unwrap();
        p
    }

    /// The document as loaded from `dir/name` (nothing is written).
    pub fn into_file(self, dir: &Path, name: &str) -> GltfFile {
        let json = self.json_with_buffer(None);
        let mut buffers = vec![self.bin];
        let declared = json["buffers"].as_array().map_or(1, Vec::len);
        buffers.resize(declared, Vec::new());
        GltfFile::new(json, buffers, dir.join(name)).unwrap()
    }
}

/// The JSON and the BIN chunk (empty without one) of .glb `bytes`, checking the container's
/// magic, total length and chunk type.
pub fn glb_chunks(bytes: &[u8]) -> (Value, Vec<u8>) {
    let u32_at = |at: usize| u32::from_le_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
    assert_eq!(&bytes[0..4], b"glTF");
    assert_eq!(u32_at(8), bytes.len());
    let jlen = u32_at(12);
    let json: Value = serde_json::from_slice(&bytes[20..20 + jlen]).unwrap();
    let at = 20 + jlen;
    let bin = if at < bytes.len() {
        assert_eq!(&bytes[at + 4..at + 8], b"BIN\0");
        bytes[at + 8..at + 8 + u32_at(at)].to_vec()
    } else {
        Vec::new()
    };
    (json, bin)
}

/// Components of an accessor type.
pub fn components(kind: &str) -> usize {
    match kind {
        "SCALAR" => 1,
        "VEC2" => 2,
        "VEC3" => 3,
        "VEC4" => 4,
        "MAT2" => 4,
        "MAT3" => 9,
        _ => 16,
    }
}

impl Gltf {
    /// As [`Gltf::accessor`], with normalised integer components.
    pub fn accessor_normalized(
        &mut self,
        bytes: &[u8],
        ctype: u32,
        kind: &str,
        count: usize,
    ) -> usize {
        let a = self.accessor(bytes, ctype, kind, count);
        self.json["accessors"][a]["normalized"] = json!(true);
        a
    }
}

/// The samples shipped in the repository.
pub fn samples() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../samples")
}

/// Runs the `skinfit` binary; a panic fails the test whatever the exit status.
pub fn skinfit(args: &[&str]) -> Output {
    let out = Command::new(env!("CARGO_BIN_EXE_skinfit"))
        .args(args)
        .output()
        .expect("run skinfit");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "skinfit panicked: {stderr}");
    out
}

/// A path as the `&str` an argument list takes.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A JSON report as written by `--report`.
pub fn report(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}
