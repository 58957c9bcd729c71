//! Shared by the malformed-input corpora (`mod corpus_support;`): the seeded generator of their
//! mutations and the split / reassembly of a safetensors file into header JSON and data.
#![allow(dead_code)]

use dsnet::format::Json;

/// The seeded generator of the mutations and sampling.
pub use crate::rng_support::SplitMix64 as Rng;

/// Splits a file into its header JSON and data.
pub fn split(bytes: &[u8]) -> (Json, Vec<u8>) {
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header = Json::parse(std::str::from_utf8(&bytes[8..8 + n]).unwrap()).unwrap();
    (header, bytes[8 + n..].to_vec())
}

/// A file from a header JSON text and data.
pub fn assemble(header: &str, data: &[u8]) -> Vec<u8> {
    let mut out = (header.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}
