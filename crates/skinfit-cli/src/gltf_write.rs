//! Writes a `Source` and its fitted skinnings as a skinned glTF (.glb or .gltf).
