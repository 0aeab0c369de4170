//! A `gestured serve` child process, for the tests and benchmark drivers that run the
//! server as its users do (benches/common includes this file).
#![allow(dead_code)]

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
            assert!(!line.contains("error"), "the server did not start: {line}");
        };
        std::thread::spawn(move || for _ in lines {});
        Self { child, addr }
    }

    /// Its process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The address it listens on, parsed.
    pub fn socket_addr(&self) -> std::net::SocketAddr {
        self.addr.parse().expect("the server printed an address")
    }
}

impl Drop for ServerChild {
    fn drop(&mut self) {
        kill_and_reap(&mut self.child);
    }
}

/// Any child process, killed when dropped.
pub struct KillOnDrop(pub std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        kill_and_reap(&mut self.0);
    }
}

fn kill_and_reap(child: &mut std::process::Child) {
    let _ = child.kill();
    let _ = child.wait();
}
