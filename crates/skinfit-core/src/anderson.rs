//! Anderson acceleration of a fixed-point iteration x ↦ G(x).
//!
//! Given the last m + 1 iterates xⱼ and their images gⱼ = G(xⱼ), with residuals fⱼ = gⱼ − xⱼ,
//! the next iterate is x = g_k − ΔG γ, where ΔF, ΔG hold the differences of consecutive f and
//! g and γ = argmin ‖f_k − ΔF γ‖ (Walker & Ni 2011, "type II"). The m × m normal equations
//! get a small ridge; an empty history gives the plain step x = g_k.

use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;
use std::collections::VecDeque;

/// The history of an accelerated iteration.
#[derive(Debug, Clone)]
pub struct Anderson {
    depth: usize,
    /// gⱼ, oldest first, at most depth + 1.
    images: VecDeque<Vec<f64>>,
    /// The newest residual f_k (the older ones live on only in their differences).
    residual: Option<Vec<f64>>,
    /// ΔFⱼ = fⱼ₊₁ − fⱼ, one fewer than `images`.
    deltas: VecDeque<Vec<f64>>,
    /// ΔFᵢ·ΔFⱼ, row i for delta i: each product is formed once, when its newer delta arrives.
    gram: VecDeque<VecDeque<f64>>,
}

impl Anderson {
    /// An empty history that mixes up to `depth` differences.
    pub fn new(depth: usize) -> Self {
        Self {
            depth,
            images: VecDeque::with_capacity(depth + 1),
            residual: None,
            deltas: VecDeque::with_capacity(depth),
            gram: VecDeque::with_capacity(depth),
        }
    }

    /// Forgets the history (after a step that did not pay, or a change of the problem).
    pub fn reset(&mut self) {
        self.images.clear();
        self.residual = None;
        self.deltas.clear();
        self.gram.clear();
    }

    /// Records x and g = G(x) and returns the next iterate.
    pub fn step(&mut self, x: Vec<f64>, g: Vec<f64>) -> Vec<f64> {
        if self.images.len() == self.depth + 1 {
            self.images.pop_front();
            self.deltas.pop_front();
            self.gram.pop_front();
            self.gram.iter_mut().for_each(|row| {
                row.pop_front();
            });
        }
        // x is only needed through f = g − x
        let mut f = x;
        f.iter_mut().zip(&g).for_each(|(f, g)| *f = g - *f);
        if let Some(last) = &self.residual {
            let delta: Vec<f64> = f.iter().zip(last).map(|(a, b)| a - b).collect();
            let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
            let mut row: VecDeque<f64> = self.deltas.iter().map(|d| dot(&delta, d)).collect();
            row.push_back(dot(&delta, &delta));
            for (old, &x) in self.gram.iter_mut().zip(&row) {
                old.push_back(x);
            }
            self.gram.push_back(row);
            self.deltas.push_back(delta);
        }
        self.images.push_back(g);
        let m = self.deltas.len();
        let fk = &*self.residual.insert(f);
        if m == 0 {
            return self.images[0].clone();
        }
        // normal equations (ΔFᵀΔF + ridge) γ = ΔFᵀ f_k
        let mut a = DMatrix::<f64>::from_fn(m, m, |i, j| self.gram[i][j]);
        let rhs = DVector::<f64>::from_fn(m, |i, _| {
            self.deltas[i].iter().zip(fk).map(|(d, f)| d * f).sum()
        });
        let scale = (0..m).map(|i| a[(i, i)]).fold(0.0, f64::max);
        for i in 0..m {
            a[(i, i)] += 1e-10 * scale + 1e-300;
        }
        let h = &self.images;
        let mut next = h[m].clone();
        if let Some(gamma) = a.cholesky().map(|c| c.solve(&rhs)) {
            // x = g_k − ΔG γ, element by element (each in the order of j: the same for any
            // thread count)
            next.par_iter_mut()
                .enumerate()
                .with_min_len(4096)
                .for_each(|(e, n)| {
                    for (j, gj) in gamma.iter().enumerate() {
                        *n -= gj * (h[j + 1][e] - h[j][e]);
                    }
                });
        }
        next
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_a_linear_fixed_point_in_few_steps() {
        // G(x) = A x + b with a contraction A of rate 0.95: plain iteration needs ~500 steps
        // for 1e-10, Anderson with depth 3 on a 3-dimensional problem needs a handful
        let a = [[0.95, 0.01, 0.0], [0.0, 0.9, 0.02], [0.01, 0.0, 0.8]];
        let b = [1.0, -2.0, 0.5];
        let g = |x: &[f64]| -> Vec<f64> {
            (0..3)
                .map(|i| (0..3).map(|j| a[i][j] * x[j]).sum::<f64>() + b[i])
                .collect()
        };
        let mut acc = Anderson::new(3);
        let mut x = vec![0.0; 3];
        let mut steps = 0;
        while steps < 50 {
            let gx = g(&x);
            let res: f64 = gx.iter().zip(&x).map(|(p, q)| (p - q).abs()).sum();
            if res < 1e-10 {
                break;
            }
            x = acc.step(x, gx);
            steps += 1;
        }
        assert!(steps <= 10, "{steps} steps");
    }
}
