//! Wavefront OBJ meshes (v, vt, vn, f; polygons as triangle fans) and their glTF form.
//!
//! glTF has one index per vertex, so corners with different (v, vt, vn) become different
//! vertices. Vertex i < positions.len() is position i (with the first vt/vn a face gives it),
//! further splits follow in order of appearance; `position_of` maps every vertex back to its
//! OBJ position, so a point cache over the OBJ positions maps onto the vertices.

use crate::error::{Error, Result};
use crate::io::gltf::doc::GltfFile;
use serde_json::json;
use std::collections::HashMap;
use std::path::Path;

/// One face corner: 0-based (position, texcoord, normal).
pub type Corner = (u32, Option<u32>, Option<u32>);

#[derive(Debug, Clone, PartialEq)]
pub struct ObjMesh {
    pub positions: Vec<[f64; 3]>,
    pub texcoords: Vec<[f64; 2]>,
    pub normals: Vec<[f64; 3]>,
    /// Faces as read (their corners), the topology of the mesh.
    pub faces: Vec<Vec<Corner>>,
    /// The glTF vertices: the corner each stands for.
    pub vertices: Vec<Corner>,
    /// OBJ position of each vertex.
    pub position_of: Vec<u32>,
    /// Triangles over `vertices` (fans of the faces).
    pub triangles: Vec<[u32; 3]>,
}

fn numbers<const K: usize>(file: &Path, line: usize, rest: &[&str]) -> Result<[f64; K]> {
    let mut out = [0.0; K];
    if rest.len() < K {
        return Err(Error::input(
            file,
            format!("line {line}: expected {K} numbers"),
        ));
    }
    for (o, s) in out.iter_mut().zip(rest) {
        *o = s
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| Error::input(file, format!("line {line}: bad number {s:?}")))?;
    }
    Ok(out)
}

/// A 1-based (or negative, relative) OBJ index into a list of `len` items, 0-based.
fn index(file: &Path, line: usize, s: &str, len: usize) -> Result<u32> {
    let bad = || Error::input(file, format!("line {line}: bad index {s:?} (have {len})"));
    let i: i64 = s.parse().map_err(|_| bad())?;
    let j = if i < 0 { len as i64 + i } else { i - 1 };
    if j < 0 || j >= len as i64 {
        return Err(bad());
    }
    Ok(j as u32)
}

impl ObjMesh {
    pub fn read(file: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, e))?;
        Self::parse(file, &text)
    }

    /// Parses OBJ text (`file` for messages).
    pub fn parse(file: &Path, text: &str) -> Result<Self> {
        let (mut positions, mut texcoords, mut normals, mut faces) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (ln, raw) in text.lines().enumerate() {
            let line = ln + 1;
            let raw = raw.split('#').next().unwrap_or("");
            let mut it = raw.split_whitespace();
            let Some(tag) = it.next() else { continue };
            let rest: Vec<&str> = it.collect();
            match tag {
                "v" => positions.push(numbers::<3>(file, line, &rest)?),
                "vt" => {
                    let uv = if rest.len() == 1 {
                        [numbers::<1>(file, line, &rest)?[0], 0.0]
                    } else {
                        numbers::<2>(file, line, &rest)?
                    };
                    texcoords.push(uv);
                }
                "vn" => normals.push(numbers::<3>(file, line, &rest)?),
                "f" => {
                    if rest.len() < 3 {
                        return Err(Error::input(
                            file,
                            format!("line {line}: a face needs 3 corners"),
                        ));
                    }
                    let mut face = Vec::with_capacity(rest.len());
                    for c in &rest {
                        let mut parts = c.split('/');
                        let v = index(file, line, parts.next().unwrap_or(""), positions.len())?;
                        let vt = match parts.next() {
                            Some(s) if !s.is_empty() => {
                                Some(index(file, line, s, texcoords.len())?)
                            }
                            _ => None,
                        };
                        let vn = match parts.next() {
                            Some(s) if !s.is_empty() => Some(index(file, line, s, normals.len())?),
                            _ => None,
                        };
                        face.push((v, vt, vn));
                    }
                    faces.push(face);
                }
                _ => {} // groups, materials, smoothing, lines: not needed
            }
        }
        if positions.is_empty() {
            return Err(Error::input(file, "no vertices"));
        }
        if u32::try_from(positions.len()).is_err() {
            return Err(Error::input(file, "too many vertices"));
        }
        // Vertex i = position i with its first corner; other corners of i get new vertices.
        let mut vertices: Vec<Corner> = (0..positions.len() as u32)
            .map(|v| (v, None, None))
            .collect();
        let mut assigned = vec![false; positions.len()];
        let mut slot: HashMap<Corner, u32> = HashMap::new();
        for c in faces.iter().flatten() {
            let v = c.0 as usize;
            if !assigned[v] {
                assigned[v] = true;
                vertices[v] = *c;
                slot.insert(*c, c.0);
            }
        }
        let mut triangles = Vec::new();
        for face in &faces {
            let mut ids = Vec::with_capacity(face.len());
            for c in face {
                let id = *slot.entry(*c).or_insert_with(|| {
                    vertices.push(*c);
                    vertices.len() as u32 - 1
                });
                ids.push(id);
            }
            triangles.extend((1..ids.len() - 1).map(|k| [ids[0], ids[k], ids[k + 1]]));
        }
        let position_of = vertices.iter().map(|c| c.0).collect();
        Ok(ObjMesh {
            positions,
            texcoords,
            normals,
            faces,
            vertices,
            position_of,
            triangles,
        })
    }

    /// The mesh as a glTF document: one buffer (POSITION, NORMAL and TEXCOORD_0 when the
    /// faces use them, u32 indices), one mesh, one node, one scene, no animation. OBJ texture
    /// v points up, glTF's down: v' = 1 − v.
    pub fn to_gltf(&self, file: &Path) -> Result<GltfFile> {
        let mut bin: Vec<u8> = Vec::new();
        let mut views = Vec::new();
        let mut accessors = Vec::new();
        let mut push = |bin: &mut Vec<u8>, data: &[f32], kind: &str, comps: usize, target: u32| {
            let offset = bin.len();
            for v in data {
                bin.extend_from_slice(&v.to_le_bytes());
            }
            views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": data.len() * 4, "target": target}));
            let mut acc = json!({"bufferView": views.len() - 1, "componentType": 5126, "count": data.len() / comps, "type": kind});
            if kind == "VEC3" && target == 34962 && accessors.is_empty() {
                let mut lo = [f32::INFINITY; 3];
                let mut hi = [f32::NEG_INFINITY; 3];
                for v in data.chunks_exact(3) {
                    for c in 0..3 {
                        lo[c] = lo[c].min(v[c]);
                        hi[c] = hi[c].max(v[c]);
                    }
                }
                acc["min"] = json!(lo);
                acc["max"] = json!(hi);
            }
            accessors.push(acc);
            accessors.len() - 1
        };
        let pos: Vec<f32> = self
            .position_of
            .iter()
            .flat_map(|&i| self.positions[i as usize].map(|c| c as f32))
            .collect();
        let mut attributes = serde_json::Map::new();
        attributes.insert(
            "POSITION".into(),
            json!(push(&mut bin, &pos, "VEC3", 3, 34962)),
        );
        if self.vertices.iter().any(|c| c.2.is_some()) {
            let nrm: Vec<f32> = self
                .vertices
                .iter()
                .flat_map(|c| {
                    c.2.map_or([0.0, 0.0, 1.0], |k| self.normals[k as usize])
                        .map(|x| x as f32)
                })
                .collect();
            attributes.insert(
                "NORMAL".into(),
                json!(push(&mut bin, &nrm, "VEC3", 3, 34962)),
            );
        }
        if self.vertices.iter().any(|c| c.1.is_some()) {
            let uv: Vec<f32> = self
                .vertices
                .iter()
                .flat_map(|c| {
                    let [u, v] = c.1.map_or([0.0, 0.0], |k| self.texcoords[k as usize]);
                    [u as f32, (1.0 - v) as f32]
                })
                .collect();
            attributes.insert(
                "TEXCOORD_0".into(),
                json!(push(&mut bin, &uv, "VEC2", 2, 34962)),
            );
        }
        let offset = bin.len();
        for t in self.triangles.iter().flatten() {
            bin.extend_from_slice(&t.to_le_bytes());
        }
        views.push(json!({"buffer": 0, "byteOffset": offset, "byteLength": self.triangles.len() * 12, "target": 34963}));
        accessors.push(json!({"bufferView": views.len() - 1, "componentType": 5125, "count": self.triangles.len() * 3, "type": "SCALAR"}));
        let name = file
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let doc = json!({
            "asset": {"version": "2.0", "generator": "skinfit"},
            "scene": 0,
            "scenes": [{"nodes": [0]}],
            "nodes": [{"mesh": 0, "name": name}],
            "meshes": [{"name": name, "primitives": [{"attributes": attributes, "indices": accessors.len() - 1, "mode": 4}]}],
            "accessors": accessors,
            "bufferViews": views,
            "buffers": [{"byteLength": bin.len()}],
        });
        GltfFile::new(doc, vec![bin], file.to_path_buf())
    }
}
