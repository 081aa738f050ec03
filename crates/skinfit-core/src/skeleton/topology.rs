//! Which bone hangs from which: a minimum spanning tree over bone pairs.
//!
//! Every pair (a, b) gets its joint ([`super::joint::solve`], prior: the seam between the two
//! bones; reach: the seam's RMS radius, at most the distance between their centroids, so that
//! the joint stays within the body's cross-section where the two bones meet) and the cost
//!
//! ```text
//! c_ab = gap_ab + μ·θ_ab·diag
//! ```
//!
//! gap_ab how far the best joint comes apart (RMS over frames), θ_ab the typical angle between
//! the two bones, diag the rest bounding-box diagonal, μ = [`TURN_WEIGHT`]. A shared joint that
//! explains both motions makes the gap small; where three bones meet at one point all three
//! pairs have a small gap, and the turn prefers the two pairs related by one joint's rotation
//! (parent–child) over the pair related by two (siblings). Kruskal's algorithm takes pairs that
//! touch on the mesh first (a vertex weighted to both, or a triangle edge between vertices of
//! the two), by increasing cost, then, only to join what touching pairs cannot, the rest.
//!
//! The root is the tree's weighted median: the bone minimising Σ_b m_b·hops(root, b), m_b its
//! total weight Σᵢ w_ib (the most central bone: the torso of a character, not a hand).

use super::joint::{self, PairJoint};
use super::{breadth_first, Skeleton};
use crate::animation::Animation;
use crate::skinning::Skinning;
use nalgebra::Vector3;
use rayon::prelude::*;

/// μ: the cost of a relative turn of one radian, as a share of the diagonal of gap.
pub const TURN_WEIGHT: f64 = 0.02;

/// Finds the tree and the joints of the bones of `s` (a fit of `anim`).
pub fn find(anim: &Animation, s: &Skinning) -> Skeleton {
    find_with_balls(anim, s).0
}

/// Per bone, the ball its joint is kept in (centre, radius): for a bone b with parent q the
/// seam of the two in `s` and its reach, as [`find`] solves their joint in; for the root its
/// joint and an infinite radius.
pub fn seam_balls(anim: &Animation, s: &Skinning, skeleton: &Skeleton) -> Vec<(Vector3<f64>, f64)> {
    BoneMoments::new(anim, s).balls(skeleton)
}

/// [`find`], with the skeleton's balls as [`seam_balls`] gives them (from the same bone
/// moments).
pub(super) fn find_with_balls(
    anim: &Animation,
    s: &Skinning,
) -> (Skeleton, Vec<(Vector3<f64>, f64)>) {
    let nb = s.num_bones;
    let moments = BoneMoments::new(anim, s);
    if nb == 1 {
        let skeleton = Skeleton {
            parents: vec![None],
            joints: vec![moments.centroid(0)],
        };
        let balls = moments.balls(&skeleton);
        return (skeleton, balls);
    }
    let diag = anim.rest_diagonal();
    let touching = touching_pairs(anim, s, &moments);
    let pairs: Vec<(usize, usize)> = (0..nb)
        .flat_map(|a| (a + 1..nb).map(move |b| (a, b)))
        .collect();
    let joints: Vec<PairJoint> = pairs
        .par_iter()
        .map(|&(a, b)| {
            let (seam, reach) = moments.ball(a, b);
            joint::solve(s, a, b, &seam, reach)
        })
        .collect();
    let mut edges: Vec<(bool, f64, usize)> = pairs
        .iter()
        .zip(&joints)
        .enumerate()
        .map(|(k, (&(a, b), j))| {
            let cost = j.gap + TURN_WEIGHT * j.turn * diag;
            (!touching[a * nb + b], cost, k)
        })
        .collect();
    edges.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)).then(x.2.cmp(&y.2)));
    let mut sets = DisjointSets::new(nb);
    let mut tree: Vec<Vec<(usize, usize)>> = vec![Vec::new(); nb];
    for &(_, _, k) in &edges {
        let (a, b) = pairs[k];
        if sets.union(a, b) {
            tree[a].push((b, k));
            tree[b].push((a, k));
        }
    }
    let root = median(&tree, &moments.mass);
    let mut parents = vec![None; nb];
    let mut positions = vec![Vector3::zeros(); nb];
    positions[root] = moments.centroid(root);
    for (b, from) in breadth_first(nb, root, |a| tree[a].iter().copied()) {
        if let Some((a, e)) = from {
            parents[b] = Some(a);
            positions[b] = joints[e].position;
        }
    }
    let skeleton = Skeleton {
        parents,
        joints: positions,
    };
    let balls = moments.balls(&skeleton);
    (skeleton, balls)
}

/// The rest centroid of the whole mesh.
fn rest_centroid(anim: &Animation) -> Vector3<f64> {
    anim.rest.iter().sum::<Vector3<f64>>() / anim.rest.len() as f64
}

/// The bone minimising Σ_b m_b·hops(r, b) over the tree (lowest index on ties).
fn median(tree: &[Vec<(usize, usize)>], mass: &[f64]) -> usize {
    let nb = tree.len();
    let cost = |r: usize| {
        let mut hops = vec![usize::MAX; nb];
        for (b, from) in breadth_first(nb, r, |a| tree[a].iter().copied()) {
            hops[b] = from.map_or(0, |(a, _)| hops[a] + 1);
        }
        (0..nb).map(|b| mass[b] * hops[b] as f64).sum::<f64>()
    };
    (0..nb)
        .map(|r| (cost(r), r))
        .min_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)))
        .map_or(0, |x| x.1)
}

/// Whether bones a and b touch, at `a·B + b` (symmetric): some vertex has weight on both (their
/// seam in `moments` has mass), or a triangle edge joins a vertex whose largest weight is on a
/// to one whose largest is on b.
fn touching_pairs(anim: &Animation, s: &Skinning, moments: &BoneMoments) -> Vec<bool> {
    let nb = s.num_bones;
    let mut out = vec![false; nb * nb];
    let mut mark = |a: usize, b: usize| {
        if a != b {
            out[a * nb + b] = true;
            out[b * nb + a] = true;
        }
    };
    for a in 0..nb {
        for b in a + 1..nb {
            if moments.seams[a * nb + b].1 > 0.0 {
                mark(a, b);
            }
        }
    }
    // slots are sorted by decreasing weight: the first with weight is the largest
    let main: Vec<usize> = (0..anim.num_vertices())
        .map(|i| {
            s.weights
                .vertex(i)
                .find(|x| x.1 > 0.0)
                .map_or(usize::MAX, |x| x.0)
        })
        .collect();
    for t in &anim.triangles {
        for (x, y) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
            let (a, b) = (main[x as usize], main[y as usize]);
            if a != usize::MAX && b != usize::MAX {
                mark(a, b);
            }
        }
    }
    out
}

/// Per-bone and per-pair weight sums over the rest pose.
struct BoneMoments {
    nb: usize,
    /// m_b = Σᵢ w_ib
    mass: Vec<f64>,
    /// Σᵢ w_ib vᵢ
    first: Vec<Vector3<f64>>,
    /// (Σᵢ mᵢ vᵢ, Σᵢ mᵢ, Σᵢ mᵢ ‖vᵢ‖²), mᵢ = min(w_ia, w_ib), at a·B + b, a < b
    seams: Vec<(Vector3<f64>, f64, f64)>,
    /// The rest centroid of the whole mesh.
    mesh_centroid: Vector3<f64>,
}

impl BoneMoments {
    /// The moments of `s` over `anim`'s rest pose.
    fn new(anim: &Animation, s: &Skinning) -> Self {
        let nb = s.num_bones;
        let mut mass = vec![0.0; nb];
        let mut first = vec![Vector3::zeros(); nb];
        let mut seams = vec![(Vector3::zeros(), 0.0, 0.0); nb * nb];
        let mut slots = Vec::with_capacity(s.weights.max_influences);
        for (i, v) in anim.rest.iter().enumerate() {
            slots.clear();
            slots.extend(s.weights.vertex(i).filter(|x| x.1 > 0.0));
            for (x, &(a, wa)) in slots.iter().enumerate() {
                mass[a] += wa;
                first[a] += wa * v;
                for &(b, wb) in &slots[x + 1..] {
                    let m = wa.min(wb);
                    let seam = &mut seams[a.min(b) * nb + a.max(b)];
                    seam.0 += m * v;
                    seam.1 += m;
                    seam.2 += m * v.norm_squared();
                }
            }
        }
        Self {
            nb,
            mass,
            first,
            seams,
            mesh_centroid: rest_centroid(anim),
        }
    }

    /// Per bone of `skeleton`, its joint's ball (see [`seam_balls`]).
    fn balls(&self, skeleton: &Skeleton) -> Vec<(Vector3<f64>, f64)> {
        (0..skeleton.num_bones())
            .map(|b| match skeleton.parents[b] {
                Some(q) if b < self.nb && q < self.nb => self.ball(b, q),
                _ => (skeleton.joints[b], f64::INFINITY),
            })
            .collect()
    }

    /// The weighted rest centroid of bone b (of the whole mesh for a bone without weight).
    fn centroid(&self, b: usize) -> Vector3<f64> {
        if self.mass[b] > 0.0 {
            self.first[b] / self.mass[b]
        } else {
            self.mesh_centroid
        }
    }

    /// Where bones a < b meet at rest: Σᵢ min(w_ia, w_ib) vᵢ / Σᵢ min(w_ia, w_ib), or the
    /// midpoint of their centroids when no vertex has weight on both.
    fn seam(&self, a: usize, b: usize) -> Vector3<f64> {
        match self.seams[a * self.nb + b] {
            (sum, mass, _) if mass > 0.0 => sum / mass,
            _ => 0.5 * (self.centroid(a) + self.centroid(b)),
        }
    }

    /// The seam of bones a ≠ b and its reach: the seam's RMS radius, at most the distance of
    /// the two centroids (that distance without a seam).
    fn ball(&self, a: usize, b: usize) -> (Vector3<f64>, f64) {
        let (a, b) = (a.min(b), a.max(b));
        let apart = (self.centroid(a) - self.centroid(b)).norm();
        let reach = self.seam_radius(a, b).map_or(apart, |r| r.min(apart));
        (self.seam(a, b), reach)
    }

    /// √(Σᵢ mᵢ ‖vᵢ − s‖² / Σᵢ mᵢ), the RMS distance of the seam's vertices from its centre s
    /// (a ring round a limb: its radius); `None` when no vertex has weight on both.
    fn seam_radius(&self, a: usize, b: usize) -> Option<f64> {
        let (sum, mass, sq) = self.seams[a * self.nb + b];
        (mass > 0.0).then(|| (sq / mass - (sum / mass).norm_squared()).max(0.0).sqrt())
    }
}

/// Union–find over bones.
struct DisjointSets {
    parent: Vec<usize>,
}

impl DisjointSets {
    fn new(n: usize) -> Self {
        Self {
            parent: (0..n).collect(),
        }
    }

    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }

    /// Joins the sets of a and b; false if they were one already.
    fn union(&mut self, a: usize, b: usize) -> bool {
        let (ra, rb) = (self.find(a), self.find(b));
        if ra == rb {
            return false;
        }
        self.parent[ra.max(rb)] = ra.min(rb);
        true
    }
}
