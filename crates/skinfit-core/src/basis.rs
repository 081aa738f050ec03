//! A reduced basis for the vertex trajectories.
//!
//! Stack vertex i's positions over the frames into one trajectory vᵢ ∈ ℝ³ᴾ (entry 3p + d is
//! coordinate d of vᵢᵖ) and the trajectories into the 3P × N matrix V. Mesh animations have
//! low rank (exact LBS with B bones has rank ≤ 4B), so an orthonormal U (3P × r) with
//! V ≈ U C, C = UᵀV (r × N, one r-vector cᵢ per vertex), keeps nearly all of V. Every sum a
//! solver needs of the form Σ_p (Xᵖ)ᵀ vᵢᵖ then becomes (XᵀU) cᵢ: its cost grows with r, not P
//! (Kavan et al. 2010 fit compressed animations the same way).
//!
//! U is found by a blocked randomized range finder (Halko, Martinsson & Tropp 2011, alg. 4.2):
//! Y = (I − UUᵀ) V Ω for a seeded random Ω (N × s), orthonormalised (Gram–Schmidt, twice) and
//! appended to U, until the part of V outside U, ‖V‖² − ‖C‖² (exact, since U is orthonormal),
//! is at most ε² ‖V − V̄‖² (V̄ each frame's vertex centroid: the scale of the motion, the
//! denominator of DisPer). Each block costs two passes over the frames.

use crate::animation::Animation;
use crate::CHUNK;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// Columns added per block of the range finder.
const BLOCK: usize = 16;

/// An orthonormal basis U of the trajectories and every vertex's coordinates in it.
#[derive(Debug, Clone)]
pub struct Basis {
    /// r, the number of basis vectors.
    pub rank: usize,
    /// U, 3P × r row-major: entry (3p + d, j) at `u[(3p + d)·r + j]`.
    pub u: Vec<f64>,
    /// C = UᵀV, N × r: vertex i's coordinates cᵢ at `coef[i·r .. (i + 1)·r]`.
    pub coef: Vec<f64>,
    /// ‖Vᵖ‖² = Σᵢ ‖vᵢᵖ‖² for each frame.
    pub frame_norms: Vec<f64>,
    /// ‖V − UC‖², the squared norm left outside the basis.
    pub residual: f64,
    /// ‖V − V̄‖², the squared norm of the motion about each frame's centroid.
    pub spread: f64,
}

impl Basis {
    /// The smallest blocked basis with ‖V − UC‖ ≤ `tolerance`·‖V − V̄‖ (or the full rank
    /// min(3P, N)). Seeded; the same for any number of threads.
    pub fn new(anim: &Animation, tolerance: f64, seed: u64) -> Self {
        let n = anim.num_vertices();
        let rows = 3 * anim.num_frames();
        let (frame_norms, spread) = norms(anim);
        let total: f64 = frame_norms.iter().sum();
        let goal = tolerance * tolerance * spread;
        let full = rows.min(n);
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x0062_6173_6973);
        // U column-major while it grows: column j at cols[j·rows ..]
        let mut cols: Vec<f64> = Vec::new();
        let mut coef_blocks: Vec<(usize, Vec<f64>)> = Vec::new();
        let mut rank = 0;
        let mut captured = 0.0;
        while rank < full && total - captured > goal {
            let s = BLOCK.min(full - rank);
            let omega: Vec<f64> = (0..n * s).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let y = sketch(anim, &omega, s);
            let added = orthonormalise(&mut cols, rank, rows, y, s);
            if added == 0 {
                break;
            }
            let block = &cols[rank * rows..(rank + added) * rows];
            let c = coordinates(anim, block, added);
            captured += c.iter().map(|x| x * x).sum::<f64>();
            coef_blocks.push((added, c));
            rank += added;
        }
        // U row-major and C vertex-major over all blocks
        let mut u = vec![0.0; rows * rank];
        for j in 0..rank {
            for row in 0..rows {
                u[row * rank + j] = cols[j * rows + row];
            }
        }
        let mut coef = vec![0.0; n * rank];
        let mut first = 0;
        for (width, c) in &coef_blocks {
            for i in 0..n {
                coef[i * rank + first..i * rank + first + width]
                    .copy_from_slice(&c[i * width..(i + 1) * width]);
            }
            first += width;
        }
        Self {
            rank,
            u,
            coef,
            frame_norms,
            residual: (total - captured).max(0.0),
            spread,
        }
    }

    /// cᵢ, vertex i's coordinates.
    #[inline]
    pub fn vertex(&self, i: usize) -> &[f64] {
        &self.coef[i * self.rank..(i + 1) * self.rank]
    }

    /// Uᵖ, the three rows of frame p (3 × r, row-major).
    #[inline]
    pub fn frame_rows(&self, p: usize) -> &[f64] {
        &self.u[3 * p * self.rank..3 * (p + 1) * self.rank]
    }

    /// ‖V − UC‖ / ‖V − V̄‖, the share of the motion the basis leaves out.
    pub fn relative_residual(&self) -> f64 {
        if self.spread > 0.0 {
            (self.residual / self.spread).sqrt()
        } else {
            0.0
        }
    }
}

/// Each frame's Σᵢ ‖vᵢᵖ‖², and Σ_p Σᵢ ‖vᵢᵖ − v̄ᵖ‖² (v̄ᵖ the frame's centroid).
fn norms(anim: &Animation) -> (Vec<f64>, f64) {
    let n = anim.num_vertices() as f64;
    let per: Vec<(f64, f64)> = (0..anim.num_frames())
        .into_par_iter()
        .map(|p| {
            let (mut sq, mut sum) = (0.0, [0.0f64; 3]);
            for v in anim.frame(p) {
                for d in 0..3 {
                    let x = v[d] as f64;
                    sq += x * x;
                    sum[d] += x;
                }
            }
            let centred = sq - sum.iter().map(|s| s * s).sum::<f64>() / n;
            (sq, centred.max(0.0))
        })
        .collect();
    (
        per.iter().map(|x| x.0).collect(),
        per.iter().map(|x| x.1).sum(),
    )
}

/// Y = V Ω (3P × s, row-major) for Ω (N × s, row-major); parallel over frames.
fn sketch(anim: &Animation, omega: &[f64], s: usize) -> Vec<f64> {
    let mut y = vec![0.0; 3 * anim.num_frames() * s];
    y.par_chunks_mut(3 * s).enumerate().for_each(|(p, yp)| {
        let (y0, rest) = yp.split_at_mut(s);
        let (y1, y2) = rest.split_at_mut(s);
        for (v, om) in anim.frame(p).iter().zip(omega.chunks_exact(s)) {
            let (a, b, c) = (v[0] as f64, v[1] as f64, v[2] as f64);
            for (((o, y0), y1), y2) in om
                .iter()
                .zip(y0.iter_mut())
                .zip(y1.iter_mut())
                .zip(y2.iter_mut())
            {
                *y0 += a * o;
                *y1 += b * o;
                *y2 += c * o;
            }
        }
    });
    y
}

/// Appends to `cols` (`rank` orthonormal columns of length `rows`) the columns of `y`
/// (row-major rows × s) made orthonormal to them and to each other (classical Gram–Schmidt,
/// twice); columns that vanish (already in the span) are dropped. Returns how many it added.
fn orthonormalise(cols: &mut Vec<f64>, rank: usize, rows: usize, y: Vec<f64>, s: usize) -> usize {
    let mut added = 0;
    for j in 0..s {
        let mut x: Vec<f64> = (0..rows).map(|row| y[row * s + j]).collect();
        let before = dot(&x, &x).sqrt();
        for _ in 0..2 {
            let dots: Vec<f64> = cols.par_chunks(rows).map(|q| dot(q, &x)).collect();
            for (q, d) in cols.chunks(rows).zip(&dots) {
                for (xi, qi) in x.iter_mut().zip(q) {
                    *xi -= d * qi;
                }
            }
        }
        let after = dot(&x, &x).sqrt();
        if !(after > 1e-10 * before && after > 0.0) {
            continue;
        }
        x.iter_mut().for_each(|v| *v /= after);
        cols.extend_from_slice(&x);
        added += 1;
    }
    debug_assert_eq!(cols.len(), (rank + added) * rows);
    added
}

/// C = QᵀV (N × s, row-major) for `s` columns Q (column-major, each 3P long); parallel over
/// blocks of vertices, each entry summed over the frames in order.
fn coordinates(anim: &Animation, q: &[f64], s: usize) -> Vec<f64> {
    let n = anim.num_vertices();
    let rows = 3 * anim.num_frames();
    // row-major copy of Q, so frame p's three rows are contiguous
    let mut qr = vec![0.0; rows * s];
    for j in 0..s {
        for row in 0..rows {
            qr[row * s + j] = q[j * rows + row];
        }
    }
    let mut c = vec![0.0; n * s];
    c.par_chunks_mut(CHUNK * s)
        .enumerate()
        .for_each(|(chunk, out)| {
            let first = chunk * CHUNK;
            for p in 0..anim.num_frames() {
                let frame = &anim.frame(p)[first..first + out.len() / s];
                let q3 = &qr[3 * p * s..3 * (p + 1) * s];
                let (q0, rest) = q3.split_at(s);
                let (q1, q2) = rest.split_at(s);
                for (v, ci) in frame.iter().zip(out.chunks_exact_mut(s)) {
                    let (a, b, cz) = (v[0] as f64, v[1] as f64, v[2] as f64);
                    for (((o, x), y), z) in ci.iter_mut().zip(q0).zip(q1).zip(q2) {
                        *o += a * x + b * y + cz * z;
                    }
                }
            }
        });
    c
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bones::tests::synthetic;

    #[test]
    fn exact_lbs_has_a_small_exact_basis() {
        // rank ≤ 4B for exact LBS: 5 bones, 30 frames (3P = 90) fit in ≤ 20 + a block
        let (anim, _) = synthetic(3, 500, 5, 30, 3, false);
        let b = Basis::new(&anim, 1e-6, 0);
        assert!(b.rank <= 20 + BLOCK, "rank {}", b.rank);
        assert!(b.relative_residual() <= 1e-6, "{}", b.relative_residual());
        // U is orthonormal and U C reproduces the frames
        let r = b.rank;
        let rows = 3 * anim.num_frames();
        for j in 0..r {
            for k in 0..r {
                let d: f64 = (0..rows)
                    .map(|row| b.u[row * r + j] * b.u[row * r + k])
                    .sum();
                let want = if j == k { 1.0 } else { 0.0 };
                assert!((d - want).abs() < 1e-9, "UᵀU[{j},{k}] = {d}");
            }
        }
        for i in [0, 17, 499] {
            for row in [0, 44, rows - 1] {
                let x: f64 = (0..r).map(|j| b.u[row * r + j] * b.vertex(i)[j]).sum();
                let want = anim.position(row / 3, i)[row % 3];
                assert!(
                    (x - want).abs() < 1e-5,
                    "vertex {i} row {row}: {x} vs {want}"
                );
            }
        }
    }

    #[test]
    fn a_loose_tolerance_keeps_fewer_vectors_and_says_what_it_left_out() {
        let (anim, _) = synthetic(4, 400, 12, 40, 3, true);
        let tight = Basis::new(&anim, 1e-6, 0);
        let loose = Basis::new(&anim, 0.2, 0);
        assert!(loose.rank < tight.rank, "{} vs {}", loose.rank, tight.rank);
        assert!(loose.relative_residual() <= 0.2);
        // the residual is the exact norm outside the basis
        let r = loose.rank;
        let rows = 3 * anim.num_frames();
        let mut out = 0.0;
        for i in 0..anim.num_vertices() {
            for row in 0..rows {
                let x: f64 = (0..r)
                    .map(|j| loose.u[row * r + j] * loose.vertex(i)[j])
                    .sum();
                out += (anim.position(row / 3, i)[row % 3] - x).powi(2);
            }
        }
        assert!(
            (out - loose.residual).abs() <= 1e-6 * out.max(1e-12),
            "{out} vs {}",
            loose.residual
        );
    }

    #[test]
    fn same_basis_for_any_thread_count() {
        let (anim, _) = synthetic(5, 700, 6, 20, 3, false);
        let run = |t: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .unwrap()
                .install(|| Basis::new(&anim, 1e-4, 1))
        };
        let (a, b) = (run(1), run(3));
        assert_eq!(a.u, b.u);
        assert_eq!(a.coef, b.coef);
    }
}
