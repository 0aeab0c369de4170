//! Re-teaching a bank under another codebook: when the codebook is refitted, every example
//! is encoded again from its raw readings and learned again, so the models are the ones
//! teaching them under the new codebook from the start would have given.

use std::sync::Arc;

use super::{Bank, BankError, Example};
use crate::core::encoder::Encoder;

impl Bank {
    /// This bank's gestures taught again under `encoder`: each example re-encoded from its
    /// readings and learned in the order it was first learned (by id, which it keeps),
    /// with the bank's settings, actions and switches. An example without its readings
    /// cannot be re-encoded, and is an error.
    pub fn recoded(&self, encoder: &Arc<Encoder>) -> Result<Bank, BankError> {
        let mut bank = Bank::for_encoder(self.model.clone(), self.decision, encoder)?;
        bank.learning = self.learning;
        bank.auto_learn = self.auto_learn;
        bank.segmentation = self.segmentation.clone();
        let mut pre = encoder.preprocessor();
        for (name, e) in self.examples_by_id() {
            let Some(recording) = &e.recording else {
                return Err(BankError::BadExample(format!(
                    "example {} of {name:?} has no readings to encode again",
                    e.id
                )));
            };
            if recording.channels() != encoder.channels() {
                return Err(BankError::BadExample(format!(
                    "example {} of {name:?} has {} channels; the codebook has {}",
                    e.id,
                    recording.channels(),
                    encoder.channels()
                )));
            }
            bank.next_id = e.id;
            bank.learn(
                name,
                Example {
                    symbols: pre.encode(recording),
                    ..e.clone()
                },
            )?;
        }
        for g in &self.gestures {
            if let Some(i) = bank.find(&g.name) {
                bank.gestures[i].action = g.action.clone();
                bank.gestures[i].auto_learn = g.auto_learn;
            }
        }
        bank.next_id = self.next_id.max(bank.next_id);
        bank.refresh_breadth();
        Ok(bank)
    }

    /// Examples that keep their readings, which [`Self::recoded`] can encode again.
    pub fn recordings(&self) -> impl Iterator<Item = &Arc<crate::core::recording::Recording>> {
        self.examples_by_id()
            .into_iter()
            .filter_map(|(_, e)| e.recording.as_ref())
    }

    /// Every example with its gesture's name, oldest first.
    fn examples_by_id(&self) -> Vec<(&str, &Example)> {
        let mut all: Vec<(&str, &Example)> = self
            .gestures
            .iter()
            .flat_map(|g| g.examples.iter().map(move |e| (g.name.as_str(), e)))
            .collect();
        all.sort_by_key(|(_, e)| e.id);
        all
    }

    /// Examples in the bank.
    pub fn example_count(&self) -> usize {
        self.gestures.iter().map(|g| g.examples.len()).sum()
    }
}
