//! The nearest of a fixed set of points: a uniform grid over their bounding box, searched in
//! growing shells of cells around the query's cell. The answer is brute force's: the least
//! `(p − v).norm_squared()`, the lowest index on ties.

use nalgebra::Vector3;

/// Finite points bucketed by the cells of a uniform grid, about one point a cell.
pub struct Grid<'a> {
    points: &'a [Vector3<f64>],
    /// The low corner of the points' bounding box.
    lo: Vector3<f64>,
    /// h, the edge of a cell: cell (x, y, z) spans lo + [x, x + 1)·h along x, and so on.
    cell: f64,
    /// Cells per axis.
    dims: [usize; 3],
    /// Cell c's points are `items[starts[c]..starts[c + 1]]`, in index order.
    starts: Vec<usize>,
    items: Vec<usize>,
    /// The size of the coordinates, for the rounding margin of the stopping test.
    scale: f64,
}

impl<'a> Grid<'a> {
    /// The grid of `points` (at least one): the box's longest side in ⌈∛n⌉ cells.
    pub fn new(points: &'a [Vector3<f64>]) -> Self {
        assert!(!points.is_empty(), "a grid of no points");
        let (lo, hi) = points[1..]
            .iter()
            .fold((points[0], points[0]), |(lo, hi), p| (lo.inf(p), hi.sup(p)));
        let longest = (hi - lo).max();
        let side = (points.len() as f64).cbrt().ceil();
        let cell = if longest > 0.0 { longest / side } else { 1.0 };
        let dims = [0, 1, 2].map(|k| ((hi[k] - lo[k]) / cell) as usize + 1);
        let mut grid = Self {
            points,
            lo,
            cell,
            dims,
            starts: vec![0; dims.iter().product::<usize>() + 1],
            items: vec![0; points.len()],
            scale: lo.amax().max(hi.amax()),
        };
        // a counting sort by cell, stable: each cell's points in index order
        let cells: Vec<usize> = points.iter().map(|p| grid.cell_of(p)).collect();
        cells.iter().for_each(|&c| grid.starts[c + 1] += 1);
        for c in 1..grid.starts.len() {
            grid.starts[c] += grid.starts[c - 1];
        }
        let mut next = grid.starts.clone();
        for (i, &c) in cells.iter().enumerate() {
            grid.items[next[c]] = i;
            next[c] += 1;
        }
        grid
    }

    /// The index of the point nearest `v`: least `(p − v).norm_squared()`, lowest index on ties.
    pub fn nearest(&self, v: &Vector3<f64>) -> usize {
        let c = self.coords(v);
        // a point may lie outside its cell, and a face be placed, by a rounding
        let slack = 1e-9 * (self.scale + v.amax());
        let mut best = (f64::INFINITY, usize::MAX);
        for r in 0.. {
            self.shell(c, r, |i| {
                let d = (self.points[i] - v).norm_squared();
                if d.total_cmp(&best.0).then(i.cmp(&best.1)).is_lt() {
                    best = (d, i);
                }
            });
            // a cell not visited is more than r cells from c along some axis k: its points
            // are at least v's distance along k from that side's face of the visited block
            let mut bound = f64::INFINITY;
            for k in 0..3 {
                let face = |x: usize| self.lo[k] + x as f64 * self.cell;
                if c[k] > r {
                    bound = bound.min(v[k] - face(c[k] - r));
                }
                if c[k] + r + 1 < self.dims[k] {
                    bound = bound.min(face(c[k] + r + 1) - v[k]);
                }
            }
            let reach = bound - slack;
            // every cell visited, or every point left strictly farther than the best
            if bound == f64::INFINITY || (reach > 0.0 && best.0 < reach * reach) {
                break;
            }
        }
        best.1
    }

    /// The cell of `v` per axis, clamped to the grid.
    fn coords(&self, v: &Vector3<f64>) -> [usize; 3] {
        // `as` saturates: below the box is cell 0
        [0, 1, 2].map(|k| (((v[k] - self.lo[k]) / self.cell) as usize).min(self.dims[k] - 1))
    }

    fn cell_of(&self, v: &Vector3<f64>) -> usize {
        let [x, y, z] = self.coords(v);
        (x * self.dims[1] + y) * self.dims[2] + z
    }

    /// Calls `visit` on every point of the cells exactly r cells (Chebyshev) from cell `c`.
    fn shell(&self, c: [usize; 3], r: usize, mut visit: impl FnMut(usize)) {
        let span = |k: usize| c[k].saturating_sub(r)..=(c[k] + r).min(self.dims[k] - 1);
        let [nz, ny] = [self.dims[2], self.dims[1]];
        let mut cell = |x: usize, y: usize, z: usize| {
            let id = (x * ny + y) * nz + z;
            self.items[self.starts[id]..self.starts[id + 1]]
                .iter()
                .for_each(|&i| visit(i));
        };
        for x in span(0) {
            for y in span(1) {
                if x.abs_diff(c[0]) == r || y.abs_diff(c[1]) == r {
                    span(2).for_each(|z| cell(x, y, z));
                } else {
                    // inside the shell's x–y outline only its two z faces are r away
                    if c[2] >= r {
                        cell(x, y, c[2] - r);
                    }
                    if c[2] + r < nz {
                        cell(x, y, c[2] + r);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Grid;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Brute force: the least squared distance, the lowest index on ties.
    fn brute(points: &[Vector3<f64>], v: &Vector3<f64>) -> usize {
        (0..points.len())
            .min_by(|&a, &b| {
                let (da, db) = (
                    (points[a] - v).norm_squared(),
                    (points[b] - v).norm_squared(),
                );
                da.total_cmp(&db).then(a.cmp(&b))
            })
            .unwrap()
    }

    fn check(points: &[Vector3<f64>], queries: &[Vector3<f64>]) -> usize {
        let grid = Grid::new(points);
        let mut ties = 0;
        for v in queries {
            let want = brute(points, v);
            assert_eq!(grid.nearest(v), want, "query {v:?}");
            let d = (points[want] - v).norm_squared();
            ties += (points
                .iter()
                .filter(|p| (*p - v).norm_squared() == d)
                .count()
                > 1) as usize;
        }
        ties
    }

    #[test]
    fn the_grid_finds_brute_forces_nearest_on_random_points() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut uniform = |n: usize, lo: f64, hi: f64| -> Vec<Vector3<f64>> {
            (0..n)
                .map(|_| Vector3::from_fn(|_, _| rng.gen_range(lo..hi)))
                .collect()
        };
        let points = uniform(3000, -2.0, 5.0);
        // queries inside and well outside the points' box
        check(&points, &uniform(2000, -10.0, 13.0));
        // a long thin cloud
        let thin: Vec<Vector3<f64>> = points
            .iter()
            .map(|p| p.component_mul(&Vector3::new(100.0, 0.01, 1.0)))
            .collect();
        check(&thin, &thin.iter().map(|p| p * 1.001).collect::<Vec<_>>());
    }

    #[test]
    fn ties_go_to_the_lowest_index_as_brute_forces_do() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // points and queries on a half-step lattice, points repeated: many equal distances
        let mut lattice = |n: usize, range: i32| -> Vec<Vector3<f64>> {
            (0..n)
                .map(|_| Vector3::from_fn(|_, _| 0.5 * rng.gen_range(-range..=range) as f64))
                .collect()
        };
        let points = lattice(800, 6);
        let ties = check(&points, &lattice(3000, 9));
        assert!(ties > 1000, "only {ties} queries with a tie");
        // flat: every point in one plane
        let flat: Vec<Vector3<f64>> = points.iter().map(|p| Vector3::new(p.x, p.y, 0.0)).collect();
        check(&flat, &lattice(1000, 8));
    }

    #[test]
    fn one_point_or_one_place() {
        let queries = [
            Vector3::new(1.0, -2.0, 3.0),
            Vector3::zeros(),
            Vector3::repeat(1e6),
        ];
        check(&[Vector3::new(0.5, 0.5, 0.5)], &queries);
        check(&[Vector3::new(0.5, 0.5, 0.5); 5], &queries);
    }
}
