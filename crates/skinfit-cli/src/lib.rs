//! The skinfit command's library half: file formats (glTF, PC2, OBJ), reports and commands,
//! around `skinfit-core`, which does the math.

pub mod bake;
pub mod cli;
pub mod compress;
pub mod error;
pub mod gltf_accessor;
pub mod gltf_anim;
pub mod gltf_compact;
pub mod gltf_doc;
pub mod gltf_joints;
pub mod gltf_json;
pub mod gltf_read;
pub mod gltf_scene;
pub mod gltf_write;
pub mod html;
pub mod input;
pub mod inspect;
pub mod memory;
pub mod meshseq;
pub mod obj;
pub mod output;
pub mod progress;
pub mod report;
pub mod run;
pub mod source;

pub use error::{Error, Result};
