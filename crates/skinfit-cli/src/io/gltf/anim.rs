//! glTF animations as tracks that can be sampled at any time, the way three.js plays them:
//! LINEAR (slerp for rotations), STEP and CUBICSPLINE (Hermite, rotations renormalised), and
//! times before the first / after the last key clamped to the end values.

use crate::error::{Error, Result};
use crate::io::gltf::accessor::Accessors;
use std::path::Path;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    Linear,
    Step,
    CubicSpline,
}

/// The node property a track animates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Property {
    Translation,
    Rotation,
    Scale,
    Weights,
}

/// One channel with its sampler's data.
#[derive(Debug, Clone)]
pub struct Track {
    pub node: usize,
    pub property: Property,
    /// Key times, finite and strictly increasing.
    pub times: Vec<f64>,
    /// Per key `width` values (CUBICSPLINE: in-tangent, value, out-tangent, 3·width).
    pub values: Vec<f64>,
    pub width: usize,
    pub interpolation: Interpolation,
}

impl Track {
    /// The value of key k (the spline vertex for CUBICSPLINE).
    fn key(&self, k: usize) -> &[f64] {
        let w = self.width;
        match self.interpolation {
            Interpolation::CubicSpline => &self.values[(3 * k + 1) * w..(3 * k + 2) * w],
            _ => &self.values[k * w..(k + 1) * w],
        }
    }

    /// Writes the value at time t into `out` (`width` values).
    pub fn sample(&self, t: f64, out: &mut [f64]) {
        let last = self.times.len() - 1;
        // i: the last key at or before t (keys at exactly t give that key's value).
        let i = self.times.partition_point(|&k| k <= t);
        if i == 0 || last == 0 {
            out.copy_from_slice(self.key(0));
            return;
        }
        if i > last {
            out.copy_from_slice(self.key(last));
            return;
        }
        let k = i - 1;
        let (t0, t1) = (self.times[k], self.times[k + 1]);
        let u = (t - t0) / (t1 - t0);
        let quat = self.property == Property::Rotation;
        match self.interpolation {
            Interpolation::Step => out.copy_from_slice(self.key(k)),
            Interpolation::Linear if quat => slerp(self.key(k), self.key(k + 1), u, out),
            Interpolation::Linear => {
                for ((o, a), b) in out.iter_mut().zip(self.key(k)).zip(self.key(k + 1)) {
                    *o = a * (1.0 - u) + b * u;
                }
            }
            Interpolation::CubicSpline => {
                // p(u) = (2u³−3u²+1)·v_k + (u³−2u²+u)·Δt·b_k + (−2u³+3u²)·v_k+1 + (u³−u²)·Δt·a_k+1
                // with b_k the out-tangent of key k and a_k+1 the in-tangent of key k+1.
                let w = self.width;
                let dt = t1 - t0;
                let (uu, uuu) = (u * u, u * u * u);
                let s2 = -2.0 * uuu + 3.0 * uu;
                let s3 = uuu - uu;
                let s0 = 1.0 - s2;
                let s1 = s3 - uu + u;
                let v0 = &self.values[(3 * k + 1) * w..];
                let b0 = &self.values[(3 * k + 2) * w..];
                let a1 = &self.values[(3 * k + 3) * w..];
                let v1 = &self.values[(3 * k + 4) * w..];
                for (c, o) in out.iter_mut().enumerate() {
                    *o = s0 * v0[c] + s1 * b0[c] * dt + s2 * v1[c] + s3 * a1[c] * dt;
                }
                if quat {
                    let n = out.iter().map(|x| x * x).sum::<f64>().sqrt();
                    if n > 0.0 {
                        out.iter_mut().for_each(|x| *x /= n);
                    }
                }
            }
        }
    }
}

/// Quaternion slerp along the shorter arc, as three.js's `Quaternion.slerpFlat`: nlerp
/// (lerp, then normalise) when the quaternions are within acos(0.9995) of each other.
fn slerp(a: &[f64], b: &[f64], u: f64, out: &mut [f64]) {
    if a == b {
        out.copy_from_slice(a);
        return;
    }
    let mut dot: f64 = (0..4).map(|c| a[c] * b[c]).sum();
    let sign = if dot < 0.0 { -1.0 } else { 1.0 };
    dot *= sign;
    let (s, t) = if dot < 0.9995 {
        let theta = dot.acos();
        let sin = theta.sin();
        (((1.0 - u) * theta).sin() / sin, (u * theta).sin() / sin)
    } else {
        (1.0 - u, u)
    };
    for c in 0..4 {
        out[c] = a[c] * s + sign * b[c] * t;
    }
    if dot >= 0.9995 {
        let n = out.iter().map(|x| x * x).sum::<f64>().sqrt();
        out.iter_mut().for_each(|x| *x /= n);
    }
}

/// One glTF animation, ready to sample.
#[derive(Debug, Clone)]
pub struct Clip {
    pub name: String,
    /// Its index in the document's `animations`.
    pub index: usize,
    pub tracks: Vec<Track>,
}

impl Clip {
    /// The latest key time of any track (three.js's clip duration).
    pub fn duration(&self) -> f64 {
        self.tracks
            .iter()
            .filter_map(|t| t.times.last().copied())
            .fold(0.0, f64::max)
    }

    /// The sorted union of every track's key times, keys closer than 1e-6 s merged (the
    /// sampling of three_eval.mjs).
    pub fn key_times(&self) -> Vec<f64> {
        let mut all: Vec<f64> = self
            .tracks
            .iter()
            .flat_map(|t| t.times.iter().copied())
            .collect();
        all.sort_by(f64::total_cmp);
        let mut out: Vec<f64> = Vec::new();
        for t in all {
            if out.last().is_none_or(|&l| t - l > 1e-6) {
                out.push(t);
            }
        }
        out
    }

    /// How many samples `fps_times` gives, floor(duration·fps + 1e-3) + 1, as f64 so that an
    /// absurd count can be refused before anything is allocated.
    pub fn fps_count(&self, fps: f64) -> f64 {
        (self.duration() * fps + 1e-3).floor() + 1.0
    }

    /// k/fps for k = 0 ..= floor(duration·fps + 1e-3).
    pub fn fps_times(&self, fps: f64) -> Vec<f64> {
        let n = self.fps_count(fps) as usize;
        (0..n).map(|k| k as f64 / fps).collect()
    }
}

/// Reads every animation of the document. `targets_of(node)` gives the number of morph
/// targets of the node's mesh (the width of a weights track), None when it has none.
pub fn load_clips(
    acc: &Accessors,
    path: &Path,
    targets_of: impl Fn(usize) -> Option<usize>,
) -> Result<Vec<Clip>> {
    let root = acc.root;
    let mut clips = Vec::with_capacity(root.animations.len());
    for (ai, anim) in root.animations.iter().enumerate() {
        let name = anim
            .name
            .clone()
            .unwrap_or_else(|| format!("animation_{ai}"));
        let err = |ci: usize, m: String| {
            Error::input(path, format!("animation {ai} ({name}) channel {ci}: {m}"))
        };
        let mut tracks = Vec::new();
        for (ci, ch) in anim.channels.iter().enumerate() {
            let Some(node) = ch.target.node else { continue };
            let property = match ch.target.path.as_str() {
                "translation" => Property::Translation,
                "rotation" => Property::Rotation,
                "scale" => Property::Scale,
                "weights" => Property::Weights,
                _ => continue, // extension-defined targets are not ours to play
            };
            let nd = root
                .nodes
                .get(node)
                .ok_or_else(|| err(ci, format!("node {node} does not exist")))?;
            if nd.matrix.is_some() && property != Property::Weights {
                return Err(err(
                    ci,
                    format!("node {node} has a matrix and cannot be animated"),
                ));
            }
            let width = match property {
                Property::Rotation => 4,
                Property::Weights => targets_of(node)
                    .ok_or_else(|| err(ci, format!("node {node} has no morph targets")))?,
                _ => 3,
            };
            let s = anim
                .samplers
                .get(ch.sampler)
                .ok_or_else(|| err(ci, format!("sampler {} does not exist", ch.sampler)))?;
            let interpolation = match s.interpolation.as_deref().unwrap_or("LINEAR") {
                "LINEAR" => Interpolation::Linear,
                "STEP" => Interpolation::Step,
                "CUBICSPLINE" => Interpolation::CubicSpline,
                other => return Err(err(ci, format!("unknown interpolation {other}"))),
            };
            let what = format!("input of animation {ai} sampler {}", ch.sampler);
            let input = acc.read_kind(s.input, &what, "SCALAR")?;
            let times = input.values;
            if let Some(k) = times.iter().position(|t| !t.is_finite()) {
                return Err(err(ci, format!("key time {k} is not finite")));
            }
            if let Some(k) = times.windows(2).position(|w| w[1] <= w[0]) {
                return Err(err(
                    ci,
                    format!(
                        "key times not increasing: {} then {} at key {}",
                        times[k],
                        times[k + 1],
                        k + 1
                    ),
                ));
            }
            let what = format!("output of animation {ai} sampler {}", ch.sampler);
            let output = acc.read(s.output, &what)?;
            let per_key = width
                * if interpolation == Interpolation::CubicSpline {
                    3
                } else {
                    1
                };
            if output.values.len() != times.len() * per_key {
                return Err(err(
                    ci,
                    format!(
                        "sampler input/output length mismatch: {} keys need {} output values, \
                         accessor {} has {}",
                        times.len(),
                        times.len() * per_key,
                        s.output,
                        output.values.len()
                    ),
                ));
            }
            if let Some(k) = output.values.iter().position(|v| !v.is_finite()) {
                return Err(err(ci, format!("output value {k} is not finite")));
            }
            tracks.push(Track {
                node,
                property,
                times,
                values: output.values,
                width,
                interpolation,
            });
        }
        clips.push(Clip {
            name,
            index: ai,
            tracks,
        });
    }
    Ok(clips)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(
        property: Property,
        interpolation: Interpolation,
        times: &[f64],
        values: &[f64],
        width: usize,
    ) -> Track {
        Track {
            node: 0,
            property,
            times: times.to_vec(),
            values: values.to_vec(),
            width,
            interpolation,
        }
    }

    fn at(t: &Track, time: f64) -> Vec<f64> {
        let mut out = vec![0.0; t.width];
        t.sample(time, &mut out);
        out
    }

    #[test]
    fn linear_step_and_clamping() {
        let lin = track(
            Property::Weights,
            Interpolation::Linear,
            &[1.0, 2.0, 4.0],
            &[0.0, 1.0, 2.0, 0.0, 4.0, 8.0],
            2,
        );
        assert_eq!(at(&lin, 0.0), vec![0.0, 1.0]);
        assert_eq!(at(&lin, 1.5), vec![1.0, 0.5]);
        assert_eq!(at(&lin, 3.0), vec![3.0, 4.0]);
        assert_eq!(at(&lin, 2.0), vec![2.0, 0.0]);
        assert_eq!(at(&lin, 9.0), vec![4.0, 8.0]);
        let step = Track {
            interpolation: Interpolation::Step,
            ..lin
        };
        assert_eq!(at(&step, 1.99), vec![0.0, 1.0]);
        assert_eq!(at(&step, 2.0), vec![2.0, 0.0]);
        assert_eq!(at(&step, 3.9), vec![2.0, 0.0]);
    }

    #[test]
    fn cubic_spline_is_hermite() {
        // One scalar: keys (0, v=0, out-tangent 1) and (2, in-tangent 3, v=1).
        // p(u) = (u³−2u²+u)·2·1 + (−2u³+3u²)·1 + (u³−u²)·2·3; at u = 0.5: 0.25 + 0.5 − 0.75.
        let c = track(
            Property::Weights,
            Interpolation::CubicSpline,
            &[0.0, 2.0],
            &[9.0, 0.0, 1.0, 3.0, 1.0, 9.0],
            1,
        );
        assert!((at(&c, 1.0)[0] - 0.0).abs() < 1e-12);
        // at u = 0.25: 0.140625·2 + 0.15625·1 − 0.046875·6.
        assert!((at(&c, 0.5)[0] - (0.28125 + 0.15625 - 0.28125)).abs() < 1e-12);
        assert_eq!(at(&c, 2.0), vec![1.0]);
        assert_eq!(at(&c, -1.0), vec![0.0]);
    }

    #[test]
    fn rotation_slerp_and_cubic_normalised() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        // identity → 90° about z; halfway is 45° about z.
        let lin = track(
            Property::Rotation,
            Interpolation::Linear,
            &[0.0, 1.0],
            &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, h, h],
            4,
        );
        let q = at(&lin, 0.5);
        let e = (std::f64::consts::PI / 8.0).sin();
        assert!(
            (q[2] - e).abs() < 1e-12 && (q[3] - (std::f64::consts::PI / 8.0).cos()).abs() < 1e-12
        );
        // the shorter arc: −q1 gives the same rotation.
        let neg = track(
            Property::Rotation,
            Interpolation::Linear,
            &[0.0, 1.0],
            &[0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -h, -h],
            4,
        );
        let q2 = at(&neg, 0.5);
        assert!((q2[2] - e).abs() < 1e-12);
        let cubic = track(
            Property::Rotation,
            Interpolation::CubicSpline,
            &[0.0, 1.0],
            &[0.0; 4]
                .iter()
                .chain(&[0.0, 0.0, 0.0, 1.0])
                .chain(&[0.0; 4])
                .chain(&[0.0; 4])
                .chain(&[0.0, 0.0, h, h])
                .chain(&[0.0; 4])
                .copied()
                .collect::<Vec<_>>(),
            4,
        );
        let q3 = at(&cubic, 0.3);
        let n: f64 = q3.iter().map(|x| x * x).sum();
        assert!((n - 1.0).abs() < 1e-12);
    }

    #[test]
    fn key_times_union_and_fps() {
        let a = track(
            Property::Weights,
            Interpolation::Linear,
            &[0.0, 0.5, 1.0],
            &[0.0; 3],
            1,
        );
        let b = track(
            Property::Weights,
            Interpolation::Linear,
            &[0.25, 0.5 + 1e-8, 1.5],
            &[0.0; 3],
            1,
        );
        let clip = Clip {
            name: "c".into(),
            index: 0,
            tracks: vec![a, b],
        };
        assert_eq!(clip.key_times(), vec![0.0, 0.25, 0.5, 1.0, 1.5]);
        assert_eq!(clip.duration(), 1.5);
        assert_eq!(clip.fps_times(2.0), vec![0.0, 0.5, 1.0, 1.5]);
    }
}
