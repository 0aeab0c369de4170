//! A codebook that a bank fits from its own examples, for a device no codebook was made
//! for: the placeholder it starts with, when to fit again, and the fit (paper section 8:
//! the vocabulary is limited by the symbols the preprocessing generates; this lets them
//! follow the user's own gestures as they are taught).

use std::sync::Arc;

use super::bank::{Bank, BankError};
use super::encoder::{Encoder, EncoderError};
use super::features::PreprocessConfig;
use super::recording::Recording;
use super::vq::LbgOptions;

/// Errors from fitting a bank's codebook.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum RefitError {
    /// The codebook could not be fitted.
    #[error(transparent)]
    Encoder(#[from] EncoderError),
    /// The examples could not be taught again under it.
    #[error(transparent)]
    Bank(#[from] BankError),
}

/// A codebook for `channels` channels fitted on a short synthetic take: it stands in until
/// the first example is taught, so that streams can be read and segmented; its symbols
/// are never learned from, since the first example refits before it is kept.
pub fn placeholder(config: &PreprocessConfig, channels: usize) -> Result<Encoder, EncoderError> {
    const READINGS: usize = 200;
    let t_ms: Vec<f64> = (0..READINGS).map(|i| i as f64 * 10.0).collect();
    let values: Vec<f64> = (0..READINGS * channels)
        .map(|i| ((i / channels) as f64 * 0.05 + (i % channels) as f64).sin())
        .collect();
    let take = Recording::new(channels, t_ms, values).map_err(|e| EncoderError::Data(e.to_string()))?;
    Ok(Encoder::fit(config, &[&take], &LbgOptions::default(), |_, _| {})?.0)
}

/// Whether a codebook fitted on `fitted_on` examples should be fitted again now that the
/// bank has `examples`: at once after the first (`fitted_on` 0 is the placeholder), then
/// each time the examples have grown by a quarter, so that the work of refitting stays in
/// proportion to the examples taught; and, when the streams are `idle`, whenever they
/// differ at all, so that a pause leaves the codebook fitted on everything taught.
pub fn due(fitted_on: usize, examples: usize, idle: bool) -> bool {
    match (fitted_on, examples) {
        (_, 0) => false,
        (0, _) => true,
        (f, n) if n != f && idle => true,
        (f, n) => n * 4 >= f * 5,
    }
}

/// A codebook fitted as `config` says on the readings of `bank`'s examples (oldest first),
/// and the bank taught again under it; with the number of examples it was fitted on.
pub fn fit(config: &PreprocessConfig, bank: &Bank) -> Result<(Arc<Encoder>, Bank, usize), RefitError> {
    let takes: Vec<&Recording> = bank.recordings().map(|r| r.as_ref()).collect();
    let (encoder, _) = Encoder::fit(config, &takes, &LbgOptions::default(), |_, _| {})?;
    let encoder = Arc::new(encoder);
    let recoded = bank.recoded(&encoder)?;
    Ok((encoder, recoded, takes.len()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::bank::{DecisionConfig, Example, Origin};
    use crate::core::config::Preset;

    /// A take of `class` (its frequency) on 3 channels, varied by `n`.
    fn take(class: usize, n: usize) -> Recording {
        take_on(3, class, n)
    }

    fn take_on(channels: usize, class: usize, n: usize) -> Recording {
        let len = 120 + 7 * n;
        let t_ms: Vec<f64> = (0..len).map(|i| i as f64 * 10.0).collect();
        let f = 0.02 * (class + 1) as f64;
        let values = (0..len * channels)
            .map(|i| {
                let (t, c) = ((i / channels) as f64, (i % channels) as f64);
                (f * t * (1.0 + 0.1 * c) + 0.3 * n as f64).sin() * (1.0 + c)
            })
            .collect();
        Recording::new(channels, t_ms, values).expect("shape")
    }

    fn taught(encoder: &Arc<Encoder>, takes: &[(usize, Recording)]) -> Bank {
        let config = Preset::Default.config();
        let mut bank = Bank::for_encoder(config.model, DecisionConfig::default(), encoder).expect("bank");
        let mut pre = encoder.preprocessor();
        for (class, r) in takes {
            let e = Example::new(pre.encode(r), Some(r.clone()), Origin::Named, 0);
            bank.learn(&format!("g{class}"), e).expect("learn");
        }
        bank
    }

    fn takes() -> Vec<(usize, Recording)> {
        (0..3).flat_map(|n| (0..3).map(move |c| (c, take(c, n)))).collect()
    }

    #[test]
    fn refitting_is_due_first_at_once_then_by_a_quarter_or_when_idle() {
        assert!(!due(0, 0, true), "nothing to fit on");
        assert!(due(0, 1, false), "the placeholder goes at the first example");
        assert!(!due(4, 4, true), "nothing new");
        assert!(!due(4, 4, false));
        assert!(due(4, 5, false), "a quarter more");
        assert!(!due(8, 9, false));
        assert!(due(8, 10, false));
        assert!(due(8, 9, true), "idle: any difference");
        assert!(due(8, 7, true), "examples removed");
        assert!(!due(8, 7, false));
    }

    #[test]
    fn a_placeholder_reads_the_devices_channels() {
        let config = Preset::Default.config().preprocess;
        let p = Arc::new(placeholder(&config, 5).expect("placeholder"));
        assert_eq!(p.channels(), 5);
        assert!(!p.encode(&take_on(5, 0, 0)).is_empty());
    }

    #[test]
    fn recoding_under_the_same_codebook_changes_nothing() {
        let config = Preset::Default.config().preprocess;
        let all = takes();
        let refs: Vec<&Recording> = all.iter().map(|(_, r)| r).collect();
        let encoder = Arc::new(
            Encoder::fit(&config, &refs, &LbgOptions::default(), |_, _| {})
                .expect("fit")
                .0,
        );
        let bank = taught(&encoder, &all);
        assert_eq!(bank.recoded(&encoder).expect("recode"), bank);
    }

    #[test]
    fn a_refit_gives_the_bank_that_teaching_under_its_codebook_gives() {
        let config = Preset::Default.config().preprocess;
        let all = takes();
        let first = Arc::new(placeholder(&config, 3).expect("placeholder"));
        let bank = taught(&first, &all);
        let (encoder, refitted, fitted_on) = fit(&config, &bank).expect("refit");
        assert_eq!(fitted_on, all.len());
        let refs: Vec<&Recording> = all.iter().map(|(_, r)| r).collect();
        let offline = Encoder::fit(&config, &refs, &LbgOptions::default(), |_, _| {})
            .expect("fit")
            .0;
        assert_eq!(*encoder, offline, "fitted on the examples' readings, oldest first");
        assert_eq!(refitted, taught(&encoder, &all));
        let pre_ids: Vec<u64> = bank
            .gestures()
            .iter()
            .flat_map(|g| g.examples.iter().map(|e| e.id))
            .collect();
        let ids: Vec<u64> = refitted
            .gestures()
            .iter()
            .flat_map(|g| g.examples.iter().map(|e| e.id))
            .collect();
        assert_eq!(ids, pre_ids, "examples keep their ids");
    }

    #[test]
    fn an_example_without_readings_cannot_be_recoded() {
        let config = Preset::Default.config().preprocess;
        let encoder = Arc::new(placeholder(&config, 3).expect("placeholder"));
        let mut bank = taught(&encoder, &takes()[..1]);
        let symbols = encoder.encode(&take(1, 0));
        bank.learn("bare", Example::new(symbols, None, Origin::Named, 0))
            .expect("learn");
        assert!(matches!(bank.recoded(&encoder), Err(BankError::BadExample(_))));
    }
}
