//! PC2 and OBJ readers on small files made here.

use skinfit_cli::io::gltf::accessor::Accessors;
use skinfit_cli::io::meshseq::{read_obj_sequence, read_pc2, read_point_cache, write_pc2};
use skinfit_cli::io::obj::ObjMesh;
use skinfit_cli::io::source::SkeletonParent;
use skinfit_cli::io::ReadOptions;
use std::path::{Path, PathBuf};

const QUAD: &str = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n";

fn quad_frames(p: usize) -> Vec<[f32; 3]> {
    (0..p)
        .flat_map(|k| {
            let z = k as f32 * 0.5;
            [
                [0.0, 0.0, z],
                [1.0, 0.0, z],
                [1.0, 1.0, -z],
                [0.0, 1.0, 0.0],
            ]
        })
        .collect()
}

#[test]
fn pc2_round_trip_and_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("a.pc2");
    let frames = quad_frames(3);
    write_pc2(&p, &frames, 4, 2.0, 0.5).unwrap();
    let c = read_pc2(&p, None).unwrap();
    assert_eq!(
        (c.points, c.samples(), c.start_frame, c.sample_rate),
        (4, 3, 2.0, 0.5)
    );
    assert_eq!(c.frames, frames);

    let bytes = std::fs::read(&p).unwrap();
    let bad = |name: &str, b: &[u8]| {
        let q = dir.path().join(name);
        std::fs::write(&q, b).unwrap();
        read_pc2(&q, None).unwrap_err().to_string()
    };
    assert!(bad("short.pc2", &bytes[..bytes.len() - 4]).contains("need"));
    assert!(bad("hdr.pc2", &bytes[..20]).contains("header"));
    let mut m = bytes.clone();
    m[0] = b'X';
    assert!(bad("magic.pc2", &m).contains("magic"));
    let mut v = bytes.clone();
    v[12] = 2;
    assert!(bad("ver.pc2", &v).contains("version 2"));
    let mut n = bytes.clone();
    n[16..20].copy_from_slice(&(-4i32).to_le_bytes());
    assert!(bad("neg.pc2", &n).contains("nothing to read"));
    let mut huge = bytes.clone();
    huge[16..20].copy_from_slice(&i32::MAX.to_le_bytes());
    huge[28..32].copy_from_slice(&i32::MAX.to_le_bytes());
    assert!(bad("huge.pc2", &huge).contains("need"));
}

#[test]
fn point_cache_on_obj() {
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("quad.obj");
    std::fs::write(&obj, QUAD).unwrap();
    let pc2 = dir.path().join("quad.pc2");
    write_pc2(&pc2, &quad_frames(4), 4, 0.0, 1.0).unwrap();
    let s = read_point_cache(&pc2, &obj, &fps(30.0)).unwrap();
    let g = &s.groups[0];
    assert_eq!(g.parent, SkeletonParent::Node(0));
    assert_eq!(g.animation.triangles, vec![[0, 1, 2], [0, 2, 3]]);
    assert_eq!(s.clips[0].name, "quad");
    assert_eq!(s.clips[0].times[3], 3.0 / 30.0);
    assert_eq!(s.world_frames(), quad_frames(4));
    // The built document reads back as the rest mesh.
    let root = s.doc.root();
    let acc = Accessors::new(&s.doc);
    let pos = acc
        .read(
            root.meshes[0].primitives[0].attributes["POSITION"],
            "POSITION",
        )
        .unwrap();
    assert_eq!(pos.values[3..6], [1.0, 0.0, 0.0]);
    // default fps 24
    let d = read_point_cache(&pc2, &obj, &ReadOptions::default()).unwrap();
    assert_eq!(d.clips[0].times[1], 1.0 / 24.0);
    // mismatched vertex count
    write_pc2(&pc2, &quad_frames(2)[..6], 3, 0.0, 1.0).unwrap();
    assert!(read_point_cache(&pc2, &obj, &ReadOptions::default())
        .unwrap_err()
        .to_string()
        .contains("3 points"));
}

#[test]
fn obj_corners_split_on_uv_and_normal() {
    let text = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\nvn 0 0 1\n\
                f 1/1/1 2/2/1 3/3/1\nf 1/5/1 3/3/1 4/4/1\n";
    let m = ObjMesh::parse(Path::new("t.obj"), text).unwrap();
    // vertex 0..3 = positions 0..3; corner (1, vt 5) is a new vertex 4 on position 0.
    assert_eq!(m.position_of, vec![0, 1, 2, 3, 0]);
    assert_eq!(m.triangles, vec![[0, 1, 2], [4, 2, 3]]);
    let doc = m.to_gltf(Path::new("t.obj")).unwrap();
    let root = doc.root();
    let acc = Accessors::new(&doc);
    let attrs = &root.meshes[0].primitives[0].attributes;
    let uv = acc.read(attrs["TEXCOORD_0"], "uv").unwrap();
    assert_eq!(uv.element(4), &[0.5, 0.5]);
    assert_eq!(uv.element(2), &[1.0, 0.0]); // v flipped
    assert!(attrs.contains_key("NORMAL"));
    assert!(ObjMesh::parse(Path::new("t.obj"), "v 0 0 0\nf 1 2 3\n")
        .unwrap_err()
        .to_string()
        .contains("line 2"));
    assert!(ObjMesh::parse(Path::new("t.obj"), "v 0 zero 0\n")
        .unwrap_err()
        .to_string()
        .contains("line 1"));
    // PC2 frames over positions map onto split vertices.
    let dir = tempfile::tempdir().unwrap();
    let obj = dir.path().join("t.obj");
    std::fs::write(&obj, text).unwrap();
    let pc2 = dir.path().join("t.pc2");
    write_pc2(&pc2, &quad_frames(2), 4, 0.0, 1.0).unwrap();
    let s = read_point_cache(&pc2, &obj, &ReadOptions::default()).unwrap();
    assert_eq!(s.groups[0].animation.frame(1)[4], [0.0, 0.0, 0.5]);
}

fn write_seq(dir: &Path, frames: usize, odd_one: Option<usize>) -> Vec<PathBuf> {
    (0..frames)
        .map(|k| {
            let p = dir.join(format!("f{k:03}.obj"));
            let z = k as f32;
            let faces = if odd_one == Some(k) {
                "f 1 2 4\nf 2 3 4\n"
            } else {
                "f 1 2 3 4\n"
            };
            std::fs::write(&p, format!("v 0 0 {z}\nv 1 0 0\nv 1 1 0\nv 0 1 0\n{faces}")).unwrap();
            p
        })
        .collect()
}

#[test]
fn obj_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let files = write_seq(dir.path(), 3, None);
    let s = read_obj_sequence(&[dir.path().to_path_buf()], &fps(10.0)).unwrap();
    assert_eq!(s.clips[0].times, vec![0.0, 0.1, 0.2]);
    assert_eq!(s.groups[0].animation.frame(2)[0], [0.0, 0.0, 2.0]);
    assert_eq!(
        read_obj_sequence(&files, &ReadOptions::default())
            .unwrap()
            .world_frames(),
        s.world_frames()
    );

    let other = tempfile::tempdir().unwrap();
    let files = write_seq(other.path(), 3, Some(1));
    let e = read_obj_sequence(&files, &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("f001.obj") && e.contains("topology"), "{e}");
    let empty = tempfile::tempdir().unwrap();
    assert!(read_obj_sequence(&[empty.path().to_path_buf()], &ReadOptions::default()).is_err());
}

/// Frames f1, f2, f10 (z = frame number) plus files a sequence must skip.
fn write_numbered(dir: &Path) {
    for k in [10, 2, 1] {
        let p = dir.join(format!("f{k}.obj"));
        std::fs::write(&p, format!("v 0 0 {k}\nv 1 0 0\nv 1 1 0\nf 1 2 3\n")).unwrap();
    }
    std::fs::write(dir.join("notes.txt"), "not a frame").unwrap();
}

fn first_z(s: &skinfit_cli::io::source::Source) -> Vec<f32> {
    let a = &s.groups[0].animation;
    (0..a.num_frames()).map(|p| a.frame(p)[0][2]).collect()
}

#[test]
fn obj_sequence_from_directory_and_glob_in_natural_order() {
    let dir = tempfile::tempdir().unwrap();
    write_numbered(dir.path());
    let from_dir = read_obj_sequence(&[dir.path().to_path_buf()], &ReadOptions::default()).unwrap();
    assert_eq!(first_z(&from_dir), vec![1.0, 2.0, 10.0]);

    // A glob the shell left unexpanded; g1.obj has other topology and must not match.
    std::fs::write(
        dir.path().join("g1.obj"),
        "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3 4\n",
    )
    .unwrap();
    let glob = read_obj_sequence(&[dir.path().join("f*.obj")], &ReadOptions::default()).unwrap();
    assert_eq!(first_z(&glob), vec![1.0, 2.0, 10.0]);
    let one = read_obj_sequence(&[dir.path().join("f?.obj")], &ReadOptions::default()).unwrap();
    assert_eq!(first_z(&one), vec![1.0, 2.0]);
    // The directory now holds g1.obj too: its topology differs, which is an error.
    assert!(read_obj_sequence(&[dir.path().to_path_buf()], &ReadOptions::default()).is_err());
    let e = read_obj_sequence(&[dir.path().join("h*.obj")], &ReadOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("h*.obj") && e.contains("matches no file"), "{e}");
    // Files given one by one keep their order.
    let listed: Vec<PathBuf> = [2, 1]
        .iter()
        .map(|k| dir.path().join(format!("f{k}.obj")))
        .collect();
    assert_eq!(
        first_z(&read_obj_sequence(&listed, &ReadOptions::default()).unwrap()),
        vec![2.0, 1.0]
    );
}

/// Read options that sample at `fps`.
fn fps(fps: f64) -> ReadOptions {
    ReadOptions {
        fps: Some(fps),
        ..ReadOptions::default()
    }
}
