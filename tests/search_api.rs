//! The bone search through the library pipeline: a `Target` in the options, the curve in the
//! report.

use skinfit_cli::{compress, BoneSearch, CompressOptions};
use skinfit_core::search::Stage;
use skinfit_core::{Bound, Target};

mod common;
use common::sample;

#[test]
fn compress_with_a_target_reports_its_curve_and_meets_it() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("bone.glb");
    let target = Target {
        rms: None,
        max_distance: Some(Bound::relative(0.03)),
    };
    let opts = CompressOptions {
        search: Some(BoneSearch {
            target,
            max_bones: 64,
            described: "max distance 3 %".into(),
        }),
        ..CompressOptions::default()
    };
    let done = compress(&[sample("dembones-bone.glb")], &out, &opts, &()).unwrap();
    let r = &done.report;
    let s = r.search.as_ref().expect("a search report");
    assert!(s.met);
    assert!(target.met_by(&skinfit_core::ErrorMetrics {
        rms: r.error.rms,
        max: r.error.max,
        diag: r.error.diag,
        ..Default::default()
    }));
    assert_eq!(s.skeletons.len(), 1);
    let sk = &s.skeletons[0];
    assert_eq!(sk.chosen, r.bones);
    assert!(sk
        .curve
        .iter()
        .any(|c| c.fit != Stage::Locate && c.bones == r.bones && c.meets));
    // the bound in world units is 3 % of the diagonal the report measures with
    let bound = s.max_distance_bound.unwrap();
    assert!((bound - 0.03 * r.error.diag).abs() < 1e-12);
    assert!(r.error.max <= bound);
    // the picture data: every vertex of the rest mesh with its error and bone
    assert_eq!(done.mesh.positions.len(), r.vertices);
    assert!(done.mesh.bone.iter().all(|&b| (b as usize) < r.bones));
}
