//! The bank's file format: what a snapshot stores of a bank, checked as it is read back.

use serde::{Deserialize, Serialize};

use super::{
    check_name, Bank, BankError, DecisionConfig, FitStreams, Gesture, LearningConfig, RankWeights, Segmentations,
};
use crate::core::model::ModelConfig;

/// Format tag of a bank file.
pub const BANK_FORMAT: &str = "gestured-bank";
/// Current version of the bank file format.
pub const BANK_VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
pub(super) struct BankFile {
    format: String,
    version: u32,
    model: ModelConfig,
    decision: DecisionConfig,
    alphabet: Vec<usize>,
    #[serde(default, skip_serializing_if = "FitStreams::is_all")]
    fit_streams: FitStreams,
    #[serde(default, skip_serializing_if = "RankWeights::is_plain")]
    rank_weights: RankWeights,
    gestures: Vec<Gesture>,
    #[serde(default = "crate::core::yes")]
    auto_learn: bool,
    #[serde(default, skip_serializing_if = "Segmentations::is_empty")]
    segmentation: Segmentations,
    #[serde(default)]
    next_id: u64,
}

impl From<Bank> for BankFile {
    fn from(b: Bank) -> Self {
        BankFile {
            format: BANK_FORMAT.into(),
            version: BANK_VERSION,
            model: b.model,
            decision: b.decision,
            alphabet: b.alphabet,
            fit_streams: b.fit_streams,
            rank_weights: b.rank_weights,
            gestures: b.gestures,
            auto_learn: b.auto_learn,
            segmentation: b.segmentation,
            next_id: b.next_id,
        }
    }
}

impl TryFrom<BankFile> for Bank {
    type Error = BankError;
    fn try_from(mut f: BankFile) -> Result<Self, BankError> {
        if f.format != BANK_FORMAT {
            return Err(BankError::File(format!(
                "format is {:?}, not {BANK_FORMAT:?}",
                f.format
            )));
        }
        if f.version != BANK_VERSION {
            return Err(BankError::File(format!(
                "version {} is not supported (this build reads {BANK_VERSION})",
                f.version
            )));
        }
        f.model.check()?;
        f.fit_streams.check(f.alphabet.len())?;
        f.rank_weights.check(f.alphabet.len())?;
        let mut seen = std::collections::HashSet::new();
        for g in &f.gestures {
            check_name(&g.name)?;
            if !seen.insert(g.name.as_str()) {
                return Err(BankError::File(format!("gesture {:?} appears twice", g.name)));
            }
            // Models were checked as they were deserialised; the alphabet must agree too.
            if g.hmm.symbols() != f.alphabet.as_slice() {
                return Err(BankError::File(format!("gesture {:?} has another alphabet", g.name)));
            }
            if g.examples.is_empty() {
                return Err(BankError::File(format!("gesture {:?} has no examples", g.name)));
            }
            for e in &g.examples {
                g.hmm
                    .check_observation(&e.symbols)
                    .map_err(|err| BankError::File(format!("gesture {:?}: {err}", g.name)))?;
            }
        }
        // Banks written before examples had ids get them now, in their stored order.
        let mut next_id = f.next_id.max(1);
        let mut ids = std::collections::HashSet::new();
        for e in f.gestures.iter().flat_map(|g| &g.examples) {
            if e.id != 0 && !ids.insert(e.id) {
                return Err(BankError::File(format!("example id {} appears twice", e.id)));
            }
            next_id = next_id.max(e.id + 1);
        }
        for e in f.gestures.iter_mut().flat_map(|g| &mut g.examples) {
            if e.id == 0 {
                e.id = next_id;
                next_id += 1;
            }
        }
        for g in &mut f.gestures {
            if g.reference.is_none() {
                g.reference = g.user_fit(&f.fit_streams);
            }
        }
        let mut bank = Bank {
            model: f.model,
            decision: f.decision,
            alphabet: f.alphabet,
            fit_streams: f.fit_streams,
            rank_weights: f.rank_weights,
            gestures: f.gestures,
            kernels: None,
            auto_learn: f.auto_learn,
            segmentation: f.segmentation,
            next_id,
            learning: LearningConfig::default(),
            breadth: Default::default(),
        };
        bank.refresh_breadth();
        Ok(bank)
    }
}
