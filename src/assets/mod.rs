//! What is built into the binary: the default codebook for the 22-sensor CyberGlove.
//!
//! Regenerate it, bit for bit, with
//! `gestured codebook --emulated -o src/assets/glove22.codebook.json`
//! (the emulated glove corpus: 14 letters, 4 performers, 8 takes each, seed 1; the default
//! preset). `tests/assets.rs` checks that it still comes out the same.

use crate::core::encoder::Encoder;

/// The embedded codebook file.
pub const GLOVE22_CODEBOOK: &str = include_str!("glove22.codebook.json");

/// The embedded default encoder.
pub fn default_encoder() -> Encoder {
    serde_json::from_str(GLOVE22_CODEBOOK).expect("the embedded codebook is valid (tests/assets.rs)")
}
