//! What the tests of several crates share: the pieces of synthetic input that must be the same wherever a
//! test builds them, kept here once instead of copied into each crate's tests. A dev-dependency only.
#![deny(missing_docs)]

/// A 64-bit hash of the integer lattice point (`i`, `j`) in layer `k`: a multiplicative mix of the
/// coordinates finished with SplitMix64-style xor-shift-multiply steps. The tests' value-noise textures
/// read it at the corners of their cells, each mapping the bits to [0, 1] its own way.
pub fn lattice_hash(i: i64, j: i64, k: u64) -> u64 {
    let mut h = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ k;
    h ^= h >> 29;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 32;
    h
}
