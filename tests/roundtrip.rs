//! Library-level round trip through the pipeline a program calls: compress a shipped sample
//! with `skinfit_cli::compress`, decode the written file with skinfit's own reader, and check
//! that the error the report gives for the written file is the error of the model as solved
//! (rigid bones are stored exactly, up to f32).

use skinfit_cli::io::gltf::read::read_gltf;
use skinfit_cli::io::ReadOptions;
use skinfit_cli::{compress, CompressOptions};
use skinfit_core::FitOptions;

mod common;
use common::sample;

fn round_trip(name: &str, fit: &FitOptions, ext: &str) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("out.{ext}"));
    let opts = CompressOptions {
        fit: fit.clone(),
        ..CompressOptions::default()
    };
    let done = compress(&[sample(name)], &path, &opts, &()).unwrap();
    let report = &done.report;
    let written = read_gltf(&path, &ReadOptions::default()).unwrap();
    assert_eq!(written.num_vertices(), report.vertices);
    assert_eq!(written.num_frames(), report.frames);
    assert_eq!(report.bytes.output, std::fs::metadata(&path).unwrap().len());

    // |RMS(file − input) − RMS(model − input)| ≤ RMS(file − model): near 0 when the file
    // holds the model
    let (file, model) = (report.error.erms_diag, report.fit_error.erms_diag);
    assert!(
        (file - model).abs() < 1e-3,
        "{name}: the written file ({file}) differs from the model ({model})"
    );
    assert!(file < 10.0, "{name}: fit is poor: {:?}", report.error);
    assert_eq!(done.error_detail.metrics.erms_diag, file);
}

#[test]
fn morph_sample_round_trips_as_glb() {
    let opts = FitOptions {
        bones: 8,
        ..FitOptions::default()
    };
    round_trip("dembones-bone.glb", &opts, "glb");
}

#[test]
fn gltf_with_external_buffer_round_trips_as_gltf() {
    let opts = FitOptions {
        bones: 4,
        ..FitOptions::default()
    };
    round_trip("AnimatedMorphCube/AnimatedMorphCube.gltf", &opts, "gltf");
}

#[test]
fn skinned_sample_round_trips_with_eight_influences() {
    let opts = FitOptions {
        bones: 8,
        max_influences: 8,
        ..FitOptions::default()
    };
    round_trip("RiggedSimple/RiggedSimple.glb", &opts, "glb");
}
