//! The PC2 and OBJ readers on arbitrary bytes: the input's first two bytes (u16 LE) give the
//! length of the PC2 part; the rest is OBJ text, split at the first NUL into two frames.
//! Reads a PC2 cache on the first frame as rest mesh, and the two frames as an OBJ sequence.
#![no_main]

use libfuzzer_sys::fuzz_target;
use skinfit_cli::io::meshseq::{read_obj_sequence, read_point_cache};
use skinfit_cli::io::ReadOptions;
use std::path::PathBuf;
use std::sync::OnceLock;

/// One scratch directory per fuzzing process.
fn scratch() -> &'static PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let d = std::env::temp_dir().join(format!("skinfit-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("scratch directory");
        d
    })
}

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let split = (u16::from_le_bytes([data[0], data[1]]) as usize).min(data.len() - 2);
    let (pc2, obj) = data[2..].split_at(split);
    let (a, b) = match obj.iter().position(|&c| c == 0) {
        Some(i) => (&obj[..i], &obj[i + 1..]),
        None => (obj, obj),
    };
    let dir = scratch();
    let (pc2_path, a_path, b_path) = (dir.join("c.pc2"), dir.join("a.obj"), dir.join("b.obj"));
    std::fs::write(&pc2_path, pc2).expect("write pc2");
    std::fs::write(&a_path, a).expect("write obj");
    std::fs::write(&b_path, b).expect("write obj");
    let _ = read_point_cache(&pc2_path, &a_path, &ReadOptions::default());
    let _ = read_obj_sequence(
        &[a_path, b_path],
        &ReadOptions {
            fps: Some(30.0),
            ..ReadOptions::default()
        },
    );
});
