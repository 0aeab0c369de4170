//! gestured: online, interactive learning of gestures with discrete HMMs, after Lee & Xu,
//! "Online, Interactive Learning of Gestures for Human/Robot Interfaces".
//!
//! # Layout
//!
//! - [`core`]: the pure recognition core (segmenter, preprocessor, vector quantiser, HMMs,
//!   gesture bank). Knows nothing of files or sockets.
//! - [`dataset`]: reading recorded gestures in the shared data-set layout.
//! - [`eval`]: the few-shot evaluation protocol and the DTW baseline.
#![deny(missing_docs)]
// The numeric kernels index several arrays with one state or time index; iterator chains
// would hide the recurrences that the comments spell out.
#![allow(clippy::needless_range_loop)]

pub mod core;
pub mod dataset;
pub mod eval;
