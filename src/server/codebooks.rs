//! Codebooks a bank fitted from its own examples, kept beside its snapshots:
//!
//! ```text
//! DIR/codebook-FFFFFFFFFFFFFFFF.json   the codebook whose fingerprint is F, and how many
//!                                      examples it was fitted on
//! ```
//!
//! A snapshot names its codebook by fingerprint; a codebook file is written and fsynced
//! before the first snapshot that names it, so a snapshot never names a codebook that is
//! not on disk.

use std::fs;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::store::{fingerprint, io_err, write_durably, StoreError};
use crate::core::encoder::Encoder;

const FORMAT: &str = "gestured-own-codebook";

/// A codebook the bank fitted itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OwnCodebook {
    format: String,
    /// Examples it was fitted on (0: the placeholder a device starts with).
    pub fitted_on: usize,
    /// The codebook.
    pub encoder: Encoder,
}

impl OwnCodebook {
    /// A codebook fitted on `fitted_on` examples.
    pub fn new(encoder: Encoder, fitted_on: usize) -> Self {
        Self {
            format: FORMAT.into(),
            fitted_on,
            encoder,
        }
    }
}

/// The fingerprint snapshots name an encoder by.
pub fn fingerprint_of(encoder: &Encoder) -> u64 {
    fingerprint(&serde_json::to_vec(encoder).expect("encoders serialise"))
}

fn path(dir: &Path, fp: u64) -> PathBuf {
    dir.join(format!("codebook-{fp:016x}.json"))
}

/// Writes `own` as a crash leaves whole or not at all; returns its fingerprint.
pub fn write(dir: &Path, own: &OwnCodebook) -> Result<u64, StoreError> {
    let fp = fingerprint_of(&own.encoder);
    let bytes = serde_json::to_vec(own).expect("codebooks serialise");
    write_durably(dir, &path(dir, fp), &bytes)?;
    Ok(fp)
}

/// The codebook of fingerprint `fp` in `dir`, if the bank fitted one.
pub fn read(dir: &Path, fp: u64) -> Result<Option<OwnCodebook>, StoreError> {
    let path = path(dir, fp);
    let bytes = match fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(io_err(&path)(e)),
    };
    let invalid = |message: String| StoreError::Invalid {
        path: path.clone(),
        message,
    };
    let own: OwnCodebook = serde_json::from_slice(&bytes).map_err(|e| invalid(e.to_string()))?;
    if own.format != FORMAT {
        return Err(invalid(format!("format is {:?}, not {FORMAT:?}", own.format)));
    }
    if fingerprint_of(&own.encoder) != fp {
        return Err(invalid(
            "its codebook does not match the fingerprint in its name".into(),
        ));
    }
    Ok(Some(own))
}

/// Removes the codebook files other than those of `keep` (the snapshots' that remain), and
/// any a killed server left half written.
pub fn prune(dir: &Path, keep: &[u64]) {
    let Ok(entries) = fs::read_dir(dir) else { return };
    for e in entries.filter_map(|e| e.ok()) {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix("codebook-") else {
            continue;
        };
        let unneeded = match rest.strip_suffix(".json") {
            Some(hex) => u64::from_str_radix(hex, 16).is_ok_and(|fp| !keep.contains(&fp)),
            None => rest.ends_with(".json.tmp"),
        };
        if unneeded {
            let _ = fs::remove_file(e.path());
        }
    }
}
