//! The input of every solver: a rest pose and P frames of N vertex positions.

use crate::error::{Error, Result};
use nalgebra::Vector3;

/// A named run of consecutive frames (one glTF animation clip, or the whole cache).
#[derive(Debug, Clone, PartialEq)]
pub struct Clip {
    pub name: String,
    /// First frame of the clip in [`Animation::frames`].
    pub start: usize,
    /// Sample time in seconds of each frame of the clip (its length is the clip's frame count).
    pub times: Vec<f64>,
}

/// A mesh animation: rest pose vᵢᴿ and frames vᵢᵖ, p = 0..P, i = 0..N.
///
/// Frames are stored frame-major in f32 (half the memory of f64; every solver accumulates in
/// f64). The rest pose is f64.
#[derive(Debug, Clone)]
pub struct Animation {
    /// Rest pose vᵢᴿ (N vertices).
    pub rest: Vec<Vector3<f64>>,
    /// P·N positions, frame p at `frames[p*N .. (p+1)*N]`.
    pub frames: Vec<[f32; 3]>,
    /// Clips in frame order; together they cover every frame exactly once.
    pub clips: Vec<Clip>,
    /// Triangles (vertex indices), used only for neighbourhoods (weight smoothing); may be empty.
    pub triangles: Vec<[u32; 3]>,
}

impl Animation {
    /// Builds an animation and checks it: N ≥ 1, P ≥ 1, frames.len() = P·N, every position
    /// finite, clips covering all frames, triangle indices in range.
    pub fn new(
        rest: Vec<Vector3<f64>>,
        frames: Vec<[f32; 3]>,
        clips: Vec<Clip>,
        triangles: Vec<[u32; 3]>,
    ) -> Result<Self> {
        let n = rest.len();
        if n == 0 {
            return Err(Error::InvalidAnimation("the mesh has no vertices".into()));
        }
        if frames.is_empty() || !frames.len().is_multiple_of(n) {
            return Err(Error::InvalidAnimation(format!(
                "{} positions do not make whole frames of {n} vertices",
                frames.len()
            )));
        }
        let p = frames.len() / n;
        if let Some(i) = rest.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(Error::InvalidAnimation(format!(
                "rest position of vertex {i} is not finite"
            )));
        }
        if let Some(k) = frames.iter().position(|v| !v.iter().all(|c| c.is_finite())) {
            return Err(Error::InvalidAnimation(format!(
                "position of vertex {} in frame {} is not finite",
                k % n,
                k / n
            )));
        }
        let covered: usize = clips.iter().map(|c| c.times.len()).sum();
        let contiguous = clips.iter().scan(0, |next, c| {
            let ok = c.start == *next;
            *next += c.times.len();
            Some(ok)
        });
        if covered != p || !contiguous.into_iter().all(|ok| ok) {
            return Err(Error::InvalidAnimation(format!(
                "clips cover {covered} frames in order, the animation has {p}"
            )));
        }
        if let Some(t) = triangles
            .iter()
            .find(|t| t.iter().any(|&i| i as usize >= n))
        {
            return Err(Error::InvalidAnimation(format!(
                "triangle {t:?} indexes past the {n} vertices"
            )));
        }
        Ok(Self {
            rest,
            frames,
            clips,
            triangles,
        })
    }

    /// One clip "all" at times 0, 1/fps, 2/fps, …
    pub fn single_clip(name: &str, frames: usize, fps: f64) -> Vec<Clip> {
        vec![Clip {
            name: name.into(),
            start: 0,
            times: (0..frames).map(|k| k as f64 / fps).collect(),
        }]
    }

    /// N, the number of vertices.
    pub fn num_vertices(&self) -> usize {
        self.rest.len()
    }

    /// P, the number of frames.
    pub fn num_frames(&self) -> usize {
        self.frames.len() / self.rest.len()
    }

    /// The N positions of frame p.
    pub fn frame(&self, p: usize) -> &[[f32; 3]] {
        let n = self.rest.len();
        &self.frames[p * n..(p + 1) * n]
    }

    /// vᵢᵖ in f64.
    #[inline]
    pub fn position(&self, p: usize, i: usize) -> Vector3<f64> {
        let v = self.frames[p * self.rest.len() + i];
        Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64)
    }

    /// Diagonal of the rest pose's axis-aligned bounding box (the scale of the model).
    pub fn rest_diagonal(&self) -> f64 {
        bounding_diagonal(self.rest.iter().copied())
    }

    /// Every (N/`vertices`)-th vertex and every (P/`frames`)-th frame (strides at least 1, so
    /// at least about that many of each, or all), as one clip without triangles; with the
    /// indices taken.
    pub fn sample(&self, vertices: usize, frames: usize) -> Sample {
        let kept = strided(self.num_vertices(), vertices);
        let times = strided(self.num_frames(), frames);
        let anim = Animation {
            rest: kept.iter().map(|&i| self.rest[i]).collect(),
            frames: times
                .iter()
                .flat_map(|&p| kept.iter().map(move |&i| self.frame(p)[i]))
                .collect(),
            clips: Animation::single_clip("sample", times.len(), 1.0),
            triangles: Vec::new(),
        };
        Sample {
            anim,
            vertices: kept,
            frames: times,
        }
    }
}

/// Every (n/`wanted`)-th of 0..n (stride at least 1): the indices [`Animation::sample`] keeps.
pub(crate) fn strided(n: usize, wanted: usize) -> Vec<usize> {
    (0..n).step_by((n / wanted.max(1)).max(1)).collect()
}

/// A strided sample of an animation ([`Animation::sample`]).
#[derive(Debug, Clone)]
pub struct Sample {
    pub anim: Animation,
    /// The vertex each sample vertex is, in order.
    pub vertices: Vec<usize>,
    /// The frame each sample frame is, in order.
    pub frames: Vec<usize>,
}

/// Length of the diagonal of the axis-aligned bounding box of `points` (0 for none).
pub fn bounding_diagonal(points: impl IntoIterator<Item = Vector3<f64>>) -> f64 {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    let mut any = false;
    for p in points {
        lo = lo.inf(&p);
        hi = hi.sup(&p);
        any = true;
    }
    if any {
        (hi - lo).norm()
    } else {
        0.0
    }
}
