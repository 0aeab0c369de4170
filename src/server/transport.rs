//! What a connection runs over. The connection's code (framing, hello and token, limits,
//! the outbound queue) is one for every transport; a transport only moves the bytes of
//! lines in and out. TCP is here; the web layer's WebSocket is in [`crate::web`].

use std::future::Future;
use std::io;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::TcpStream;

use crate::protocol::framing::LineFramer;

/// A connection's two directions.
pub trait Transport: Send + 'static {
    /// What arrives.
    type Reader: Inbound;
    /// What is sent.
    type Writer: Outbound;
    /// Splits it so that reading and writing go on at once.
    fn split(self) -> (Self::Reader, Self::Writer);
}

/// The incoming direction.
pub trait Inbound: Send + 'static {
    /// Waits for bytes and pushes them into `framer`; `Ok(false)` once the peer has closed.
    /// Cancel-safe: nothing is pushed unless it returns.
    fn read_into(&mut self, framer: &mut LineFramer) -> impl Future<Output = io::Result<bool>> + Send;
}

/// The outgoing direction.
pub trait Outbound: Send + 'static {
    /// Writes whole lines, each ending in `\n`.
    fn write_lines(&mut self, lines: &[u8]) -> impl Future<Output = io::Result<()>> + Send;
    /// Closes this direction, telling the peer.
    fn close(self) -> impl Future<Output = ()> + Send;
}

/// A TCP connection and its peer.
pub struct Tcp(pub TcpStream);

/// The reading half of a TCP connection, with its buffer.
pub struct TcpReader {
    half: OwnedReadHalf,
    buf: Box<[u8]>,
}

impl Transport for Tcp {
    type Reader = TcpReader;
    type Writer = OwnedWriteHalf;

    fn split(self) -> (TcpReader, OwnedWriteHalf) {
        let (half, writer) = self.0.into_split();
        let buf = vec![0u8; 16 * 1024].into_boxed_slice();
        (TcpReader { half, buf }, writer)
    }
}

impl Inbound for TcpReader {
    async fn read_into(&mut self, framer: &mut LineFramer) -> io::Result<bool> {
        let n = self.half.read(&mut self.buf).await?;
        framer.push(&self.buf[..n]);
        Ok(n > 0)
    }
}

impl Outbound for OwnedWriteHalf {
    async fn write_lines(&mut self, lines: &[u8]) -> io::Result<()> {
        self.write_all(lines).await
    }

    async fn close(mut self) {
        let _ = self.shutdown().await;
    }
}
