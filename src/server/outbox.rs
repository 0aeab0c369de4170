//! A client's outbound queue, bounded in bytes rather than messages: a client that does not
//! read is found out by how much it has left unread, whatever the size of its messages.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

use tokio::sync::mpsc;

/// The sending side, held by the recognizer and the connection.
#[derive(Clone, Debug)]
pub struct Outbox {
    tx: mpsc::UnboundedSender<Arc<str>>,
    queued: Arc<AtomicUsize>,
    limit: usize,
}

/// The receiving side, drained by the connection's writer.
#[derive(Debug)]
pub struct Inbox {
    rx: mpsc::UnboundedReceiver<Arc<str>>,
    queued: Arc<AtomicUsize>,
}

/// A queue that holds at most `limit` bytes not yet written.
pub fn outbox(limit: usize) -> (Outbox, Inbox) {
    let (tx, rx) = mpsc::unbounded_channel();
    let queued = Arc::new(AtomicUsize::new(0));
    (
        Outbox {
            tx,
            queued: Arc::clone(&queued),
            limit,
        },
        Inbox { rx, queued },
    )
}

impl Outbox {
    /// Queues a line; `false` if that would pass the limit (the client is not reading) or
    /// the connection is gone. Nothing is queued then.
    pub fn send(&self, line: Arc<str>) -> bool {
        let len = line.len();
        let before = self.queued.fetch_add(len, Ordering::AcqRel);
        if before + len > self.limit || self.tx.send(line).is_err() {
            self.queued.fetch_sub(len, Ordering::AcqRel);
            return false;
        }
        true
    }

    /// Bytes queued and not yet written.
    pub fn queued(&self) -> usize {
        self.queued.load(Ordering::Acquire)
    }
}

impl Inbox {
    /// The next line to write; `None` once every sender is gone and the queue is empty.
    pub async fn recv(&mut self) -> Option<Arc<str>> {
        self.rx.recv().await
    }

    /// Marks a line as written, freeing its bytes.
    pub fn written(&self, line: &str) {
        self.queued.fetch_sub(line.len(), Ordering::AcqRel);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn the_limit_is_in_bytes() {
        let (out, mut inbox) = outbox(10);
        assert!(out.send("12345".into()));
        assert!(out.send("12345".into()));
        assert!(!out.send("1".into()), "over the limit");
        let line = inbox.recv().await.unwrap();
        inbox.written(&line);
        assert!(out.send("1".into()));
        assert_eq!(out.queued(), 6);
    }
}
