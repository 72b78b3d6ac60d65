//! The unit tests of `examples/custom_energy.rs` (the property suite of its energy, its kind
//! built from a spec): the example file is compiled here as a module, so `cargo test` runs its
//! `#[cfg(test)]` tests while the example itself is built as the program `tests/cli.rs` runs.

#[path = "../examples/custom_energy.rs"]
#[allow(dead_code)]
mod custom_energy;
