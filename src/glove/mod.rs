//! The CyberGlove: its serial protocol ([`protocol`]) and a synthetic hand performing the
//! paper's 14 letters ([`hand`]), with a generator of recorded gestures for data sets and
//! codebooks ([`synth`]). Pure: no serial ports or sockets here.

pub mod hand;
pub mod protocol;
pub mod synth;
