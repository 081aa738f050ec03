//! Compressed geometry decoded at load time, so that every accessor reads as if the file were
//! plain glTF:
//! - EXT_meshopt_compression: each compressed buffer view (ATTRIBUTES, TRIANGLES or INDICES
//!   mode; NONE, OCTAHEDRAL, QUATERNION or EXPONENTIAL filter) is decoded with meshoptimizer's
//!   own decoders (the `meshopt` crate) into a buffer of its own, and the view is pointed at it.
//!   The fallback buffer it names may hold no data (the extension is then required).
//! - KHR_draco_mesh_compression: each compressed primitive is decoded with `draco-core`; its
//!   attributes and indices become accessors over new views of the decoded data, in Draco's
//!   point order (the one three.js's DRACOLoader gives and uncompressed morph targets follow).
//!
//! Only the typed [`Root`] is redirected; the JSON stays as read, so the writer keeps what it
//! does not convert compressed ([`Decoded`] says what was). Every error names the buffer view
//! (or primitive) whose data is malformed.

use crate::error::{Error, Result};
use crate::io::gltf::json::{BufferView, Root};
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

pub const EXT_MESHOPT: &str = "EXT_meshopt_compression";
pub const KHR_DRACO: &str = "KHR_draco_mesh_compression";

/// Most bytes one compressed view may decode to (checked before allocating).
pub const MAX_DECODED_BYTES: u64 = 1 << 29;
/// Most bytes all compressed views and primitives of a document may decode to.
pub const MAX_TOTAL_DECODED_BYTES: u64 = 1 << 30;

/// What [`decode`] replaced.
#[derive(Debug, Clone, Default)]
pub struct Decoded {
    /// The meshopt-compressed buffer views (indices into the JSON's `bufferViews`).
    pub meshopt_views: BTreeSet<usize>,
    /// The accessors decoded from Draco (they have no bufferView in the JSON).
    pub draco_accessors: BTreeSet<usize>,
    /// The Draco-compressed primitives, as (mesh, primitive).
    pub draco_primitives: BTreeSet<(usize, usize)>,
}

impl Decoded {
    /// Whether accessor `a` of `root`'s JSON reads from decoded data.
    pub fn accessor_is_decoded(&self, json: &Value, a: usize) -> bool {
        if self.draco_accessors.contains(&a) {
            return true;
        }
        json.get("accessors")
            .and_then(|v| v.get(a))
            .and_then(|acc| acc.get("bufferView"))
            .and_then(Value::as_u64)
            .is_some_and(|v| self.meshopt_views.contains(&(v as usize)))
    }
}

/// A buffer that is only EXT_meshopt_compression's fallback: it may have no data at all.
pub fn is_fallback_buffer(buffer: &Value) -> bool {
    buffer
        .pointer("/extensions/EXT_meshopt_compression/fallback")
        .and_then(Value::as_bool)
        == Some(true)
}

/// Decodes every compressed view and primitive of the document: the decoded bytes are
/// appended to `buffers` and `root` is pointed at them.
pub fn decode(
    json: &Value,
    root: &mut Root,
    buffers: &mut Vec<Vec<u8>>,
    path: &Path,
) -> Result<Decoded> {
    let mut decoded = Decoded::default();
    let mut total = 0u64;
    let views = json
        .get("bufferViews")
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    for (k, view) in views.iter().enumerate() {
        if let Some(ext) = view.pointer("/extensions/EXT_meshopt_compression") {
            let bytes = decode_meshopt_view(view, ext, buffers)
                .map_err(|m| Error::input(path, format!("bufferView {k} ({EXT_MESHOPT}): {m}")))?;
            let byte_length = bytes.len() as u64;
            total += byte_length;
            if total > MAX_TOTAL_DECODED_BYTES {
                return Err(Error::input(
                    path,
                    format!(
                        "bufferView {k} ({EXT_MESHOPT}): the decoded views exceed the limit of \
                         {MAX_TOTAL_DECODED_BYTES} bytes"
                    ),
                ));
            }
            let stride = root.buffer_views.get(k).and_then(|v| v.byte_stride);
            buffers.push(bytes);
            if let Some(v) = root.buffer_views.get_mut(k) {
                *v = BufferView {
                    buffer: buffers.len() - 1,
                    byte_offset: 0,
                    byte_length,
                    byte_stride: stride,
                };
            }
            decoded.meshopt_views.insert(k);
        }
    }
    let meshes = json
        .get("meshes")
        .and_then(Value::as_array)
        .map(Vec::as_slice)
        .unwrap_or(&[]);
    for (mi, mesh) in meshes.iter().enumerate() {
        let prims = mesh
            .get("primitives")
            .and_then(Value::as_array)
            .map(Vec::as_slice)
            .unwrap_or(&[]);
        for (pi, prim) in prims.iter().enumerate() {
            let Some(ext) = prim.pointer("/extensions/KHR_draco_mesh_compression") else {
                continue;
            };
            decode_draco_primitive(prim, ext, root, buffers, &mut decoded).map_err(|m| {
                let view = ext.get("bufferView").and_then(Value::as_u64);
                let view = view.map_or(String::new(), |v| format!(", bufferView {v}"));
                Error::input(
                    path,
                    format!("mesh {mi} primitive {pi} ({KHR_DRACO}{view}): {m}"),
                )
            })?;
            decoded.draco_primitives.insert((mi, pi));
        }
    }
    Ok(decoded)
}

fn u64_field(v: &Value, key: &str) -> std::result::Result<Option<u64>, String> {
    match v.get(key) {
        None => Ok(None),
        Some(x) => x
            .as_u64()
            .map(Some)
            .ok_or_else(|| format!("{key} {x} is not a non-negative integer")),
    }
}

/// The decoded bytes of one EXT_meshopt_compression view (its parent's byteLength of them).
fn decode_meshopt_view(
    view: &Value,
    ext: &Value,
    buffers: &[Vec<u8>],
) -> std::result::Result<Vec<u8>, String> {
    let need = |key: &str| u64_field(ext, key)?.ok_or_else(|| format!("no {key}"));
    let buffer = need("buffer")? as usize;
    let offset = u64_field(ext, "byteOffset")?.unwrap_or(0);
    let length = need("byteLength")?;
    let stride = need("byteStride")?;
    let count = need("count")?;
    let mode = ext.get("mode").and_then(Value::as_str).unwrap_or("");
    let filter = ext.get("filter").and_then(Value::as_str).unwrap_or("NONE");
    let parent_length = u64_field(view, "byteLength")?.ok_or("the view has no byteLength")?;
    if let Some(s) = u64_field(view, "byteStride")? {
        if s != stride {
            return Err(format!(
                "byteStride {stride} differs from the bufferView's byteStride {s}"
            ));
        }
    }
    let parent = u64_field(view, "buffer")?.ok_or("the view has no buffer")? as usize;
    if parent >= buffers.len() {
        return Err(format!("its fallback buffer {parent} does not exist"));
    }
    let data = buffers
        .get(buffer)
        .ok_or_else(|| format!("buffer {buffer} does not exist"))?;
    let src = offset
        .checked_add(length)
        .filter(|&end| end <= data.len() as u64)
        .map(|end| &data[offset as usize..end as usize])
        .ok_or_else(|| {
            format!(
                "compressed range {offset}..{} exceeds buffer {buffer} of {} bytes",
                offset as u128 + length as u128,
                data.len()
            )
        })?;
    match mode {
        "ATTRIBUTES" if stride == 0 || stride % 4 != 0 || stride > 256 => {
            return Err(format!(
                "byteStride {stride} is not a multiple of 4 in 4..=256 (ATTRIBUTES)"
            ))
        }
        "TRIANGLES" | "INDICES" if stride != 2 && stride != 4 => {
            return Err(format!("byteStride {stride} is not 2 or 4 ({mode})"))
        }
        "TRIANGLES" if count % 3 != 0 => {
            return Err(format!("count {count} is not a multiple of 3 (TRIANGLES)"))
        }
        "ATTRIBUTES" | "TRIANGLES" | "INDICES" => {}
        m => return Err(format!("unknown mode {m:?}")),
    }
    match (filter, mode) {
        ("NONE", _) => {}
        (_, "TRIANGLES" | "INDICES") => {
            return Err(format!(
                "filter {filter} is only allowed in ATTRIBUTES mode"
            ))
        }
        ("OCTAHEDRAL", _) if stride != 4 && stride != 8 => {
            return Err(format!("byteStride {stride} is not 4 or 8 (OCTAHEDRAL)"))
        }
        ("QUATERNION", _) if stride != 8 => {
            return Err(format!("byteStride {stride} is not 8 (QUATERNION)"))
        }
        ("OCTAHEDRAL" | "QUATERNION" | "EXPONENTIAL", _) => {}
        (f, _) => return Err(format!("unknown filter {f:?}")),
    }
    let size = count
        .checked_mul(stride)
        .filter(|&s| s <= MAX_DECODED_BYTES)
        .ok_or_else(|| {
            format!(
                "{count} elements of {stride} bytes exceed the limit of {MAX_DECODED_BYTES} bytes"
            )
        })?;
    if parent_length > MAX_DECODED_BYTES {
        return Err(format!(
            "the view's byteLength {parent_length} exceeds the limit of {MAX_DECODED_BYTES} bytes"
        ));
    }
    if size > parent_length {
        return Err(format!(
            "{count} elements of {stride} bytes do not fit the view's byteLength {parent_length}"
        ));
    }
    let (count, stride) = (count as usize, stride as usize);
    // u32 storage: the filters read 16- and 32-bit components in place.
    let mut out = vec![0u32; (parent_length as usize).div_ceil(4)];
    let rc = if count == 0 {
        0
    } else {
        let dst = out.as_mut_ptr().cast::<std::ffi::c_void>();
        // SAFETY: `out` holds at least count × stride bytes (checked above), aligned to 4;
        // meshoptimizer's decoders check the source length themselves.
        unsafe {
            match mode {
                "ATTRIBUTES" => meshopt::ffi::meshopt_decodeVertexBuffer(
                    dst,
                    count,
                    stride,
                    src.as_ptr(),
                    src.len(),
                ),
                "TRIANGLES" => meshopt::ffi::meshopt_decodeIndexBuffer(
                    dst,
                    count,
                    stride,
                    src.as_ptr(),
                    src.len(),
                ),
                _ => meshopt::ffi::meshopt_decodeIndexSequence(
                    dst,
                    count,
                    stride,
                    src.as_ptr(),
                    src.len(),
                ),
            }
        }
    };
    if rc != 0 {
        return Err(format!(
            "truncated or corrupt: the {} compressed bytes do not decode as {count} elements \
             of {stride} bytes ({mode})",
            src.len()
        ));
    }
    if count > 0 && filter != "NONE" {
        let dst = out.as_mut_ptr().cast::<std::ffi::c_void>();
        // SAFETY: as above; the strides were checked against what each filter takes.
        unsafe {
            match filter {
                "OCTAHEDRAL" => meshopt::ffi::meshopt_decodeFilterOct(dst, count, stride),
                "QUATERNION" => meshopt::ffi::meshopt_decodeFilterQuat(dst, count, stride),
                _ => meshopt::ffi::meshopt_decodeFilterExp(dst, count, stride),
            }
        }
    }
    let mut bytes: Vec<u8> = out.iter().flat_map(|w| w.to_le_bytes()).collect();
    bytes.truncate(parent_length as usize);
    Ok(bytes)
}

/// The bytes of one component of a glTF component type.
fn component_bytes(ctype: u32) -> Option<usize> {
    match ctype {
        5120 | 5121 => Some(1),
        5122 | 5123 => Some(2),
        5125 | 5126 => Some(4),
        _ => None,
    }
}

fn components_of(kind: &str) -> Option<usize> {
    match kind {
        "SCALAR" => Some(1),
        "VEC2" => Some(2),
        "VEC3" => Some(3),
        "VEC4" => Some(4),
        _ => None,
    }
}

/// One Draco scalar (little endian, `width` bytes of `dt`) as f64.
fn draco_scalar(dt: draco_core::DataType, b: &[u8]) -> f64 {
    use draco_core::DataType as D;
    match dt {
        D::Int8 => b[0] as i8 as f64,
        D::Uint8 | D::Bool => b[0] as f64,
        D::Int16 => i16::from_le_bytes([b[0], b[1]]) as f64,
        D::Uint16 => u16::from_le_bytes([b[0], b[1]]) as f64,
        D::Int32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        D::Uint32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        D::Float32 => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        D::Float64 => f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]),
        D::Int64 => i64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f64,
        D::Uint64 => u64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f64,
        _ => 0.0,
    }
}

/// The glTF component type a Draco data type is stored as without conversion.
fn gltf_type_of(dt: draco_core::DataType) -> Option<u32> {
    use draco_core::DataType as D;
    match dt {
        D::Int8 => Some(5120),
        D::Uint8 => Some(5121),
        D::Int16 => Some(5122),
        D::Uint16 => Some(5123),
        D::Uint32 => Some(5125),
        D::Float32 => Some(5126),
        _ => None,
    }
}

/// `v` written as one component of glTF type `ctype`.
fn put_component(out: &mut Vec<u8>, ctype: u32, v: f64) {
    match ctype {
        5120 => out.push(v as i8 as u8),
        5121 => out.push(v as u8),
        5122 => out.extend((v as i16).to_le_bytes()),
        5123 => out.extend((v as u16).to_le_bytes()),
        5125 => out.extend((v as u32).to_le_bytes()),
        _ => out.extend((v as f32).to_le_bytes()),
    }
}

/// Decodes one Draco primitive and points its accessors at the decoded data.
fn decode_draco_primitive(
    prim: &Value,
    ext: &Value,
    root: &mut Root,
    buffers: &mut Vec<Vec<u8>>,
    decoded: &mut Decoded,
) -> std::result::Result<(), String> {
    let view = u64_field(ext, "bufferView")?.ok_or("no bufferView")? as usize;
    let bv = root
        .buffer_views
        .get(view)
        .ok_or_else(|| format!("bufferView {view} does not exist"))?;
    let data = buffers
        .get(bv.buffer)
        .ok_or_else(|| format!("buffer {} does not exist", bv.buffer))?;
    let src = bv
        .byte_offset
        .checked_add(bv.byte_length)
        .filter(|&e| e <= data.len() as u64)
        .map(|e| &data[bv.byte_offset as usize..e as usize])
        .ok_or_else(|| {
            format!(
                "range {}..{} exceeds buffer {} of {} bytes",
                bv.byte_offset,
                bv.byte_offset as u128 + bv.byte_length as u128,
                bv.buffer,
                data.len()
            )
        })?;
    if !src.starts_with(b"DRACO") {
        return Err("not a Draco stream (no DRACO header)".into());
    }
    // draco-core returns errors for the malformed streams it was tested with; a panic past
    // those is caught (and its message kept off stderr: the error below says what failed).
    // The hook is global, but documents load on one thread.
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let mesh = std::panic::catch_unwind(|| {
        // draco-core's default ceilings (2 GiB decoded) are above what skinfit reads
        let limits = draco_core::DecodeLimits::default()
            .with_max_points(MAX_DECODED_BYTES / 12)
            .with_max_faces(MAX_DECODED_BYTES / 12)
            .with_max_decoded_bytes(MAX_DECODED_BYTES);
        let mut buffer = draco_core::DecoderBuffer::new(src).with_limits(limits);
        let mut decoder = draco_core::MeshDecoder::new();
        let mut mesh = draco_core::Mesh::new();
        decoder
            .decode(&mut buffer, &mut mesh)
            .map(|_| mesh)
            .map_err(|e| format!("the Draco stream does not decode: {e:?}"))
    })
    .map_err(|_| "the Draco decoder failed on this stream".to_string());
    std::panic::set_hook(hook);
    let mesh = mesh??;
    let points = mesh.num_points();

    let mut new_view = |bytes: Vec<u8>, root: &mut Root| -> usize {
        let byte_length = bytes.len() as u64;
        buffers.push(bytes);
        root.buffer_views.push(BufferView {
            buffer: buffers.len() - 1,
            byte_offset: 0,
            byte_length,
            byte_stride: None,
        });
        root.buffer_views.len() - 1
    };
    let attributes = ext
        .get("attributes")
        .and_then(Value::as_object)
        .ok_or("no attributes")?;
    let prim_attrs: BTreeMap<String, u64> = prim
        .get("attributes")
        .and_then(Value::as_object)
        .map(|m| {
            m.iter()
                .filter_map(|(k, v)| Some((k.clone(), v.as_u64()?)))
                .collect()
        })
        .unwrap_or_default();
    for (name, id) in attributes {
        let id = id
            .as_u64()
            .ok_or_else(|| format!("attribute {name}: id {id} is not an integer"))?;
        let a = *prim_attrs
            .get(name)
            .ok_or_else(|| format!("attribute {name} is not among the primitive's attributes"))?
            as usize;
        let acc = root
            .accessors
            .get(a)
            .ok_or_else(|| format!("accessor {a} ({name}) does not exist"))?;
        let att = u32::try_from(id)
            .ok()
            .and_then(|id| mesh.attribute_by_unique_id(id))
            .ok_or_else(|| format!("attribute {name}: the stream has no attribute {id}"))?;
        let ncomp = components_of(&acc.kind)
            .ok_or_else(|| format!("accessor {a} ({name}): type {} for Draco", acc.kind))?;
        let csize = component_bytes(acc.component_type).ok_or_else(|| {
            format!(
                "accessor {a} ({name}): componentType {}",
                acc.component_type
            )
        })?;
        if acc.count != points as u64 {
            return Err(format!(
                "accessor {a} ({name}): count {} but the stream decodes {points} points",
                acc.count
            ));
        }
        let dt = att.data_type();
        let width = dt.byte_length();
        let stride = att.byte_stride() as usize;
        let have = att.num_components() as usize;
        if width == 0 || have < ncomp {
            return Err(format!(
                "attribute {name}: {have} components of {dt:?}, the accessor wants {ncomp}"
            ));
        }
        let same = gltf_type_of(dt) == Some(acc.component_type);
        let raw = att.buffer().data();
        let mut bytes = Vec::with_capacity(points * ncomp * csize);
        for p in 0..points {
            let vi = att.mapped_index(draco_core::PointIndex(p as u32)).0 as usize;
            let at = vi.saturating_mul(stride);
            let value = at
                .checked_add(ncomp * width)
                .and_then(|end| raw.get(at..end))
                .ok_or_else(|| format!("attribute {name}: value {vi} of point {p} is missing"))?;
            if same {
                bytes.extend_from_slice(value);
            } else {
                for c in 0..ncomp {
                    let v = draco_scalar(dt, &value[c * width..(c + 1) * width]);
                    put_component(&mut bytes, acc.component_type, v);
                }
            }
        }
        let v = new_view(bytes, root);
        let acc = &mut root.accessors[a];
        acc.buffer_view = Some(v);
        acc.byte_offset = 0;
        decoded.draco_accessors.insert(a);
    }
    if let Some(i) = prim.get("indices").and_then(Value::as_u64) {
        let i = i as usize;
        let acc = root
            .accessors
            .get(i)
            .ok_or_else(|| format!("accessor {i} (indices) does not exist"))?;
        let faces = mesh.num_faces();
        if acc.count != 3 * faces as u64 {
            return Err(format!(
                "accessor {i} (indices): count {} but the stream decodes {faces} triangles",
                acc.count
            ));
        }
        let ctype = acc.component_type;
        if !matches!(ctype, 5121 | 5123 | 5125) {
            return Err(format!("accessor {i} (indices): componentType {ctype}"));
        }
        let max = match ctype {
            5121 => u8::MAX as u32,
            5123 => u16::MAX as u32,
            _ => u32::MAX,
        };
        let mut bytes = Vec::with_capacity(3 * faces * 4);
        for f in 0..faces {
            for p in mesh.face(draco_core::FaceIndex(f as u32)) {
                if p.0 > max {
                    return Err(format!(
                        "accessor {i} (indices): point {} does not fit componentType {ctype}",
                        p.0
                    ));
                }
                put_component(&mut bytes, ctype, p.0 as f64);
            }
        }
        let v = new_view(bytes, root);
        let acc = &mut root.accessors[i];
        acc.buffer_view = Some(v);
        acc.byte_offset = 0;
        decoded.draco_accessors.insert(i);
    }
    Ok(())
}
