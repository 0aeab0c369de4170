//! What a connection says of itself: its hello (role, stream, device) and the pushes it
//! subscribes to.

use crate::protocol::reply::Subscribed;
use crate::protocol::{Device, ErrorCode, ProtoError, Role, Topic};

use super::{proto_err, ClientId, Recognizer};

impl Recognizer {
    /// A hello (its token was checked before): refused on a bank with gestures when it
    /// requires an empty one (and the connection closed, so that nothing it sends after is
    /// done), and for a device the codebook does not take unless the bank may fit one of
    /// its own; a collector's hello names its stream and run.
    pub(super) fn hello(
        &mut self,
        client: ClientId,
        role: Role,
        name: Option<String>,
        session: Option<String>,
        device: Option<Device>,
        require_empty_bank: bool,
    ) -> Result<(), ProtoError> {
        if require_empty_bank && !self.bank.is_empty() {
            if let Some(c) = self.clients.get_mut(&client) {
                c.closing = true;
                c.finish.notify_one();
            }
            return Err(proto_err(
                ErrorCode::BankNotEmpty,
                format!(
                    "this bank has {} gestures, and the hello requires an empty one: give the server a bank of its own (gestured serve --bank \"$(mktemp -d)\")",
                    self.bank.len()
                ),
            ));
        }
        if let Some(d) = device.filter(|d| d.channels.len() != self.encoder.channels()) {
            if !self.may_fit_codebook() {
                return Err(proto_err(
                    ErrorCode::WrongChannels,
                    format!(
                        "device {:?} has {} channels, but this server's codebook takes {}: give the server a codebook made for this device (gestured codebook on its recordings, then serve --codebook FILE)",
                        d.name,
                        d.channels.len(),
                        self.encoder.channels()
                    ),
                ));
            }
            self.adopt_device(&d)?;
        }
        match (role, name, session) {
            (Role::Collector, Some(stream), Some(session)) => self.collector_hello(client, &stream, session),
            _ => Ok(()),
        }
    }

    /// Sets the pushes a connection gets.
    pub(super) fn subscribe(&mut self, client: ClientId, topics: Vec<Topic>) -> Subscribed {
        if let Some(c) = self.clients.get_mut(&client) {
            c.topics = topics.iter().copied().collect();
        }
        self.watch_signals();
        Subscribed { topics }
    }
}
