//! Error metrics between a reference animation V and an approximation V' (same N, P).
//!
//! With D = V − V' over all 3NP coordinates:
//! - `erms` = 100·‖D‖_F / √(3NP) (Kavan et al. 2010)
//! - `disper` = 100·‖D‖_F / ‖V − V_avg‖_F, where V_avg repeats, in each frame, the centroid
//!   (mean position) of that frame's N reference vertices
//! - `max_avg_dist` = (1/P) Σ_p maxᵢ ‖vᵢᵖ − v'ᵢᵖ‖
//! - `max` = max_{p,i} ‖vᵢᵖ − v'ᵢᵖ‖
//! - `rms` = ‖D‖_F / √(3NP), the coordinate RMS in model units
//! - `erms_diag` = 1000·rms / diag, diag = bounding-box diagonal of the rest pose: scale-free,
//!   so models of different sizes compare (the published E_RMS of Le & Deng uses ½·diag
//!   instead, i.e. twice this figure).

/// The summary figures of one comparison.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ErrorMetrics {
    pub erms: f64,
    pub disper: f64,
    pub max_avg_dist: f64,
    pub max: f64,
    pub rms: f64,
    pub erms_diag: f64,
    pub diag: f64,
}

/// Metrics plus where the error lives: per frame and per vertex.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ErrorReport {
    pub metrics: ErrorMetrics,
    /// Coordinate RMS of each frame.
    pub frame_rms: Vec<f64>,
    /// Largest vertex distance of each frame.
    pub frame_max: Vec<f64>,
    /// RMS distance of each vertex over all frames.
    pub vertex_rms: Vec<f64>,
}

/// Compares `approx` against `reference`, both frame-major with `n` vertices a frame.
/// `diag` is the scale used by `erms_diag` (normally the rest-pose bounding-box diagonal).
///
/// Panics if the two lengths differ or are not a whole number of frames.
pub fn compare(reference: &[[f32; 3]], approx: &[[f32; 3]], n: usize, diag: f64) -> ErrorReport {
    assert_eq!(
        reference.len(),
        approx.len(),
        "compare: animations of different sizes"
    );
    assert!(
        n > 0 && reference.len().is_multiple_of(n),
        "compare: not a whole number of frames"
    );
    let mut acc = ErrorAccumulator::new(n, diag);
    for (r, a) in reference.chunks(n).zip(approx.chunks(n)) {
        acc.add_frame(r, a);
    }
    acc.finish()
}

/// Builds an [`ErrorReport`] one frame at a time, so that neither animation has to be held
/// whole in memory.
#[derive(Debug, Clone)]
pub struct ErrorAccumulator {
    n: usize,
    diag: f64,
    frame_sq: Vec<f64>,
    frame_max: Vec<f64>,
    vertex_sq: Vec<f64>,
    spread_sq: f64,
}

impl ErrorAccumulator {
    /// An empty comparison of frames of `n` vertices; `diag` scales `erms_diag`.
    pub fn new(n: usize, diag: f64) -> Self {
        Self {
            n,
            diag,
            frame_sq: Vec::new(),
            frame_max: Vec::new(),
            vertex_sq: vec![0.0; n],
            spread_sq: 0.0,
        }
    }

    /// Adds one frame: `reference` and `approx` hold its n positions. Panics on other lengths.
    pub fn add_frame<R: Position, A: Position>(&mut self, reference: &[R], approx: &[A]) {
        assert!(
            reference.len() == self.n && approx.len() == self.n,
            "add_frame: frame of the wrong size"
        );
        // V_avg for this frame: the centroid of its reference vertices
        let mut c = [0.0f64; 3];
        for v in reference {
            let v = v.xyz();
            for k in 0..3 {
                c[k] += v[k];
            }
        }
        c.iter_mut().for_each(|x| *x /= self.n as f64);
        let (mut sq, mut max) = (0.0, 0.0f64);
        for (i, (r, a)) in reference.iter().zip(approx).enumerate() {
            let (r, a) = (r.xyz(), a.xyz());
            let mut d2 = 0.0;
            for k in 0..3 {
                d2 += (r[k] - a[k]).powi(2);
                self.spread_sq += (r[k] - c[k]).powi(2);
            }
            sq += d2;
            self.vertex_sq[i] += d2;
            max = max.max(d2.sqrt());
        }
        self.frame_sq.push(sq);
        self.frame_max.push(max);
    }

    /// The metrics of all frames added so far (all zero for none).
    pub fn finish(self) -> ErrorReport {
        let (n, p) = (self.n, self.frame_sq.len());
        if p == 0 || n == 0 {
            return ErrorReport::default();
        }
        let total_sq: f64 = self.frame_sq.iter().sum();
        let rms = (total_sq / (3 * n * p) as f64).sqrt();
        let metrics = ErrorMetrics {
            erms: 100.0 * rms,
            disper: if self.spread_sq > 0.0 {
                100.0 * (total_sq / self.spread_sq).sqrt()
            } else {
                0.0
            },
            max_avg_dist: self.frame_max.iter().sum::<f64>() / p as f64,
            max: self.frame_max.iter().copied().fold(0.0, f64::max),
            rms,
            erms_diag: if self.diag > 0.0 {
                1000.0 * rms / self.diag
            } else {
                0.0
            },
            diag: self.diag,
        };
        ErrorReport {
            metrics,
            frame_rms: self
                .frame_sq
                .iter()
                .map(|s| (s / (3 * n) as f64).sqrt())
                .collect(),
            frame_max: self.frame_max,
            vertex_rms: self
                .vertex_sq
                .iter()
                .map(|s| (s / p as f64).sqrt())
                .collect(),
        }
    }
}

/// The error of a fitted `skinning` against the animation it was fitted to, in fit space,
/// with `diag` = the rest-pose diagonal. Frames are evaluated one at a time.
pub fn measure_fit(anim: &crate::Animation, skinning: &crate::Skinning) -> ErrorReport {
    let n = anim.num_vertices();
    let mut acc = ErrorAccumulator::new(n, anim.rest_diagonal());
    let mut approx = vec![nalgebra::Vector3::zeros(); n];
    for p in 0..anim.num_frames() {
        skinning.deform_frame(p, &anim.rest, &mut approx);
        acc.add_frame(anim.frame(p), &approx);
    }
    acc.finish()
}

/// A 3-D point in either storage precision.
pub trait Position {
    fn xyz(&self) -> [f64; 3];
}

impl Position for [f32; 3] {
    #[inline]
    fn xyz(&self) -> [f64; 3] {
        [self[0] as f64, self[1] as f64, self[2] as f64]
    }
}

impl Position for nalgebra::Vector3<f64> {
    #[inline]
    fn xyz(&self) -> [f64; 3] {
        [self.x, self.y, self.z]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_offsets_give_known_metrics() {
        // two vertices, two frames; the approximation is off by 0.3 in x on vertex 1, frame 1
        let r = vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
        ];
        let mut a = r.clone();
        a[3][0] += 0.3;
        let e = compare(&r, &a, 2, 2.0).metrics;
        let rms = (0.09f64 / 12.0).sqrt();
        assert!((e.rms - rms).abs() < 1e-7);
        assert!((e.erms - 100.0 * rms).abs() < 1e-5);
        // spread: each frame has centroid (0.5,0,0): four offsets of 0.5
        assert!((e.disper - 100.0 * (0.09f64 / 1.0).sqrt()).abs() < 1e-4);
        assert!((e.max_avg_dist - 0.15).abs() < 1e-6);
        assert!((e.max - 0.3).abs() < 1e-6);
        assert!((e.erms_diag - 1000.0 * rms / 2.0).abs() < 1e-5);
    }
}
