//! Which symbol streams count for what: the fit that decides "unknown", and the weights
//! that rank gestures.

use std::borrow::Cow;

use serde::{Deserialize, Serialize};

use super::{per_symbol, BankError};
use crate::core::encoder::Encoder;
use crate::core::features::MAX_RANK_WEIGHT;
use crate::core::hmm::{DiscreteHmm, Observations};

/// The symbol streams whose fit decides "unknown" (all of them when empty). Codebooks of
/// one channel each rank gestures well but say little about whether a take is one of the
/// known gestures at all: every new take, taught or not, lands in other cells of some
/// channels. Codebooks of all channels together do tell (docs/ACCURACY.md, "Accuracy on real
/// recordings").
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct FitStreams(Vec<usize>);

impl FitStreams {
    /// The streams an encoder marks as judging the fit.
    pub fn of(encoder: &Encoder) -> Self {
        Self(encoder.fit_streams())
    }

    /// Whether every stream counts.
    pub fn is_all(&self) -> bool {
        self.0.is_empty()
    }

    /// `hmm` over these streams alone, ready to measure fits (built once for many).
    pub fn model<'a>(&'a self, hmm: &'a DiscreteHmm) -> FitModel<'a> {
        let hmm = if self.0.is_empty() {
            Cow::Borrowed(hmm)
        } else {
            Cow::Owned(hmm.marginal(&self.0))
        };
        FitModel { hmm, streams: self }
    }

    /// How well `hmm` explains `o` over these streams; see [`FitModel::fit`].
    pub fn fit(&self, hmm: &DiscreteHmm, o: &Observations) -> f64 {
        self.model(hmm).fit(o)
    }

    pub(super) fn check(&self, streams: usize) -> Result<(), BankError> {
        let increasing = self.0.windows(2).all(|w| w[0] < w[1]);
        if !increasing || self.0.last().is_some_and(|&s| s >= streams) {
            return Err(BankError::File(format!(
                "fit streams {:?} are not distinct streams below {streams}",
                self.0
            )));
        }
        Ok(())
    }
}

/// A model over the fit streams (see [`FitStreams::model`]).
pub struct FitModel<'a> {
    hmm: Cow<'a, DiscreteHmm>,
    streams: &'a FitStreams,
}

impl FitModel<'_> {
    /// ln P(O | λ) per symbol over the fit streams. Every fit the bank compares (the
    /// unknown test, the drift safeguard) is this one.
    pub fn fit(&self, o: &Observations) -> f64 {
        let ll = if self.streams.0.is_empty() {
            self.hmm.log_likelihood(o)
        } else {
            self.hmm.log_likelihood(&o.select(&self.streams.0))
        };
        per_symbol(ll, o.len())
    }
}

/// How many times each stream counts when gestures are ranked (see
/// [`crate::core::features::StreamSpec::rank_weight`]); empty when every stream counts
/// once, so that ranking is by ln P(O | λ) itself. Stored as the weights, one per stream.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "Vec<u32>", into = "Vec<u32>")]
pub struct RankWeights {
    weights: Vec<u32>,
    /// Each stream of weight w, named w - 1 times: what ranking multiplies in again.
    extra: Vec<usize>,
}

impl From<Vec<u32>> for RankWeights {
    fn from(weights: Vec<u32>) -> Self {
        let extra = weights
            .iter()
            .enumerate()
            .flat_map(|(s, &w)| std::iter::repeat_n(s, w.saturating_sub(1) as usize))
            .collect();
        Self { weights, extra }
    }
}

impl From<RankWeights> for Vec<u32> {
    fn from(r: RankWeights) -> Self {
        r.weights
    }
}

impl RankWeights {
    /// The weights an encoder's stream specs give.
    pub fn of(encoder: &Encoder) -> Self {
        Self::from(encoder.rank_weights())
    }

    /// Whether every stream counts once.
    pub fn is_plain(&self) -> bool {
        self.extra.is_empty()
    }

    /// What gestures are ranked by before the breadth penalty: ln P(O | λ) with each
    /// stream's probabilities counted as often as its weight.
    pub fn log_likelihood(&self, hmm: &DiscreteHmm, o: &Observations) -> f64 {
        hmm.log_likelihood_weighted(o, &self.extra)
    }

    pub(super) fn check(&self, streams: usize) -> Result<(), BankError> {
        let fits = self.weights.len() == streams && self.weights.iter().all(|w| (1..=MAX_RANK_WEIGHT).contains(w));
        if !self.weights.is_empty() && !fits {
            return Err(BankError::File(format!(
                "rank weights {:?} are not one of 1 to {MAX_RANK_WEIGHT} for each of the {streams} streams",
                self.weights
            )));
        }
        Ok(())
    }
}
