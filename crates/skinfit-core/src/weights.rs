//! The weight update: per-vertex least squares on the simplex with at most K non-zeros.
