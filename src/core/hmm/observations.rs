//! Observation sequences: T steps of one symbol per stream, time-major.

use serde::{Deserialize, Serialize};

use super::{HmmError, Symbol};

/// A sequence of T observations over S streams, stored time-major.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(try_from = "ObservationsFile")]
pub struct Observations {
    streams: usize,
    symbols: Vec<Symbol>,
}

/// [`Observations`] as stored, checked by [`Observations::new`] when read: a bank file's
/// sequence of 0 streams, or of symbols that do not split into its streams, is refused
/// rather than left to divide by zero or hide a partial step.
#[derive(Deserialize)]
struct ObservationsFile {
    streams: usize,
    symbols: Vec<Symbol>,
}

impl TryFrom<ObservationsFile> for Observations {
    type Error = HmmError;
    fn try_from(raw: ObservationsFile) -> Result<Self, HmmError> {
        Self::new(raw.streams, raw.symbols)
    }
}

impl Observations {
    /// Builds a sequence from time-major symbols (`symbols.len()` must be a multiple of `streams`).
    pub fn new(streams: usize, symbols: Vec<Symbol>) -> Result<Self, HmmError> {
        if streams == 0 || !symbols.len().is_multiple_of(streams) {
            return Err(HmmError::BadObservation(format!(
                "{} symbols do not split into {streams} streams",
                symbols.len()
            )));
        }
        Ok(Self { streams, symbols })
    }

    /// The same steps with only some of the streams, in the order given.
    ///
    /// # Panics
    /// If `streams` is empty or names a stream the sequence does not have.
    pub fn select(&self, streams: &[usize]) -> Observations {
        assert!(
            !streams.is_empty() && streams.iter().all(|&s| s < self.streams),
            "bad streams"
        );
        let symbols = self
            .symbols
            .chunks_exact(self.streams)
            .flat_map(|step| streams.iter().map(|&s| step[s]))
            .collect();
        Observations {
            streams: streams.len(),
            symbols,
        }
    }

    /// A single-stream sequence.
    pub fn single(symbols: Vec<Symbol>) -> Self {
        Self { streams: 1, symbols }
    }

    /// Number of time steps T.
    pub fn len(&self) -> usize {
        self.symbols.len() / self.streams
    }

    /// True when there are no time steps.
    pub fn is_empty(&self) -> bool {
        self.symbols.is_empty()
    }

    /// Number of streams S.
    pub fn streams(&self) -> usize {
        self.streams
    }

    /// The S symbols observed at time `t`.
    pub fn step(&self, t: usize) -> &[Symbol] {
        &self.symbols[t * self.streams..(t + 1) * self.streams]
    }

    /// Whether every symbol is inside its stream's alphabet, for as many streams: one
    /// pass, which for one stream takes the maximum (vectorised), where a test per symbol
    /// at a time would not be. The E-step's and scoring's kernels read the tables at the
    /// columns that symbols name unchecked, and ask this of every sequence.
    pub(super) fn inside(&self, alphabet: &[usize]) -> bool {
        if let [k] = alphabet {
            return (self.symbols.iter().fold(0, |a, &s| a.max(s)) as usize) < *k;
        }
        self.symbols
            .chunks_exact(alphabet.len())
            .all(|step| step.iter().zip(alphabet).all(|(&s, &k)| (s as usize) < k))
    }

    /// Checks that the sequence has one stream per alphabet and only symbols within each.
    pub fn check_alphabet(&self, alphabet: &[usize]) -> Result<(), HmmError> {
        if self.streams != alphabet.len() {
            return Err(HmmError::BadObservation(format!(
                "{} streams, the alphabet has {}",
                self.streams,
                alphabet.len()
            )));
        }
        if self.inside(alphabet) {
            return Ok(());
        }
        // Some symbol is outside: find the first, for the message.
        for t in 0..self.len() {
            for (s, &sym) in self.step(t).iter().enumerate() {
                if sym as usize >= alphabet[s] {
                    return Err(HmmError::BadObservation(format!(
                        "symbol {sym} at t={t} is outside stream {s}'s alphabet of {}",
                        alphabet[s]
                    )));
                }
            }
        }
        Ok(())
    }

    /// All symbols, time-major.
    pub fn as_slice(&self) -> &[Symbol] {
        &self.symbols
    }

    /// Appends one time step.
    ///
    /// # Panics
    /// If `step.len()` differs from the number of streams.
    pub fn push(&mut self, step: &[Symbol]) {
        assert_eq!(step.len(), self.streams, "wrong number of streams");
        self.symbols.extend_from_slice(step);
    }
}
