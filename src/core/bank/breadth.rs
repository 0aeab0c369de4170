//! How broadly each gesture's model explains the other gestures' examples, and the penalty
//! a model pays for explaining them better than the bank's models do on average.
//!
//! A model trained on one or two takes can come out broad: its states spread over the
//! symbols of two quite different performances, or dwell on postures every gesture passes
//! through. It then explains takes of other gestures nearly as well as their own models do
//! and wins some of them (on UWave at k = 2, two of eight gestures drew 72 of the 159
//! errors, seed 1). The measure is the cohort normalisation of speaker verification: a
//! gesture's breadth is the mean log-likelihood per symbol (weighted as the bank ranks by
//! it) that its model gives a cohort of other gestures' examples (the newest
//! [`COHORT_PER_GESTURE`] of each gesture, at most [`COHORT_MAX`] in all, gestures in
//! bank order). A gesture broader than the bank's mean
//! breadth is ranked by its log-likelihood less `penalty` × the excess × the symbols of
//! the take; narrower ones pay nothing.
//!
//! The values are cached per gesture and example id, so that a change to one gesture
//! costs a pass of its model over the cohort and passes of every model over its new
//! cohort examples, not a rebuild.

use std::collections::{BTreeMap, HashSet};

use super::{per_symbol, Example, Gesture, RankWeights};

/// Newest examples of each gesture in the cohort.
pub const COHORT_PER_GESTURE: usize = 2;
/// Most examples in the cohort.
pub const COHORT_MAX: usize = 64;

/// Per gesture, in bank order: the cached cohort values and the excess breadth.
#[derive(Clone, Debug, Default, PartialEq)]
pub(super) struct Breadth {
    /// Per gesture: example id → log-likelihood per symbol under its model, for the cohort
    /// examples of other gestures. Ordered, so that means are summed in one order and a
    /// run repeats bit for bit.
    cross: Vec<BTreeMap<u64, f64>>,
    /// The cohort's (example id, owner) at the last refresh, sorted.
    cohort: Vec<(u64, usize)>,
    /// Per gesture: its breadth above the bank's mean, nats per symbol (≥ 0).
    excess: Vec<f64>,
}

impl Breadth {
    /// Gesture `i`'s model changed: its values go.
    pub(super) fn invalidate(&mut self, i: usize) {
        if let Some(row) = self.cross.get_mut(i) {
            row.clear();
        }
    }

    /// Gesture `i` was deleted.
    pub(super) fn remove(&mut self, i: usize) {
        if i < self.cross.len() {
            self.cross.remove(i);
        }
    }

    /// The excess breadth of gesture `i`, nats per symbol.
    pub(super) fn excess(&self, i: usize) -> f64 {
        self.excess.get(i).copied().unwrap_or(0.0)
    }

    /// Brings the values up to date with `gestures` (after [`Self::invalidate`] or
    /// [`Self::remove`] for the ones that changed): computes the missing ones, drops the
    /// ones whose example left the cohort, and recomputes every excess.
    /// Values are what the bank ranks by, `rank`'s weighted log-likelihoods.
    pub(super) fn refresh(&mut self, gestures: &[Gesture], rank: &RankWeights) {
        self.cross.resize_with(gestures.len(), BTreeMap::new);
        let cohort = cohort(gestures);
        let mut members: Vec<(u64, usize)> = cohort.iter().map(|&(owner, e)| (e.id, owner)).collect();
        members.sort_unstable();
        // Rows hold only cohort examples of other gestures: with the cohort and its owners
        // unchanged, a row with as many values as that is complete; otherwise every row
        // drops the examples that left (or changed owner) first.
        let changed = members != self.cohort;
        let in_cohort: HashSet<u64> = if changed {
            members.iter().map(|m| m.0).collect()
        } else {
            HashSet::new()
        };
        let mut own = vec![0usize; gestures.len()];
        for &(owner, _) in &cohort {
            own[owner] += 1;
        }
        for (g, row) in self.cross.iter_mut().enumerate() {
            if changed {
                let own_ids = cohort.iter().filter(|c| c.0 == g).map(|c| c.1.id);
                let own_ids: HashSet<u64> = own_ids.collect();
                row.retain(|id, _| in_cohort.contains(id) && !own_ids.contains(id));
            }
            if row.len() == cohort.len() - own[g] {
                continue;
            }
            for &(owner, e) in &cohort {
                if owner != g && !row.contains_key(&e.id) {
                    let ll = rank.log_likelihood(&gestures[g].hmm, &e.symbols);
                    row.insert(e.id, per_symbol(ll, e.symbols.len()));
                }
            }
        }
        // A model can give a take zero probability (no emission prior): such values say
        // nothing about breadth and would make every mean infinite.
        let breadth: Vec<Option<f64>> = self
            .cross
            .iter()
            .map(|row| {
                let (sum, n) = row
                    .values()
                    .filter(|v| v.is_finite())
                    .fold((0.0, 0usize), |(s, n), v| (s + v, n + 1));
                (n > 0).then(|| sum / n as f64)
            })
            .collect();
        self.cohort = members;
        let known: Vec<f64> = breadth.iter().flatten().copied().collect();
        let mean = known.iter().sum::<f64>() / known.len().max(1) as f64;
        self.excess = breadth.iter().map(|b| b.map_or(0.0, |b| (b - mean).max(0.0))).collect();
    }
}

/// The cohort: (owner's index, example), the newest examples of each gesture in bank
/// order, at most [`COHORT_MAX`].
fn cohort(gestures: &[Gesture]) -> Vec<(usize, &Example)> {
    gestures
        .iter()
        .enumerate()
        .flat_map(|(i, g)| g.examples.iter().rev().take(COHORT_PER_GESTURE).map(move |e| (i, e)))
        .take(COHORT_MAX)
        .collect()
}
