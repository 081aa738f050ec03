//! Point caches and mesh sequences: PC2 (+ OBJ rest mesh), OBJ sequences, as a `Source`.
//!
//! PC2 layout (little endian): `POINTCACHE2\0`, i32 version = 1, i32 points, f32 start
//! frame, f32 sample rate, i32 samples, then samples × points × xyz f32.
//!
//! Sample times: PC2's "sample rate" is the frame step between samples (1 = every frame),
//! not a rate per second, so the times are t_k = k · step / fps, with fps given by the caller
//! (default 24) and step = the header's sample rate when it is positive and finite, else 1.
//! OBJ sequences: t_k = k / fps.

use crate::error::{Error, Result};
use crate::io::obj::ObjMesh;
use crate::io::source::{AnimatedGroup, ClipSampling, MeshPart, SkeletonParent, Source};
use crate::io::ReadOptions;
use crate::memory;
use nalgebra::{Matrix4, Vector3};
use skinfit_core::{Animation, Clip};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

const PC2_MAGIC: &[u8; 12] = b"POINTCACHE2\0";
/// Frames per second when the caller gives none.
pub const DEFAULT_FPS: f64 = 24.0;

/// A PC2 point cache.
#[derive(Debug, Clone, PartialEq)]
pub struct Pc2 {
    /// samples × points positions, frame-major.
    pub frames: Vec<[f32; 3]>,
    pub points: usize,
    pub start_frame: f32,
    pub sample_rate: f32,
}

impl Pc2 {
    /// Number of samples (frames).
    pub fn samples(&self) -> usize {
        self.frames.len() / self.points.max(1)
    }
}

/// What a PC2 file's 32-byte header says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pc2Header {
    pub points: usize,
    pub samples: usize,
    pub start_frame: f32,
    pub sample_rate: f32,
}

/// Bytes reading `samples` frames of `points` positions holds at its peak: 12 bytes a
/// position for each of the file's data (PC2) or the frames as read (OBJ), the decoded f32
/// positions, and their copy in the `Animation`'s vertex order.
pub fn sequence_bytes(points: usize, samples: usize) -> u64 {
    3 * 12 * points as u64 * samples as u64
}

/// Refuses, before it is read, a sequence that would take more than `max_bytes`.
fn check_size(path: &Path, points: usize, samples: usize, max_bytes: Option<u64>) -> Result<()> {
    memory::check(
        &format!(
            "reading {} ({points} points × {samples} frames)",
            path.display()
        ),
        sequence_bytes(points, samples),
        max_bytes,
    )
}

/// Reads and checks the header of a PC2 file, and that the file holds all its data.
pub fn read_pc2_header(path: &Path) -> Result<Pc2Header> {
    let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    header_of(&mut file, path)
}

/// [`read_pc2_header`] on an open `file` (named `path` in errors), which is left just past
/// the header.
fn header_of(file: &mut std::fs::File, path: &Path) -> Result<Pc2Header> {
    let len = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut bytes = Vec::with_capacity(32);
    Read::by_ref(file)
        .take(32)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(path, e))?;
    let bad = |m: String| Error::input(path, m);
    if bytes.len() < 32 {
        return Err(bad(format!(
            "{} bytes, shorter than the 32-byte PC2 header",
            bytes.len()
        )));
    }
    if &bytes[..12] != PC2_MAGIC {
        return Err(bad(format!(
            "bad magic {:?}, expected POINTCACHE2",
            String::from_utf8_lossy(&bytes[..12])
        )));
    }
    let i32_at =
        |o: usize| i32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    let f32_at =
        |o: usize| f32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
    let version = i32_at(12);
    if version != 1 {
        return Err(bad(format!("PC2 version {version}, only 1 is supported")));
    }
    let (points, samples) = (i32_at(16), i32_at(28));
    if points <= 0 || samples <= 0 {
        return Err(bad(format!(
            "{points} points × {samples} samples: nothing to read"
        )));
    }
    let expected = 32 + points as u128 * samples as u128 * 12;
    if (len as u128) < expected {
        return Err(bad(format!(
            "{points} points × {samples} samples need {expected} bytes, the file has {len}"
        )));
    }
    Ok(Pc2Header {
        points: points as usize,
        samples: samples as usize,
        start_frame: f32_at(20),
        sample_rate: f32_at(24),
    })
}

/// Reads a PC2 file, checking the header and that the data is complete; refuses, before
/// reading the data, a cache that would take more than `max_bytes` ([`sequence_bytes`]).
pub fn read_pc2(path: &Path, max_bytes: Option<u64>) -> Result<Pc2> {
    let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let header = header_of(&mut file, path)?;
    check_size(path, header.points, header.samples, max_bytes)?;
    // straight into the positions, a block at a time: the file's bytes are never all held
    let count = header.points * header.samples;
    let mut frames = Vec::with_capacity(count);
    let mut block = vec![0u8; 12 << 16];
    while frames.len() < count {
        let take = (count - frames.len()).min(1 << 16);
        file.read_exact(&mut block[..12 * take])
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::UnexpectedEof => {
                    Error::input(path, "the file shrank while it was read")
                }
                _ => Error::io(path, e),
            })?;
        frames.extend(block[..12 * take].chunks_exact(12).map(|c| {
            let f = |o: usize| f32::from_le_bytes([c[o], c[o + 1], c[o + 2], c[o + 3]]);
            [f(0), f(4), f(8)]
        }));
    }
    Ok(Pc2 {
        frames,
        points: header.points,
        start_frame: header.start_frame,
        sample_rate: header.sample_rate,
    })
}

/// Writes `frames` (samples × points, frame-major) as PC2 version 1.
pub fn write_pc2(
    path: &Path,
    frames: &[[f32; 3]],
    points: usize,
    start_frame: f32,
    sample_rate: f32,
) -> Result<()> {
    let out = pc2_bytes(frames, points, start_frame, sample_rate)?;
    std::fs::File::create(path)
        .and_then(|mut f| f.write_all(&out))
        .map_err(|e| Error::io(path, e))
}

/// The bytes of a PC2 version 1 file holding `frames` (samples × points, frame-major).
pub fn pc2_bytes(
    frames: &[[f32; 3]],
    points: usize,
    start_frame: f32,
    sample_rate: f32,
) -> Result<Vec<u8>> {
    if points == 0 || !frames.len().is_multiple_of(points) {
        return Err(Error::Internal(format!(
            "write_pc2: {} positions are not whole frames of {points} points",
            frames.len()
        )));
    }
    let samples = frames.len() / points;
    let (Ok(p), Ok(s)) = (i32::try_from(points), i32::try_from(samples)) else {
        return Err(Error::Internal(
            "write_pc2: too many points or samples for PC2".into(),
        ));
    };
    let mut out = Vec::with_capacity(32 + frames.len() * 12);
    out.extend_from_slice(PC2_MAGIC);
    out.extend_from_slice(&1i32.to_le_bytes());
    out.extend_from_slice(&p.to_le_bytes());
    out.extend_from_slice(&start_frame.to_le_bytes());
    out.extend_from_slice(&sample_rate.to_le_bytes());
    out.extend_from_slice(&s.to_le_bytes());
    for v in frames {
        for c in v {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    Ok(out)
}

/// The one-group source of a vertex animation of `mesh` (positions per original OBJ vertex,
/// frame-major), with frame 0 as rest.
fn source_from(
    file: &Path,
    mesh: &ObjMesh,
    positions: Vec<[f32; 3]>,
    points: usize,
    times: Vec<f64>,
) -> Result<Source> {
    // the mesh's vertices are the cache's points in order (no split seams): no copy
    let same = mesh.position_of.len() == points
        && mesh
            .position_of
            .iter()
            .enumerate()
            .all(|(i, &p)| p as usize == i);
    let frames: Vec<[f32; 3]> = if same {
        positions
    } else {
        positions
            .chunks_exact(points)
            .flat_map(|f| mesh.position_of.iter().map(move |&i| f[i as usize]))
            .collect()
    };
    let n = mesh.position_of.len();
    let rest = frames[..n]
        .iter()
        .map(|v| Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64))
        .collect();
    let name = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "animation".into());
    let clip = Clip {
        name: name.clone(),
        start: 0,
        times: times.clone(),
    };
    let p = times.len();
    let animation = Animation::new(rest, frames, vec![clip], mesh.triangles.clone())
        .map_err(|e| Error::input(file, e.to_string()))?;
    Ok(Source {
        doc: mesh.to_gltf(file)?,
        groups: vec![AnimatedGroup {
            name: name.clone(),
            animation,
            parts: vec![MeshPart {
                node: 0,
                mesh: 0,
                primitive: 0,
                offset: 0,
                count: n,
            }],
            parent: SkeletonParent::Node(0),
            to_world: vec![Matrix4::identity(); p],
            rig: None,
        }],
        clips: vec![ClipSampling {
            name,
            animation: None,
            times,
        }],
    })
}

/// A PC2 cache on the rest mesh `obj` (which gives the triangles and UVs/normals; its vertex
/// count must equal the cache's points). Times: see the module doc.
pub fn read_point_cache(pc2: &Path, obj: &Path, opts: &ReadOptions) -> Result<Source> {
    opts.check()?;
    let fps = opts.fps.unwrap_or(DEFAULT_FPS);
    let cache = read_pc2(pc2, opts.max_bytes)?;
    let mesh = ObjMesh::read(obj)?;
    let (points, samples) = (cache.points, cache.samples());
    if mesh.positions.len() != points {
        return Err(Error::input(
            pc2,
            format!(
                "{points} points, but {} has {} vertices",
                obj.display(),
                mesh.positions.len()
            ),
        ));
    }
    let rate = cache.sample_rate;
    let step = if rate.is_finite() && rate > 0.0 {
        rate as f64
    } else {
        1.0
    };
    let times = (0..samples).map(|k| k as f64 * step / fps).collect();
    source_from(pc2, &mesh, cache.frames, points, times)
}

/// The OBJ files of a sequence: several `inputs` as given; for a single directory, its .obj
/// files; for a single path whose file name has `*` or `?` (a glob the shell did not
/// expand), the files it matches. Both in natural order (f2.obj before f10.obj).
pub fn sequence_files(inputs: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let single = match inputs {
        [] => return Err(Error::Usage("no OBJ files given".into())),
        [one] if one.is_dir() => Some((one.as_path(), None)),
        [one] if !one.exists() && file_name(one).contains(['*', '?']) => {
            let dir = one
                .parent()
                .filter(|d| !d.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            Some((dir, Some(file_name(one))))
        }
        _ => None,
    };
    let Some((dir, pattern)) = single else {
        return Ok(inputs.to_vec());
    };
    let given = inputs[0].as_path();
    if dir.to_string_lossy().contains(['*', '?']) {
        return Err(Error::input(given, "wildcards work only in the file name"));
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .filter(|p| match &pattern {
            Some(pat) => wildcard_match(pat.as_bytes(), file_name(p).as_bytes()),
            None => p.extension().is_some_and(|e| e.eq_ignore_ascii_case("obj")),
        })
        .collect();
    files.sort_by(|a, b| natural_cmp(&file_name(a), &file_name(b)));
    if files.is_empty() {
        return Err(Error::input(
            given,
            match pattern {
                Some(_) => "the pattern matches no file",
                None => "no .obj files in the directory",
            },
        ));
    }
    Ok(files)
}

/// The last component of `p` ("" for none).
pub(crate) fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Shell-style match of a whole name: `*` any run of bytes, `?` any one byte.
fn wildcard_match(pat: &[u8], name: &[u8]) -> bool {
    match pat.split_first() {
        None => name.is_empty(),
        Some((b'*', rest)) => (0..=name.len()).any(|k| wildcard_match(rest, &name[k..])),
        Some((&c, rest)) => name
            .split_first()
            .is_some_and(|(&n, tail)| (c == b'?' || c == n) && wildcard_match(rest, tail)),
    }
}

/// Orders names with runs of digits compared as numbers ("f2" < "f10"), ties by plain order.
fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    fn chunks(s: &str) -> Vec<(bool, &str)> {
        let mut out = Vec::new();
        let mut start = 0;
        let bytes = s.as_bytes();
        for i in 1..=bytes.len() {
            if i == bytes.len() || bytes[i].is_ascii_digit() != bytes[start].is_ascii_digit() {
                out.push((bytes[start].is_ascii_digit(), &s[start..i]));
                start = i;
            }
        }
        out
    }
    fn key(s: &str) -> Vec<(bool, usize, &str)> {
        chunks(s)
            .into_iter()
            .map(|(digits, c)| {
                let trimmed = if digits { c.trim_start_matches('0') } else { c };
                (digits, trimmed.len() * usize::from(digits), trimmed)
            })
            .collect()
    }
    key(a).cmp(&key(b)).then_with(|| a.cmp(b))
}

/// A sequence of OBJ meshes with equal topology (the first gives the faces), one frame each
/// at k/fps (default 24).
pub fn read_obj_sequence(inputs: &[PathBuf], opts: &ReadOptions) -> Result<Source> {
    opts.check()?;
    let fps = opts.fps.unwrap_or(DEFAULT_FPS);
    let files = sequence_files(inputs)?;
    let first = ObjMesh::read(&files[0])?;
    let points = first.positions.len();
    check_size(&files[0], points, files.len(), opts.max_bytes)?;
    let mut positions: Vec<[f32; 3]> = Vec::with_capacity(points * files.len());
    positions.extend(first.positions.iter().map(|v| v.map(|c| c as f32)));
    for f in &files[1..] {
        let m = ObjMesh::read(f)?;
        if m.positions.len() != points || m.faces != first.faces {
            return Err(Error::input(
                f,
                format!(
                    "topology differs from {} ({} vertices, {} faces vs {} and {})",
                    files[0].display(),
                    m.positions.len(),
                    m.faces.len(),
                    points,
                    first.faces.len()
                ),
            ));
        }
        positions.extend(m.positions.iter().map(|v| v.map(|c| c as f32)));
    }
    let times = (0..files.len()).map(|k| k as f64 / fps).collect();
    source_from(&files[0], &first, positions, points, times)
}
