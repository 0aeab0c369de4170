//! gestured: online, interactive learning of gestures with discrete HMMs, after Lee & Xu,
//! "Online, Interactive Learning of Gestures for Human/Robot Interfaces".
//!
//! # Layout
//!
//! - [`core`]: the pure recognition core (segmenter, preprocessor, vector quantiser, HMMs,
//!   gesture bank). Knows nothing of files or sockets.
//! - [`assets`]: the embedded default codebook.
//! - [`dataset`]: reading and writing recorded gestures in the shared data-set layout.
//! - [`glove`]: the CyberGlove serial protocol and a synthetic hand (pure).
//! - [`eval`]: the few-shot evaluation protocol and the DTW baseline.
//! - [`protocol`]: the wire protocol's messages, decoding and line framing (no I/O).
//! - [`server`]: the recognizer service over TCP, and the bank's durable store.
//! - [`web`]: the web page and its WebSocket (`serve --http`), served by the server.
//! - [`remote`]: a connection to a recognizer for programs: hello, calls, pushes.
//! - [`client`]: the interactive labelling client.
//! - [`collector`]: the serial host's glove reader, streaming to the server.
//! - [`emulator`]: a CyberGlove on a pseudo-terminal.
//! - [`demo`]: all of it in one process, learning live.
//! - `plot`: line charts for the offline tools (the `plot` feature, on by default).
#![deny(missing_docs)]
// The numeric kernels index several arrays with one state or time index; iterator chains
// would hide the recurrences that the comments spell out.
#![allow(clippy::needless_range_loop)]

pub mod assets;
pub mod client;
pub mod collector;
pub mod core;
pub mod dataset;
pub mod demo;
pub mod emulator;
pub mod eval;
pub mod glove;
pub mod osc;
#[cfg(feature = "plot")]
pub mod plot;
pub mod protocol;
pub mod remote;
pub mod server;
pub mod web;
