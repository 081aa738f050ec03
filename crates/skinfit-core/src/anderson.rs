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
    /// (fⱼ, gⱼ), oldest first, at most depth + 1.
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
        // keep (f, g): x is only needed through f = g − x
        let mut f = x;
        f.iter_mut().zip(&g).for_each(|(f, g)| *f = g - *f);
        self.history.push_back((f, g));
        let m = self.history.len() - 1;
        if m == 0 {
            return self.history[0].1.clone();
        }
        // ΔF_j = f_{j+1} − f_j, formed entry by entry inside the dot products (no copies)
        let h = &self.history;
        let df_dot = |i: usize, j: usize| -> f64 {
            let (a1, a0, b1, b0) = (&h[i + 1].0, &h[i].0, &h[j + 1].0, &h[j].0);
            (0..a1.len())
                .map(|e| (a1[e] - a0[e]) * (b1[e] - b0[e]))
                .sum()
        };
        let fk = &h[m].0;
        let mut a = DMatrix::<f64>::from_fn(m, m, &df_dot);
        let rhs = DVector::<f64>::from_fn(m, |i, _| {
            let (a1, a0) = (&h[i + 1].0, &h[i].0);
            (0..fk.len()).map(|e| (a1[e] - a0[e]) * fk[e]).sum()
        });
        let scale = (0..m).map(|i| a[(i, i)]).fold(0.0, f64::max);
        for i in 0..m {
            a[(i, i)] += 1e-10 * scale + 1e-300;
        }
        let mut next = h[m].1.clone();
        if let Some(gamma) = a.cholesky().map(|c| c.solve(&rhs)) {
            for (j, gj) in gamma.iter().enumerate() {
                let (g1, g0) = (&h[j + 1].1, &h[j].1);
                for ((n, a), b) in next.iter_mut().zip(g1).zip(g0) {
                    *n -= gj * (a - b);
                }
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
