//! Who may open the page and its WebSocket. Browsers let any site open a WebSocket to
//! loopback, so without a token (a loopback-only server) a request must name a loopback
//! host (which defeats DNS rebinding), and a browser's `Origin` must be the page's own (which
//! stops another site's script from driving the robot). With a token, the token guards the
//! protocol and only the origin is checked.

use std::net::{IpAddr, SocketAddr};

use axum::http::{header, HeaderMap};

use super::Handoff;

/// The web layer's checks and where it hands sockets.
pub struct Gate {
    token: bool,
    max_message: usize,
    handoff: Handoff,
}

impl Gate {
    /// A gate for a server with (`token`) or without a token, whose lines are at most `max_line`.
    pub fn new(token: bool, max_line: usize, handoff: Handoff) -> Self {
        Self {
            token,
            // Frames up to twice the line limit get the protocol's `line_too_long`; longer
            // ones close the socket, so that no connection holds more than this.
            max_message: 2 * max_line + 2,
            handoff,
        }
    }

    /// Largest WebSocket message accepted, bytes.
    pub fn max_message(&self) -> usize {
        self.max_message
    }

    pub(super) fn sender(&self) -> Handoff {
        self.handoff.clone()
    }

    /// Whether a request may be served; why not, for the person who sent it.
    pub fn check(&self, headers: &HeaderMap) -> Result<(), &'static str> {
        let host = headers
            .get(header::HOST)
            .and_then(|h| h.to_str().ok())
            .ok_or("no Host header")?;
        if !self.token && !is_loopback(host) {
            return Err(
                "this server has no token, so it serves only pages asked for as localhost or a loopback address",
            );
        }
        match headers.get(header::ORIGIN).map(|o| o.to_str()) {
            None => Ok(()),
            Some(Ok(origin)) if same_origin(origin, host) => Ok(()),
            Some(_) => Err("the WebSocket may be opened only from this server's own page"),
        }
    }
}

/// Whether `host` (a Host header: name or address, with an optional port) is this machine.
fn is_loopback(host: &str) -> bool {
    let name = match host.parse::<SocketAddr>() {
        Ok(addr) => return addr.ip().is_loopback(),
        Err(_) => host.rsplit_once(':').map_or(host, |(name, port)| {
            if port.chars().all(|c| c.is_ascii_digit()) {
                name
            } else {
                host
            }
        }),
    };
    let name = name.trim_start_matches('[').trim_end_matches(']');
    name.eq_ignore_ascii_case("localhost") || name.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
}

/// Whether `origin` (scheme://host[:port]) is the page served as `host`.
fn same_origin(origin: &str, host: &str) -> bool {
    origin
        .strip_prefix("http://")
        .or_else(|| origin.strip_prefix("https://"))
        .is_some_and(|o| o.eq_ignore_ascii_case(host))
}

#[cfg(test)]
mod tests {
    use super::*;
    use axum::http::HeaderValue;

    fn gate(token: bool) -> Gate {
        let (tx, _rx) = tokio::sync::mpsc::channel(1);
        Gate::new(token, 1024, tx)
    }

    fn headers(host: &str, origin: Option<&str>) -> HeaderMap {
        let mut h = HeaderMap::new();
        h.insert(header::HOST, HeaderValue::from_str(host).unwrap());
        if let Some(o) = origin {
            h.insert(header::ORIGIN, HeaderValue::from_str(o).unwrap());
        }
        h
    }

    #[test]
    fn loopback_hosts_are_recognised() {
        for host in [
            "localhost",
            "LOCALHOST:8080",
            "127.0.0.1",
            "127.0.0.1:9",
            "127.8.9.1:80",
            "[::1]:8080",
            "[::1]",
        ] {
            assert!(is_loopback(host), "{host}");
        }
        for host in [
            "10.0.0.5:80",
            "example.com",
            "localhost.example.com:80",
            "evil.test:127",
            "[::2]:80",
            "",
        ] {
            assert!(!is_loopback(host), "{host}");
        }
    }

    #[test]
    fn without_a_token_only_loopback_hosts_and_their_own_pages_pass() {
        let g = gate(false);
        assert!(g.check(&headers("127.0.0.1:8080", None)).is_ok());
        assert!(g
            .check(&headers("127.0.0.1:8080", Some("http://127.0.0.1:8080")))
            .is_ok());
        assert!(g
            .check(&headers("localhost:8080", Some("http://localhost:8080")))
            .is_ok());
        // DNS rebinding: another name that now resolves to 127.0.0.1.
        assert!(g
            .check(&headers("rebound.example:8080", Some("http://rebound.example:8080")))
            .is_err());
        // Another site's script in the user's browser.
        assert!(g
            .check(&headers("127.0.0.1:8080", Some("http://evil.example")))
            .is_err());
        assert!(g
            .check(&headers("127.0.0.1:8080", Some("http://127.0.0.1:9999")))
            .is_err());
        assert!(g.check(&headers("127.0.0.1:8080", Some("null"))).is_err());
        assert!(g.check(&HeaderMap::new()).is_err());
    }

    #[test]
    fn with_a_token_any_host_passes_but_only_from_its_own_page() {
        let g = gate(true);
        assert!(g.check(&headers("10.0.0.5:8080", None)).is_ok());
        assert!(g.check(&headers("lab-pc:8080", Some("http://lab-pc:8080"))).is_ok());
        assert!(g.check(&headers("lab-pc:8080", Some("http://evil.example"))).is_err());
    }
}
