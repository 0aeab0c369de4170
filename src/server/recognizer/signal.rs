//! The `signal` topic: each followed stream's readings, thinned, pushed a few times a second
//! to the clients that asked (the web page's live plots). Nothing is kept while nobody does.

use crate::protocol::{Message, Topic};

use super::info::hundredths;
use super::Recognizer;

/// Readings closer together than this are not sent (50 a second at most).
const EVERY_MS: f64 = 20.0;

/// Most readings of one stream held between two pushes, should pushes fall behind.
const MOST_HELD: usize = 256;

/// A stream's readings waiting to be pushed.
#[derive(Debug, Default)]
pub(super) struct Tap {
    last_ms: Option<f64>,
    t_ms: Vec<f64>,
    values: Vec<Vec<f64>>,
}

impl Tap {
    /// Keeps a reading if it is far enough from the last one kept (or the stream's clock
    /// went back, as when its collector restarted).
    pub(super) fn offer(&mut self, t_ms: f64, values: &[f64]) {
        let due = self.last_ms.is_none_or(|last| t_ms - last >= EVERY_MS || t_ms < last);
        if due && self.t_ms.len() < MOST_HELD {
            self.last_ms = Some(t_ms);
            self.t_ms.push(t_ms);
            self.values.push(hundredths(values));
        }
    }

    fn take(&mut self) -> Option<(Vec<f64>, Vec<Vec<f64>>)> {
        (!self.t_ms.is_empty()).then(|| (std::mem::take(&mut self.t_ms), std::mem::take(&mut self.values)))
    }
}

impl Recognizer {
    /// Whether anyone wants `signal` pushes, looked at again whenever that may change.
    pub(super) fn watch_signals(&mut self) {
        self.signal_watched = self.clients.values().any(|c| c.topics.contains(&Topic::Signal));
    }

    /// Pushes every stream's readings kept since the last time.
    pub(super) fn push_signals(&mut self) {
        self.watch_signals();
        let mut taken = Vec::new();
        for (name, state) in &mut self.streams {
            if let Some(t) = state.tap.take() {
                taken.push((name.clone(), t));
            }
        }
        if !self.signal_watched {
            return;
        }
        taken.sort_by(|a, b| a.0.cmp(&b.0));
        for (stream, (t_ms, values)) in taken {
            let seq = self.next_seq();
            self.push(Message::Signal {
                seq,
                stream,
                t_ms,
                values,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tap_keeps_one_reading_per_interval_and_follows_a_clock_that_restarts() {
        let mut tap = Tap::default();
        for i in 0..10 {
            tap.offer(i as f64 * 10.0, &[i as f64 + 0.123]);
        }
        let (t, v) = tap.take().unwrap();
        assert_eq!(t, vec![0.0, 20.0, 40.0, 60.0, 80.0]);
        assert_eq!(v[1], vec![2.12]);
        assert!(tap.take().is_none());
        tap.offer(85.0, &[0.0]);
        tap.offer(100.0, &[0.0]);
        tap.offer(5.0, &[0.0]);
        assert_eq!(tap.take().unwrap().0, vec![100.0, 5.0]);
    }

    #[test]
    fn a_tap_holds_a_bounded_number_of_readings() {
        let mut tap = Tap::default();
        for i in 0..10 * MOST_HELD {
            tap.offer(i as f64 * EVERY_MS, &[1.0]);
        }
        assert_eq!(tap.take().unwrap().0.len(), MOST_HELD);
    }
}
