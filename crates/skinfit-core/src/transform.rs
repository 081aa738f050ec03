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

    /// (self ∘ other)(x) = self(other(x)).
    pub fn compose(&self, other: &Self) -> Self {
        Self {
            m: self.m * other.m,
            t: self.m * other.t + self.t,
        }
    }

    /// The inverse map, or `None` when `m` is singular.
    pub fn inverse(&self) -> Option<Self> {
        let mi = self.m.try_inverse()?;
        Some(Self {
            m: mi,
            t: -(mi * self.t),
        })
    }

    /// Row-major 3×4 [m | t], the 12 numbers a frame streams per bone.
    pub fn to_rows(&self) -> [f64; 12] {
        let m = &self.m;
        [
            m[(0, 0)],
            m[(0, 1)],
            m[(0, 2)],
            self.t.x,
            m[(1, 0)],
            m[(1, 1)],
            m[(1, 2)],
            self.t.y,
            m[(2, 0)],
            m[(2, 1)],
            m[(2, 2)],
            self.t.z,
        ]
    }
}
