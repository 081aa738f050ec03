//! The glTF reader on arbitrary bytes (GLB or JSON): it must return Ok or Err, never panic,
//! and never allocate past the memory limit it is given.
#![no_main]

use libfuzzer_sys::fuzz_target;
use skinfit_cli::io::gltf::doc::GltfFile;
use skinfit_cli::io::gltf::read::read_document;
use skinfit_cli::io::ReadOptions;
use std::path::Path;

/// The memory budget of one read: far below libFuzzer's 2 GiB RSS limit, and small enough
/// that a unit stays well under a second with AddressSanitizer.
const MAX_BYTES: u64 = 16 << 20;

fuzz_target!(|data: &[u8]| {
    // A directory that does not exist: external buffer URIs fail to load.
    let path = Path::new("/nonexistent-skinfit-fuzz/input.gltf");
    let Ok(doc) = GltfFile::from_bytes(path, data) else {
        return;
    };
    let plain = ReadOptions {
        max_bytes: Some(MAX_BYTES),
        ..Default::default()
    };
    let resampled = ReadOptions {
        fps: Some(30.0),
        merge: true,
        max_bytes: Some(MAX_BYTES),
        ..Default::default()
    };
    let _ = read_document(doc.clone(), &plain);
    let _ = read_document(doc, &resampled);
});
