//! Point caches and mesh sequences: PC2 (+ OBJ rest mesh), OBJ sequences, as a `Source`.
