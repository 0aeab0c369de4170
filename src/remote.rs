//! A connection to a recognizer, for programs that embed gestured's protocol: connect, say
//! hello, send requests with ids and await their typed replies, read the pushes.
//!
//! ```no_run
//! # async fn demo() -> Result<(), gestured::remote::ClientError> {
//! use gestured::protocol::{reply::Listing, Message, Request, Role};
//! use gestured::remote::{Client, Hello};
//!
//! let mut client = Client::connect("127.0.0.1:7878").await?;
//! client.hello(Hello::new(Role::Client).name("my tool")).await?;
//! let listing: Listing = client.call(Request::List { offset: 0, limit: None }).await?;
//! println!("{} gestures", listing.total);
//! while let Some(push) = client.next_push().await? {
//!     if let Message::Classified { gesture, decision, .. } = push {
//!         println!("{gesture:?}: {decision:?}");
//!     }
//! }
//! # Ok(()) }
//! ```
//!
//! One task owns a [`Client`]: a call reads until its reply comes, keeping the pushes it
//! reads meanwhile for [`Client::next_push`], in order.

use std::collections::VecDeque;
use std::time::Duration;

use serde::de::DeserializeOwned;
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader, Lines};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpStream, ToSocketAddrs};

use crate::protocol::{Device, ErrorCode, Message, Request, Role, PROTO_VERSION};

/// What can go wrong talking to a recognizer.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The socket failed.
    #[error("connection: {0}")]
    Io(#[from] std::io::Error),
    /// The server closed the connection.
    #[error("the server closed the connection")]
    Closed,
    /// Nothing came within the client's timeout.
    #[error("no message from the server within {0:?}")]
    Timeout(Duration),
    /// The server refused the request.
    #[error("{code}: {message}")]
    Refused {
        /// Its stable code.
        code: ErrorCode,
        /// For people.
        message: String,
    },
    /// A line that is no message of this protocol, or a reply of another shape than asked.
    #[error("cannot read the server's {what}: {cause}")]
    Decode {
        /// What was read.
        what: String,
        /// Why it did not decode.
        cause: serde_json::Error,
    },
    /// The server's first message was not its hello.
    #[error("the server's first message was not a hello: {0:?}")]
    NoHello(Box<Message>),
}

/// A client's hello, built up from its role.
#[derive(Clone, Debug)]
pub struct Hello {
    role: Role,
    name: Option<String>,
    token: Option<String>,
    session: Option<String>,
    device: Option<Device>,
    wall_ms: Option<f64>,
    require_empty_bank: bool,
}

impl Hello {
    /// A hello in this role, with nothing else said.
    pub fn new(role: Role) -> Self {
        Self {
            role,
            name: None,
            token: None,
            session: None,
            device: None,
            wall_ms: None,
            require_empty_bank: false,
        }
    }

    /// A name for the server's logs; a collector's stream.
    pub fn name(mut self, name: impl Into<String>) -> Self {
        self.name = Some(name.into());
        self
    }

    /// The shared token, where the server requires one.
    pub fn token(mut self, token: impl Into<String>) -> Self {
        self.token = Some(token.into());
        self
    }

    /// A collector's run, the same on each of its reconnections.
    pub fn session(mut self, session: impl Into<String>) -> Self {
        self.session = Some(session.into());
        self
    }

    /// The device whose readings the connection sends.
    pub fn device(mut self, device: Device) -> Self {
        self.device = Some(device);
        self
    }

    /// The sender's wall-clock time, ms since the Unix epoch (the server logs the skew).
    pub fn wall_ms(mut self, wall_ms: f64) -> Self {
        self.wall_ms = Some(wall_ms);
        self
    }

    /// Refuse the connection unless the bank has no gestures.
    pub fn require_empty_bank(mut self) -> Self {
        self.require_empty_bank = true;
        self
    }

    /// The request.
    pub fn request(self) -> Request {
        Request::Hello {
            proto: PROTO_VERSION,
            role: self.role,
            name: self.name,
            token: self.token,
            wall_ms: self.wall_ms,
            session: self.session,
            device: self.device,
            require_empty_bank: self.require_empty_bank,
            _server: None,
        }
    }
}

/// Whether a message is no reply to a request of its own: a push, or an error answering no
/// id (a refused reading).
fn is_push(m: &Message) -> bool {
    m.topic().is_some() || matches!(m, Message::Error { re: None, .. })
}

/// A connection to a recognizer.
pub struct Client {
    lines: Lines<BufReader<OwnedReadHalf>>,
    writer: OwnedWriteHalf,
    server: Message,
    next_id: u64,
    /// Pushes (and errors answering no id) read while waiting for a reply, oldest first.
    pushes: VecDeque<Message>,
    timeout: Option<Duration>,
}

impl Client {
    /// Connects and reads the server's hello.
    pub async fn connect(addr: impl ToSocketAddrs) -> Result<Self, ClientError> {
        let stream = TcpStream::connect(addr).await?;
        stream.set_nodelay(true)?;
        let (read, writer) = stream.into_split();
        let mut client = Self {
            lines: BufReader::new(read).lines(),
            writer,
            server: Message::Ok {
                re: None,
                detail: Default::default(),
            },
            next_id: 0,
            pushes: VecDeque::new(),
            timeout: None,
        };
        match client.read().await? {
            hello @ Message::Hello { .. } => client.server = hello,
            other => return Err(ClientError::NoHello(Box::new(other))),
        }
        Ok(client)
    }

    /// Makes every wait for a message fail after `timeout` (by default one waits for good).
    pub fn with_timeout(mut self, timeout: Duration) -> Self {
        self.timeout = Some(timeout);
        self
    }

    /// The server's hello: its version, the channels its codebook takes, and its limits.
    pub fn server(&self) -> &Message {
        &self.server
    }

    /// Says hello (needed first where the server requires a token).
    pub async fn hello(&mut self, hello: Hello) -> Result<(), ClientError> {
        self.call::<crate::protocol::reply::Welcomed>(hello.request())
            .await
            .map(drop)
    }

    /// Sends `request` with an id of its own and returns its reply as `R`, the reply type of
    /// the request's kind ([`crate::protocol::reply`]); an error reply is
    /// [`ClientError::Refused`].
    pub async fn call<R: DeserializeOwned>(&mut self, request: Request) -> Result<R, ClientError> {
        let kind = request.kind();
        let message = self.call_message(request).await?;
        match message.ok_detail::<R>().expect("an ok reply") {
            Ok(r) => Ok(r),
            Err(cause) => Err(ClientError::Decode {
                what: format!("reply to {kind}"),
                cause,
            }),
        }
    }

    /// Sends `request` with an id of its own and returns its `ok` reply as it came.
    pub async fn call_message(&mut self, request: Request) -> Result<Message, ClientError> {
        self.next_id += 1;
        let id = Value::from(self.next_id);
        self.write(&request, Some(id.clone())).await?;
        let re = Some(id);
        match self
            .wait(|m| matches!(m, Message::Ok { re: r, .. } | Message::Error { re: r, .. } if *r == re))
            .await?
        {
            Message::Error { code, message, .. } => Err(ClientError::Refused { code, message }),
            ok => Ok(ok),
        }
    }

    /// Sends `request` with no id, waiting for nothing (readings, whose only reply is a
    /// refusal, which comes as a push-like [`Message::Error`]).
    pub async fn send(&mut self, request: &Request) -> Result<(), ClientError> {
        self.write(request, None).await
    }

    /// Sends `request` with the id given, waiting for nothing: the reply comes to
    /// [`Self::next_message`].
    pub async fn send_with_id(&mut self, request: &Request, id: Value) -> Result<(), ClientError> {
        self.write(request, Some(id)).await
    }

    /// Sends a line as it is, for a tool that passes on what a person typed.
    pub async fn send_line(&mut self, line: &str) -> Result<(), ClientError> {
        self.writer.write_all(line.as_bytes()).await?;
        self.writer.write_all(b"\n").await?;
        Ok(())
    }

    /// The next message of any kind (replies too), the pushes kept by earlier waits first;
    /// `None` when the server has closed the connection. Safe to cancel (in a `select!`).
    pub async fn next_message(&mut self) -> Result<Option<Message>, ClientError> {
        if let Some(m) = self.pushes.pop_front() {
            return Ok(Some(m));
        }
        match self.read().await {
            Ok(m) => Ok(Some(m)),
            Err(ClientError::Closed) => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// The next push (or error answering no id), in the order the server sent them;
    /// `None` when the server has closed the connection.
    pub async fn next_push(&mut self) -> Result<Option<Message>, ClientError> {
        if let Some(m) = self.pushes.pop_front() {
            return Ok(Some(m));
        }
        loop {
            match self.read().await {
                Ok(m) if is_push(&m) => return Ok(Some(m)),
                // A reply nobody waits for any more (its call was cancelled).
                Ok(_) => continue,
                Err(ClientError::Closed) => return Ok(None),
                Err(e) => return Err(e),
            }
        }
    }

    /// The first message `want` takes, from the pushes kept or as read; the pushes read
    /// meanwhile are kept for [`Self::next_push`], in order.
    pub async fn wait(&mut self, want: impl Fn(&Message) -> bool) -> Result<Message, ClientError> {
        if let Some(i) = self.pushes.iter().position(&want) {
            return Ok(self.pushes.remove(i).expect("found"));
        }
        loop {
            match self.read().await? {
                m if want(&m) => return Ok(m),
                m if is_push(&m) => self.pushes.push_back(m),
                _ => {}
            }
        }
    }

    async fn write(&mut self, request: &Request, id: Option<Value>) -> Result<(), ClientError> {
        let mut line = request.line_with_id(id);
        line.push('\n');
        self.writer.write_all(line.as_bytes()).await?;
        Ok(())
    }

    async fn read(&mut self) -> Result<Message, ClientError> {
        let next = self.lines.next_line();
        let line = match self.timeout {
            Some(t) => tokio::time::timeout(t, next)
                .await
                .map_err(|_| ClientError::Timeout(t))?,
            None => next.await,
        }?;
        let line = line.ok_or(ClientError::Closed)?;
        serde_json::from_str(&line).map_err(|cause| ClientError::Decode {
            what: format!("line {line:?}"),
            cause,
        })
    }
}
