//! Error metrics between a reference animation V and an approximation V' (same N, P).
//!
//! With D = V − V' over all 3NP coordinates:
//! - `erms`         = 100·‖D‖_F / √(3NP)                       (Kavan et al. 2010)
//! - `disper`       = 100·‖D‖_F / ‖V − V_avg‖_F, where V_avg repeats, in each frame, the centroid
//!                    (mean position) of that frame's N reference vertices
//! - `max_avg_dist` = (1/P) Σ_p maxᵢ ‖vᵢᵖ − v'ᵢᵖ‖
//! - `max`          = max_{p,i} ‖vᵢᵖ − v'ᵢᵖ‖
//! - `rms`          = ‖D‖_F / √(3NP), the coordinate RMS in model units
//! - `erms_diag`    = 1000·rms / diag, diag = bounding-box diagonal of the rest pose: scale-free,
//!                    so models of different sizes compare (the published E_RMS of Le & Deng uses
//!                    ½·diag instead, i.e. twice this figure).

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
        n > 0 && reference.len() % n == 0,
        "compare: not a whole number of frames"
    );
    let p = reference.len() / n;
    let mut frame_sq = vec![0.0; p];
    let mut frame_max = vec![0.0f64; p];
    let mut spread_sq = 0.0;
    let mut vertex_sq = vec![0.0; n];
    for f in 0..p {
        let r = &reference[f * n..(f + 1) * n];
        let a = &approx[f * n..(f + 1) * n];
        // centroid of the reference frame: V_avg for this frame
        let mut c = [0.0f64; 3];
        for v in r {
            for k in 0..3 {
                c[k] += v[k] as f64;
            }
        }
        c.iter_mut().for_each(|x| *x /= n as f64);
        for i in 0..n {
            let mut d2 = 0.0;
            for k in 0..3 {
                let d = r[i][k] as f64 - a[i][k] as f64;
                d2 += d * d;
                let s = r[i][k] as f64 - c[k];
                spread_sq += s * s;
            }
            frame_sq[f] += d2;
            vertex_sq[i] += d2;
            frame_max[f] = frame_max[f].max(d2.sqrt());
        }
    }
    let total_sq: f64 = frame_sq.iter().sum();
    let rms = (total_sq / (3 * n * p) as f64).sqrt();
    let metrics = ErrorMetrics {
        erms: 100.0 * rms,
        disper: if spread_sq > 0.0 {
            100.0 * (total_sq / spread_sq).sqrt()
        } else {
            0.0
        },
        max_avg_dist: frame_max.iter().sum::<f64>() / p as f64,
        max: frame_max.iter().copied().fold(0.0, f64::max),
        rms,
        erms_diag: if diag > 0.0 { 1000.0 * rms / diag } else { 0.0 },
        diag,
    };
    ErrorReport {
        metrics,
        frame_rms: frame_sq
            .iter()
            .map(|s| (s / (3 * n) as f64).sqrt())
            .collect(),
        frame_max,
        vertex_rms: vertex_sq.iter().map(|s| (s / p as f64).sqrt()).collect(),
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
