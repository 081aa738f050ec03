//! The last step of writing a glTF: drop the accessors and buffer views nothing references any
//! more, embed external images, repack every kept byte into one buffer and serialise the
//! document as .glb (JSON + BIN chunks) or .gltf (the buffer as a base64 data URI).

use crate::error::{Error, Result};
use base64::Engine;
use serde_json::{json, Map, Value};
use std::path::Path;

/// The output container.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// Binary glTF: one file, JSON chunk + BIN chunk.
    Glb,
    /// JSON glTF with the buffer and images as data URIs.
    Gltf,
}

impl Format {
    /// The format a file name asks for: `.glb` or `.gltf` (any case).
    pub fn from_path(path: &Path) -> Result<Self> {
        match path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref()
        {
            Some("glb") => Ok(Format::Glb),
            Some("gltf") => Ok(Format::Gltf),
            _ => Err(Error::Usage(format!(
                "{}: the output must end in .glb or .gltf",
                path.display()
            ))),
        }
    }
}

/// Buffer views are placed at multiples of this in the packed buffer.
const VIEW_ALIGN: usize = 4;
const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;

/// The array `json[key]`, empty when absent.
pub(crate) fn array<'a>(json: &'a Value, key: &str) -> &'a [Value] {
    json.get(key)
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or(&[])
}

/// The array `json[key]`, created empty when absent (`json` must be an object).
pub(crate) fn array_mut<'a>(json: &'a mut Value, key: &str) -> &'a mut Vec<Value> {
    let obj = json.as_object_mut().expect("a glTF object");
    let slot = obj.entry(key).or_insert_with(|| Value::Array(Vec::new()));
    if !slot.is_array() {
        *slot = Value::Array(Vec::new());
    }
    slot.as_array_mut().unwrap()
}

/// `v` as an index, if it is a non-negative integer.
pub(crate) fn index(v: Option<&Value>) -> Option<usize> {
    v.and_then(Value::as_u64).map(|i| i as usize)
}

/// Calls `f` on every value in the document that holds an accessor index (core spec plus
/// EXT_mesh_gpu_instancing).
fn visit_accessor_refs(json: &mut Value, f: &mut dyn FnMut(&mut Value)) {
    let obj = json.as_object_mut().expect("a glTF object");
    if let Some(Value::Array(meshes)) = obj.get_mut("meshes") {
        for mesh in meshes {
            let Some(Value::Array(prims)) = mesh.get_mut("primitives") else {
                continue;
            };
            for prim in prims {
                if let Some(Value::Object(attrs)) = prim.get_mut("attributes") {
                    attrs.values_mut().for_each(&mut *f);
                }
                if let Some(i) = prim.get_mut("indices") {
                    f(i);
                }
                if let Some(Value::Array(targets)) = prim.get_mut("targets") {
                    for t in targets {
                        if let Value::Object(t) = t {
                            t.values_mut().for_each(&mut *f);
                        }
                    }
                }
            }
        }
    }
    if let Some(Value::Array(skins)) = obj.get_mut("skins") {
        for skin in skins {
            if let Some(i) = skin.get_mut("inverseBindMatrices") {
                f(i);
            }
        }
    }
    if let Some(Value::Array(anims)) = obj.get_mut("animations") {
        for anim in anims {
            let Some(Value::Array(samplers)) = anim.get_mut("samplers") else {
                continue;
            };
            for s in samplers {
                for key in ["input", "output"] {
                    if let Some(i) = s.get_mut(key) {
                        f(i);
                    }
                }
            }
        }
    }
    if let Some(Value::Array(nodes)) = obj.get_mut("nodes") {
        for node in nodes {
            if let Some(Value::Object(attrs)) =
                node.pointer_mut("/extensions/EXT_mesh_gpu_instancing/attributes")
            {
                attrs.values_mut().for_each(&mut *f);
            }
        }
    }
}

/// Calls `f` on every value that holds a buffer view index (accessors, sparse accessors,
/// images, KHR_draco_mesh_compression).
fn visit_view_refs(json: &mut Value, f: &mut dyn FnMut(&mut Value)) {
    let obj = json.as_object_mut().expect("a glTF object");
    if let Some(Value::Array(accessors)) = obj.get_mut("accessors") {
        for a in accessors {
            for ptr in [
                "/bufferView",
                "/sparse/indices/bufferView",
                "/sparse/values/bufferView",
            ] {
                if let Some(v) = a.pointer_mut(ptr) {
                    f(v);
                }
            }
        }
    }
    if let Some(Value::Array(images)) = obj.get_mut("images") {
        for img in images {
            if let Some(v) = img.get_mut("bufferView") {
                f(v);
            }
        }
    }
    if let Some(Value::Array(meshes)) = obj.get_mut("meshes") {
        for mesh in meshes {
            let Some(Value::Array(prims)) = mesh.get_mut("primitives") else {
                continue;
            };
            for prim in prims {
                if let Some(v) =
                    prim.pointer_mut("/extensions/KHR_draco_mesh_compression/bufferView")
                {
                    f(v);
                }
            }
        }
    }
}

/// Walks the references of one kind, calling the closure on each.
type Visitor = fn(&mut Value, &mut dyn FnMut(&mut Value));

/// Keeps the elements of `json[key]` that some reference (found by `visit`) points at, in
/// order, and rewrites the references. Errors on a reference past the array.
fn collect_garbage(json: &mut Value, key: &str, visit: Visitor, file: &Path) -> Result<()> {
    let len = array(json, key).len();
    let mut used = vec![false; len];
    let mut bad = None;
    visit(json, &mut |v| match index(Some(v)) {
        Some(i) if i < len => used[i] = true,
        _ => bad = Some(v.clone()),
    });
    if let Some(v) = bad {
        return Err(Error::input(
            file,
            format!("a reference to {key} {v} is invalid"),
        ));
    }
    let mut remap = vec![usize::MAX; len];
    let mut next = 0;
    for (i, &u) in used.iter().enumerate() {
        if u {
            remap[i] = next;
            next += 1;
        }
    }
    visit(json, &mut |v| {
        *v = Value::from(remap[v.as_u64().unwrap() as usize])
    });
    if len > 0 {
        let items = std::mem::take(array_mut(json, key));
        let kept: Vec<Value> = items
            .into_iter()
            .zip(&used)
            .filter_map(|(x, &u)| u.then_some(x))
            .collect();
        if kept.is_empty() {
            json.as_object_mut().unwrap().remove(key);
        } else {
            *array_mut(json, key) = kept;
        }
    }
    Ok(())
}

/// The bytes behind a data URI (`data:[mime][;base64],payload`) and its media type.
fn decode_data_uri(uri: &str) -> Option<(String, Vec<u8>)> {
    let rest = uri.strip_prefix("data:")?;
    let (head, payload) = rest.split_once(',')?;
    let mime = head.strip_suffix(";base64")?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(payload)
        .ok()?;
    Some((mime.to_string(), bytes))
}

/// `%XX` escapes of a relative URI decoded (glTF URIs are percent-encoded).
fn percent_decode(uri: &str) -> String {
    let b = uri.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        if b[i] == b'%' && i + 2 < b.len() {
            if let (Some(h), Some(l)) = (hex(b[i + 1]), hex(b[i + 2])) {
                out.push((h * 16 + l) as u8);
                i += 3;
                continue;
            }
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// An image's media type from its first bytes, else from the file name.
fn image_mime(bytes: &[u8], name: &str) -> Option<&'static str> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        Some("image/png")
    } else if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Some("image/jpeg")
    } else if bytes.len() >= 12 && &bytes[0..4] == b"RIFF" && &bytes[8..12] == b"WEBP" {
        Some("image/webp")
    } else if bytes.starts_with(b"\xABKTX 20\xBB") {
        Some("image/ktx2")
    } else {
        let lower = name.to_ascii_lowercase();
        [
            (".png", "image/png"),
            (".jpg", "image/jpeg"),
            (".jpeg", "image/jpeg"),
            (".webp", "image/webp"),
            (".ktx2", "image/ktx2"),
        ]
        .iter()
        .find(|(ext, _)| lower.ends_with(ext))
        .map(|&(_, m)| m)
    }
}

/// Makes every image self-contained: external files are read (relative to `file`'s folder);
/// for .glb the bytes of external and data-URI images become buffer views (returned, to be
/// appended after the existing views), for .gltf external images become data URIs.
fn embed_images(
    json: &mut Value,
    format: Format,
    first_view: usize,
    file: &Path,
) -> Result<Vec<Vec<u8>>> {
    let dir = file.parent().unwrap_or(Path::new("."));
    let mut blobs = Vec::new();
    let Some(Value::Array(images)) = json.get_mut("images") else {
        return Ok(blobs);
    };
    for (k, img) in images.iter_mut().enumerate() {
        let Some(uri) = img.get("uri").and_then(Value::as_str).map(str::to_string) else {
            continue;
        };
        let declared = img
            .get("mimeType")
            .and_then(Value::as_str)
            .map(str::to_string);
        let (mime, bytes, external) = match decode_data_uri(&uri) {
            Some((m, bytes)) => (declared.unwrap_or(m), bytes, false),
            None if uri.starts_with("data:") => {
                return Err(Error::input(file, format!("image {k}: malformed data URI")))
            }
            None => {
                let path = dir.join(percent_decode(&uri));
                let bytes = std::fs::read(&path).map_err(|e| Error::io(&path, e))?;
                let mime = match declared {
                    Some(m) => m,
                    None => image_mime(&bytes, &uri)
                        .ok_or_else(|| {
                            Error::input(&path, format!("image {k}: unknown image type"))
                        })?
                        .to_string(),
                };
                (mime, bytes, true)
            }
        };
        let obj = img.as_object_mut().unwrap();
        match format {
            Format::Glb => {
                obj.remove("uri");
                obj.insert("bufferView".into(), Value::from(first_view + blobs.len()));
                obj.insert("mimeType".into(), Value::from(mime));
                blobs.push(bytes);
            }
            Format::Gltf if external => {
                let data = base64::engine::general_purpose::STANDARD.encode(&bytes);
                obj.insert(
                    "uri".into(),
                    Value::from(format!("data:{mime};base64,{data}")),
                );
            }
            Format::Gltf => {}
        }
    }
    Ok(blobs)
}

/// Takes EXT_meshopt_compression and KHR_draco_mesh_compression off `extensionsUsed` and
/// `extensionsRequired` when no buffer view or primitive uses them any more.
fn drop_unused_compression(json: &mut Value) {
    let meshopt = array(json, "bufferViews")
        .iter()
        .any(|v| v.pointer("/extensions/EXT_meshopt_compression").is_some());
    let draco = array(json, "meshes").iter().any(|m| {
        array(m, "primitives").iter().any(|p| {
            p.pointer("/extensions/KHR_draco_mesh_compression")
                .is_some()
        })
    });
    let unused: Vec<&str> = [
        (!meshopt).then_some("EXT_meshopt_compression"),
        (!draco).then_some("KHR_draco_mesh_compression"),
    ]
    .into_iter()
    .flatten()
    .collect();
    for key in ["extensionsUsed", "extensionsRequired"] {
        let Some(Value::Array(list)) = json.get_mut(key) else {
            continue;
        };
        list.retain(|e| !e.as_str().is_some_and(|e| unused.contains(&e)));
        if list.is_empty() {
            json.as_object_mut().unwrap().remove(key);
        }
    }
}

/// Rounds `n` up to a multiple of `a`.
fn align(n: usize, a: usize) -> usize {
    n.div_ceil(a) * a
}

/// Garbage-collects accessors and buffer views, embeds images and packs all data into one
/// buffer, then serialises. `buffers[i]` holds the bytes of `json.buffers[i]`; `file` is the
/// input document (errors name it; external images are relative to it).
pub(crate) fn pack(
    mut json: Value,
    buffers: &[&[u8]],
    file: &Path,
    format: Format,
) -> Result<Vec<u8>> {
    collect_garbage(&mut json, "accessors", visit_accessor_refs, file)?;
    collect_garbage(&mut json, "bufferViews", visit_view_refs, file)?;
    drop_unused_compression(&mut json);
    let first_image_view = array(&json, "bufferViews").len();
    let images = embed_images(&mut json, format, first_image_view, file)?;

    let mut bin = Vec::new();
    // EXT_meshopt_compression views kept compressed: their bytes go to the one buffer, the
    // views themselves to a fallback buffer without data (the extension is required).
    let mut fallback = 0usize;
    let views = array_mut(&mut json, "bufferViews");
    for (k, view) in views.iter_mut().enumerate() {
        if let Some(Value::Object(ext)) = view.pointer_mut("/extensions/EXT_meshopt_compression") {
            let buffer = index(ext.get("buffer"));
            let offset = index(ext.get("byteOffset")).unwrap_or(0);
            let length = index(ext.get("byteLength"));
            let bytes = match (buffer, length) {
                (Some(b), Some(len)) if b < buffers.len() && offset + len <= buffers[b].len() => {
                    &buffers[b][offset..offset + len]
                }
                _ => {
                    return Err(Error::input(
                        file,
                        format!("bufferView {k}: compressed data lie outside their buffer"),
                    ))
                }
            };
            bin.resize(align(bin.len(), VIEW_ALIGN), 0);
            ext.insert("buffer".into(), Value::from(0));
            ext.insert("byteOffset".into(), Value::from(bin.len()));
            bin.extend_from_slice(bytes);
            let obj = view.as_object_mut().unwrap();
            fallback = align(fallback, VIEW_ALIGN);
            obj.insert("buffer".into(), Value::from(1));
            obj.insert("byteOffset".into(), Value::from(fallback));
            fallback += index(obj.get("byteLength")).unwrap_or(0);
            continue;
        }
        let buffer = index(view.get("buffer"));
        let offset = index(view.get("byteOffset")).unwrap_or(0);
        let length = index(view.get("byteLength"));
        let bytes = match (buffer, length) {
            (Some(b), Some(len)) if b < buffers.len() && offset + len <= buffers[b].len() => {
                &buffers[b][offset..offset + len]
            }
            _ => {
                return Err(Error::input(
                    file,
                    format!("bufferView {k} lies outside its buffer"),
                ))
            }
        };
        bin.resize(align(bin.len(), VIEW_ALIGN), 0);
        let obj = view.as_object_mut().unwrap();
        obj.insert("buffer".into(), Value::from(0));
        obj.insert("byteOffset".into(), Value::from(bin.len()));
        bin.extend_from_slice(bytes);
    }
    for blob in &images {
        bin.resize(align(bin.len(), VIEW_ALIGN), 0);
        views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": blob.len()}));
        bin.extend_from_slice(blob);
    }
    if views.is_empty() {
        json.as_object_mut().unwrap().remove("bufferViews");
    }

    let obj = json.as_object_mut().unwrap();
    let asset = obj
        .entry("asset")
        .or_insert_with(|| json!({"version": "2.0"}));
    if let Value::Object(a) = asset {
        a.insert(
            "generator".into(),
            Value::from(concat!("skinfit ", env!("CARGO_PKG_VERSION"))),
        );
    }
    obj.remove("buffers");
    if !bin.is_empty() {
        let mut buffer = Map::new();
        buffer.insert("byteLength".into(), Value::from(bin.len()));
        if format == Format::Gltf {
            let data = base64::engine::general_purpose::STANDARD.encode(&bin);
            buffer.insert(
                "uri".into(),
                Value::from(format!("data:application/octet-stream;base64,{data}")),
            );
        }
        let mut list = vec![Value::Object(buffer)];
        if fallback > 0 {
            list.push(json!({
                "byteLength": fallback,
                "extensions": {"EXT_meshopt_compression": {"fallback": true}},
            }));
        }
        obj.insert("buffers".into(), Value::Array(list));
    }

    match format {
        Format::Gltf => {
            let mut text = serde_json::to_vec_pretty(&json)
                .map_err(|e| Error::Internal(format!("serialising the glTF JSON: {e}")))?;
            text.push(b'\n');
            Ok(text)
        }
        Format::Glb => glb(&json, &bin),
    }
}

/// A GLB container: 12-byte header, the JSON chunk padded with spaces, the BIN chunk (if any)
/// padded with zeros.
fn glb(json: &Value, bin: &[u8]) -> Result<Vec<u8>> {
    let mut text = serde_json::to_vec(json)
        .map_err(|e| Error::Internal(format!("serialising the glTF JSON: {e}")))?;
    text.resize(align(text.len(), 4), b' ');
    let bin_len = align(bin.len(), 4);
    let total = 12 + 8 + text.len() + if bin.is_empty() { 0 } else { 8 + bin_len };
    let total32 = u32::try_from(total)
        .map_err(|_| Error::Usage(format!("the output ({total} bytes) is too big for GLB")))?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(GLB_MAGIC);
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&total32.to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&text);
    if !bin.is_empty() {
        out.extend_from_slice(&(bin_len as u32).to_le_bytes());
        out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
        out.extend_from_slice(bin);
        out.resize(total, 0);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unreferenced_accessors_and_views_are_dropped_and_indices_remapped() {
        let doc = json!({
            "asset": {"version": "2.0"},
            "buffers": [{"byteLength": 12}],
            "bufferViews": [
                {"buffer": 0, "byteOffset": 0, "byteLength": 4},
                {"buffer": 0, "byteOffset": 4, "byteLength": 4},
                {"buffer": 0, "byteOffset": 8, "byteLength": 4}
            ],
            "accessors": [
                {"bufferView": 0, "componentType": 5126, "count": 1, "type": "SCALAR"},
                {"bufferView": 2, "componentType": 5126, "count": 1, "type": "SCALAR"}
            ],
            "skins": [{"inverseBindMatrices": 1, "joints": [0]}],
            "nodes": [{}]
        });
        let data: Vec<u8> = (0u8..12).collect();
        let out = pack(doc, &[&data], Path::new("t.gltf"), Format::Gltf).unwrap();
        let v: Value = serde_json::from_slice(&out).unwrap();
        assert_eq!(v["skins"][0]["inverseBindMatrices"], 0);
        assert_eq!(array(&v, "accessors").len(), 1);
        assert_eq!(v["accessors"][0]["bufferView"], 0);
        assert_eq!(v["bufferViews"][0]["byteOffset"], 0);
        let (_, bytes) = decode_data_uri(v["buffers"][0]["uri"].as_str().unwrap()).unwrap();
        assert_eq!(bytes, vec![8, 9, 10, 11]);
    }

    #[test]
    fn glb_chunks_are_aligned_and_sized() {
        let doc = json!({"asset": {"version": "2.0"}, "buffers": [{"byteLength": 5}],
            "bufferViews": [{"buffer": 0, "byteLength": 5}],
            "images": [{"bufferView": 0, "mimeType": "image/png"}]});
        let data = [1u8, 2, 3, 4, 5];
        let out = pack(doc, &[&data], Path::new("t.glb"), Format::Glb).unwrap();
        assert_eq!(&out[0..4], b"glTF");
        assert_eq!(
            u32::from_le_bytes(out[8..12].try_into().unwrap()) as usize,
            out.len()
        );
        let json_len = u32::from_le_bytes(out[12..16].try_into().unwrap()) as usize;
        assert_eq!(json_len % 4, 0);
        let bin_at = 20 + json_len;
        let bin_len = u32::from_le_bytes(out[bin_at..bin_at + 4].try_into().unwrap()) as usize;
        assert_eq!(bin_len, 8);
        assert_eq!(&out[bin_at + 8..bin_at + 13], &data);
        let v: Value = serde_json::from_slice(&out[20..20 + json_len]).unwrap();
        assert_eq!(v["buffers"][0]["byteLength"], 5);
        assert!(v["asset"]["generator"]
            .as_str()
            .unwrap()
            .starts_with("skinfit "));
    }

    #[test]
    fn a_reference_past_the_accessors_is_an_error_naming_the_file() {
        let doc = json!({"asset": {"version": "2.0"}, "skins": [{"inverseBindMatrices": 3}]});
        let err = pack(doc, &[], Path::new("bad.gltf"), Format::Glb).unwrap_err();
        assert!(err.to_string().contains("bad.gltf"), "{err}");
    }

    #[test]
    fn percent_escapes_are_decoded() {
        assert_eq!(percent_decode("a%20b%2Fc.png"), "a b/c.png");
        assert_eq!(percent_decode("100%"), "100%");
    }
}
