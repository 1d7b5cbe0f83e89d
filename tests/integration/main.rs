//! The Rust integration tests, one module per area, in one test binary: each binary links the
//! whole crate, so one binary instead of nine saves most of `cargo test`'s compile and link time
//! (issue 14). The readers' fuzzer stays a binary of its own (tests/fuzz_readers.rs): it installs
//! a counting global allocator, which must not see the other tests' allocations.

mod bake_formats;
mod detail;
mod dif;
mod formats;
mod gltf;
mod rig;
mod rig_common;
mod synth;
mod synth_mocap;
