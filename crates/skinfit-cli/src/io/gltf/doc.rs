//! A glTF document as JSON plus loaded buffers: loading .glb/.gltf (data URIs, external
//! files) and decoding accessors, with errors that name the accessor.

use crate::error::{Error, Result};
use crate::io::gltf::compressed::{self, Decoded};
use crate::io::gltf::json::Root;
use base64::Engine;
use serde::Deserialize;
use std::io::Read;
use std::path::{Path, PathBuf};

/// A loaded glTF document: its JSON, parsed once into the typed [`Root`] the readers use.
#[derive(Debug, Clone)]
pub struct GltfFile {
    /// The document's JSON, as read (private: the `root` parsed from it must stay its view).
    json: serde_json::Value,
    root: Root,
    /// The bytes of each buffer, in order (GLB chunk, data URI or external file; empty for an
    /// EXT_meshopt_compression fallback buffer without data), then the decoded data of the
    /// compressed views and primitives that `root` points at.
    pub buffers: Vec<Vec<u8>>,
    /// What was decoded from EXT_meshopt_compression and KHR_draco_mesh_compression.
    pub decoded: Decoded,
    /// The file it was read from (for messages and for resolving relative URIs).
    pub path: PathBuf,
}

const GLB_MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;
/// Extensions that change how geometry is stored, which this reader cannot decode
/// (EXT_meshopt_compression and KHR_draco_mesh_compression are decoded, see [`compressed`]).
const UNSUPPORTED_REQUIRED: &[&str] = &["KHR_meshopt_compression"];

impl GltfFile {
    /// Reads a .glb or .gltf file and every buffer it references. A file starting with the
    /// GLB magic is read as GLB; a `.glb` file without it is an error; anything else is JSON.
    pub fn load(path: &Path) -> Result<GltfFile> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_bytes(path, &bytes)
    }

    /// Parses the bytes of a .glb or .gltf file as if read from `path` (which names it in
    /// messages and anchors relative buffer URIs).
    pub fn from_bytes(path: &Path, bytes: &[u8]) -> Result<GltfFile> {
        let is_glb_name = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("glb"));
        let (json_bytes, bin) = if bytes.starts_with(GLB_MAGIC) {
            let (j, b) = split_glb(bytes).map_err(|m| Error::input(path, m))?;
            (j, b)
        } else if is_glb_name {
            let magic = &bytes[..bytes.len().min(4)];
            return Err(Error::input(
                path,
                format!("not a GLB file: magic {magic:02x?}, expected \"glTF\""),
            ));
        } else {
            (bytes, None)
        };
        let json_bytes = json_bytes
            .strip_prefix(b"\xEF\xBB\xBF")
            .unwrap_or(json_bytes);
        let json: serde_json::Value = serde_json::from_slice(json_bytes)
            .map_err(|e| Error::input(path, format!("invalid JSON: {e}")))?;
        let root = parse_root(&json, path)?;
        if let Some(ext) = root
            .extensions_required
            .iter()
            .find(|e| UNSUPPORTED_REQUIRED.contains(&e.as_str()))
        {
            return Err(Error::input(
                path,
                format!("required extension {ext} is not supported"),
            ));
        }
        let json_buffers = json
            .get("buffers")
            .and_then(|b| b.as_array())
            .map(Vec::as_slice)
            .unwrap_or(&[]);
        let mut buffers = Vec::with_capacity(root.buffers.len());
        for (i, b) in root.buffers.iter().enumerate() {
            let fallback = json_buffers
                .get(i)
                .is_some_and(compressed::is_fallback_buffer);
            let data = match &b.uri {
                None if i == 0 && bin.is_some() => bin.unwrap_or_default().to_vec(),
                // meshopt's fallback: the compressed views' decoded data stand in for it
                None if fallback => {
                    buffers.push(Vec::new());
                    continue;
                }
                None => {
                    return Err(Error::input(
                        path,
                        format!("buffer {i} has no uri and no GLB BIN chunk"),
                    ))
                }
                Some(uri) => load_uri(path, i, uri, b.byte_length)?,
            };
            if (data.len() as u64) < b.byte_length {
                return Err(Error::input(
                    path,
                    format!(
                        "buffer {i} has {} bytes, byteLength says {}",
                        data.len(),
                        b.byte_length
                    ),
                ));
            }
            let mut data = data;
            data.truncate(b.byte_length as usize);
            buffers.push(data);
        }
        Self::new(json, buffers, path.to_path_buf())
    }

    /// A document from its JSON and loaded buffers, as if read from `path`; an error if the
    /// JSON is not a glTF 2.0 document.
    /// Compressed views and primitives are decoded here (see [`compressed`]).
    pub fn new(
        json: serde_json::Value,
        mut buffers: Vec<Vec<u8>>,
        path: PathBuf,
    ) -> Result<GltfFile> {
        let mut root = parse_root(&json, &path)?;
        if buffers.len() != root.buffers.len() {
            return Err(Error::Internal(format!(
                "{} buffers loaded for {} declared",
                buffers.len(),
                root.buffers.len()
            )));
        }
        let decoded = compressed::decode(&json, &mut root, &mut buffers, &path)?;
        Ok(GltfFile {
            json,
            root,
            buffers,
            decoded,
            path,
        })
    }

    /// The document's JSON, as read.
    pub fn json(&self) -> &serde_json::Value {
        &self.json
    }

    /// How many buffers the JSON declares (`buffers` past them hold decoded data).
    pub fn declared_buffers(&self) -> usize {
        self.root.buffers.len()
    }

    /// The typed view of the JSON, parsed when the document was loaded, pointed at the decoded
    /// data of compressed views and primitives.
    pub fn root(&self) -> &Root {
        &self.root
    }
}

/// The typed view of a document's JSON (errors name the file).
fn parse_root(json: &serde_json::Value, path: &Path) -> Result<Root> {
    Root::deserialize(json).map_err(|e| Error::input(path, format!("not a glTF 2.0 document: {e}")))
}

/// Splits a GLB container into its JSON chunk and optional BIN chunk, checking the header
/// (magic, version 2, total length) and that every chunk lies inside the file.
fn split_glb(bytes: &[u8]) -> std::result::Result<(&[u8], Option<&[u8]>), String> {
    let u32_at = |o: usize| -> Option<u32> {
        bytes
            .get(o..o.checked_add(4)?)
            .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    if bytes.len() < 12 {
        return Err(format!(
            "truncated GLB: {} bytes, the header alone is 12",
            bytes.len()
        ));
    }
    let version = u32_at(4).unwrap_or(0);
    if version != 2 {
        return Err(format!("GLB version {version}, only 2 is supported"));
    }
    let total = u32_at(8).unwrap_or(0) as usize;
    if total > bytes.len() {
        return Err(format!(
            "truncated GLB: header says {total} bytes, the file has {}",
            bytes.len()
        ));
    }
    if total < 12 {
        return Err(format!(
            "GLB header length {total} is shorter than the header"
        ));
    }
    let mut off = 12usize;
    let mut json = None;
    let mut bin = None;
    let mut index = 0;
    while off < total {
        let (Some(len), Some(kind)) = (u32_at(off), u32_at(off + 4)) else {
            return Err(format!(
                "GLB chunk {index} header at byte {off} is truncated"
            ));
        };
        let start = off + 8;
        let end = start
            .checked_add(len as usize)
            .filter(|&e| e <= total)
            .ok_or_else(|| {
                format!(
                    "GLB chunk {index} length {len} at byte {off} runs past the {total}-byte file"
                )
            })?;
        let data = &bytes[start..end];
        match kind {
            CHUNK_JSON if index == 0 => json = Some(data),
            CHUNK_JSON => return Err("GLB has more than one JSON chunk".into()),
            CHUNK_BIN if index == 1 => bin = Some(data),
            CHUNK_BIN => return Err(format!("GLB BIN chunk at position {index}, expected 1")),
            _ if index == 0 => return Err("GLB does not start with a JSON chunk".into()),
            _ => {} // unknown chunks are skipped, as the spec says
        }
        off = end;
        index += 1;
    }
    let json = json.ok_or("GLB has no JSON chunk")?;
    Ok((json, bin))
}

/// The bytes of buffer `index` from a `data:` URI (base64) or a file relative to `gltf` (at
/// most `byte_length` of them).
fn load_uri(gltf: &Path, index: usize, uri: &str, byte_length: u64) -> Result<Vec<u8>> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let (header, payload) = rest
            .split_once(',')
            .ok_or_else(|| Error::input(gltf, format!("buffer {index}: data URI without ','")))?;
        if !header.ends_with(";base64") {
            return Err(Error::input(
                gltf,
                format!("buffer {index}: data URI is not base64 ({header})"),
            ));
        }
        return base64::engine::general_purpose::STANDARD
            .decode(payload.trim())
            .map_err(|e| Error::input(gltf, format!("buffer {index}: bad base64 data URI: {e}")));
    }
    if uri.contains("://") {
        return Err(Error::input(
            gltf,
            format!("buffer {index}: remote URI {uri} is not supported"),
        ));
    }
    let file = uri_file(gltf, uri)
        .ok_or_else(|| Error::input(gltf, format!("buffer {index}: bad URI {uri}")))?;
    let cannot = |e: &dyn std::fmt::Display| {
        Error::input(
            gltf,
            format!("buffer {index}: cannot read {}: {e}", file.display()),
        )
    };
    // Only a regular file, and only its first byteLength bytes: a device such as /dev/zero
    // or a pipe would otherwise be read without end.
    let meta = std::fs::metadata(&file).map_err(|e| cannot(&e))?;
    if !meta.is_file() {
        return Err(cannot(&"not a regular file"));
    }
    let mut data = Vec::new();
    std::fs::File::open(&file)
        .and_then(|f| f.take(byte_length.min(meta.len())).read_to_end(&mut data))
        .map_err(|e| cannot(&e))?;
    Ok(data)
}

/// The file a relative URI of `gltf` names; None for data: and remote URIs and bad escapes.
pub fn uri_file(gltf: &Path, uri: &str) -> Option<PathBuf> {
    if uri.starts_with("data:") || uri.contains("://") {
        return None;
    }
    Some(
        gltf.parent()
            .unwrap_or(Path::new(""))
            .join(percent_decode(uri)?),
    )
}

/// Decodes %XX escapes (RFC 3986) into UTF-8; None for a malformed escape or bad UTF-8.
fn percent_decode(s: &str) -> Option<String> {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%' {
            let hex = std::str::from_utf8(b.get(i + 1..i + 3)?).ok()?;
            out.push(u8::from_str_radix(hex, 16).ok()?);
            i += 3;
        } else {
            out.push(b[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percent_decoding() {
        assert_eq!(
            percent_decode("a%20b%C3%A9.bin").as_deref(),
            Some("a bé.bin")
        );
        assert_eq!(percent_decode("bad%2"), None);
        assert_eq!(percent_decode("bad%zz"), None);
    }

    #[test]
    fn glb_container_checks() {
        let json = br#"{"asset":{"version":"2.0"}}  "#;
        let mut glb = Vec::new();
        glb.extend_from_slice(b"glTF");
        glb.extend_from_slice(&2u32.to_le_bytes());
        glb.extend_from_slice(&((12 + 8 + json.len()) as u32).to_le_bytes());
        glb.extend_from_slice(&(json.len() as u32).to_le_bytes());
        glb.extend_from_slice(&CHUNK_JSON.to_le_bytes());
        glb.extend_from_slice(json);
        assert!(split_glb(&glb).is_ok());
        assert!(split_glb(&glb[..10]).unwrap_err().contains("truncated"));
        assert!(split_glb(&glb[..glb.len() - 1])
            .unwrap_err()
            .contains("truncated"));
        let mut lying = glb.clone();
        lying[12..16].copy_from_slice(&1000u32.to_le_bytes());
        assert!(split_glb(&lying).unwrap_err().contains("runs past"));
        let mut v1 = glb.clone();
        v1[4] = 1;
        assert!(split_glb(&v1).unwrap_err().contains("version 1"));
    }
}
