//! Where each step of a batch reads the emission table and adds its counts, kept from one
//! E-step to the next: a fit's E-steps run the same batches in the same order, and
//! finding the columns again was a tenth of an E-step four sequences to a register.

use crate::core::hmm::Observations;

/// The E-steps of batches side by side, each with its own layout of a batch's columns.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(in crate::core::hmm) enum Kernel {
    /// `few_states`: four sequences, (T, 4).
    FewStates,
    /// `pairs`: two sequences, (T + ⌈T / 2⌉, 4).
    Pairs,
}

/// Each batch's columns, in the order the E-step asks for them. The sequences are
/// borrowed for as long as the cache lives, so a batch of the same sequences (by
/// address) under the same kernel has the same columns; the table's layout is the
/// accumulator's, fixed when it is made.
#[derive(Default)]
pub(in crate::core::hmm) struct Columns<'s> {
    batches: Vec<Batch<'s>>,
    /// The batch the E-step is at.
    next: usize,
}

struct Batch<'s> {
    kernel: Kernel,
    sequences: Vec<&'s Observations>,
    columns: Vec<usize>,
}

impl<'s> Columns<'s> {
    /// Back to the first batch, for a new E-step.
    pub(in crate::core::hmm) fn rewind(&mut self) {
        self.next = 0;
    }

    /// The columns of the E-step's next batch, `sequences` under `kernel`: the last
    /// E-step's where it had the same batch there, else `find`'s (from empty).
    pub(in crate::core::hmm) fn next(
        &mut self,
        kernel: Kernel,
        sequences: &[&'s Observations],
        find: impl FnOnce(&mut Vec<usize>),
    ) -> &[usize] {
        let at = self.next;
        self.next += 1;
        if at == self.batches.len() {
            self.batches.push(Batch {
                kernel,
                sequences: Vec::new(),
                columns: Vec::new(),
            });
        }
        let batch = &mut self.batches[at];
        let same = batch.kernel == kernel
            && batch.sequences.len() == sequences.len()
            && batch.sequences.iter().zip(sequences).all(|(a, b)| std::ptr::eq(*a, *b));
        if !same {
            batch.kernel = kernel;
            batch.sequences.clear();
            batch.sequences.extend_from_slice(sequences);
            batch.columns.clear();
            find(&mut batch.columns);
        }
        &batch.columns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_batch_is_found_once_until_it_changes() {
        let (a, b) = (Observations::single(vec![1, 2]), Observations::single(vec![1, 2]));
        let mut cache = Columns::default();
        let found = std::cell::Cell::new(0);
        let find = |marker: usize| {
            let found = &found;
            move |c: &mut Vec<usize>| {
                found.set(found.get() + 1);
                c.push(marker);
            }
        };
        for _ in 0..3 {
            cache.rewind();
            assert_eq!(cache.next(Kernel::Pairs, &[&a, &b], find(1)), [1]);
            assert_eq!(cache.next(Kernel::FewStates, &[&a], find(2)), [2]);
        }
        // The same content at another address, or another kernel, is found again.
        cache.rewind();
        assert_eq!(cache.next(Kernel::Pairs, &[&b, &a], find(3)), [3]);
        assert_eq!(cache.next(Kernel::Pairs, &[&a], find(4)), [4]);
        assert_eq!(found.get(), 4);
    }
}
