//! The bone update for fixed weights: rigid (Procrustes, bone by bone) or affine (one linear solve).
