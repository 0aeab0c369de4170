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

/// The `p` quantile (0..=1) of sorted values, NaN if there are none.
pub fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * p).round() as usize]
}

/// A `gestured serve` child process on a loopback port of its own, killed when dropped.
pub struct ServerChild {
    pub child: std::process::Child,
    /// The address it listens on.
    pub addr: String,
}

impl ServerChild {
    /// Starts `gestured serve --listen 127.0.0.1:0 --bank BANK ARGS…` and waits for it to
    /// say where it listens.
    pub fn start(bank: &std::path::Path, args: &[&str]) -> Self {
        use std::io::BufRead;
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_gestured"))
            .args(["serve", "--listen", "127.0.0.1:0", "--bank"])
            .arg(bank)
            .args(args)
            .env("RUST_LOG", "error")
            .stderr(std::process::Stdio::piped())
            .stdout(std::process::Stdio::null())
            .spawn()
            .expect("start gestured serve");
        let mut lines = std::io::BufReader::new(child.stderr.take().unwrap()).lines();
        let addr = loop {
            let line = lines.next().expect("the server printed its address").unwrap();
            if let Some(a) = line.strip_prefix("gestured: listening on ") {
                break a.trim().to_string();
            }
        };
        std::thread::spawn(move || for _ in lines {});
        Self { child, addr }
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }
}

impl Drop for ServerChild {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[path = "../../tests/common/proc.rs"]
mod proc;
#[allow(unused_imports)] // each driver uses some of them
pub use proc::{cpu_seconds, footprint};
