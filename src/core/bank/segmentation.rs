//! How streams are cut into gestures, as the bank keeps it: a server-wide choice and a
//! choice per stream name, so that a switch made by a client outlives a restart.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::BankError;

/// Most streams that may have a choice of their own: names come from clients, and each
/// one is stored with the bank.
pub const MAX_STREAM_CHOICES: usize = 1024;

/// How a stream is cut into gestures.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Segmentation {
    /// A gesture ends when the hand has been still ([`crate::core::segment`]).
    Stillness,
    /// Taught gestures are found as the stream flows, with no stillness between them
    /// ([`crate::core::spot`]); stillness still cuts what the spotter did not find, so
    /// that an untaught gesture is asked about.
    Spotting,
}

impl Segmentation {
    /// The name on the wire and in logs.
    pub fn as_str(self) -> &'static str {
        match self {
            Segmentation::Stillness => "stillness",
            Segmentation::Spotting => "spotting",
        }
    }
}

/// The choices made by request. Where there is none, the server's command line decides.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Segmentations {
    /// For every stream without a choice of its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub server: Option<Segmentation>,
    /// Per stream name.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub streams: BTreeMap<String, Segmentation>,
}

impl Segmentations {
    /// Whether no choice was made.
    pub fn is_empty(&self) -> bool {
        self.server.is_none() && self.streams.is_empty()
    }

    /// The server-wide mode: its choice, else `default` (the command line's).
    pub fn server_mode(&self, default: Segmentation) -> Segmentation {
        self.server.unwrap_or(default)
    }

    /// The mode of `stream`: its own choice, else the server-wide mode.
    pub fn mode(&self, stream: &str, default: Segmentation) -> Segmentation {
        self.streams
            .get(stream)
            .copied()
            .unwrap_or_else(|| self.server_mode(default))
    }

    /// Checks, without changing anything, that [`Self::set`] would succeed.
    pub fn check(&self, stream: Option<&str>, mode: Option<Segmentation>) -> Result<(), BankError> {
        match (stream, mode) {
            (Some(s), Some(_)) if !self.streams.contains_key(s) && self.streams.len() >= MAX_STREAM_CHOICES => {
                Err(BankError::TooManyStreamChoices)
            }
            _ => Ok(()),
        }
    }

    /// Sets (or with `None` clears) the choice for one stream or, with no stream, the
    /// server's.
    pub fn set(&mut self, stream: Option<&str>, mode: Option<Segmentation>) -> Result<(), BankError> {
        self.check(stream, mode)?;
        match (stream, mode) {
            (None, m) => self.server = m,
            (Some(s), Some(m)) => {
                self.streams.insert(s.to_string(), m);
            }
            (Some(s), None) => {
                self.streams.remove(s);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Segmentation::*;

    #[test]
    fn a_stream_takes_its_own_choice_then_the_servers_then_the_command_lines() {
        let mut s = Segmentations::default();
        assert_eq!(s.mode("a", Stillness), Stillness);
        assert_eq!(s.mode("a", Spotting), Spotting);
        s.set(None, Some(Spotting)).unwrap();
        assert_eq!(s.mode("a", Stillness), Spotting);
        s.set(Some("a"), Some(Stillness)).unwrap();
        assert_eq!(s.mode("a", Stillness), Stillness);
        assert_eq!(s.mode("b", Stillness), Spotting);
        s.set(Some("a"), None).unwrap();
        s.set(None, None).unwrap();
        assert!(s.is_empty());
        assert_eq!(s.mode("a", Spotting), Spotting);
    }

    #[test]
    fn choices_past_the_limit_are_refused_but_changing_or_clearing_one_is_not() {
        let mut s = Segmentations::default();
        for i in 0..MAX_STREAM_CHOICES {
            s.set(Some(&format!("s{i}")), Some(Spotting)).unwrap();
        }
        let before = s.clone();
        assert!(matches!(
            s.set(Some("one-more"), Some(Spotting)),
            Err(BankError::TooManyStreamChoices)
        ));
        assert_eq!(s, before);
        s.set(Some("s0"), Some(Stillness)).unwrap();
        s.set(Some("s1"), None).unwrap();
        s.set(Some("one-more"), Some(Spotting)).unwrap();
        assert_eq!(s.streams.len(), MAX_STREAM_CHOICES);
    }

    #[test]
    fn the_stored_form_omits_what_was_never_chosen() {
        let mut s = Segmentations::default();
        assert_eq!(serde_json::to_string(&s).unwrap(), "{}");
        s.set(Some("glove-1"), Some(Spotting)).unwrap();
        let json = serde_json::to_string(&s).unwrap();
        assert_eq!(json, r#"{"streams":{"glove-1":"spotting"}}"#);
        assert_eq!(serde_json::from_str::<Segmentations>(&json).unwrap(), s);
    }
}
