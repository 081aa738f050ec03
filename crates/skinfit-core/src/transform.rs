//! A bone transform: a 3×4 affine map x ↦ M x + t (rigid when M is a rotation).

use nalgebra::{Matrix3, Vector3};

/// T(x) = m·x + t. For rigid bones `m` is a rotation (det = +1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoneTransform {
    pub m: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl Default for BoneTransform {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl BoneTransform {
    pub const IDENTITY: Self = Self {
        m: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        t: Vector3::new(0.0, 0.0, 0.0),
    };

    pub fn new(m: Matrix3<f64>, t: Vector3<f64>) -> Self {
        Self { m, t }
    }

    /// T(x) = m·x + t.
    #[inline]
    pub fn apply(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.m * x + self.t
    }

    /// The inverse map, or `None` when `m` is singular.
    pub fn inverse(&self) -> Option<Self> {
        let mi = self.m.try_inverse()?;
        Some(Self {
            m: mi,
            t: -(mi * self.t),
        })
    }
}

/// The rotation nearest to `m` in the Frobenius norm: U·diag(1, 1, det(UVᵀ))·Vᵀ from the SVD
/// m = UΣVᵀ (the sign flip on the smallest singular value). The identity if the SVD fails.
///
/// The same rotation as [`crate::procrustes::rotation_maximising`]`(mᵀ)` (both maximise
/// tr(Rᵀm)), but not the same bits: that one runs nalgebra's unordered SVD with its own
/// tolerance (1e-15, 200 iterations) and falls back to a prior, this one the sorted SVD with
/// the default tolerance. Making either call the other moves the last bits of the rotations,
/// which changes the L-BFGS fits and the written joint quaternions (outputs no longer
/// byte-identical, e.g. horse-gallop's ERMS·diag 1.08636 → 1.08568), so both stay.
pub fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    let (Some(mut u), Some(vt)) = (svd.u, svd.v_t) else {
        return Matrix3::identity();
    };
    if (u * vt).determinant() < 0.0 {
        let c = -u.column(2);
        u.set_column(2, &c);
    }
    u * vt
}
