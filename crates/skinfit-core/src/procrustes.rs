//! Weighted rigid (Procrustes) fits.
//!
//! Plain form: minimise Σᵢ cᵢ ‖R aᵢ + t − qᵢ‖² over rotations R (det +1) and translations t.
//! With centroids ā = Σ c a / Σ c, q̄ = Σ c q / Σ c and the cross-covariance
//! H = Σ c (a − ā)(q − q̄)ᵀ = U S Vᵀ, the optimum is R = V diag(1, 1, d) Uᵀ with
//! d = sign det(V Uᵀ) (so a reflection is never returned) and t = q̄ − R ā.
//!
//! SSDR form (the bone update of LBS): minimise Σᵢ ‖qᵢ − wᵢ (R aᵢ + t)‖². It equals the plain
//! form with cᵢ = wᵢ² and targets qᵢ/wᵢ, whose sums Σ c = Σ w², Σ c a = Σ w² a,
//! Σ c (q/w) = Σ w q and Σ c a (q/w)ᵀ = Σ w a qᵀ need no division by w.

use crate::transform::BoneTransform;
use nalgebra::{Matrix3, Vector3};

/// Running sums of a weighted rigid fit. Points are taken relative to an origin (e.g. their
/// centroid), which keeps the cross-covariance accurate for models far from the origin.
#[derive(Debug, Clone, Copy)]
pub struct RigidFit {
    origin: Vector3<f64>,
    /// Σ c
    sum_c: f64,
    /// Σ c a′ with a′ = a − origin
    sum_a: Vector3<f64>,
    /// Σ c q
    sum_q: Vector3<f64>,
    /// Σ c a′ qᵀ
    sum_aq: Matrix3<f64>,
}

impl RigidFit {
    /// Empty sums; `origin` is any point near the aᵢ (it does not change the optimum).
    pub fn new(origin: Vector3<f64>) -> Self {
        Self {
            origin,
            sum_c: 0.0,
            sum_a: Vector3::zeros(),
            sum_q: Vector3::zeros(),
            sum_aq: Matrix3::zeros(),
        }
    }

    /// Adds the term c ‖R a + t − q‖².
    #[inline]
    pub fn add(&mut self, a: &Vector3<f64>, q: &Vector3<f64>, c: f64) {
        let a = a - self.origin;
        self.sum_c += c;
        self.sum_a += c * a;
        self.sum_q += c * q;
        self.sum_aq += (c * a) * q.transpose();
    }

    /// Adds the SSDR term ‖q − w (R a + t)‖² (= w² ‖R a + t − q/w‖² + const). The tests'
    /// reference form of [`Self::add_residual`].
    #[cfg(test)]
    pub fn add_scaled(&mut self, a: &Vector3<f64>, q: &Vector3<f64>, w: f64) {
        let a = a - self.origin;
        self.sum_c += w * w;
        self.sum_a += (w * w) * a;
        self.sum_q += w * q;
        self.sum_aq += (w * a) * q.transpose();
    }

    /// The SSDR sums of targets qᵢ = wᵢ T aᵢ over a bone's points (those summed in `m`), for
    /// an affine T; add each point's residual with [`Self::add_residual`] to get the targets
    /// qᵢ = dᵢ + wᵢ T aᵢ. With x = M a′ + t′ (a′ = a − o, t′ = t + M o):
    /// Σ w q = M S₁ + t′ S₀ and Σ w a′ qᵀ = S₂ Mᵀ + S₁ t′ᵀ, no pass over the points.
    pub fn mapped(m: &RestMoments, t: &BoneTransform) -> Self {
        let tp = t.t + t.m * m.origin;
        Self {
            origin: m.origin,
            sum_c: m.c,
            sum_a: m.a,
            sum_q: t.m * m.a + m.c * tp,
            sum_aq: m.aa * t.m.transpose() + m.a * tp.transpose(),
        }
    }

    /// Adds the residual part w d of a target q = d + w T a (see [`Self::mapped`]).
    #[inline]
    pub fn add_residual(&mut self, a_rel: &Vector3<f64>, d: &Vector3<f64>, w: f64) {
        let wd = w * d;
        self.sum_q += wd;
        self.sum_aq += a_rel * wd.transpose();
    }

    /// The optimal rigid transform, or `None` when no term has positive weight. Where the data
    /// leave the rotation undetermined (one point, collinear points) it stays close to `prior`
    /// ([`rotation_near`]).
    pub fn solve(&self, prior: &Matrix3<f64>) -> Option<BoneTransform> {
        if self.sum_c <= 0.0 || !self.sum_c.is_finite() {
            return None;
        }
        let abar = self.sum_a / self.sum_c;
        let qbar = self.sum_q / self.sum_c;
        // H = Σ c (a′ − ā′)(q − q̄)ᵀ = Σ c a′ qᵀ − (Σ c) ā′ q̄ᵀ
        let h = self.sum_aq - self.sum_c * abar * qbar.transpose();
        let r = rotation_near(&h, prior);
        // t = q̄ − R ā, with ā = ā′ + origin
        Some(BoneTransform::new(r, qbar - r * (abar + self.origin)))
    }
}

/// w²-weighted moments of a bone's rest points about an origin o: S₀ = Σ w², S₁ = Σ w² a′,
/// S₂ = Σ w² a′ a′ᵀ with a′ = a − o (for [`RigidFit::mapped`]).
#[derive(Debug, Clone, Copy)]
pub struct RestMoments {
    pub origin: Vector3<f64>,
    c: f64,
    a: Vector3<f64>,
    aa: Matrix3<f64>,
}

impl RestMoments {
    /// Empty sums about `origin`.
    pub fn new(origin: Vector3<f64>) -> Self {
        Self {
            origin,
            c: 0.0,
            a: Vector3::zeros(),
            aa: Matrix3::zeros(),
        }
    }

    /// Adds a point a′ (relative to the origin) with weight w.
    pub fn add(&mut self, a_rel: &Vector3<f64>, w: f64) {
        let w2 = w * w;
        self.c += w2;
        self.a += w2 * a_rel;
        self.aa += (w2 * a_rel) * a_rel.transpose();
    }
}

/// The rotation R maximising tr(R H), kept close to `prior` where H leaves it undetermined: H
/// gets a tiny bias 10⁻⁹‖H‖·priorᵀ, which selects R = prior among equally good rotations and is
/// negligible otherwise. `prior` itself when H is zero or not finite. Every rigid bone update
/// (linear, reduced, skeleton) takes its rotation from here.
pub fn rotation_near(h: &Matrix3<f64>, prior: &Matrix3<f64>) -> Matrix3<f64> {
    let norm = h.norm();
    if norm > 0.0 && norm.is_finite() {
        rotation_maximising(&(h + (1e-9 * norm) * prior.transpose())).unwrap_or(*prior)
    } else {
        *prior
    }
}

/// The rotation R maximising tr(R H): R = V diag(1, 1, d) Uᵀ for H = U S Vᵀ, d = sign det(V Uᵀ)
/// (the sign flip goes on the smallest singular value), i.e. the rotation nearest to Hᵀ
/// ([`crate::transform::try_nearest_rotation`]). `None` if H is not finite.
pub fn rotation_maximising(h: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    crate::transform::try_nearest_rotation(&h.transpose())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Rotation3, UnitQuaternion, Vector4};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_rotation(rng: &mut ChaCha8Rng) -> Matrix3<f64> {
        let q = Vector4::from_fn(|_, _| rng.gen_range(-1.0..1.0));
        *UnitQuaternion::from_quaternion(nalgebra::Quaternion::from(q))
            .to_rotation_matrix()
            .matrix()
    }

    fn random_vec(rng: &mut ChaCha8Rng, s: f64) -> Vector3<f64> {
        Vector3::from_fn(|_, _| rng.gen_range(-s..s))
    }

    /// Σ c ‖R a + t − q‖².
    fn objective(t: &BoneTransform, a: &[Vector3<f64>], q: &[Vector3<f64>], c: &[f64]) -> f64 {
        (0..a.len())
            .map(|i| c[i] * (t.apply(&a[i]) - q[i]).norm_squared())
            .sum()
    }

    fn fit(a: &[Vector3<f64>], q: &[Vector3<f64>], c: &[f64]) -> BoneTransform {
        let mut f = RigidFit::new(a[0]);
        for i in 0..a.len() {
            f.add(&a[i], &q[i], c[i]);
        }
        f.solve(&Matrix3::identity()).unwrap()
    }

    #[test]
    fn mapped_sums_equal_the_pointwise_ssdr_sums() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let t = BoneTransform::new(
            random_rotation(&mut rng) + Matrix3::from_fn(|_, _| rng.gen_range(-0.1..0.1)),
            random_vec(&mut rng, 5.0),
        );
        let origin = Vector3::new(10.0, -3.0, 2.0);
        let (mut pointwise, mut moments) = (RigidFit::new(origin), RestMoments::new(origin));
        let pts: Vec<_> = (0..30)
            .map(|_| {
                let a = origin + random_vec(&mut rng, 1.0);
                (a, random_vec(&mut rng, 0.5), rng.gen_range(0.05..1.0))
            })
            .collect();
        for (a, d, w) in &pts {
            pointwise.add_scaled(a, &(d + *w * t.apply(a)), *w);
            moments.add(&(a - origin), *w);
        }
        let mut mapped = RigidFit::mapped(&moments, &t);
        for (a, d, w) in &pts {
            mapped.add_residual(&(a - origin), d, *w);
        }
        let (x, y) = (
            pointwise.solve(&Matrix3::identity()).unwrap(),
            mapped.solve(&Matrix3::identity()).unwrap(),
        );
        assert!((x.m - y.m).norm() < 1e-10 && (x.t - y.t).norm() < 1e-9);
        assert!((pointwise.sum_aq - mapped.sum_aq).norm() < 1e-9 * pointwise.sum_aq.norm());
    }

    #[test]
    fn recovers_exact_rigid_motion_far_from_origin() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let r0 = random_rotation(&mut rng);
        let t0 = Vector3::new(300.0, -200.0, 50.0);
        let a: Vec<_> = (0..20)
            .map(|_| random_vec(&mut rng, 1.0) + Vector3::new(1000.0, 0.0, 0.0))
            .collect();
        let q: Vec<_> = a.iter().map(|x| r0 * x + t0).collect();
        let c: Vec<f64> = (0..20).map(|_| rng.gen_range(0.1..2.0)).collect();
        let t = fit(&a, &q, &c);
        assert!((t.m - r0).norm() < 1e-8, "{}", (t.m - r0).norm());
        assert!((t.t - t0).norm() < 1e-5);
    }

    #[test]
    fn noisy_fit_is_a_local_minimum_and_beats_random_rotations() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let r0 = random_rotation(&mut rng);
        let a: Vec<_> = (0..15).map(|_| random_vec(&mut rng, 1.0)).collect();
        let q: Vec<_> = a
            .iter()
            .map(|x| r0 * x + random_vec(&mut rng, 0.3))
            .collect();
        let c: Vec<f64> = (0..15).map(|_| rng.gen_range(0.0..1.0)).collect();
        let t = fit(&a, &q, &c);
        assert!((t.m.determinant() - 1.0).abs() < 1e-12);
        assert!((t.m.transpose() * t.m - Matrix3::identity()).norm() < 1e-12);
        let best = objective(&t, &a, &q, &c);
        // small rotations and translations about the optimum never improve it
        for _ in 0..200 {
            let d = Rotation3::from_scaled_axis(random_vec(&mut rng, 1e-3));
            let p = BoneTransform::new(d.matrix() * t.m, t.t + random_vec(&mut rng, 1e-3));
            assert!(objective(&p, &a, &q, &c) >= best - 1e-12);
        }
        // brute force: random rotations, each with its best translation t = q̄ − R ā
        let sc: f64 = c.iter().sum();
        let abar = (0..15).map(|i| c[i] * a[i]).sum::<Vector3<f64>>() / sc;
        let qbar = (0..15).map(|i| c[i] * q[i]).sum::<Vector3<f64>>() / sc;
        for _ in 0..5000 {
            let r = random_rotation(&mut rng);
            let p = BoneTransform::new(r, qbar - r * abar);
            assert!(objective(&p, &a, &q, &c) >= best - 1e-12);
        }
    }

    #[test]
    fn mirrored_targets_still_give_a_rotation() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let a: Vec<_> = (0..10).map(|_| random_vec(&mut rng, 1.0)).collect();
        let q: Vec<_> = a.iter().map(|x| Vector3::new(-x.x, x.y, x.z)).collect();
        let t = fit(&a, &q, &[1.0; 10]);
        assert!((t.m.determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn single_point_keeps_the_prior_rotation() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let prior = random_rotation(&mut rng);
        let mut f = RigidFit::new(Vector3::zeros());
        let a = Vector3::new(1.0, 2.0, 3.0);
        let q = Vector3::new(-1.0, 0.5, 2.0);
        f.add(&a, &q, 2.0);
        let t = f.solve(&prior).unwrap();
        assert!((t.m - prior).norm() < 1e-12);
        assert!((t.apply(&a) - q).norm() < 1e-12);
        assert!(RigidFit::new(a).solve(&prior).is_none());
    }

    #[test]
    fn scaled_form_matches_division_form() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let r0 = random_rotation(&mut rng);
        let a: Vec<_> = (0..12).map(|_| random_vec(&mut rng, 1.0)).collect();
        let w: Vec<f64> = (0..12).map(|_| rng.gen_range(0.05..1.0)).collect();
        // qᵢ = wᵢ (R0 aᵢ + t0) + noise
        let t0 = random_vec(&mut rng, 1.0);
        let q: Vec<_> = (0..12)
            .map(|i| w[i] * (r0 * a[i] + t0) + random_vec(&mut rng, 0.01))
            .collect();
        let mut s = RigidFit::new(a[0]);
        let mut d = RigidFit::new(a[0]);
        for i in 0..12 {
            s.add_scaled(&a[i], &q[i], w[i]);
            d.add(&a[i], &(q[i] / w[i]), w[i] * w[i]);
        }
        let ts = s.solve(&Matrix3::identity()).unwrap();
        let td = d.solve(&Matrix3::identity()).unwrap();
        assert!((ts.m - td.m).norm() < 1e-10 && (ts.t - td.t).norm() < 1e-10);
        // and it minimises Σ ‖q − w (R a + t)‖² against perturbations
        let obj = |t: &BoneTransform| -> f64 {
            (0..12)
                .map(|i| (q[i] - w[i] * t.apply(&a[i])).norm_squared())
                .sum()
        };
        let best = obj(&ts);
        for _ in 0..200 {
            let dr = Rotation3::from_scaled_axis(random_vec(&mut rng, 1e-3));
            let p = BoneTransform::new(dr.matrix() * ts.m, ts.t + random_vec(&mut rng, 1e-3));
            assert!(obj(&p) >= best - 1e-12);
        }
    }
}
