//! Recorded gestures in the shared data-set layout:
//!
//! ```text
//! NAME/CLASS__ID.csv   one gesture per file: header `t_ms,<channels>`, one row per reading
//! NAME/INFO.json       provenance (optional here)
//! ```

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

use crate::core::recording::Recording;

/// The longest take a data set may hold, in ms. Resampling costs frames in proportion to
/// the time a take spans, not to its rows, so one stamp in the wrong units (seconds since
/// 1970 among milliseconds from the start) would otherwise exhaust memory.
pub const MAX_TAKE_MS: f64 = 3_600_000.0;

/// Errors reading a data set; each names the file, and the line where there is one.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The folder or a file could not be read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        error: std::io::Error,
    },
    /// A file's contents are malformed.
    #[error("{path}:{line}: {message}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// The folder holds no gesture files.
    #[error("{0}: no CLASS__ID.csv files")]
    Empty(PathBuf),
    /// Files disagree on their channels.
    #[error("{path}: channels {found:?} differ from {expected:?} in the other files")]
    Channels {
        /// The file.
        path: PathBuf,
        /// Its channels.
        found: Vec<String>,
        /// The others' channels.
        expected: Vec<String>,
    },
}

/// One recorded gesture.
#[derive(Clone, Debug)]
pub struct Take {
    /// Its label.
    pub class: String,
    /// The take's id within its class.
    pub id: String,
    /// Its readings.
    pub recording: Recording,
}

/// A data set: takes of several classes over the same channels.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// The folder's name.
    pub name: String,
    /// Channel names from the CSV header.
    pub channels: Vec<String>,
    /// Takes, sorted by class then id.
    pub takes: Vec<Take>,
}

impl Dataset {
    /// Class names, sorted.
    pub fn classes(&self) -> Vec<String> {
        let set: BTreeSet<&str> = self.takes.iter().map(|t| t.class.as_str()).collect();
        set.into_iter().map(String::from).collect()
    }

    /// Indices of the takes of each class, in the order of [`Self::classes`].
    pub fn by_class(&self) -> Vec<Vec<usize>> {
        let classes = self.classes();
        classes
            .iter()
            .map(|c| (0..self.takes.len()).filter(|&i| &self.takes[i].class == c).collect())
            .collect()
    }
}

/// Loads every `CLASS__ID.csv` in `dir` (the extension in any case).
pub fn load(dir: &Path) -> Result<Dataset, DatasetError> {
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |error| DatasetError::Io { path, error }
    };
    let mut files: Vec<PathBuf> = fs::read_dir(dir)
        .map_err(io(dir))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("csv")) && stem(p).contains("__"))
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(DatasetError::Empty(dir.to_path_buf()));
    }
    let mut channels: Option<Vec<String>> = None;
    let mut takes = Vec::new();
    for path in files {
        let text = fs::read_to_string(&path).map_err(io(&path))?;
        let (names, recording) = parse_csv(&text).map_err(|(line, message)| DatasetError::Parse {
            path: path.clone(),
            line,
            message,
        })?;
        match &channels {
            Some(expected) if *expected != names => {
                return Err(DatasetError::Channels {
                    path,
                    found: names,
                    expected: expected.clone(),
                })
            }
            Some(_) => {}
            None => channels = Some(names),
        }
        let s = stem(&path);
        let (class, id) = s.split_once("__").expect("filtered on __");
        takes.push(Take {
            class: class.to_string(),
            id: id.to_string(),
            recording,
        });
    }
    takes.sort_by(|a, b| (&a.class, &a.id).cmp(&(&b.class, &b.id)));
    Ok(Dataset {
        name: dir
            .canonicalize()
            .ok()
            .and_then(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .unwrap_or_else(|| dir.display().to_string()),
        channels: channels.unwrap_or_default(),
        takes,
    })
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Parses one take: a `t_ms,<channels>` header, then rows of numbers. Errors carry the
/// 1-based line number.
pub fn parse_csv(text: &str) -> Result<(Vec<String>, Recording), (usize, String)> {
    // A spreadsheet's export may begin with a byte-order mark.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let (_, header) = lines.next().ok_or((1, "empty file".to_string()))?;
    let cols: Vec<&str> = header.split(',').map(str::trim).collect();
    if cols.first() != Some(&"t_ms") {
        return Err((
            1,
            format!("header must start with t_ms, found {:?}", cols.first().unwrap_or(&"")),
        ));
    }
    if cols.len() < 2 {
        return Err((1, "header names no channels".into()));
    }
    let channels: Vec<String> = cols[1..].iter().map(|s| s.to_string()).collect();
    let c = channels.len();
    let mut t_ms = Vec::new();
    let mut values = Vec::new();
    for (i, line) in lines {
        let cells: Vec<&str> = line.split(',').map(str::trim).collect();
        if cells.len() != c + 1 {
            return Err((i + 1, format!("{} cells, header has {}", cells.len(), c + 1)));
        }
        for (j, cell) in cells.iter().enumerate() {
            let v: f64 = cell
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .ok_or_else(|| (i + 1, format!("cell {} ({:?}) is not a finite number", j + 1, cell)))?;
            if j == 0 {
                // Equal stamps are a clock's resolution, not an error: the resampler keeps
                // the first reading at a time (as it does live).
                if let Some(&last) = t_ms.last().filter(|&&last| v < last) {
                    return Err((i + 1, format!("t_ms {v} goes back (the row before has {last})")));
                }
                if let Some(&first) = t_ms.first().filter(|&&first| v - first > MAX_TAKE_MS) {
                    return Err((
                        i + 1,
                        format!(
                            "t_ms {v} is {} ms after the first reading; a take may span at most an \
                             hour (a time stamp in other units?)",
                            v - first
                        ),
                    ));
                }
                t_ms.push(v);
            } else {
                values.push(v);
            }
        }
    }
    if t_ms.is_empty() {
        return Err((2, "no readings".into()));
    }
    let rec = Recording::new(c, t_ms, values).map_err(|e| (1, e.to_string()))?;
    Ok((channels, rec))
}

/// Writes one take as `dir/CLASS__ID.csv` in the layout [`load`] reads.
pub fn write_take(
    dir: &Path,
    class: &str,
    id: &str,
    channels: &[String],
    recording: &Recording,
) -> Result<PathBuf, DatasetError> {
    let path = dir.join(format!("{class}__{id}.csv"));
    write_csv(&path, channels, recording)?;
    Ok(path)
}

/// Writes a recording as one CSV file of the layout: a `t_ms,<channels>` header, a row per
/// reading.
pub fn write_csv(path: &Path, channels: &[String], recording: &Recording) -> Result<(), DatasetError> {
    use std::fmt::Write as _;
    let mut text = String::from("t_ms");
    for c in channels {
        text.push(',');
        text.push_str(c);
    }
    text.push('\n');
    for (t, v) in recording.readings() {
        let _ = write!(text, "{t}");
        for x in v {
            let _ = write!(text, ",{x}");
        }
        text.push('\n');
    }
    fs::write(path, text).map_err(|error| DatasetError::Io {
        path: path.to_path_buf(),
        error,
    })
}

/// Splits a JSON-lines recording (lines of `{"type":"reading","stream":..,"t_ms":..,
/// "values":[..]}`, other lines ignored) into one recording per stream and gesture, cut
/// where a stream is silent for more than a second or by `{"type":"end"}` lines.
pub fn parse_jsonl(text: &str) -> Result<Vec<Recording>, (usize, String)> {
    use std::collections::BTreeMap;
    let mut open: BTreeMap<String, Recording> = BTreeMap::new();
    let mut done = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value = serde_json::from_str(line).map_err(|e| (i + 1, e.to_string()))?;
        let stream = v["stream"].as_str().unwrap_or("default").to_string();
        match v["type"].as_str() {
            Some("reading") => {
                let t = v["t_ms"].as_f64().ok_or((i + 1, "reading without t_ms".to_string()))?;
                let values: Vec<f64> = v["values"]
                    .as_array()
                    .ok_or((i + 1, "reading without values".to_string()))?
                    .iter()
                    .map(|x| x.as_f64().ok_or((i + 1, "a value is not a number".to_string())))
                    .collect::<Result<_, _>>()?;
                let rec = open
                    .entry(stream.clone())
                    .or_insert_with(|| Recording::empty(values.len()));
                if rec.channels() != values.len() {
                    return Err((
                        i + 1,
                        format!("{} values, earlier readings had {}", values.len(), rec.channels()),
                    ));
                }
                let gap = rec.times().last().is_some_and(|&last| t - last > 1000.0 || t <= last);
                if gap {
                    let c = rec.channels();
                    done.push(std::mem::replace(rec, Recording::empty(c)));
                }
                rec.push(t, &values);
            }
            Some("end") => {
                if let Some(rec) = open.remove(&stream) {
                    done.push(rec);
                }
            }
            _ => {}
        }
    }
    done.extend(open.into_values());
    done.retain(|r| !r.is_empty());
    Ok(done)
}
