//! `serve --http`: the web page, and at `/ws` a WebSocket that speaks the line protocol.
//!
//! The web layer only upgrades: each WebSocket is handed to the server, which admits and
//! serves it exactly as a TCP connection (the same hello, token, limits and code path).
//! The page's files are compiled into the binary.

mod gate;
mod limit;
mod socket;

use std::net::SocketAddr;
use std::sync::Arc;

use axum::extract::ws::WebSocketUpgrade;
use axum::extract::{ConnectInfo, State};
use axum::http::{header, HeaderMap, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::Router;
use tokio::net::TcpListener;
use tokio::sync::mpsc;

pub use gate::Gate;
pub use socket::Socket;

/// The page's files: path, content type, body.
const FILES: [(&str, &str, &str); 3] = [
    ("/", "text/html; charset=utf-8", include_str!("page/index.html")),
    ("/app.js", "text/javascript; charset=utf-8", include_str!("page/app.js")),
    ("/style.css", "text/css; charset=utf-8", include_str!("page/style.css")),
];

/// Serves the page and upgrades `/ws`, holding at most `max_connections` connections at
/// once, until the task is aborted (the server aborts it when it stops, having closed the
/// WebSockets with its other connections).
pub async fn serve(listener: TcpListener, max_connections: usize, gate: Gate) {
    let gate = Arc::new(gate);
    let mut app = Router::new().route("/ws", get(upgrade));
    for (path, kind, body) in FILES {
        app = app.route(
            path,
            get(move |headers: HeaderMap, State(gate): State<Arc<Gate>>| async move {
                match gate.check(&headers) {
                    Ok(()) => file(kind, body),
                    Err(why) => (StatusCode::FORBIDDEN, why).into_response(),
                }
            }),
        );
    }
    let app = app.with_state(gate);
    let listener = limit::Limited::new(listener, max_connections);
    let served = axum::serve(listener, app.into_make_service_with_connect_info::<limit::Peer>());
    if let Err(e) = served.await {
        tracing::error!(cause = %e, "the web listener failed");
    }
}

fn file(kind: &'static str, body: &'static str) -> Response {
    let mut r = body.into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(kind));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    // The page answers queries with a click: no other site may frame it.
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'self'; connect-src 'self'; img-src 'self' data:; frame-ancestors 'none'",
        ),
    );
    r
}

async fn upgrade(
    State(gate): State<Arc<Gate>>,
    ConnectInfo(limit::Peer(peer)): ConnectInfo<limit::Peer>,
    headers: HeaderMap,
    ws: WebSocketUpgrade,
) -> Response {
    if let Err(why) = gate.check(&headers) {
        return (StatusCode::FORBIDDEN, why).into_response();
    }
    let limit = gate.max_message();
    let handoff = gate.sender();
    ws.max_message_size(limit)
        .max_frame_size(limit)
        .on_upgrade(move |socket| async move {
            // The server is stopping if nobody takes it; the socket just closes.
            let _ = handoff.send((Socket(socket), peer)).await;
        })
}

/// Where upgraded sockets go.
pub type Handoff = mpsc::Sender<(Socket, SocketAddr)>;
