//! Anderson acceleration of a fixed-point iteration x ↦ G(x).
//!
//! Given the last m + 1 iterates xⱼ and their images gⱼ = G(xⱼ), with residuals fⱼ = gⱼ − xⱼ,
//! the next iterate is x = g_k − ΔG γ, where ΔF, ΔG hold the differences of consecutive f and
//! g and γ = argmin ‖f_k − ΔF γ‖ (Walker & Ni 2011, "type II"). The m × m normal equations
//! get a small ridge; an empty history gives the plain step x = g_k.

use nalgebra::{DMatrix, DVector};
use std::collections::VecDeque;

/// The history of an accelerated iteration.
#[derive(Debug, Clone)]
pub struct Anderson {
    depth: usize,
    /// (xⱼ, gⱼ), oldest first, at most depth + 1.
    history: VecDeque<(Vec<f64>, Vec<f64>)>,
}

impl Anderson {
    /// An empty history that mixes up to `depth` differences.
    pub fn new(depth: usize) -> Self {
        Self {
            depth,
            history: VecDeque::with_capacity(depth + 1),
        }
    }

    /// Forgets the history (after a step that did not pay, or a change of the problem).
    pub fn reset(&mut self) {
        self.history.clear();
    }

    /// Records x and g = G(x) and returns the next iterate.
    pub fn step(&mut self, x: Vec<f64>, g: Vec<f64>) -> Vec<f64> {
        if self.history.len() == self.depth + 1 {
            self.history.pop_front();
        }
        self.history.push_back((x, g));
        let m = self.history.len() - 1;
        let (xk, gk) = &self.history[m];
        if m == 0 {
            return gk.clone();
        }
        let f = |j: usize| -> Vec<f64> {
            let (x, g) = &self.history[j];
            g.iter().zip(x).map(|(a, b)| a - b).collect()
        };
        let fk: Vec<f64> = gk.iter().zip(xk).map(|(a, b)| a - b).collect();
        let fs: Vec<Vec<f64>> = (0..=m).map(f).collect();
        let df: Vec<Vec<f64>> = (0..m)
            .map(|j| fs[j + 1].iter().zip(&fs[j]).map(|(a, b)| a - b).collect())
            .collect();
        let dot = |a: &[f64], b: &[f64]| -> f64 { a.iter().zip(b).map(|(x, y)| x * y).sum() };
        let mut a = DMatrix::<f64>::from_fn(m, m, |i, j| dot(&df[i], &df[j]));
        let rhs = DVector::<f64>::from_fn(m, |i, _| dot(&df[i], &fk));
        let scale = (0..m).map(|i| a[(i, i)]).fold(0.0, f64::max);
        for i in 0..m {
            a[(i, i)] += 1e-10 * scale + 1e-300;
        }
        let Some(gamma) = a.cholesky().map(|c| c.solve(&rhs)) else {
            return gk.clone();
        };
        let mut next = gk.clone();
        for (j, gj) in gamma.iter().enumerate() {
            let (g1, g0) = (&self.history[j + 1].1, &self.history[j].1);
            for ((n, a), b) in next.iter_mut().zip(g1).zip(g0) {
                *n -= gj * (a - b);
            }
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
