//! Weighted rigid (Procrustes) fits.
