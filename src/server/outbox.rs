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

    /// Moves every line queued now (after at least one, waiting for it) into `batch`, up to
    /// `max` bytes unless the first line alone is longer: one write for a burst of pushes.
    /// `false` once every sender is gone and the queue is empty.
    pub async fn recv_batch(&mut self, batch: &mut Vec<u8>, max: usize) -> bool {
        let Some(first) = self.rx.recv().await else {
            return false;
        };
        batch.extend_from_slice(first.as_bytes());
        while batch.len() < max {
            match self.rx.try_recv() {
                Ok(line) => batch.extend_from_slice(line.as_bytes()),
                Err(_) => break,
            }
        }
        true
    }

    /// Marks `bytes` of queued lines as written, freeing them.
    pub fn written(&self, bytes: usize) {
        self.queued.fetch_sub(bytes, Ordering::AcqRel);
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
        inbox.written(line.len());
        assert!(out.send("1".into()));
        assert_eq!(out.queued(), 6);
    }

    #[tokio::test]
    async fn a_batch_takes_what_is_queued_up_to_its_size() {
        let (out, mut inbox) = outbox(100);
        for line in ["ab\n", "cd\n", "ef\n"] {
            assert!(out.send(line.into()));
        }
        let mut batch = Vec::new();
        assert!(inbox.recv_batch(&mut batch, 5).await);
        assert_eq!(batch, b"ab\ncd\n", "stops once past 5 bytes");
        batch.clear();
        assert!(inbox.recv_batch(&mut batch, 5).await);
        assert_eq!(batch, b"ef\n");
        drop(out);
        assert!(!inbox.recv_batch(&mut batch, 5).await, "closed and empty");
    }
}
