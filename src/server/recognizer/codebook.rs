//! A codebook the bank fits from its own examples, for a device that no codebook was
//! given for: adopting the device with a placeholder, refitting as examples grow (off this
//! thread, but for the first), and going on with the new codebook durably.

use std::sync::mpsc::{self, TryRecvError};
use std::sync::Arc;

use crate::core::bank::Bank;
use crate::core::encoder::Encoder;
use crate::core::refit::{self, RefitError};
use crate::core::segment::ChannelScales;
use crate::protocol::{Device, ErrorCode, ProtoError};
use crate::server::codebooks::{self, OwnCodebook};

use super::{bank_err, proto_err, store_err, Recognizer};

type Fitted = Result<(Arc<Encoder>, Bank, usize), RefitError>;

/// The state of a bank that fits its own codebook.
pub(super) struct Own {
    /// Examples the codebook in force was fitted on (0: the placeholder).
    fitted_on: usize,
    /// A fit under way on another thread, and the bank's version it started from.
    job: Option<(u64, mpsc::Receiver<Fitted>)>,
    /// A fit came back after the bank had changed: the next waits for the streams to be
    /// idle, so that a user teaching without pause does not keep a core refitting.
    stale: bool,
    /// The example count a fit failed at, not tried again until it changes.
    failed_at: Option<usize>,
}

impl Own {
    pub(super) fn new(fitted_on: usize) -> Self {
        Self {
            fitted_on,
            job: None,
            stale: false,
            failed_at: None,
        }
    }
}

impl Recognizer {
    /// Whether a device the codebook does not take may have one fitted: no codebook was
    /// given and the bank has nothing that depends on the one in force.
    pub(super) fn may_fit_codebook(&self) -> bool {
        self.config.fit_codebook && self.bank.is_empty() && self.own.as_ref().is_none_or(|o| o.fitted_on == 0)
    }

    /// Whether examples keep their readings: always when the bank fits its own codebook,
    /// which encodes them again with each fit.
    pub(super) fn keeps_recordings(&self) -> bool {
        self.config.keep_recordings || self.own.is_some()
    }

    /// Examples the bank's own codebook was fitted on; `None` for a given codebook.
    pub(super) fn codebook_fitted_on(&self) -> Option<usize> {
        self.own.as_ref().map(|o| o.fitted_on)
    }

    /// Goes on with a placeholder codebook for device `d`, to be fitted on its first example.
    pub(super) fn adopt_device(&mut self, d: &Device) -> Result<(), ProtoError> {
        let placeholder = refit::placeholder(&self.config.preprocess, d.channels.len())
            .map_err(|e| proto_err(ErrorCode::Internal, e.to_string()))?;
        let encoder = Arc::new(placeholder);
        let bank = self.bank.recoded(&encoder).map_err(bank_err)?;
        self.install(encoder, bank, 0)?;
        tracing::info!(
            device = %d.name,
            channels = d.channels.len(),
            "no codebook takes this device: one is fitted from its examples as they are taught"
        );
        Ok(())
    }

    /// Collects a finished fit, or starts one if it is due. The first fit (from the
    /// placeholder) runs here, so that the first gesture taught is recognised next time.
    pub(super) fn refit_codebook(&mut self, idle: bool) {
        let Some(own) = &mut self.own else { return };
        if let Some((version, done)) = &own.job {
            let result = match done.try_recv() {
                Ok(result) => result,
                Err(TryRecvError::Empty) => return,
                Err(TryRecvError::Disconnected) => Err(RefitError::Encoder(crate::core::encoder::EncoderError::Data(
                    "the fitting thread ended without a result".into(),
                ))),
            };
            let version = *version;
            own.job = None;
            self.finish_refit(version, result);
            return;
        }
        let examples = self.bank.example_count();
        let wanted = refit::due(own.fitted_on, examples, idle) && (idle || !own.stale);
        if !wanted || own.failed_at == Some(examples) || self.store.failed().is_some() {
            return;
        }
        if own.fitted_on == 0 {
            let result = refit::fit(&self.config.preprocess, &self.bank);
            self.finish_refit(self.version, result);
            return;
        }
        let (tx, rx) = mpsc::channel();
        let (config, bank, wake) = (self.config.preprocess.clone(), self.bank.clone(), self.wake.clone());
        let spawned = std::thread::Builder::new().name("codebook".into()).spawn(move || {
            crate::server::priority::lower_this_thread();
            let _ = tx.send(refit::fit(&config, &bank));
            if let Some(wake) = wake {
                wake();
            }
        });
        match spawned {
            Ok(_) => own.job = Some((self.version, rx)),
            Err(e) => tracing::warn!(cause = %e, "no thread to fit the codebook on; trying again later"),
        }
    }

    /// Goes on with a finished fit, if the bank is still the one it was fitted from.
    fn finish_refit(&mut self, version: u64, result: Fitted) {
        let examples = self.bank.example_count();
        let trainer_busy = self.trainer.as_ref().is_some_and(|t| t.busy());
        let own = self.own.as_mut().expect("fits only for an own codebook");
        match result {
            Err(e) => {
                own.failed_at = Some(examples);
                tracing::warn!(cause = %e, examples, "could not fit the codebook; going on with the one in force");
            }
            // A change since (or one being trained) would be lost, or learned in the old
            // codebook's symbols: fit again later.
            Ok(_) if version != self.version || trainer_busy => own.stale = true,
            Ok((encoder, bank, fitted_on)) => {
                if let Err(e) = self.install(encoder, bank, fitted_on) {
                    tracing::error!(cause = %e.message, "could not keep the new codebook; going on with the one in force");
                    return;
                }
                tracing::info!(examples = fitted_on, "codebook fitted on the bank's examples");
            }
        }
    }

    /// Makes `encoder` (fitted on `fitted_on` examples) and `bank`, taught under it, the
    /// ones in force: the codebook file and a snapshot naming it first, so that a restart
    /// finds both.
    fn install(&mut self, encoder: Arc<Encoder>, bank: Bank, fitted_on: usize) -> Result<(), ProtoError> {
        let old = self.store.codebook();
        let dir = self.store.dir().to_path_buf();
        let durable = codebooks::write(&dir, &OwnCodebook::new((*encoder).clone(), fitted_on))
            .and_then(|fp| self.store.snapshot_with_codebook(&bank, fp).map(|()| fp));
        let fp = match durable {
            Ok(fp) => fp,
            Err(e) => {
                self.stats.storage_errors += 1;
                return Err(store_err(e));
            }
        };
        codebooks::prune(&dir, &[fp, old]);
        self.preprocessor = encoder.preprocessor();
        self.scales = ChannelScales::new(encoder.channel_scale());
        self.encoder = encoder;
        self.bank = bank;
        self.bank.set_learning(self.config.learning);
        self.version += 1;
        self.own = Some(Own::new(fitted_on));
        self.stats.codebook_fits += u64::from(fitted_on > 0);
        self.encode_held_again();
        self.respot_streams();
        Ok(())
    }

    /// The symbols held for later (open queries, undo, recognitions waiting to be learned)
    /// in the new codebook's.
    fn encode_held_again(&mut self) {
        let pre = &mut self.preprocessor;
        for q in self.queries.values_mut() {
            q.symbols = pre.encode(&q.recording);
        }
        for e in &mut self.undo {
            e.symbols = pre.encode(&e.recording);
        }
        self.pending.retain_mut(|p| match &p.example.recording {
            Some(r) => {
                p.example.symbols = pre.encode(r);
                true
            }
            None => false,
        });
    }
}
