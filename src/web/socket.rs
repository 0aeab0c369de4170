//! A WebSocket as a connection's transport: one protocol line per text frame, each way.

use std::io;

use axum::extract::ws::{Message, WebSocket};
use futures_util::stream::{SplitSink, SplitStream};
use futures_util::{SinkExt, StreamExt};

use crate::protocol::framing::LineFramer;
use crate::server::transport::{Inbound, Outbound, Transport};

/// An upgraded WebSocket, served as a connection.
pub struct Socket(pub(super) WebSocket);

/// Frames arriving.
pub struct Reader(SplitStream<WebSocket>);

/// Frames going out.
pub struct Writer(SplitSink<WebSocket, Message>);

impl Transport for Socket {
    type Reader = Reader;
    type Writer = Writer;

    fn split(self) -> (Reader, Writer) {
        let (tx, rx) = self.0.split();
        (Reader(rx), Writer(tx))
    }
}

impl Inbound for Reader {
    async fn read_into(&mut self, framer: &mut LineFramer) -> io::Result<bool> {
        // Each frame ends a line, so the framer's limit and errors are the TCP path's; a
        // frame holding several lines is several requests, as it would be over TCP.
        let mut line = |bytes: &[u8]| {
            framer.push(bytes);
            framer.push(b"\n");
        };
        match self.0.next().await {
            None | Some(Ok(Message::Close(_))) => Ok(false),
            Some(Err(e)) => Err(io::Error::other(e)),
            Some(Ok(Message::Text(t))) => {
                line(t.as_bytes());
                Ok(true)
            }
            Some(Ok(Message::Binary(b))) => {
                line(&b);
                Ok(true)
            }
            // Pings are answered by the WebSocket layer; they show the peer is there.
            Some(Ok(Message::Ping(_) | Message::Pong(_))) => Ok(true),
        }
    }
}

impl Outbound for Writer {
    async fn write_lines(&mut self, lines: &[u8]) -> io::Result<()> {
        for line in lines.split(|&b| b == b'\n').filter(|l| !l.is_empty()) {
            let text = std::str::from_utf8(line).map_err(io::Error::other)?;
            self.0
                .feed(Message::Text(text.into()))
                .await
                .map_err(io::Error::other)?;
        }
        self.0.flush().await.map_err(io::Error::other)
    }

    async fn close(mut self) {
        let _ = self.0.close().await;
    }
}
