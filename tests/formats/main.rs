//! Hostile input: the malformed body, dynamics and state-blob corpora.
//!
//! One test binary per area (linking 39 binaries dominated `cargo test` on 2 cores); each
//! module below was a test file of its own.

#[path = "../corpus_support/mod.rs"]
mod corpus_support;
#[path = "../rng_support/mod.rs"]
mod rng_support;

mod malformed_corpus;
mod malformed_dynamics;
mod malformed_state;
