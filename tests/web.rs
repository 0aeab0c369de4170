//! `serve --http`: the page's files, and the protocol over a WebSocket, attacked as a
//! hostile page or client would.

mod common;

use std::net::SocketAddr;
use std::time::Duration;

use common::{Client, TestServer, TIMEOUT};
use futures_util::{SinkExt, StreamExt};
use gestured::server::ServerConfig;
use serde_json::{json, Value};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::client::IntoClientRequest;
use tokio_tungstenite::tungstenite::http::HeaderValue;
use tokio_tungstenite::tungstenite::Message;

type Ws = tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// A raw HTTP/1.1 GET: the status line's code, the head, and the body.
async fn get(addr: SocketAddr, path: &str, host: &str, origin: Option<&str>) -> (u16, String, String) {
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    let origin = origin.map(|o| format!("Origin: {o}\r\n")).unwrap_or_default();
    let head = format!("GET {path} HTTP/1.1\r\nHost: {host}\r\n{origin}Connection: close\r\n\r\n");
    s.write_all(head.as_bytes()).await.unwrap();
    let mut all = String::new();
    tokio::time::timeout(TIMEOUT, s.read_to_string(&mut all))
        .await
        .unwrap()
        .unwrap();
    let (head, body) = all.split_once("\r\n\r\n").unwrap();
    let code = head.split(' ').nth(1).unwrap().parse().unwrap();
    (code, head.to_ascii_lowercase(), body.to_string())
}

async fn ws_with(
    addr: SocketAddr,
    host: Option<&str>,
    origin: Option<&str>,
) -> Result<Ws, tokio_tungstenite::tungstenite::Error> {
    let mut req = format!("ws://{addr}/ws").into_client_request().unwrap();
    if let Some(h) = host {
        req.headers_mut().insert("host", HeaderValue::from_str(h).unwrap());
    }
    if let Some(o) = origin {
        req.headers_mut().insert("origin", HeaderValue::from_str(o).unwrap());
    }
    tokio_tungstenite::connect_async(req).await.map(|(ws, _)| ws)
}

/// A WebSocket from the server's own page, past its hello.
async fn ws(addr: SocketAddr) -> (Ws, Value) {
    let mut ws = ws_with(addr, None, Some(&format!("http://{addr}"))).await.unwrap();
    let hello = recv(&mut ws).await.expect("hello");
    assert_eq!(hello["type"], "hello", "{hello}");
    (ws, hello)
}

async fn send(ws: &mut Ws, v: Value) {
    ws.send(Message::text(v.to_string())).await.unwrap();
}

/// The next message, `None` once the socket closes (or after the timeout).
async fn recv(ws: &mut Ws) -> Option<Value> {
    loop {
        match tokio::time::timeout(TIMEOUT, ws.next()).await.ok()?? {
            Ok(Message::Text(t)) => {
                assert!(!t.contains('\n'), "one message per frame: {t:?}");
                return Some(serde_json::from_str(&t).unwrap());
            }
            Ok(Message::Close(_)) | Err(_) => return None,
            Ok(_) => continue,
        }
    }
}

async fn recv_until(ws: &mut Ws, want: impl Fn(&Value) -> bool) -> Value {
    loop {
        let m = recv(ws).await.expect("the message looked for");
        if want(&m) {
            return m;
        }
    }
}

async fn web_server(config: ServerConfig) -> (TestServer, SocketAddr) {
    let server = TestServer::start_web(config).await;
    let http = server.http.unwrap();
    (server, http)
}

#[tokio::test]
async fn the_page_is_served_with_headers_that_keep_other_sites_out() {
    let dir = tempfile::tempdir().unwrap();
    let (server, http) = web_server(ServerConfig::new(dir.path().into())).await;
    let host = http.to_string();
    let (code, head, body) = get(http, "/", &host, None).await;
    assert_eq!(code, 200);
    assert!(head.contains("content-type: text/html"), "{head}");
    assert!(head.contains("x-frame-options: deny"), "{head}");
    assert!(head.contains("content-security-policy: default-src 'self'"), "{head}");
    assert!(body.contains("app.js"), "the page loads its script: {body}");
    let (code, head, body) = get(http, "/app.js", &host, None).await;
    assert_eq!(code, 200);
    assert!(head.contains("content-type: text/javascript"), "{head}");
    assert!(body.contains("WebSocket"), "the script speaks over a WebSocket");
    assert_eq!(get(http, "/style.css", &host, None).await.0, 200);
    assert_eq!(get(http, "/nothing-here", &host, None).await.0, 404);
    // Without a token, only loopback names: a rebound DNS name is refused.
    let (code, _, body) = get(http, "/", "rebound.example", None).await;
    assert_eq!(code, 403);
    assert!(body.contains("no token"), "{body}");
    server.stop().await;
}

#[tokio::test]
async fn the_websocket_speaks_the_protocol_of_the_tcp_socket_to_the_same_recognizer() {
    let dir = tempfile::tempdir().unwrap();
    let (server, http) = web_server(ServerConfig::new(dir.path().into())).await;
    let (mut w, hello) = ws(http).await;
    assert_eq!(hello["channels"], 22);
    assert_eq!(hello["auth_required"], false);
    send(&mut w, json!({"type":"ping","id":"p1"})).await;
    assert_eq!(recv(&mut w).await.unwrap(), json!({"type":"ok","re":"p1","pong":true}));
    // Bad lines get the TCP socket's errors, and the connection goes on.
    w.send(Message::text("{not json")).await.unwrap();
    assert_eq!(recv(&mut w).await.unwrap()["code"], "bad_json");
    let long = format!("{{\"type\":\"ping\",\"pad\":\"{}\"}}", "x".repeat(70_000));
    w.send(Message::text(long)).await.unwrap();
    assert_eq!(recv(&mut w).await.unwrap()["code"], "line_too_long");
    // A frame of two lines is two requests, as over TCP.
    w.send(Message::text(
        "{\"type\":\"ping\",\"id\":1}\n{\"type\":\"ping\",\"id\":2}",
    ))
    .await
    .unwrap();
    assert_eq!(recv(&mut w).await.unwrap()["re"], 1);
    assert_eq!(recv(&mut w).await.unwrap()["re"], 2);

    // A gesture sent over TCP is asked about on the WebSocket, answered there, and the
    // TCP client hears it learned.
    let (mut tcp, _) = Client::connect(server.addr).await;
    let take = common::letter_stream("A", 1, 1, 0.0);
    tcp.send(common::gesture_request("glove-1", &take)).await;
    let query = recv_until(&mut w, |m| m["type"] == "query").await;
    assert_eq!(query["stream"], "glove-1");
    send(&mut w, json!({"type":"new","qid":query["qid"],"label":"A","id":"n1"})).await;
    let ok = recv_until(&mut w, |m| m["re"] == "n1").await;
    assert_eq!(
        (ok["type"].as_str(), ok["created"].as_bool()),
        (Some("ok"), Some(true)),
        "{ok}"
    );
    let learned = tcp.recv_type("learned").await;
    assert_eq!(learned["gesture"], "A");
    drop(w);
    server.stop().await;
}

#[tokio::test]
async fn another_sites_page_cannot_open_the_websocket() {
    let dir = tempfile::tempdir().unwrap();
    let (server, http) = web_server(ServerConfig::new(dir.path().into())).await;
    for (host, origin) in [
        (None, Some("http://evil.example")),
        (None, Some("null")),
        (Some("rebound.example"), Some("http://rebound.example")),
        (Some("rebound.example"), None),
    ] {
        let refused = ws_with(http, host, origin).await;
        match refused {
            Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 403, "{host:?} {origin:?}"),
            other => panic!("{host:?} {origin:?} was let in: {:?}", other.map(|_| ())),
        }
    }
    // A script (no Origin) on this machine is let in, as over TCP.
    let mut w = ws_with(http, None, None).await.unwrap();
    assert_eq!(recv(&mut w).await.unwrap()["type"], "hello");
    server.stop().await;
}

#[tokio::test]
async fn with_a_token_the_websocket_holds_back_everything_until_a_good_hello() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().into());
    let token = "a-token-of-20-bytes!";
    config.token = Some(token.into());
    config.hello_timeout = Duration::from_millis(500);
    let (server, http) = web_server(config).await;
    // Any host is served with a token; the page then asks for it.
    assert_eq!(get(http, "/", "lab-pc:8080", None).await.0, 200);

    // A request before hello closes the socket with unauthorized.
    let (mut w, hello) = ws(http).await;
    assert_eq!(hello["auth_required"], true);
    send(&mut w, json!({"type":"list","id":"l1"})).await;
    let e = recv(&mut w).await.unwrap();
    assert_eq!(
        (e["code"].as_str(), e["fatal"].as_bool()),
        (Some("unauthorized"), Some(true)),
        "{e}"
    );
    assert!(recv(&mut w).await.is_none(), "closed after the error");

    // A wrong token: unauthorized, closed.
    let (mut w, _) = ws(http).await;
    send(
        &mut w,
        json!({"type":"hello","proto":1,"token":"not-the-token-at-all","id":"h"}),
    )
    .await;
    assert_eq!(recv(&mut w).await.unwrap()["code"], "unauthorized");
    assert!(recv(&mut w).await.is_none());

    // Silence: closed at the hello deadline.
    let (mut w, _) = ws(http).await;
    let e = recv(&mut w).await.unwrap();
    assert!(e["message"].as_str().unwrap().contains("no hello"), "{e}");

    // The right token: served, pushes and all. (The wrong one above spaces this address's
    // checks 200 ms apart.)
    tokio::time::sleep(Duration::from_millis(250)).await;
    let (mut w, _) = ws(http).await;
    send(&mut w, json!({"type":"hello","proto":1,"token":token,"id":"h"})).await;
    assert_eq!(recv(&mut w).await.unwrap(), json!({"type":"ok","re":"h"}));
    send(&mut w, json!({"type":"list","id":"l1"})).await;
    assert_eq!(recv(&mut w).await.unwrap()["total"], 0);
    server.stop().await;
}

#[tokio::test]
async fn websockets_close_with_the_server_and_frames_past_the_limit_close_the_socket() {
    let dir = tempfile::tempdir().unwrap();
    let (server, http) = web_server(ServerConfig::new(dir.path().into())).await;
    // Twice the line limit and more: the socket is closed rather than the frame held.
    let (mut w, _) = ws(http).await;
    let huge = "x".repeat(3 * gestured::protocol::DEFAULT_MAX_LINE);
    let _ = w.send(Message::text(huge)).await;
    assert!(recv(&mut w).await.is_none(), "closed");
    // A stopping server tells its WebSocket clients, as its TCP ones.
    let (mut w, _) = ws(http).await;
    let stopped = tokio::spawn(server.stop());
    let e = recv(&mut w).await.expect("the error that closes it");
    assert_eq!(e["code"], "shutting_down", "{e}");
    assert!(recv(&mut w).await.is_none());
    stopped.await.unwrap();
}

#[tokio::test]
async fn signal_pushes_go_only_to_who_asks_and_examples_come_back_thinned() {
    let dir = tempfile::tempdir().unwrap();
    let (server, _http) = web_server(ServerConfig::new(dir.path().into())).await;
    let (mut watcher, _) = Client::connect(server.addr).await;
    let r = watcher
        .call(json!({"type":"subscribe","topics":["signal","query"]}), "s")
        .await;
    assert_eq!(r["topics"], json!(["signal", "query"]));
    let (mut bystander, _) = Client::connect(server.addr).await;
    let (mut glove, _) = Client::connect(server.addr).await;
    let take = common::letter_stream("L", 1, 10, 0.0);
    common::send_readings(&mut glove, "glove-1", &take, 0).await;

    // The watcher sees the stream, thinned to one reading per 20 ms, values to hundredths.
    let mut times = Vec::new();
    while times.last().is_none_or(|&t| t < take.last().unwrap().0 - 20.0) {
        let s = watcher.recv_type("signal").await;
        assert_eq!(s["stream"], "glove-1");
        let (t, v) = (s["t_ms"].as_array().unwrap(), s["values"].as_array().unwrap());
        assert_eq!(t.len(), v.len());
        for (t, v) in t.iter().zip(v) {
            assert_eq!(v.as_array().unwrap().len(), 22);
            for x in v.as_array().unwrap() {
                let x = x.as_f64().unwrap();
                assert!((x * 100.0 - (x * 100.0).round()).abs() < 1e-6, "{x}");
            }
            times.push(t.as_f64().unwrap());
        }
    }
    assert_eq!(times[0], take[0].0);
    assert!(times.windows(2).all(|w| w[1] - w[0] >= 20.0), "{times:?}");
    assert!(
        times.len() as f64 >= 0.8 * (take.last().unwrap().0 - take[0].0) / 20.0,
        "{} readings",
        times.len()
    );
    // Nobody else asked: the bystander has the query but never a signal.
    let query = bystander.recv_type("query").await;
    bystander.call(json!({"type":"ping"}), "p").await;
    assert!(
        bystander.pending().iter().all(|m| m["type"] != "signal"),
        "{:?}",
        bystander.pending()
    );

    // Taught, the example's readings come back at most `points` of them, ends kept.
    let r = bystander
        .call(json!({"type":"new","qid":query["qid"],"label":"halt"}), "n")
        .await;
    let id = r["example"].clone();
    let e = bystander
        .call(json!({"type":"example","gesture":"halt","example":id,"points":10}), "x")
        .await;
    assert_eq!(e["type"], "ok", "{e}");
    let n = e["readings"].as_u64().unwrap() as usize;
    assert!(n > 10, "{e}");
    let t = e["t_ms"].as_array().unwrap();
    assert_eq!((t.len(), e["values"].as_array().unwrap().len()), (10, 10));
    let segment_start = query["span"]["start_ms"].as_f64().unwrap();
    let segment_end = query["span"]["end_ms"].as_f64().unwrap();
    assert_eq!(
        (t[0].as_f64().unwrap(), t[9].as_f64().unwrap()),
        (segment_start, segment_end)
    );
    for (req, code) in [
        (
            json!({"type":"example","gesture":"halt","example":id,"points":1}),
            "bad_value",
        ),
        (
            json!({"type":"example","gesture":"halt","example":id,"points":1001}),
            "bad_value",
        ),
        (json!({"type":"example","gesture":"halt","example":999}), "not_found"),
        (json!({"type":"example","gesture":"nope","example":id}), "not_found"),
    ] {
        let r = bystander.call(req.clone(), "bad").await;
        assert_eq!(r["code"], code, "{req} -> {r}");
    }
    server.stop().await;
}

#[tokio::test]
async fn idle_http_connections_are_bounded_and_cannot_crowd_out_the_tcp_port() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = ServerConfig::new(dir.path().into());
    config.max_connections = 3;
    let (server, http) = web_server(config).await;
    // Three connections that never send a request fill the web listener.
    let mut idle = Vec::new();
    for _ in 0..3 {
        idle.push(tokio::net::TcpStream::connect(http).await.unwrap());
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let host = http.to_string();
    let waiting = tokio::spawn(async move { get(http, "/", &host, None).await.0 });
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(!waiting.is_finished(), "a fourth connection was served beside three");
    // The protocol's own port is not theirs to take.
    let (mut tcp, _) = Client::connect(server.addr).await;
    assert_eq!(tcp.call(json!({"type":"ping"}), "p").await["pong"], true);
    // One closes: the waiting request is served.
    drop(idle.pop());
    assert_eq!(tokio::time::timeout(TIMEOUT, waiting).await.unwrap().unwrap(), 200);
    server.stop().await;
}
