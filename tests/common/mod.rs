//! What the workspace's tests share.

use std::path::{Path, PathBuf};

/// A sample shipped in the repository (samples/).
pub fn sample(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("samples")
        .join(name)
}
