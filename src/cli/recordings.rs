//! Reading recordings for the offline tools: a data-set folder, or a JSON-lines recording
//! of `reading` messages (as `collect --record` writes), cut into gestures.

use std::path::Path;

use anyhow::Context;
use gestured::core::recording::Recording;

/// The data set in the folder `path`, its errors prefixed with the folder's name.
pub fn load_data_set(path: &Path) -> anyhow::Result<gestured::dataset::Dataset> {
    gestured::dataset::load(path).with_context(|| format!("cannot load data set {}", path.display()))
}

/// All recordings at `path`.
pub fn load(path: &Path) -> anyhow::Result<Vec<Recording>> {
    if path.is_dir() {
        let d = gestured::dataset::load(path)?;
        return Ok(d.takes.into_iter().map(|t| t.recording).collect());
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    gestured::dataset::parse_jsonl(&text).map_err(|(line, m)| anyhow::anyhow!("{}:{line}: {m}", path.display()))
}
