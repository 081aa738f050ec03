//! Reads a glTF document into a `Source`: animated meshes sampled into core `Animation`s.
