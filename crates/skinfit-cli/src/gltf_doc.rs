//! A glTF document as JSON plus loaded buffers: loading .glb/.gltf (data URIs, external
//! files) and decoding accessors, with errors that name the accessor.

use std::path::PathBuf;

/// A loaded glTF document.
#[derive(Debug, Clone)]
pub struct GltfFile {
    /// The document's JSON, as read.
    pub json: serde_json::Value,
    /// The bytes of each buffer, in order (GLB chunk, data URI or external file).
    pub buffers: Vec<Vec<u8>>,
    /// The file it was read from (for messages and for resolving relative URIs).
    pub path: PathBuf,
}
