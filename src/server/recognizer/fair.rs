//! The events waiting for the recognizer, served one client at a time in turn: a client
//! that pipelines slow requests (a batch retrain is tens of milliseconds) delays its own
//! replies, not another client's.

use std::collections::{HashMap, VecDeque};

use super::{ClientId, Event};

/// Most events taken from the channel ahead of being handled: past it, connections wait
/// on the bounded channel (and their sockets), as they would without this queue.
pub(super) const AHEAD: usize = 4096;

#[derive(Default)]
pub(super) struct Fair {
    /// Each client's events, in the order they came.
    clients: HashMap<ClientId, VecDeque<Event>>,
    /// The clients with events, in the order they are served.
    turns: VecDeque<ClientId>,
    /// Events of no client (ticks, training and actions done, shutdown), in order.
    others: VecDeque<Event>,
    len: usize,
}

impl Event {
    fn client(&self) -> Option<ClientId> {
        match self {
            Event::Connect { client, .. }
            | Event::Hello { client, .. }
            | Event::Disconnect { client }
            | Event::Request { client, .. }
            | Event::Reply { client, .. } => Some(*client),
            Event::Tick | Event::Trained | Event::ActionDone(_) | Event::Shutdown => None,
        }
    }
}

impl Fair {
    pub(super) fn len(&self) -> usize {
        self.len
    }

    pub(super) fn push(&mut self, event: Event) {
        self.len += 1;
        match event.client() {
            None => self.others.push_back(event),
            Some(client) => {
                let queue = self.clients.entry(client).or_default();
                if queue.is_empty() {
                    self.turns.push_back(client);
                }
                queue.push_back(event);
            }
        }
    }

    /// The next event: the server's own first (shutdown only once no client's is left),
    /// then the next client's in turn.
    pub(super) fn pop(&mut self) -> Option<Event> {
        let shutdown_waits = matches!(self.others.front(), Some(Event::Shutdown)) && !self.turns.is_empty();
        let event = match self.others.pop_front() {
            Some(e) if !shutdown_waits => Some(e),
            Some(shutdown) => {
                self.others.push_front(shutdown);
                self.next_client()
            }
            None => self.next_client(),
        };
        if event.is_some() {
            self.len -= 1;
        }
        event
    }

    fn next_client(&mut self) -> Option<Event> {
        let client = self.turns.pop_front()?;
        let queue = self.clients.get_mut(&client).expect("a client with a turn has events");
        let event = queue.pop_front();
        if queue.is_empty() {
            self.clients.remove(&client);
        } else {
            self.turns.push_back(client);
        }
        event
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::Request;

    fn ping(client: ClientId, id: u64) -> Event {
        Event::Request {
            client,
            id: Some(id.into()),
            request: Request::Ping {},
        }
    }

    fn who(e: &Event) -> (Option<ClientId>, Option<u64>) {
        match e {
            Event::Request { client, id, .. } => (Some(*client), id.as_ref().and_then(|v| v.as_u64())),
            other => (other.client(), None),
        }
    }

    #[test]
    fn clients_take_turns_and_keep_their_own_order() {
        let mut f = Fair::default();
        for i in 0..3 {
            f.push(ping(1, i));
        }
        f.push(ping(2, 10));
        f.push(Event::Shutdown);
        f.push(ping(2, 11));
        f.push(Event::Tick);
        assert_eq!(f.len(), 7);
        let mut order = Vec::new();
        while let Some(e) = f.pop() {
            order.push(who(&e));
        }
        assert_eq!(
            order,
            [
                (Some(1), Some(0)),
                (Some(2), Some(10)),
                (Some(1), Some(1)),
                (Some(2), Some(11)),
                (Some(1), Some(2)),
                (None, None),
                (None, None),
            ]
        );
        assert_eq!(f.len(), 0);
    }

    #[test]
    fn ticks_go_first_and_shutdown_last() {
        let mut f = Fair::default();
        f.push(ping(1, 0));
        f.push(Event::Shutdown);
        f.push(Event::Tick);
        assert!(
            matches!(f.pop(), Some(Event::Request { .. })),
            "shutdown waits for the clients"
        );
        assert!(matches!(f.pop(), Some(Event::Shutdown)));
        assert!(matches!(f.pop(), Some(Event::Tick)));
        assert!(f.pop().is_none());
    }
}
