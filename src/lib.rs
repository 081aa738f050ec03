//! The root package of the skinfit workspace: it holds the cross-crate end-to-end tests
//! (`tests/`) and the benchmarks (`benches/`). The library is `skinfit-core`, the command
//! line `skinfit-cli`.
