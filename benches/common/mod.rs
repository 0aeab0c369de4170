//! Helpers shared by the hand-rolled benchmark drivers.
#![allow(dead_code)]

/// The value after `--name` on the command line, or `default`.
pub fn arg(name: &str, default: u64) -> u64 {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The drivers' runtime: two workers, as many as this machine's cores.
pub fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a tokio runtime")
}

/// The `p` quantile (0..=1) of sorted values, NaN if there are none.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

#[path = "../../tests/common/child.rs"]
mod child;
#[allow(unused_imports)] // each driver uses some of them
pub use child::{KillOnDrop, ServerChild};

#[path = "../../tests/common/proc.rs"]
mod proc;
#[allow(unused_imports)] // each driver uses some of them
pub use proc::{cpu_seconds, footprint};
