//! Library-level round trip: read a shipped sample, fit it, write a skinned glTF, decode that
//! file with skinfit's own reader, and check that the decoded animation reproduces the fitted
//! model (so the error a report gives for the written file is the model's error).

use skinfit_cli::compress::compare_sources;
use skinfit_cli::gltf_read::{read_gltf, ReadOptions};
use skinfit_cli::gltf_write::{write_skinned, Format};
use skinfit_core::{fit, FitOptions};
use std::path::Path;

fn sample(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("samples")
        .join(name)
}

fn round_trip(name: &str, opts: &FitOptions, format: Format, ext: &str) {
    let src = read_gltf(&sample(name), &ReadOptions::default()).unwrap();
    let fits: Vec<_> = src
        .groups
        .iter()
        .map(|g| {
            fit(
                &g.animation,
                opts,
                g.rig.as_ref().map(|r| &r.skinning),
                &|_| {},
            )
            .unwrap()
            .skinning
        })
        .collect();
    let bytes = write_skinned(&src, &fits, format).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("out.{ext}"));
    std::fs::write(&path, bytes).unwrap();
    let written = read_gltf(&path, &ReadOptions::default()).unwrap();
    assert_eq!(written.num_vertices(), src.num_vertices());

    // the decoded file against the model as solved, in world space: equal up to f32 storage
    let mut model = src.clone();
    for (g, s) in model.groups.iter_mut().zip(&fits) {
        g.animation.frames = s.deform_all(&g.animation.rest);
    }
    let vs_model = compare_sources(&model, &written).unwrap().metrics;
    let vs_input = compare_sources(&src, &written).unwrap().metrics;
    assert!(
        vs_model.erms_diag < 1e-3,
        "{name}: written file differs from the model by {vs_model:?}"
    );
    assert!(
        vs_input.erms_diag < 10.0,
        "{name}: fit is poor: {vs_input:?}"
    );
}

#[test]
fn morph_sample_round_trips_as_glb() {
    let opts = FitOptions {
        bones: 8,
        ..FitOptions::default()
    };
    round_trip("dembones-bone.glb", &opts, Format::Glb, "glb");
}

#[test]
fn gltf_with_external_buffer_round_trips_as_gltf() {
    let opts = FitOptions {
        bones: 4,
        ..FitOptions::default()
    };
    round_trip(
        "AnimatedMorphCube/AnimatedMorphCube.gltf",
        &opts,
        Format::Gltf,
        "gltf",
    );
}

#[test]
fn skinned_sample_round_trips_with_eight_influences() {
    let opts = FitOptions {
        bones: 8,
        max_influences: 8,
        ..FitOptions::default()
    };
    round_trip("RiggedSimple/RiggedSimple.glb", &opts, Format::Glb, "glb");
}
