//! The symbols a set of training sequences uses. Baum-Welch only ever reads the emission
//! columns of those symbols, so it runs on tables restricted to them (plus one column that
//! stands for all the others): an M-step then costs what the examples use, not the whole
//! alphabet. One or two examples of 10-40 symbols use a few of a 64-word codebook's symbols.

use super::{Observations, Symbol};

/// Per stream, which symbols of the alphabet some sequence uses.
#[derive(Clone, Debug, PartialEq)]
pub(super) struct UsedSymbols {
    /// Per stream, the alphabet size K_s.
    alphabet: Vec<usize>,
    /// Per stream, the used symbols in increasing order.
    used: Vec<Vec<Symbol>>,
    /// Per stream, each symbol's index among the used ones (`UNUSED` if it is not used).
    index: Vec<Vec<Symbol>>,
}

/// `index` entry of a symbol no sequence uses.
const UNUSED: Symbol = Symbol::MAX;

impl UsedSymbols {
    /// The symbols `sequences` use, each of which must fit `alphabet`.
    pub(super) fn of(sequences: &[&Observations], alphabet: &[usize]) -> Self {
        let mut seen: Vec<Vec<bool>> = alphabet.iter().map(|&k| vec![false; k]).collect();
        for o in sequences {
            for step in o.as_slice().chunks_exact(alphabet.len()) {
                for (s, &sym) in step.iter().enumerate() {
                    seen[s][sym as usize] = true;
                }
            }
        }
        let mut used = Vec::with_capacity(alphabet.len());
        let mut index = Vec::with_capacity(alphabet.len());
        for flags in &seen {
            let mut stream_index = vec![UNUSED; flags.len()];
            let mut stream_used = Vec::new();
            for (sym, _) in flags.iter().enumerate().filter(|(_, &f)| f) {
                stream_index[sym] = stream_used.len() as Symbol;
                stream_used.push(sym as Symbol);
            }
            used.push(stream_used);
            index.push(stream_index);
        }
        Self {
            alphabet: alphabet.to_vec(),
            used,
            index,
        }
    }

    /// True when restricted tables would have at most three quarters of the columns of
    /// whole ones. Restricting costs a copy of the sequences and of the tables, which a
    /// smaller saving did not repay (measured in the history of docs/BENCHMARKS.md).
    pub(super) fn worth_restricting(&self) -> bool {
        let restricted: usize = (0..self.alphabet.len())
            .map(|s| self.used[s].len() + usize::from(self.unused(s) > 0))
            .sum();
        4 * restricted <= 3 * self.alphabet.iter().sum::<usize>()
    }

    /// The used symbols of `stream`, in increasing order.
    pub(super) fn used(&self, stream: usize) -> &[Symbol] {
        &self.used[stream]
    }

    /// Symbols of `stream` that no sequence uses.
    pub(super) fn unused(&self, stream: usize) -> usize {
        self.alphabet[stream] - self.used[stream].len()
    }

    /// `o` with every symbol replaced by its index among the used ones.
    ///
    /// # Panics
    /// If `o` has a symbol that none of the sequences this was built from has.
    pub(super) fn remap(&self, o: &Observations) -> Observations {
        let streams = self.alphabet.len();
        let symbols = o
            .as_slice()
            .iter()
            .enumerate()
            .map(|(i, &sym)| {
                let to = self.index[i % streams][sym as usize];
                assert_ne!(to, UNUSED, "symbol {sym} was not in the training set");
                to
            })
            .collect();
        Observations::new(streams, symbols).expect("same streams as the original")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_and_renumbers_the_symbols_in_use() {
        let a = Observations::new(2, vec![5, 0, 2, 1, 5, 1]).unwrap();
        let b = Observations::new(2, vec![7, 1]).unwrap();
        let used = UsedSymbols::of(&[&a, &b], &[8, 2]);
        assert_eq!(used.used(0), &[2, 5, 7]);
        assert_eq!(used.used(1), &[0, 1]);
        assert_eq!((used.unused(0), used.unused(1)), (5, 0));
        assert!(used.worth_restricting(), "4 columns of 10 would do");
        assert_eq!(used.remap(&a).as_slice(), &[1, 0, 0, 1, 1, 1]);
        assert_eq!(used.remap(&b).as_slice(), &[2, 1]);
        assert!(UsedSymbols::of(&[&a], &[6, 2]).used(0).len() == 2);
        let full = Observations::new(1, vec![0, 1, 2, 1]).unwrap();
        assert!(!UsedSymbols::of(&[&full], &[4]).worth_restricting(), "4 columns of 4");
    }
}
