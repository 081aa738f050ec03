//! The decoders of compressed glTF data on arbitrary streams: an EXT_meshopt_compression view
//! (mode, filter, stride and count taken from the first bytes) and a KHR_draco_mesh_compression
//! primitive, each alone in a document around the stream. Loading must return Ok or Err,
//! never panic, and never allocate past the decoders' limits.
#![no_main]

use libfuzzer_sys::fuzz_target;
use serde_json::json;
use skinfit_cli::io::gltf::doc::GltfFile;
use std::path::PathBuf;

fuzz_target!(|data: &[u8]| {
    let Some((head, stream)) = data.split_first_chunk::<4>() else {
        return;
    };
    let path = PathBuf::from("/nonexistent-skinfit-fuzz/input.glb");
    let mode = ["ATTRIBUTES", "TRIANGLES", "INDICES"][head[0] as usize % 3];
    let filter = ["NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL"][head[1] as usize % 4];
    let stride = match mode {
        "ATTRIBUTES" => 4 * (1 + head[2] as usize % 8),
        _ => 2 + 2 * (head[2] as usize % 2),
    };
    let count = 3 * (head[3] as usize + 1);
    let meshopt = json!({
        "asset": {"version": "2.0"},
        "extensionsUsed": ["EXT_meshopt_compression"],
        "extensionsRequired": ["EXT_meshopt_compression"],
        "buffers": [{"byteLength": stream.len()},
            {"byteLength": count * stride, "extensions": {"EXT_meshopt_compression": {"fallback": true}}}],
        "bufferViews": [{"buffer": 1, "byteLength": count * stride, "byteStride": stride,
            "extensions": {"EXT_meshopt_compression": {"buffer": 0, "byteLength": stream.len(),
                "byteStride": stride, "count": count, "mode": mode, "filter": filter}}}],
    });
    let _ = GltfFile::new(meshopt, vec![stream.to_vec(), Vec::new()], path.clone());
    let points = 1 + head[3] as usize % 64;
    let draco = json!({
        "asset": {"version": "2.0"},
        "extensionsUsed": ["KHR_draco_mesh_compression"],
        "extensionsRequired": ["KHR_draco_mesh_compression"],
        "buffers": [{"byteLength": stream.len()}],
        "bufferViews": [{"buffer": 0, "byteLength": stream.len()}],
        "accessors": [
            {"componentType": 5126, "type": "VEC3", "count": points},
            {"componentType": 5123, "type": "VEC4", "count": points},
            {"componentType": 5123, "type": "SCALAR", "count": 3 * points}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1}, "indices": 2,
            "extensions": {"KHR_draco_mesh_compression": {"bufferView": 0,
                "attributes": {"POSITION": head[1] % 4, "JOINTS_0": head[2] % 4}}}}]}],
    });
    let _ = GltfFile::new(draco, vec![stream.to_vec()], path);
});
