//! `read_document_frames`: a window of the sampling reads the same frames as the whole file.

use skinfit_cli::io::gltf::doc::GltfFile;
use skinfit_cli::io::gltf::read::{read_document_frames, read_gltf};
use skinfit_cli::io::ReadOptions;

mod common;
use common::samples;

#[test]
fn windows_read_the_frames_of_the_whole_file() {
    let root = samples();
    for name in ["dembones-bone.glb", "RiggedSimple/RiggedSimple.glb"] {
        let path = root.join(name);
        let opts = ReadOptions::default();
        let whole = read_gltf(&path, &opts).unwrap();
        let frames: usize = whole.clips.iter().map(|c| c.times.len()).sum();
        assert!(frames > 7, "{name}: {frames} frames");
        let mut seen = 0;
        for start in (0..frames).step_by(7) {
            let end = (start + 7).min(frames);
            let (part, total) =
                read_document_frames(GltfFile::load(&path).unwrap(), &opts, start..end).unwrap();
            assert_eq!(total, frames);
            assert_eq!(part.num_vertices(), whole.num_vertices());
            let times: Vec<f64> = part.clips.iter().flat_map(|c| c.times.clone()).collect();
            let all: Vec<f64> = whole.clips.iter().flat_map(|c| c.times.clone()).collect();
            assert_eq!(times, all[start..end]);
            for (g, w) in part.groups.iter().zip(&whole.groups) {
                for p in start..end {
                    assert_eq!(
                        g.animation.frame(p - start),
                        w.animation.frame(p),
                        "{name} {p}"
                    );
                    assert_eq!(g.world_frame(p - start), w.world_frame(p));
                }
            }
            seen += end - start;
        }
        assert_eq!(seen, frames);
    }
}

#[test]
fn empty_or_out_of_range_windows_are_errors() {
    let path = samples().join("dembones-bone.glb");
    let opts = ReadOptions::default();
    for window in [5..5, 99..101, 200..210] {
        let got = read_document_frames(GltfFile::load(&path).unwrap(), &opts, window.clone());
        let err = got.err().unwrap_or_else(|| panic!("{window:?} was read"));
        assert!(
            err.to_string()
                .contains("asked of a sampling of 100 frames"),
            "{err}"
        );
    }
}
