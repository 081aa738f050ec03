//! The baked world-space frames of real glTF samples against three.js (r187) caches in
//! ../shared/data/reference: max error ≤ 1e-5 × the bounding-box diagonal of frame 0.
//! Runs only where ../shared exists (skips with a message otherwise).

use skinfit_cli::io::gltf::doc::GltfFile;
use skinfit_cli::io::gltf::read::read_gltf;
use skinfit_cli::io::meshseq::read_pc2;
use skinfit_cli::io::ReadOptions;
use std::path::{Path, PathBuf};

const MODELS: &[(&str, &str)] = &[
    ("CesiumMan", "glb"),
    ("Fox", "glb"),
    ("RiggedSimple", "glb"),
    ("Horse", "glb"),
    ("Flamingo", "glb"),
    ("Parrot", "glb"),
    ("Stork", "glb"),
    ("AnimatedMorphSphere", "gltf"),
    ("MorphStressTest", "gltf"),
];

fn shared() -> Option<PathBuf> {
    let d = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    d.is_dir().then_some(d)
}

/// The name of the first animation (three_eval's default clip), when there are several.
fn first_clip(path: &Path) -> Option<String> {
    let doc = GltfFile::load(path).expect("load");
    let anims = doc.json()["animations"].as_array()?;
    (anims.len() > 1).then(|| {
        anims[0]["name"]
            .as_str()
            .map(String::from)
            .unwrap_or_else(|| "animation_0".into())
    })
}

#[test]
fn bake_matches_three_js() {
    let Some(data) = shared() else {
        eprintln!("skipping bake_matches_three_js: ../shared/data not found");
        return;
    };
    let mut failures = Vec::new();
    for (model, ext) in MODELS {
        let file = data.join(format!("gltf/{model}/{model}.{ext}"));
        let reference =
            read_pc2(&data.join(format!("reference/{model}.three.pc2")), None).expect("reference");
        let opts = ReadOptions {
            clip: first_clip(&file),
            ..Default::default()
        };
        let source = read_gltf(&file, &opts).unwrap_or_else(|e| panic!("{model}: {e}"));
        let ours = source.world_frames();
        let n = reference.points;
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for v in &reference.frames[..n] {
            for c in 0..3 {
                lo[c] = lo[c].min(v[c] as f64);
                hi[c] = hi[c].max(v[c] as f64);
            }
        }
        let diag = (0..3).map(|c| (hi[c] - lo[c]).powi(2)).sum::<f64>().sqrt();
        if ours.len() != reference.frames.len() {
            failures.push(format!(
                "{model}: {} positions ({} vertices), reference {} ({n} × {})",
                ours.len(),
                source.num_vertices(),
                reference.frames.len(),
                reference.samples()
            ));
            continue;
        }
        let (mut worst, mut at) = (0.0f64, 0);
        for (k, (a, b)) in ours.iter().zip(&reference.frames).enumerate() {
            let d = (0..3)
                .map(|c| (a[c] as f64 - b[c] as f64).powi(2))
                .sum::<f64>()
                .sqrt();
            if d > worst {
                (worst, at) = (d, k);
            }
        }
        eprintln!(
            "{model}: {} frames × {n} vertices, max error {worst:.3e} = {:.3e} × diagonal (frame {}, vertex {})",
            reference.samples(),
            worst / diag,
            at / n,
            at % n
        );
        if worst > 1e-5 * diag {
            failures.push(format!(
                "{model}: max error {:.3e} × diagonal",
                worst / diag
            ));
        }
    }
    assert!(failures.is_empty(), "{failures:#?}");
}

/// The PC2 + OBJ form of a mesh sequence reads as the same positions as its glb form.
#[test]
fn point_cache_matches_glb() {
    let Some(data) = shared() else {
        eprintln!("skipping point_cache_matches_glb: ../shared/data not found");
        return;
    };
    for name in ["horse-gallop", "dembones-bone"] {
        let dir = data.join("meshseq");
        let glb =
            read_gltf(&dir.join(format!("{name}.glb")), &ReadOptions::default()).expect("glb");
        let pc2 = skinfit_cli::io::meshseq::read_point_cache(
            &dir.join(format!("{name}.pc2")),
            &dir.join(format!("{name}.obj")),
            &ReadOptions {
                fps: Some(30.0),
                ..ReadOptions::default()
            },
        )
        .expect("pc2");
        let (a, b) = (glb.world_frames(), pc2.world_frames());
        assert_eq!(a.len(), b.len(), "{name}");
        let worst = a
            .iter()
            .zip(&b)
            .map(|(p, q)| (0..3).map(|c| (p[c] - q[c]).abs()).fold(0f32, f32::max))
            .fold(0f32, f32::max);
        let diag = glb.groups[0].animation.rest_diagonal();
        eprintln!("{name}: glb vs pc2 max difference {worst:.3e} (diagonal {diag:.3})");
        assert!((worst as f64) <= 1e-5 * diag, "{name}: {worst}");
        assert_eq!(
            pc2.groups[0].animation.triangles.len(),
            glb.groups[0].animation.triangles.len()
        );
    }
}
