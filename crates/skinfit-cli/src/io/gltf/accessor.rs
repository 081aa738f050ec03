//! Accessor decoding: every component type, normalized integers (glTF 2.0 §3.11 and
//! KHR_mesh_quantization), byteStride, matrix column padding, sparse substitution and bounds
//! checks. Every error names the accessor and what it was read for, e.g.
//! "accessor 12 (POSITION of mesh 0 primitive 1): bufferView range 0..4096 exceeds buffer 0
//! of 1024 bytes".

use crate::error::{Error, Result};
use crate::io::gltf::doc::GltfFile;
use crate::io::gltf::json::{Accessor, Root};

/// Most values (count × components) accepted for one accessor, checked before allocating
/// (2²⁶ f64 are 512 MiB).
pub const MAX_VALUES: u64 = 1 << 26;

/// A decoded accessor: `count` elements of `components` values, element-major, as f64
/// (normalized integers already mapped to [0, 1] or [−1, 1]).
#[derive(Debug, Clone, PartialEq)]
pub struct AccessorData {
    pub count: usize,
    pub components: usize,
    pub values: Vec<f64>,
    /// The accessor's `type` ("SCALAR", "VEC3", …).
    pub kind: String,
    pub component_type: u32,
    pub normalized: bool,
}

impl AccessorData {
    /// Element e.
    pub fn element(&self, e: usize) -> &[f64] {
        &self.values[e * self.components..(e + 1) * self.components]
    }
}

/// Reads accessors of one document.
pub struct Accessors<'a> {
    pub file: &'a GltfFile,
    pub root: &'a Root,
    /// Most values (count × components) one accessor may decode (`MAX_VALUES` by default).
    pub max_values: u64,
}

fn component_size(ctype: u32) -> Option<usize> {
    match ctype {
        5120 | 5121 => Some(1),
        5122 | 5123 => Some(2),
        5125 | 5126 => Some(4),
        _ => None,
    }
}

/// (components, columns) of an accessor type; matrices are column-major.
fn type_shape(kind: &str) -> Option<(usize, usize)> {
    match kind {
        "SCALAR" => Some((1, 1)),
        "VEC2" => Some((2, 1)),
        "VEC3" => Some((3, 1)),
        "VEC4" => Some((4, 1)),
        "MAT2" => Some((4, 2)),
        "MAT3" => Some((9, 3)),
        "MAT4" => Some((16, 4)),
        _ => None,
    }
}

/// One component at `b` (little endian); normalized per glTF: u8/255, u16/65535,
/// max(i8/127, −1), max(i16/32767, −1).
fn component(b: &[u8], ctype: u32, normalized: bool) -> f64 {
    match (ctype, normalized) {
        (5120, false) => b[0] as i8 as f64,
        (5120, true) => (b[0] as i8 as f64 / 127.0).max(-1.0),
        (5121, false) => b[0] as f64,
        (5121, true) => b[0] as f64 / 255.0,
        (5122, n) => {
            let v = i16::from_le_bytes([b[0], b[1]]) as f64;
            if n {
                (v / 32767.0).max(-1.0)
            } else {
                v
            }
        }
        (5123, n) => {
            let v = u16::from_le_bytes([b[0], b[1]]) as f64;
            if n {
                v / 65535.0
            } else {
                v
            }
        }
        (5125, _) => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
        _ => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
    }
}

impl<'a> Accessors<'a> {
    /// The accessors of `file` (its parsed [`Root`]).
    pub fn new(file: &'a GltfFile) -> Self {
        Self {
            file,
            root: file.root(),
            max_values: MAX_VALUES,
        }
    }

    fn err(&self, index: usize, what: &str, problem: impl std::fmt::Display) -> Error {
        Error::input(
            &self.file.path,
            format!("accessor {index} ({what}): {problem}"),
        )
    }

    /// The bytes of buffer view `view`, checked against its buffer.
    fn view_bytes(&self, index: usize, what: &str, view: usize) -> Result<(&'a [u8], Option<u64>)> {
        let bv =
            self.root.buffer_views.get(view).ok_or_else(|| {
                self.err(index, what, format!("bufferView {view} does not exist"))
            })?;
        let buf = self.file.buffers.get(bv.buffer).ok_or_else(|| {
            self.err(
                index,
                what,
                format!("bufferView {view}: buffer {} does not exist", bv.buffer),
            )
        })?;
        let end = bv.byte_offset.checked_add(bv.byte_length);
        match end {
            Some(end) if end <= buf.len() as u64 => Ok((
                &buf[bv.byte_offset as usize..end as usize],
                bv.byte_stride.filter(|&s| s > 0),
            )),
            _ => Err(self.err(
                index,
                what,
                format!(
                    "bufferView range {}..{} exceeds buffer {} of {} bytes",
                    bv.byte_offset,
                    bv.byte_offset as u128 + bv.byte_length as u128,
                    bv.buffer,
                    buf.len()
                ),
            )),
        }
    }

    /// Decodes accessor `index`; `what` says what it is read for (used in messages).
    pub fn read(&self, index: usize, what: &str) -> Result<AccessorData> {
        let acc: &Accessor = self
            .root
            .accessors
            .get(index)
            .ok_or_else(|| self.err(index, what, "does not exist"))?;
        let csize = component_size(acc.component_type).ok_or_else(|| {
            self.err(
                index,
                what,
                format!("unknown componentType {}", acc.component_type),
            )
        })?;
        let (ncomp, cols) = type_shape(&acc.kind)
            .ok_or_else(|| self.err(index, what, format!("unknown type {:?}", acc.kind)))?;
        if acc.normalized && matches!(acc.component_type, 5125 | 5126) {
            return Err(self.err(
                index,
                what,
                "normalized is only allowed for 8- and 16-bit integers",
            ));
        }
        if acc.count == 0 {
            return Err(self.err(index, what, "count is 0"));
        }
        if acc.count.saturating_mul(ncomp as u64) > self.max_values {
            return Err(self.err(
                index,
                what,
                format!(
                    "count {} × {ncomp} components exceeds the limit of {} values",
                    acc.count, self.max_values
                ),
            ));
        }
        let count = acc.count as usize;
        // Matrix columns start on 4-byte boundaries (MAT2/MAT3 of 8- or 16-bit components).
        let rows = ncomp / cols;
        let col_stride = (rows * csize).div_ceil(4) * 4;
        let col_stride = if cols == 1 { rows * csize } else { col_stride };
        let elem_size = cols * col_stride;
        let offset_of = |c: usize| (c / rows) * col_stride + (c % rows) * csize;
        let decode_elem = |bytes: &[u8], out: &mut [f64]| {
            for (c, o) in out.iter_mut().enumerate() {
                let at = offset_of(c);
                *o = component(&bytes[at..at + csize], acc.component_type, acc.normalized);
            }
        };

        let mut values = match acc.buffer_view {
            None => vec![0.0; count * ncomp],
            Some(view) => {
                let (bytes, stride) = self.view_bytes(index, what, view)?;
                let stride = match stride {
                    Some(s) if (s as usize) < elem_size => {
                        return Err(self.err(
                            index,
                            what,
                            format!("byteStride {s} is smaller than the {elem_size}-byte element"),
                        ))
                    }
                    Some(s) => s as usize,
                    None => elem_size,
                };
                let need = (stride as u128) * (count as u128 - 1) + elem_size as u128;
                if acc.byte_offset as u128 + need > bytes.len() as u128 {
                    return Err(self.err(
                        index,
                        what,
                        format!(
                            "{count} elements of {elem_size} bytes (stride {stride}) from byte {} \
                         exceed bufferView {view} of {} bytes",
                            acc.byte_offset,
                            bytes.len()
                        ),
                    ));
                }
                let base = acc.byte_offset as usize;
                let mut values = vec![0.0; count * ncomp];
                for (e, out) in values.chunks_exact_mut(ncomp).enumerate() {
                    let at = base + e * stride;
                    decode_elem(&bytes[at..at + elem_size], out);
                }
                values
            }
        };
        if let Some(sparse) = &acc.sparse {
            if sparse.count == 0 || sparse.count > acc.count {
                return Err(self.err(
                    index,
                    what,
                    format!("sparse count {} not in 1..={}", sparse.count, acc.count),
                ));
            }
            let n = sparse.count as usize;
            let isize_ = match sparse.indices.component_type {
                5121 | 5123 | 5125 => component_size(sparse.indices.component_type).unwrap_or(4),
                t => {
                    return Err(self.err(index, what, format!("sparse indices componentType {t}")))
                }
            };
            let (ibytes, _) = self.view_bytes(index, what, sparse.indices.buffer_view)?;
            let (vbytes, _) = self.view_bytes(index, what, sparse.values.buffer_view)?;
            let ioff = sparse.indices.byte_offset as u128;
            let voff = sparse.values.byte_offset as u128;
            if ioff + (n * isize_) as u128 > ibytes.len() as u128 {
                return Err(self.err(index, what, "sparse indices exceed their bufferView"));
            }
            if voff + (n * elem_size) as u128 > vbytes.len() as u128 {
                return Err(self.err(index, what, "sparse values exceed their bufferView"));
            }
            let mut last: Option<usize> = None;
            for k in 0..n {
                let at = ioff as usize + k * isize_;
                let target = component(
                    &ibytes[at..at + isize_],
                    sparse.indices.component_type,
                    false,
                ) as usize;
                if target >= count || last.is_some_and(|l| target <= l) {
                    return Err(self.err(
                        index,
                        what,
                        format!(
                            "sparse index {target} (entry {k}) is out of range or not increasing"
                        ),
                    ));
                }
                last = Some(target);
                let at = voff as usize + k * elem_size;
                decode_elem(
                    &vbytes[at..at + elem_size],
                    &mut values[target * ncomp..(target + 1) * ncomp],
                );
            }
        }
        Ok(AccessorData {
            count,
            components: ncomp,
            values,
            kind: acc.kind.clone(),
            component_type: acc.component_type,
            normalized: acc.normalized,
        })
    }

    /// The elements of accessor `index` as stored (their bytes, each padded to `align`), as one
    /// tightly strided block, and that stride; sparse substitution is left to the accessor's
    /// `sparse` (for copying an accessor out of compressed storage).
    pub fn element_bytes(
        &self,
        index: usize,
        what: &str,
        align: usize,
    ) -> Result<(Vec<u8>, usize)> {
        let acc: &Accessor = self
            .root
            .accessors
            .get(index)
            .ok_or_else(|| self.err(index, what, "does not exist"))?;
        let csize = component_size(acc.component_type).ok_or_else(|| {
            self.err(
                index,
                what,
                format!("unknown componentType {}", acc.component_type),
            )
        })?;
        let (ncomp, cols) = type_shape(&acc.kind)
            .ok_or_else(|| self.err(index, what, format!("unknown type {:?}", acc.kind)))?;
        let rows = ncomp / cols;
        let elem_size = if cols == 1 {
            rows * csize
        } else {
            cols * (rows * csize).div_ceil(4) * 4
        };
        let stride = elem_size.div_ceil(align.max(1)) * align.max(1);
        if acc.count.saturating_mul(stride as u64) > self.max_values.saturating_mul(8) {
            return Err(self.err(index, what, format!("count {} is too large", acc.count)));
        }
        let count = acc.count as usize;
        let mut out = vec![0u8; count * stride];
        if let Some(view) = acc.buffer_view {
            let (bytes, view_stride) = self.view_bytes(index, what, view)?;
            let from = match view_stride {
                Some(s) if (s as usize) < elem_size => {
                    return Err(self.err(index, what, format!("byteStride {s} is too small")))
                }
                Some(s) => s as usize,
                None => elem_size,
            };
            let base = acc.byte_offset as usize;
            for e in 0..count {
                let at = base + e * from;
                let src = bytes.get(at..at + elem_size).ok_or_else(|| {
                    self.err(
                        index,
                        what,
                        format!("element {e} exceeds bufferView {view}"),
                    )
                })?;
                out[e * stride..e * stride + elem_size].copy_from_slice(src);
            }
        }
        Ok((out, stride))
    }

    /// Reads an accessor that must be of type `kind`.
    pub fn read_kind(&self, index: usize, what: &str, kind: &str) -> Result<AccessorData> {
        let d = self.read(index, what)?;
        if d.kind != kind {
            return Err(self.err(index, what, format!("type {}, expected {kind}", d.kind)));
        }
        Ok(d)
    }

    /// Reads an integer accessor (unsigned, not normalized) of type `kind`, e.g. indices or
    /// JOINTS_n, each value below `limit`.
    pub fn read_indices(
        &self,
        index: usize,
        what: &str,
        kind: &str,
        limit: usize,
    ) -> Result<Vec<u32>> {
        let d = self.read_kind(index, what, kind)?;
        if !matches!(d.component_type, 5121 | 5123 | 5125) || d.normalized {
            return Err(self.err(
                index,
                what,
                format!(
                    "componentType {} is not an unsigned integer",
                    d.component_type
                ),
            ));
        }
        if let Some((k, v)) = d
            .values
            .iter()
            .enumerate()
            .find(|(_, &v)| v as usize >= limit)
        {
            return Err(self.err(
                index,
                what,
                format!("value {v} at {k} is not below {limit}"),
            ));
        }
        Ok(d.values.iter().map(|&v| v as u32).collect())
    }
}
