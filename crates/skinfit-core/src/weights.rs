//! The weight update: per-vertex least squares on the simplex with at most K non-zeros.
//!
//! For fixed bones, vertex i's weights minimise ‖A w − v‖² over the 3P stacked coordinates,
//! where column b of A is aᵢᵦ = [T_bᵖ vᵢᴿ]ₚ and v = [vᵢᵖ]ₚ, subject to w ≥ 0, Σ w = 1 and at most
//! K non-zeros. Because Σ w = 1, ‖A w − v‖² = ‖(A − v 1ᵀ) w‖² = wᵀ Q w with
//!
//! ```text
//! Q_bc = G_bc − h_b − h_c + ‖v‖²,   G = AᵀA,   h = Aᵀv,
//! ```
//!
//! (Q_bb is the error of bone b alone), which keeps the problem well scaled. G never costs
//! O(P) per vertex: with r̃ = [vᵢᴿ; 1] and T̃ = [M | t] (3×4),
//! G_bc = r̃ᵀ (Σ_p T̃_bᵖᵀ T̃_cᵖ) r̃, and the 4×4 sums are computed once per update. h_b =
//! r̃ · Σ_p T̃_bᵖᵀ vᵢᵖ is O(PB) per vertex. The simplex QP is solved by a primal active-set
//! method on all B bones (exact KKT on the free set, warm-started from the current weights);
//! if more than K bones end up non-zero, the K largest are kept and the QP is solved again on
//! them.
//!
//! Optional smoothness λ Σ_{edges (i,j)} ‖wᵢ − wⱼ‖² is handled per vertex as a proximal term
//! toward the neighbours' mean weights (Jacobi: the neighbours' weights of the previous
//! update): λ dᵢ ‖wᵢ − w̄ᵢ‖², dᵢ the number of neighbours. See [`Smoothing`].

use crate::animation::Animation;
use crate::basis::Basis;
use crate::skinning::{Skinning, Weights};
use crate::CHUNK;
use nalgebra::DMatrix;
use rayon::prelude::*;

/// The reduced weight update tries, besides a vertex's current bones, the CANDIDATES·K bones
/// that fit it best alone (least Q_bb) and the [`PRICED`]·K of least price; the linear
/// method's tries all.
pub const CANDIDATES: usize = 3;
/// Bones (times K) the reduced weight update adds to its candidates by price: at the current
/// weights w (Σ w = 1) the error's gradient along bone b is, up to terms equal for every bone,
///
/// ```text
/// sᵦ = Σⱼ wⱼ G_bj(vᵢ) − h_b = ⟨T_b ṽᵢ, Σⱼ wⱼ T_j ṽᵢ − vᵢ⟩   (summed over the frames)
/// ```
///
/// (bone b's trajectory against the vertex's residual), and moving weight onto the bone of
/// least sᵦ lowers the error whenever the current weights are not optimal over all bones. So
/// the QP on the candidates can improve a vertex whenever any bone could, which the
/// best-alone bones do not promise: a vertex blended half and half fits its own bones badly
/// alone, and on data with a bone hierarchy the bones that fit it best alone may all be
/// others (tree5k from its true bones: E_RMS_r 0.44 after one update and 0.19 at convergence
/// without priced candidates, 0.0004 with them). docs/methods.md measures it.
pub const PRICED: usize = 2;
/// Rounds of the swap search (one swap a round) when a vertex's weights are cut to K bones.
pub const SWAP_ROUNDS: usize = 2;
/// Vertices per parallel work item of the per-vertex solves, within a [`CHUNK`] (whose
/// vertices' terms come from one product).
const SOLVE_CHUNK: usize = 32;

/// The ten (k, l), k ≤ l, index pairs of a symmetric 4×4 quadratic form.
const PAIRS: [(usize, usize); 10] = [
    (0, 0),
    (0, 1),
    (0, 2),
    (0, 3),
    (1, 1),
    (1, 2),
    (1, 3),
    (2, 2),
    (2, 3),
    (3, 3),
];

/// Vertex neighbourhoods (from triangle edges), compressed rows.
#[derive(Debug, Clone)]
pub struct Adjacency {
    offsets: Vec<usize>,
    list: Vec<u32>,
}

impl Adjacency {
    /// The edge neighbours of each of `n` vertices, sorted, without duplicates.
    pub fn from_triangles(n: usize, triangles: &[[u32; 3]]) -> Self {
        let mut pairs: Vec<(u32, u32)> = Vec::with_capacity(6 * triangles.len());
        for t in triangles {
            for (a, b) in [(t[0], t[1]), (t[1], t[2]), (t[2], t[0])] {
                if a != b {
                    pairs.push((a, b));
                    pairs.push((b, a));
                }
            }
        }
        pairs.sort_unstable();
        pairs.dedup();
        let mut offsets = vec![0usize; n + 1];
        for &(a, _) in &pairs {
            offsets[a as usize + 1] += 1;
        }
        for i in 0..n {
            offsets[i + 1] += offsets[i];
        }
        Self {
            offsets,
            list: pairs.into_iter().map(|(_, b)| b).collect(),
        }
    }

    /// The neighbours of vertex i.
    pub fn neighbours(&self, i: usize) -> &[u32] {
        &self.list[self.offsets[i]..self.offsets[i + 1]]
    }
}

/// Weight smoothness of one update: vertex i's problem gets λᵢ ‖w − w̄ᵢ‖² added, with
/// λᵢ = `lambda`·dᵢ and w̄ᵢ the mean of its neighbours' current weights.
#[derive(Debug, Clone, Copy)]
pub struct Smoothing<'a> {
    pub adjacency: &'a Adjacency,
    /// λ in the units of the data term (squared distance summed over frames).
    pub lambda: f64,
}

/// Solves the weights of every vertex for the bones in `s` (in place), with at most `k`
/// influences. The current weights warm-start each vertex. Deterministic, parallel.
pub fn update(anim: &Animation, s: &mut Skinning, k: usize, smooth: Option<Smoothing>) {
    let rows = row_transforms(s);
    solve_all(anim, s, k, smooth, &rows, Source::Frames(&rows), 0);
}

/// [`update`] with the swap search of [`update_reduced`]: a vertex cut to K bones may then trade
/// a kept bone for one the cut dropped. The skeleton's re-fit solves its weights this way.
pub fn update_with_swaps(anim: &Animation, s: &mut Skinning, k: usize) {
    let rows = row_transforms(s);
    solve_all(anim, s, k, None, &rows, Source::Frames(&rows), SWAP_ROUNDS);
}

/// [`update`] against the trajectories in `basis` (vᵢ ≈ U cᵢ): u_b = Σ_p T̃_bᵖᵀ vᵢᵖ becomes
/// (T_bᵀU) cᵢ, 4Br per vertex instead of 12BP, and ‖vᵢ‖² becomes ‖cᵢ‖² (the part of vᵢ outside
/// the basis adds the same constant to every choice of weights).
///
/// With `swap_rounds` > 0, a vertex whose optimum uses more than K bones is not only cut to its
/// K largest weights: a swap search then trades one kept bone for one the cut dropped, the swap
/// that lowers the vertex's error most, for up to `swap_rounds` rounds ([`crate::reduced`]
/// runs one a weight update in its final descent and [`SWAP_ROUNDS`] in its swap stage).
pub fn update_reduced(
    anim: &Animation,
    basis: &Basis,
    s: &mut Skinning,
    k: usize,
    smooth: Option<Smoothing>,
    swap_rounds: usize,
) {
    let rows = row_transforms(s);
    let proj = projection(&rows, s.num_bones, basis);
    solve_all(
        anim,
        s,
        k,
        smooth,
        &rows,
        Source::Basis { basis, proj },
        swap_rounds,
    );
}

fn solve_all(
    anim: &Animation,
    s: &mut Skinning,
    k: usize,
    smooth: Option<Smoothing>,
    rows: &[f64],
    source: Source,
    swap_rounds: usize,
) {
    let nb = s.num_bones;
    let n = anim.num_vertices();
    let candidates = match source {
        Source::Frames(_) => None,
        Source::Basis { .. } => Some(CANDIDATES * k),
    };
    let ctx = Context::new(anim, s, k, rows, candidates, smooth, swap_rounds);
    let mut out = Weights::zeros(n, k);
    out.bones
        .par_chunks_mut(CHUNK * k)
        .zip(out.values.par_chunks_mut(CHUNK * k))
        .enumerate()
        .for_each(|(chunk, (bones, values))| {
            let first = chunk * CHUNK;
            let len = bones.len() / k;
            // the vertices of a chunk solve in parallel too, SOLVE_CHUNK at a time (a mesh of
            // a few chunks would leave threads idle); each vertex's solve depends only on its
            // own terms, so the weights are the same however the chunk is split
            let mut solve = |terms: &(dyn Fn(usize, &mut Scratch) -> f64 + Sync)| {
                bones
                    .par_chunks_mut(SOLVE_CHUNK * k)
                    .zip(values.par_chunks_mut(SOLVE_CHUNK * k))
                    .enumerate()
                    .for_each(|(part, (bones, values))| {
                        let mut sc = Scratch::new(nb);
                        let slots = bones.chunks_mut(k).zip(values.chunks_mut(k));
                        for (j, (ob, ow)) in (part * SOLVE_CHUNK..).zip(slots) {
                            let vv = terms(j, &mut sc);
                            _ = ctx.solve_vertex(first + j, vv, &mut sc, None, ob, ow);
                        }
                    })
            };
            match &source {
                Source::Frames(rows) => solve(&|j, sc| ctx.linear_term(rows, first + j, &mut sc.u)),
                Source::Basis { basis, proj } => {
                    let (c, u) = chunk_terms(basis, proj, first, len);
                    solve(&|j, sc| {
                        sc.u.copy_from_slice(u.column(j).as_slice());
                        c.column(j).norm_squared()
                    })
                }
            }
        });
    s.weights = out;
}

/// What removing each bone would cost: for bone b, the rise of the squared error (against
/// `basis`) when every vertex b influences is solved again on the other bones, all bones
/// fixed,
///
/// ```text
/// cost(b) = Σ_{i : w_ib > 0} ( min_{w ∈ Δᴷ, w_b = 0} eᵢ(w) − min_{w ∈ Δᴷ} eᵢ(w) ),
/// ```
///
/// eᵢ the vertex's error and Δᴷ the K-sparse simplex (each minimum by the reduced update's
/// solve: K + 1 per vertex). What [`crate::prune`] ranks bones by.
pub fn removal_costs(anim: &Animation, basis: &Basis, s: &Skinning, k: usize) -> Vec<f64> {
    let nb = s.num_bones;
    let rows = row_transforms(s);
    let proj = projection(&rows, nb, basis);
    let ctx = Context::new(anim, s, k, &rows, Some(CANDIDATES * k), None, 0);
    let n = anim.num_vertices();
    // per chunk of vertices, the bones' costs; summed in chunk order (deterministic)
    let partial: Vec<Vec<f64>> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|chunk| {
            let first = chunk * CHUNK;
            let len = CHUNK.min(n - first);
            let (c, u) = chunk_terms(basis, &proj, first, len);
            // each vertex's rises, SOLVE_CHUNK vertices at a time in parallel, then added in
            // vertex order: the sums of one pass over the chunk
            let rises: Vec<Vec<(usize, f64)>> = (0..len.div_ceil(SOLVE_CHUNK))
                .into_par_iter()
                .map(|part| {
                    let mut sc = Scratch::new(nb);
                    let (mut ob, mut ow) = (vec![0u32; k], vec![0.0; k]);
                    let mut bones = Vec::with_capacity(k);
                    let mut rises = Vec::new();
                    for j in part * SOLVE_CHUNK..len.min((part + 1) * SOLVE_CHUNK) {
                        let i = first + j;
                        let vv = c.column(j).norm_squared();
                        bones.clear();
                        bones.extend(s.weights.vertex(i).filter(|x| x.1 > 0.0).map(|x| x.0));
                        sc.u.copy_from_slice(u.column(j).as_slice());
                        let Some(free) = ctx.solve_vertex(i, vv, &mut sc, None, &mut ob, &mut ow)
                        else {
                            continue;
                        };
                        for &b in &bones {
                            sc.u.copy_from_slice(u.column(j).as_slice());
                            if let Some(without) =
                                ctx.solve_vertex(i, vv, &mut sc, Some(b), &mut ob, &mut ow)
                            {
                                rises.push((b, (without - free).max(0.0)));
                            }
                        }
                    }
                    rises
                })
                .collect();
            let mut cost = vec![0.0; nb];
            for (b, rise) in rises.into_iter().flatten() {
                cost[b] += rise;
            }
            cost
        })
        .collect();
    let mut cost = vec![0.0; nb];
    for part in &partial {
        cost.iter_mut().zip(part).for_each(|(a, b)| *a += b);
    }
    cost
}

/// [`project_rows`] as the 4B × r matrix the chunks multiply.
fn projection(rows: &[f64], nb: usize, basis: &Basis) -> DMatrix<f64> {
    DMatrix::from_row_slice(4 * nb, basis.rank, &project_rows(rows, nb, basis))
}

/// The coordinates C (r × `len`) of vertices `first..first + len` in `basis` and their
/// u columns U = `proj`·C at once, a GEMM (4B × r)·(r × len).
fn chunk_terms(
    basis: &Basis,
    proj: &DMatrix<f64>,
    first: usize,
    len: usize,
) -> (DMatrix<f64>, DMatrix<f64>) {
    let r = basis.rank;
    let c = DMatrix::from_column_slice(r, len, &basis.coef[first * r..(first + len) * r]);
    let u = proj * &c;
    (c, u)
}

/// P_b = T_bᵀ U (4 × r) for every bone, from [`row_transforms`]' layout: row 4b + k of the
/// 4B × r row-major result is Σ_p Σ_d (T̃_bᵖ)_dk U_(3p+d)·.
pub(crate) fn project_rows(rows: &[f64], nb: usize, basis: &Basis) -> Vec<f64> {
    let r = basis.rank;
    let w = 4 * nb;
    let mut out = vec![0.0; w * r];
    out.par_chunks_mut(4 * r).enumerate().for_each(|(b, pb)| {
        for p in 0..rows.len() / (3 * w) {
            let u = basis.frame_rows(p);
            for d in 0..3 {
                let t = &rows[p * 3 * w + d * w + 4 * b..p * 3 * w + d * w + 4 * b + 4];
                let ud = &u[d * r..(d + 1) * r];
                for (k, tk) in t.iter().enumerate() {
                    for (o, x) in pb[k * r..(k + 1) * r].iter_mut().zip(ud) {
                        *o += tk * x;
                    }
                }
            }
        }
    });
    out
}

/// Frame p's transforms as three rows of 4B numbers: entry 4b + k of row d is (T̃_bᵖ)_dk, so
/// Σ_p T̃_bᵖᵀ v for all b is three contiguous multiply-adds per frame. Frame-major.
pub(crate) fn row_transforms(s: &Skinning) -> Vec<f64> {
    let nb = s.num_bones;
    let mut out = vec![0.0; 12 * nb * s.num_frames()];
    for (p, frame) in out.chunks_mut(12 * nb).enumerate() {
        for (b, t) in s.frame_transforms(p).iter().enumerate() {
            for d in 0..3 {
                let row = &mut frame[d * 4 * nb + 4 * b..d * 4 * nb + 4 * b + 4];
                row[0] = t.m[(d, 0)];
                row[1] = t.m[(d, 1)];
                row[2] = t.m[(d, 2)];
                row[3] = t.t[d];
            }
        }
    }
    out
}

/// M_bc = Σ_p T̃_bᵖᵀ T̃_cᵖ (4×4, (M)_kl = Σ_p col_k(T̃_bᵖ)·col_l(T̃_cᵖ)), folded so that
/// r̃ᵀ M_bc r̃ = Σ_{(k,l) ∈ PAIRS} coef[k,l] r̃_k r̃_l. Row-major over (b, c); O(B²P). `rows`
/// is [`row_transforms`]' layout: (T̃_bᵖ)_dk at `rows[p·12B + d·4B + 4b + k]`.
pub(crate) fn pair_moments(rows: &[f64], nb: usize, p_count: usize) -> Vec<[f64; 10]> {
    let at = |p: usize, b: usize, d: usize, k: usize| rows[p * 12 * nb + d * 4 * nb + 4 * b + k];
    // M_cb = M_bcᵀ, so the fold of (c, b) is the fold of (b, c), bit for bit (the same
    // products, commuted, summed in the same order): only c ≥ b is computed
    let per_bone: Vec<Vec<[f64; 10]>> = (0..nb)
        .into_par_iter()
        .map(|b| {
            (b..nb)
                .map(|c| {
                    let mut m = [[0.0f64; 4]; 4];
                    for p in 0..p_count {
                        for (k, mk) in m.iter_mut().enumerate() {
                            for (l, mkl) in mk.iter_mut().enumerate() {
                                *mkl += at(p, b, 0, k) * at(p, c, 0, l)
                                    + at(p, b, 1, k) * at(p, c, 1, l)
                                    + at(p, b, 2, k) * at(p, c, 2, l);
                            }
                        }
                    }
                    let mut out = [0.0; 10];
                    for (o, &(k, l)) in out.iter_mut().zip(PAIRS.iter()) {
                        *o = if k == l { m[k][k] } else { m[k][l] + m[l][k] };
                    }
                    out
                })
                .collect()
        })
        .collect();
    (0..nb * nb)
        .map(|j| {
            let (b, c) = (j / nb, j % nb);
            if c >= b {
                per_bone[b][c - b]
            } else {
                per_bone[c][b - c]
            }
        })
        .collect()
}

/// Where each vertex's u_b = Σ_p T̃_bᵖᵀ vᵢᵖ and ‖vᵢ‖² come from.
enum Source<'a> {
    /// The frames: O(PB) per vertex; [`row_transforms`]' layout.
    Frames(&'a [f64]),
    /// A trajectory basis: u = P cᵢ with P = [`project_rows`] (4B × r), ‖vᵢ‖² ≈ ‖cᵢ‖².
    Basis {
        basis: &'a Basis,
        proj: DMatrix<f64>,
    },
}

/// r̃ᵀ M r̃ for a folded 4×4 form (see [`pair_moments`]) and r̃ = [x; 1].
pub(crate) fn quad_form(c: &[f64; 10], rt: &[f64; 4]) -> f64 {
    c.iter()
        .zip(PAIRS.iter())
        .map(|(m, &(k, l))| m * rt[k] * rt[l])
        .sum()
}

/// Everything the per-vertex solves share.
struct Context<'a> {
    anim: &'a Animation,
    nb: usize,
    k: usize,
    /// `Some(m)`: each vertex's QP runs on its current bones, the m bones of least
    /// single-bone error (Q_bb) and the [`PRICED`]·K of least price only; `None`: on all bones.
    candidates: Option<usize>,
    coef: Vec<[f64; 10]>,
    old: &'a Weights,
    smooth: Option<Smoothing<'a>>,
    /// Rounds of the swap search a vertex cut to K bones goes on to (0: none).
    swap_rounds: usize,
}

impl<'a> Context<'a> {
    /// The solves' shared terms for the bones of `s` (`rows` its [`row_transforms`]), its
    /// weights the old ones.
    fn new(
        anim: &'a Animation,
        s: &'a Skinning,
        k: usize,
        rows: &[f64],
        candidates: Option<usize>,
        smooth: Option<Smoothing<'a>>,
        swap_rounds: usize,
    ) -> Self {
        Self {
            anim,
            nb: s.num_bones,
            k,
            candidates,
            coef: pair_moments(rows, s.num_bones, s.num_frames()),
            old: &s.weights,
            smooth,
            swap_rounds,
        }
    }
}

/// Per-thread buffers of the vertex solves (no allocation per vertex).
struct Scratch {
    /// u_b = Σ_p T̃_bᵖᵀ vᵢᵖ, at 4b..4b+4
    u: Vec<f64>,
    /// h_b = u_b · r̃
    h: Vec<f64>,
    diag: Vec<f64>,
    /// Linear term c of the QP (the smoothness pull λ w̄).
    c: Vec<f64>,
    /// The bones the QP may use, and a buffer to rank them.
    cand: Vec<usize>,
    order: Vec<usize>,
    /// Each bone's price sᵦ at the current weights (see [`PRICED`]).
    price: Vec<f64>,
    /// The G_bj the prices read, kept for the QP's columns of the current bones: row s (B
    /// long) is G_·j for j the s-th current bone, and `row_of[j]` = s (`usize::MAX` for a bone
    /// with no row; `rows_for` lists the bones that have one).
    gram: Vec<f64>,
    row_of: Vec<usize>,
    rows_for: Vec<usize>,
    /// Which bones are candidates already (to merge the candidate lists without sorting).
    marked: Vec<bool>,
    /// The vertex whose columns of Q the solver holds over all bones, if any: they are read
    /// over all bones when every bone is a candidate, and a further solve of the same vertex
    /// (removal_costs' K + 1) reads them again instead of computing them.
    columns_of: Option<usize>,
    keep: Vec<usize>,
    /// Bones the truncation to K dropped (the swap search's pool).
    pool: Vec<usize>,
    pairs: Vec<(usize, f64)>,
    qp: SimplexQp,
}

impl Scratch {
    fn new(nb: usize) -> Self {
        Self {
            u: vec![0.0; 4 * nb],
            h: vec![0.0; nb],
            diag: vec![0.0; nb],
            c: vec![0.0; nb],
            cand: Vec::with_capacity(nb),
            order: Vec::with_capacity(nb),
            price: vec![0.0; nb],
            gram: Vec::new(),
            row_of: vec![usize::MAX; nb],
            rows_for: Vec::with_capacity(nb),
            marked: vec![false; nb],
            columns_of: None,
            keep: Vec::with_capacity(nb),
            pool: Vec::with_capacity(nb),
            pairs: Vec::with_capacity(nb),
            qp: SimplexQp::new(nb),
        }
    }
}

impl Context<'_> {
    /// Writes u_b = Σ_p T̃_bᵖᵀ vᵢᵖ (at 4b..4b+4) into `u` and returns ‖vᵢ‖², over the frames:
    /// the O(PB) part, with `rows` as [`row_transforms`].
    fn linear_term(&self, rows: &[f64], i: usize, u: &mut [f64]) -> f64 {
        let anim = self.anim;
        let n = anim.num_vertices();
        let w = 4 * self.nb;
        u.iter_mut().for_each(|u| *u = 0.0);
        let mut vv = 0.0;
        for p in 0..anim.num_frames() {
            let v = anim.frames[p * n + i];
            let (x, y, z) = (v[0] as f64, v[1] as f64, v[2] as f64);
            vv += x * x + y * y + z * z;
            let rows = &rows[p * 3 * w..(p + 1) * 3 * w];
            let (r0, rest) = rows.split_at(w);
            let (r1, r2) = rest.split_at(w);
            for (((u, a), b), c) in u.iter_mut().zip(r0).zip(r1).zip(r2) {
                *u += a * x + b * y + c * z;
            }
        }
        vv
    }

    /// Vertex i's weights into its K slots, from `sc.u` (u_b at 4b..4b+4) and vv = ‖vᵢ‖², on
    /// every bone but `banned`; returns their value wᵀQw − 2cᵀw (without smoothing: the
    /// vertex's squared error against its coordinates), unless the swap search ran.
    fn solve_vertex(
        &self,
        i: usize,
        vv: f64,
        sc: &mut Scratch,
        banned: Option<usize>,
        out_b: &mut [u32],
        out_w: &mut [f64],
    ) -> Option<f64> {
        let nb = self.nb;
        let r = self.anim.rest[i];
        let rt = [r.x, r.y, r.z, 1.0];
        let mut rr = [0.0; 10];
        for (o, &(k, l)) in rr.iter_mut().zip(PAIRS.iter()) {
            *o = rt[k] * rt[l];
        }
        let quad = |c: &[f64; 10]| -> f64 { c.iter().zip(&rr).map(|(a, b)| a * b).sum() };
        for (h, u) in sc.h.iter_mut().zip(sc.u.chunks_exact(4)) {
            *h = u[0] * rt[0] + u[1] * rt[1] + u[2] * rt[2] + u[3];
        }
        // smoothness: λᵢ and c = λᵢ w̄ᵢ
        sc.c.iter_mut().for_each(|c| *c = 0.0);
        let mut lambda = 0.0;
        if let Some(sm) = &self.smooth {
            let nbrs = sm.adjacency.neighbours(i);
            if !nbrs.is_empty() && sm.lambda > 0.0 {
                lambda = sm.lambda * nbrs.len() as f64;
                let share = sm.lambda; // λᵢ / dᵢ per neighbour weight
                for &j in nbrs {
                    for (b, w) in self.old.vertex(j as usize) {
                        sc.c[b] += share * w;
                    }
                }
            }
        }
        // Q_bb = G_bb − 2 h_b + ‖v‖² (+ λᵢ)
        let mut gscale = vv;
        for b in 0..nb {
            let g = quad(&self.coef[b * nb + b]);
            gscale += g / nb as f64;
            sc.diag[b] = g - 2.0 * sc.h[b] + vv + lambda;
        }
        // the Gram subtraction loses ~1e-16·G; the ridge stays above that noise
        let floor = 1e-13 * gscale + 1e-250;
        sc.pairs.clear();
        sc.pairs.extend(
            self.old
                .vertex(i)
                .filter(|&(b, w)| w > 0.0 && Some(b) != banned),
        );
        // candidates: all bones, or the current ones and the `m` of least error alone
        let shortlist = self.candidates.filter(|&m| m + self.k < nb);
        let every_bone = shortlist.is_none();
        sc.cand.clear();
        match shortlist {
            Some(m) => {
                sc.order.clear();
                sc.order.extend(0..nb);
                let diag = &sc.diag;
                sc.order.select_nth_unstable_by(m - 1, |&a, &b| {
                    diag[a].total_cmp(&diag[b]).then(a.cmp(&b))
                });
                sc.cand.extend_from_slice(&sc.order[..m]);
                sc.cand.iter().for_each(|&b| sc.marked[b] = true);
                // and the PRICED·K bones of least price sᵦ (see PRICED) at the current weights
                let sum: f64 = sc.pairs.iter().map(|p| p.1).sum();
                if sum > 0.0 {
                    // G_bj for the current bones j: the QP's first columns are these
                    sc.gram.resize(sc.pairs.len() * nb, 0.0);
                    for (row, &(j, _)) in sc.pairs.iter().enumerate() {
                        sc.row_of[j] = row;
                        sc.rows_for.push(j);
                    }
                    let gram = &mut sc.gram;
                    for (b, price) in sc.price.iter_mut().enumerate() {
                        let blend: f64 = sc
                            .pairs
                            .iter()
                            .enumerate()
                            .map(|(row, &(j, w))| {
                                let g = quad(&self.coef[b * nb + j]);
                                gram[row * nb + b] = g;
                                w * g
                            })
                            .sum();
                        *price = blend / sum - sc.h[b];
                    }
                    let q = (PRICED * self.k).min(nb);
                    sc.order.clear();
                    sc.order.extend(0..nb);
                    let price = &sc.price;
                    sc.order.select_nth_unstable_by(q - 1, |&a, &b| {
                        price[a].total_cmp(&price[b]).then(a.cmp(&b))
                    });
                    sc.order[..q].iter().for_each(|&b| sc.marked[b] = true);
                }
                sc.pairs.iter().for_each(|p| sc.marked[p.0] = true);
                // the union in increasing order (what sorting and deduplicating would give)
                sc.cand.clear();
                for (b, marked) in sc.marked.iter_mut().enumerate() {
                    if std::mem::take(marked) {
                        sc.cand.push(b);
                    }
                }
            }
            None => sc.cand.extend(0..nb),
        }
        if let Some(b) = banned {
            sc.cand.retain(|&c| c != b);
        }
        let (coef, h, cand) = (&self.coef, &sc.h, &sc.cand);
        let (gram, row_of) = (&sc.gram, &sc.row_of);
        let mut column = |c: usize, out: &mut [f64]| {
            // coef is symmetric in (b, c), bit for bit: row c is column c, and a current
            // bone's G_·c was read for the prices; only the candidates are read
            match row_of[c] {
                // every bone when every bone may be a candidate (a banned one too), so that
                // the column serves the vertex's other solves
                usize::MAX if every_bone => {
                    for (j, out) in out.iter_mut().enumerate() {
                        *out = quad(&coef[c * nb + j]) - h[j] - h[c] + vv;
                    }
                }
                usize::MAX => {
                    for &j in cand {
                        out[j] = quad(&coef[c * nb + j]) - h[j] - h[c] + vv;
                    }
                }
                row => {
                    let g = &gram[row * nb..(row + 1) * nb];
                    for &j in cand {
                        out[j] = g[j] - h[j] - h[c] + vv;
                    }
                }
            }
            out[c] += lambda;
        };
        // the same vertex's Q as the last solve's, with every column read whole: kept
        if !every_bone || sc.columns_of != Some(i) {
            sc.qp.reset();
        }
        sc.columns_of = every_bone.then_some(i);
        sc.qp
            .solve(&sc.diag, &sc.c, &mut column, floor, cand, &sc.pairs);
        sc.pairs.clear();
        sc.pairs.extend(sc.qp.support());
        if sc.pairs.len() > self.k {
            sc.pairs.sort_by(crate::skinning::canonical_order);
            sc.pool.clear();
            sc.pool.extend(sc.pairs[self.k..].iter().map(|&(b, _)| b));
            sc.pairs.truncate(self.k);
            sc.keep.clear();
            sc.keep.extend(sc.pairs.iter().map(|&(b, _)| b));
            sc.qp
                .solve(&sc.diag, &sc.c, &mut column, floor, &sc.keep, &sc.pairs);
            sc.pairs.clear();
            sc.pairs.extend(sc.qp.support());
            if self.swap_rounds > 0 {
                let search = (&mut sc.keep[..], &mut sc.pool[..], self.swap_rounds);
                sc.qp
                    .swap_search(&sc.diag, &sc.c, &mut column, floor, search, &mut sc.pairs);
            }
        }
        // the swap search leaves the solver on its last trial, whose value is not the result's
        let value = (self.swap_rounds == 0).then(|| sc.qp.value(&sc.c));
        write_slots(&mut sc.pairs, out_b, out_w);
        for b in sc.rows_for.drain(..) {
            sc.row_of[b] = usize::MAX;
        }
        value
    }
}

/// Writes (bone, weight) pairs into K slots the way [`Weights::set_vertex`] does: decreasing
/// weight (ties by bone), padded with (0, 0).
fn write_slots(pairs: &mut [(usize, f64)], out_b: &mut [u32], out_w: &mut [f64]) {
    pairs.sort_by(crate::skinning::canonical_order);
    for (s, (ob, ow)) in out_b.iter_mut().zip(out_w.iter_mut()).enumerate() {
        let (b, w) = pairs.get(s).copied().unwrap_or((0, 0.0));
        *ob = b as u32;
        *ow = w;
    }
}

/// A primal active-set solver for
///
/// ```text
/// min wᵀ Q w − 2 cᵀ w   subject to   w ≥ 0,  Σ w = 1,  w_j = 0 for j not allowed
/// ```
///
/// with Q symmetric positive semi-definite, read column by column on demand. On the free set
/// F the equality-constrained optimum solves (Q_FF + ρI) z = c_F + α 1 with α fixed by Σ z = 1,
/// i.e. z = x + α y, Q x = c, Q y = 1, α = (1 − Σx)/Σy (Cholesky, ρ a tiny ridge). A bone j ∉ F
/// enters when its multiplier (Q w − c)_j − α is negative; a step that would make some z_f
/// negative stops at the boundary and drops f.
pub struct SimplexQp {
    nb: usize,
    cols: Vec<f64>,
    have: Vec<bool>,
    w: Vec<f64>,
    free: Vec<usize>,
    in_free: Vec<bool>,
    banned: Vec<bool>,
    chol: Vec<f64>,
    /// Rows of `chol` valid for the current F (a prefix), and the ρ they were factored with.
    factored: usize,
    rho: f64,
    inv: Vec<f64>,
    x: Vec<f64>,
    y: Vec<f64>,
    /// A trial support of [`Self::swap_search`].
    trial: Vec<usize>,
}

impl SimplexQp {
    /// A solver for problems over `nb` variables.
    pub fn new(nb: usize) -> Self {
        Self {
            nb,
            cols: vec![0.0; nb * nb],
            have: vec![false; nb],
            w: vec![0.0; nb],
            free: Vec::with_capacity(nb),
            in_free: vec![false; nb],
            banned: vec![false; nb],
            chol: vec![0.0; nb * nb],
            factored: 0,
            rho: 0.0,
            inv: vec![0.0; nb],
            x: vec![0.0; nb],
            y: vec![0.0; nb],
            trial: Vec::with_capacity(nb),
        }
    }

    /// Forgets the cached columns of Q (call before a new Q).
    pub fn reset(&mut self) {
        self.have.iter_mut().for_each(|h| *h = false);
    }

    /// The non-zero (variable, value) pairs of the last solution.
    pub fn support(&self) -> impl Iterator<Item = (usize, f64)> + '_ {
        self.free
            .iter()
            .map(|&j| (j, self.w[j]))
            .filter(|&(_, w)| w > 0.0)
    }

    /// Solves the QP. `diag` is the diagonal of Q, `column(j, out)` writes column j of Q,
    /// `ridge` is a floor for ρ, `allowed` lists the variables that may be non-zero and
    /// `start` is a warm start (pairs with positive value are used, renormalised; empty: the
    /// best single variable).
    pub fn solve(
        &mut self,
        diag: &[f64],
        c: &[f64],
        column: &mut dyn FnMut(usize, &mut [f64]),
        ridge: f64,
        allowed: &[usize],
        start: &[(usize, f64)],
    ) {
        let nb = self.nb;
        self.clear_free();
        self.banned.iter_mut().for_each(|b| *b = false);
        // warm start, restricted to `allowed` (caller guarantees indices < nb)
        let total: f64 = start
            .iter()
            .filter(|&&(j, w)| w > 0.0 && allowed.contains(&j))
            .map(|&(_, w)| w)
            .sum();
        if total > 0.0 {
            for &(j, w) in start {
                if w > 0.0 && allowed.contains(&j) && !self.in_free[j] {
                    self.free.push(j);
                    self.in_free[j] = true;
                    self.w[j] = w / total;
                }
            }
        } else {
            self.start_single(diag, c, allowed);
        }
        let mut last_added = usize::MAX;
        for _ in 0..(4 * nb + 20) {
            self.read_free_columns(column);
            let alpha = self.equality_optimum(c, ridge);
            let f = self.free.len();
            if (0..f).all(|a| self.x[a] > 0.0) {
                for a in 0..f {
                    self.w[self.free[a]] = self.x[a];
                }
                // pricing: g_j = (Q w − c)_j must be ≥ α for every j outside F
                let mut scale = ridge;
                for &j in &self.free {
                    scale = scale.max(diag[j].abs());
                }
                let tol = 1e-11 * scale;
                let mut best = (usize::MAX, -tol);
                for &j in allowed {
                    if self.in_free[j] || self.banned[j] {
                        continue;
                    }
                    let g: f64 = self
                        .free
                        .iter()
                        .map(|&f| self.cols[f * nb + j] * self.w[f])
                        .sum::<f64>()
                        - c[j];
                    if g - alpha < best.1 {
                        best = (j, g - alpha);
                    }
                }
                if best.0 == usize::MAX {
                    break;
                }
                self.free.push(best.0);
                self.in_free[best.0] = true;
                last_added = best.0;
            } else {
                // step from w toward z until the first variable reaches 0
                let mut t = 1.0f64;
                let mut block = 0;
                for a in 0..f {
                    let (wj, zj) = (self.w[self.free[a]], self.x[a]);
                    if zj <= 0.0 {
                        let ta = if wj > 0.0 { wj / (wj - zj) } else { 0.0 };
                        if ta < t {
                            t = ta;
                            block = a;
                        }
                    }
                }
                let bj = self.free[block];
                if t <= 0.0 && bj == last_added {
                    // a degenerate entry: it cannot move; stop offering it until w changes
                    self.banned[bj] = true;
                } else if t > 0.0 {
                    self.banned.iter_mut().for_each(|b| *b = false);
                }
                for a in 0..f {
                    let j = self.free[a];
                    self.w[j] += t * (self.x[a] - self.w[j]);
                }
                self.w[bj] = 0.0;
                last_added = usize::MAX;
                let (w, in_free) = (&mut self.w, &mut self.in_free);
                self.free.retain(|&j| {
                    let keep = w[j] > 0.0;
                    if !keep {
                        w[j] = 0.0;
                        in_free[j] = false;
                    }
                    keep
                });
                self.factored = 0;
                if self.free.is_empty() {
                    self.start_single(diag, c, allowed);
                }
            }
        }
        // exact feasibility: Σ w = 1 on the support
        let sum: f64 = self.free.iter().map(|&j| self.w[j].max(0.0)).sum();
        for &j in &self.free {
            self.w[j] = if sum > 0.0 {
                self.w[j].max(0.0) / sum
            } else {
                1.0 / self.free.len() as f64
            };
        }
    }

    /// The swap search after a [`Self::solve`] on `keep` (the K bones a cut kept; `pool` the
    /// bones it dropped) whose support is in `pairs`: each of up to `rounds` rounds
    /// makes the one trade of a kept bone for a dropped one that lowers the value most (by
    /// more than 1e-9 of it), a trial valued by [`Self::equality_value`] (its optimum under
    /// Σ w = 1 alone, counted only when all its weights are positive), solves again on the
    /// new `keep` and puts that support in `pairs`. Leaves the solver needing a
    /// [`Self::solve`] before [`Self::support`] is read again.
    pub fn swap_search(
        &mut self,
        diag: &[f64],
        c: &[f64],
        column: &mut dyn FnMut(usize, &mut [f64]),
        ridge: f64,
        (keep, pool, rounds): (&mut [usize], &mut [usize], usize),
        pairs: &mut Vec<(usize, f64)>,
    ) {
        let mut trial = std::mem::take(&mut self.trial);
        let mut value = self.value(c);
        for _ in 0..rounds {
            let mut best = None;
            let mut lowest = value - 1e-9 * value.abs();
            for a in 0..keep.len() {
                for (d, &dropped) in pool.iter().enumerate() {
                    trial.clear();
                    trial.extend_from_slice(keep);
                    trial[a] = dropped;
                    let v = self.equality_value(c, column, ridge, &trial);
                    if let Some(v) = v.filter(|&v| v < lowest) {
                        best = Some((a, d));
                        lowest = v;
                    }
                }
            }
            let Some((a, d)) = best else { break };
            std::mem::swap(&mut keep[a], &mut pool[d]);
            value = lowest;
            self.solve(diag, c, column, ridge, keep, &[]);
            pairs.clear();
            pairs.extend(self.support());
        }
        self.trial = trial;
    }

    /// wᵀ Q w − 2 cᵀ w at the last solution (Q from the columns it read).
    pub fn value(&self, c: &[f64]) -> f64 {
        let nb = self.nb;
        let mut v = 0.0;
        for &a in &self.free {
            let qa: f64 = self
                .free
                .iter()
                .map(|&b| self.cols[a * nb + b] * self.w[b])
                .sum();
            v += self.w[a] * (qa - 2.0 * c[a]);
        }
        v
    }

    /// The value wᵀ Q w − 2 cᵀ w of the optimum on exactly the variables `set` under Σ w = 1
    /// alone, when every wⱼ there is positive (then it is the QP's optimum on `set`); None
    /// otherwise. With (Q + ρI) w = c + α1 and Σ w = 1 the value is α − cᵀw − ρ‖w‖². Leaves the
    /// solver needing a [`Self::solve`] before [`Self::support`] is read again.
    pub fn equality_value(
        &mut self,
        c: &[f64],
        column: &mut dyn FnMut(usize, &mut [f64]),
        ridge: f64,
        set: &[usize],
    ) -> Option<f64> {
        self.clear_free();
        self.free.extend_from_slice(set);
        self.read_free_columns(column);
        let alpha = self.equality_optimum(c, ridge);
        let x = &self.x[..set.len()];
        if x.iter().any(|&z| z <= 0.0) {
            return None;
        }
        let cx: f64 = set.iter().zip(x).map(|(&j, z)| c[j] * z).sum();
        let xx: f64 = x.iter().map(|z| z * z).sum();
        Some(alpha - cx - self.rho * xx)
    }

    /// Reads the columns Q_·j of F not read yet.
    fn read_free_columns(&mut self, column: &mut dyn FnMut(usize, &mut [f64])) {
        let nb = self.nb;
        for &j in &self.free {
            if !self.have[j] {
                column(j, &mut self.cols[j * nb..(j + 1) * nb]);
                self.have[j] = true;
            }
        }
    }

    /// F = ∅, w = 0 (and no rows of `chol` valid).
    fn clear_free(&mut self) {
        for &j in &self.free {
            self.w[j] = 0.0;
            self.in_free[j] = false;
        }
        self.free.clear();
        self.factored = 0;
    }

    /// F = {the allowed j minimising Q_jj − 2 c_j}, w = e_j.
    fn start_single(&mut self, diag: &[f64], c: &[f64], allowed: &[usize]) {
        let j = allowed
            .iter()
            .copied()
            .min_by(|&a, &b| (diag[a] - 2.0 * c[a]).total_cmp(&(diag[b] - 2.0 * c[b])))
            .unwrap_or(0);
        self.free.push(j);
        self.in_free[j] = true;
        self.w[j] = 1.0;
    }

    /// The optimum on F with Σ z = 1, into `x[..|F|]`; returns α.
    fn equality_optimum(&mut self, c: &[f64], ridge: f64) -> f64 {
        let nb = self.nb;
        let f = self.free.len();
        let mut maxd = 0.0f64;
        for &j in &self.free {
            maxd = maxd.max(self.cols[j * nb + j].abs());
        }
        let mut rho = ridge.max(1e-12 * maxd);
        while !self.factor(rho) {
            rho = (rho * 100.0).max(1e-300);
        }
        // y = (Q+ρI)⁻¹ 1, x = (Q+ρI)⁻¹ c_F (x = 0 when c_F = 0: no smoothing)
        let (l, inv) = (&self.chol[..], &self.inv[..f]);
        self.y[..f].fill(1.0);
        chol_solve(l, nb, inv, &mut self.y[..f]);
        let mut any = false;
        for a in 0..f {
            self.x[a] = c[self.free[a]];
            any |= self.x[a] != 0.0;
        }
        if any {
            chol_solve(l, nb, inv, &mut self.x[..f]);
        }
        let sx: f64 = self.x[..f].iter().sum();
        let sy: f64 = self.y[..f].iter().sum();
        let alpha = (1.0 - sx) / sy;
        for a in 0..f {
            self.x[a] += alpha * self.y[a];
        }
        alpha
    }

    /// L Lᵀ = Q_FF + ρ I: the lower triangle of `chol` (row-major, row stride B) and 1/L_aa in
    /// `inv`; false when a pivot is not positive. Rows already factored with the same ρ are
    /// kept (a variable entering F appends one row: O(|F|²), not O(|F|³)).
    fn factor(&mut self, rho: f64) -> bool {
        let nb = self.nb;
        let f = self.free.len();
        let first = if self.rho == rho { self.factored } else { 0 };
        self.factored = 0;
        self.rho = rho;
        for a in first..f {
            for b in 0..=a {
                let (ra, rb) = (
                    &self.chol[a * nb..a * nb + b],
                    &self.chol[b * nb..b * nb + b],
                );
                let dot: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
                let s = self.cols[self.free[b] * nb + self.free[a]] - dot;
                if a == b {
                    let s = s + rho;
                    if s.is_nan() || s <= 0.0 {
                        return false;
                    }
                    self.chol[a * nb + a] = s.sqrt();
                    self.inv[a] = 1.0 / self.chol[a * nb + a];
                } else {
                    self.chol[a * nb + b] = s * self.inv[b];
                }
            }
        }
        self.factored = f;
        true
    }
}

/// Solves L Lᵀ z = v in place: L lower triangular, row-major with row stride `stride`,
/// `inv` = 1/diag(L).
fn chol_solve(l: &[f64], stride: usize, inv: &[f64], v: &mut [f64]) {
    let n = v.len();
    for a in 0..n {
        let dot: f64 = l[a * stride..a * stride + a]
            .iter()
            .zip(&v[..a])
            .map(|(l, x)| l * x)
            .sum();
        v[a] = (v[a] - dot) * inv[a];
    }
    for a in (0..n).rev() {
        let mut s = v[a];
        for k in a + 1..n {
            s -= l[k * stride + a] * v[k];
        }
        v[a] = s * inv[a];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn priced_candidates_reach_a_blend_that_no_bone_fits_alone() {
        // every vertex is half bone 0 (turning +θ about z) and half bone 1 (−θ): that blend
        // shrinks the xy-plane by cos θ, which 16 other bones turning by a few degrees fit far
        // better alone than bones 0 and 1 do. The best-alone candidates (3K = 12) are then all
        // such decoys; the priced ones bring bones 0 and 1 back, and the update is exact.
        use crate::animation::Animation;
        use crate::transform::BoneTransform;
        use nalgebra::{Rotation3, Vector3};
        let (n, p, nb, k) = (200, 12, 18, 4);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let rest: Vec<Vector3<f64>> = (0..n)
            .map(|_| Vector3::from_fn(|_, _| rng.gen_range(-1.0..1.0)))
            .collect();
        let turn = |angle: f64| {
            BoneTransform::new(
                *Rotation3::from_axis_angle(&Vector3::z_axis(), angle).matrix(),
                Vector3::zeros(),
            )
        };
        let decoys: Vec<f64> = (0..nb - 2).map(|_| rng.gen_range(-0.05..0.05)).collect();
        let mut transforms = Vec::new();
        for f in 0..p {
            let theta = 0.6 * (f + 1) as f64 / p as f64;
            transforms.push(turn(theta));
            transforms.push(turn(-theta));
            transforms.extend(decoys.iter().map(|&d| turn(d * theta)));
        }
        let mut truth = Skinning {
            num_bones: nb,
            transforms,
            weights: Weights::zeros(n, k),
        };
        for i in 0..n {
            truth.weights.set_vertex(i, &[(0, 0.5), (1, 0.5)]);
        }
        let frames = truth.deform_all(&rest);
        let anim =
            Animation::new(rest, frames, Animation::single_clip("t", p, 30.0), vec![]).unwrap();
        let basis = Basis::new(&anim, 1e-9, 0);
        // start: every vertex on decoy bone 2
        let mut s = Skinning {
            weights: Weights::one_hot(&vec![2; n], k),
            ..truth.clone()
        };
        for _ in 0..3 {
            update_reduced(&anim, &basis, &mut s, k, None, 0);
        }
        let rms = (crate::record::squared_error(&anim, &s) / (3 * n * p) as f64).sqrt();
        assert!(rms < 1e-5, "rms {rms}");
        for i in 0..n {
            let on_true: f64 = s.weights.vertex(i).filter(|x| x.0 < 2).map(|x| x.1).sum();
            assert!((on_true - 1.0).abs() < 1e-4, "vertex {i}: {on_true}");
        }
    }

    /// Q = DᵀD for a random m×nb D, plus c.
    fn random_problem(rng: &mut ChaCha8Rng, nb: usize, m: usize) -> (Vec<f64>, Vec<f64>) {
        let d: Vec<f64> = (0..m * nb).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let mut q = vec![0.0; nb * nb];
        for a in 0..nb {
            for b in 0..nb {
                q[a * nb + b] = (0..m).map(|r| d[r * nb + a] * d[r * nb + b]).sum();
            }
        }
        let c = (0..nb).map(|_| rng.gen_range(-0.5..0.5)).collect();
        (q, c)
    }

    fn objective(q: &[f64], c: &[f64], w: &[f64]) -> f64 {
        let nb = c.len();
        let mut s = 0.0;
        for a in 0..nb {
            for b in 0..nb {
                s += w[a] * q[a * nb + b] * w[b];
            }
            s -= 2.0 * c[a] * w[a];
        }
        s
    }

    /// Brute force: every support S (with the allowed ones), the KKT point on S if feasible,
    /// keeping the best; exact for a strictly convex objective.
    fn brute_force(q: &[f64], c: &[f64], allowed: &[usize]) -> f64 {
        let nb = c.len();
        let mut best = f64::INFINITY;
        for mask in 1u32..(1 << allowed.len()) {
            let s: Vec<usize> = (0..allowed.len())
                .filter(|&a| mask & (1 << a) != 0)
                .map(|a| allowed[a])
                .collect();
            let f = s.len();
            // [Q_SS 1; 1ᵀ 0] [z; −α] = [c_S; 1]
            let mut m = nalgebra::DMatrix::zeros(f + 1, f + 1);
            let mut rhs = nalgebra::DVector::zeros(f + 1);
            for a in 0..f {
                for b in 0..f {
                    m[(a, b)] = q[s[a] * nb + s[b]];
                }
                m[(a, f)] = 1.0;
                m[(f, a)] = 1.0;
                rhs[a] = c[s[a]];
            }
            rhs[f] = 1.0;
            if let Some(z) = m.lu().solve(&rhs) {
                if (0..f).all(|a| z[a] >= -1e-12) {
                    let mut w = vec![0.0; nb];
                    for a in 0..f {
                        w[s[a]] = z[a].max(0.0);
                    }
                    best = best.min(objective(q, c, &w));
                }
            }
        }
        best
    }

    fn run_qp(q: &[f64], c: &[f64], allowed: &[usize], start: &[(usize, f64)]) -> Vec<f64> {
        let nb = c.len();
        let diag: Vec<f64> = (0..nb).map(|j| q[j * nb + j]).collect();
        let mut qp = SimplexQp::new(nb);
        qp.reset();
        let mut col = |j: usize, out: &mut [f64]| out.copy_from_slice(&q[j * nb..(j + 1) * nb]);
        qp.solve(&diag, c, &mut col, 0.0, allowed, start);
        let mut w = vec![0.0; nb];
        for (j, v) in qp.support() {
            w[j] = v;
        }
        w
    }

    #[test]
    fn active_set_matches_support_enumeration() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for trial in 0..300 {
            let nb = 2 + trial % 7;
            // m < nb gives singular Q (the ridge path), m ≥ nb strictly convex
            let m = if trial % 3 == 0 { nb / 2 + 1 } else { nb + 3 };
            let (q, mut c) = random_problem(&mut rng, nb, m);
            if trial % 2 == 0 {
                c.iter_mut().for_each(|x| *x = 0.0);
            }
            let all: Vec<usize> = (0..nb).collect();
            let start: Vec<(usize, f64)> = if trial % 4 == 1 {
                vec![(nb - 1, 0.3), (0, 0.7)]
            } else {
                vec![]
            };
            let w = run_qp(&q, &c, &all, &start);
            assert!(w.iter().all(|&x| x >= 0.0));
            assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-12);
            let got = objective(&q, &c, &w);
            if m >= nb {
                let want = brute_force(&q, &c, &all);
                assert!(got <= want + 1e-9 * (1.0 + want.abs()), "{got} vs {want}");
            } else {
                // singular Q: compare against a dense random search of the simplex
                for _ in 0..2000 {
                    let mut v: Vec<f64> = (0..nb).map(|_| rng.gen::<f64>().powi(3)).collect();
                    let s: f64 = v.iter().sum();
                    v.iter_mut().for_each(|x| *x /= s);
                    assert!(got <= objective(&q, &c, &v) + 1e-9);
                }
            }
            // restricted to a subset
            let sub: Vec<usize> = (0..nb).filter(|j| j % 2 == 0).collect();
            let w = run_qp(&q, &c, &sub, &[]);
            assert!((0..nb).all(|j| j % 2 == 0 || w[j] == 0.0));
            if m >= nb {
                let want = brute_force(&q, &c, &sub);
                let got = objective(&q, &c, &w);
                assert!(got <= want + 1e-9 * (1.0 + want.abs()), "{got} vs {want}");
            }
        }
    }

    #[test]
    fn adjacency_lists_edge_neighbours() {
        let a = Adjacency::from_triangles(5, &[[0, 1, 2], [2, 1, 3]]);
        assert_eq!(a.neighbours(0), &[1, 2]);
        assert_eq!(a.neighbours(1), &[0, 2, 3]);
        assert_eq!(a.neighbours(2), &[0, 1, 3]);
        assert_eq!(a.neighbours(4), &[] as &[u32]);
    }
}
