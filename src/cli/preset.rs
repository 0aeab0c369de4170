//! `gestured config`: print a preset, and load the configuration of the commands that
//! take one. A configuration is a preset with fields laid over it: first the `--settings`
//! file's configuration sections, then the `--config` file's, so the flag wins.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context};
use gestured::core::config::{Config, Preset};
use gestured::core::features::PreprocessConfig;
use serde_json::{Map, Value};

/// The sections of a configuration, in a file as in `gestured config`'s output.
pub const SECTIONS: [&str; 4] = ["preprocess", "model", "decision", "learning"];

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Preset to print: default, absolute, paper (= paper-b), paper-a, paper-b.
    #[arg(long, default_value = "default")]
    preset: String,
    /// Print JSON instead of TOML (JSON can also unset a field, with null).
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let preset = preset(&a.preset)?;
    print!("{}", render(&preset.config(), preset, a.json)?);
    Ok(())
}

/// `config` as a file, TOML or JSON, naming the preset it was made from, so that a field
/// the preset leaves unset (and the file leaves out) stays unset when the file is read
/// back over another preset.
pub fn render(config: &Config, base: Preset, json: bool) -> anyhow::Result<String> {
    if json {
        let mut value = serde_json::to_value(config)?;
        value["preset"] = base.name().into();
        return Ok(serde_json::to_string_pretty(&value)? + "\n");
    }
    let body = toml::to_string(config).context("the configuration has no TOML form")?;
    Ok(format!(
        "# The recognizer's configuration ({}): these sections can sit in a --settings file\n\
         # beside [serve], or be given alone with --config.\npreset = \"{}\"\n\n{body}",
        base.name(),
        base.name()
    ))
}

/// `--preset` and `--config`, for every command that takes a configuration.
#[derive(Debug, clap::Args)]
pub struct Choice {
    /// Configuration preset: default, absolute, paper (= paper-b), paper-a.
    #[arg(long, default_value = "default")]
    pub preset: String,
    /// A configuration file, TOML (as `gestured config` prints) or JSON (.json, as
    /// `gestured config --json` prints): the fields it gives replace the preset's and the
    /// --settings file's; a field inside a section (such as `model.train`) is given whole.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The configuration sections of the `--settings` file, set once the command line is
    /// parsed.
    #[arg(skip)]
    pub settings: Option<Box<Overlay>>,
}

/// Sections of a configuration read from a file, to lay over a preset.
#[derive(Clone, Debug)]
pub struct Overlay {
    source: String,
    preset: Option<String>,
    sections: Map<String, Value>,
}

impl Overlay {
    /// The configuration sections of a `--settings` table (and its `preset`, if it has
    /// one); None if it has no sections.
    pub fn from_settings(table: &toml::Table, path: &Path) -> anyhow::Result<Option<Overlay>> {
        let sections: toml::Table = table
            .iter()
            .filter(|(k, _)| SECTIONS.contains(&k.as_str()))
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect();
        if sections.is_empty() {
            return Ok(None);
        }
        Overlay::from_table(sections, path).map(Some)
    }

    /// A `--config` file: TOML, or JSON if its name ends in .json.
    fn read(path: &Path) -> anyhow::Result<Overlay> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let invalid = || format!("{} is not a valid configuration", path.display());
        if path.extension().is_some_and(|e| e == "json") {
            let value: Value = match serde_json::from_str(&text) {
                Ok(v) => v,
                Err(e) if text.parse::<toml::Table>().is_ok() => {
                    return Err(anyhow::anyhow!(
                        "{e}: it reads as TOML, as `gestured config` prints; name it .toml"
                    ))
                    .with_context(invalid);
                }
                Err(e) => return Err(e).with_context(invalid),
            };
            return Overlay::from_value(value, path).with_context(invalid);
        }
        let table: toml::Table = text.parse().with_context(invalid)?;
        Overlay::from_table(table, path).with_context(invalid)
    }

    fn from_table(table: toml::Table, path: &Path) -> anyhow::Result<Overlay> {
        Overlay::from_value(serde_json::to_value(table)?, path)
    }

    fn from_value(value: Value, path: &Path) -> anyhow::Result<Overlay> {
        let Value::Object(mut top) = value else {
            bail!("a configuration is a table of sections ({})", SECTIONS.join(", "));
        };
        let preset = match top.remove("preset") {
            None => None,
            Some(Value::String(p)) => Some(p),
            Some(other) => bail!("preset = {other} is not a preset's name"),
        };
        for (key, value) in &top {
            if !SECTIONS.contains(&key.as_str()) {
                bail!("{key} is no section of a configuration ({})", SECTIONS.join(", "));
            }
            if !value.is_object() {
                bail!("{key} is a section: a table of fields");
            }
        }
        Ok(Overlay {
            source: path.display().to_string(),
            preset,
            sections: top,
        })
    }

    /// Lays the overlay's fields over `config`'s, each field whole.
    fn lay_over(&self, config: &mut Value) {
        for (section, fields) in &self.sections {
            let target = config
                .as_object_mut()
                .expect("a configuration is an object")
                .entry(section.clone())
                .or_insert_with(|| Value::Object(Map::new()));
            if let (Some(target), Some(fields)) = (target.as_object_mut(), fields.as_object()) {
                for (field, value) in fields {
                    target.insert(field.clone(), value.clone());
                }
            }
        }
    }
}

impl Choice {
    /// The configuration chosen.
    pub fn load(&self) -> anyhow::Result<Config> {
        self.load_described().map(|chosen| chosen.config)
    }

    /// The configuration chosen, with the preset it is laid over and where it comes from.
    pub fn load_described(&self) -> anyhow::Result<Chosen> {
        let file = self.config.as_deref().map(Overlay::read).transpose()?;
        let overlays: Vec<&Overlay> = self.settings.as_deref().into_iter().chain(&file).collect();
        // The preset a file names is its base, as `gestured config` wrote it; the flag's
        // otherwise.
        let name = overlays
            .iter()
            .rev()
            .find_map(|o| o.preset.as_deref())
            .unwrap_or(&self.preset);
        let base = preset(name)?;
        let mut value = serde_json::to_value(base.config())?;
        for overlay in &overlays {
            overlay.lay_over(&mut value);
        }
        let sources = overlays
            .iter()
            .map(|o| o.source.as_str())
            .collect::<Vec<_>>()
            .join(" with ");
        let described = match sources.is_empty() {
            true => format!("preset {name}"),
            false => format!("preset {name} with {sources}"),
        };
        let invalid = || format!("{sources} is not a valid configuration");
        let mut unknown = Vec::new();
        let config: Config =
            serde_ignored::deserialize(value, |path| unknown.push(path.to_string())).with_context(invalid)?;
        if !unknown.is_empty() {
            return Err(anyhow::anyhow!("no configuration has the field {}", unknown.join(", "))).with_context(invalid);
        }
        config.preprocess.check().with_context(invalid)?;
        config.model.check().with_context(invalid)?;
        config
            .learning
            .check()
            .map_err(anyhow::Error::msg)
            .with_context(invalid)?;
        Ok(Chosen {
            config,
            base,
            described,
        })
    }
}

/// A configuration as [`Choice::load_described`] gives it.
pub struct Chosen {
    pub config: Config,
    /// The preset its files' fields were laid over.
    pub base: Preset,
    /// Where it comes from, for the line a server prints at start.
    pub described: String,
}

/// The preset of that name.
pub fn preset(name: &str) -> anyhow::Result<Preset> {
    Preset::from_name(name).with_context(|| {
        format!(
            "unknown preset {name:?}; choose one of: {}",
            Preset::ALL.map(Preset::name).join(", ")
        )
    })
}

/// A word for the user where codebooks were fitted at a rate above the configured one (see
/// `min_frames`): `fitted` is the lowest and highest, `what` names the recordings.
pub fn raised_rate_note(fitted: [f64; 2], config: &PreprocessConfig, what: &str) -> Option<String> {
    let [lo, hi] = fitted;
    // To the millihertz, and no more: a rate raised by a hair must not print as the
    // configured one.
    let hz = |r: f64| (r * 1000.0).round() / 1000.0;
    let rates = if lo == hi {
        format!("{}", hz(hi))
    } else {
        format!("{}-{}", hz(lo), hz(hi))
    };
    (hi > config.resample_hz).then(|| {
        format!(
            "resampled at {rates} Hz, not {} Hz: the median {what} spans fewer than {} frames at that rate",
            config.resample_hz,
            config.min_frames.unwrap_or(0)
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn choice(preset: &str, config: Option<&Path>, settings: Option<&str>) -> anyhow::Result<Config> {
        let dir = tempfile::tempdir().unwrap();
        let settings = settings
            .map(|text| {
                let path = dir.path().join("s.toml");
                Overlay::from_settings(&text.parse().unwrap(), &path)
            })
            .transpose()?
            .flatten();
        Choice {
            preset: preset.into(),
            config: config.map(Path::to_path_buf),
            settings: settings.map(Box::new),
        }
        .load()
    }

    fn written(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    #[test]
    fn every_preset_printed_in_either_form_reads_back_as_itself() {
        let dir = tempfile::tempdir().unwrap();
        for p in Preset::ALL {
            for json in [false, true] {
                let name = if json { "c.json" } else { "c.toml" };
                let file = written(dir.path(), name, &render(&p.config(), p, json).unwrap());
                // Read over another preset: the file's own preset line (TOML) or its
                // nulls (JSON) keep the fields it leaves unset unset.
                let other = if p == Preset::Default { "paper-a" } else { "default" };
                assert_eq!(
                    choice(other, Some(&file), None).unwrap(),
                    p.config(),
                    "{name} of {}",
                    p.name()
                );
            }
        }
    }

    #[test]
    fn fields_lay_over_the_preset_and_the_config_file_wins() {
        let dir = tempfile::tempdir().unwrap();
        let settings = "[serve]\nlisten = \"x\"\n[learning]\nmax_examples = 7\n[model]\nrestarts = 5\n";
        let config = choice("default", None, Some(settings)).unwrap();
        let mut want = Preset::Default.config();
        want.learning.max_examples = 7;
        want.model.restarts = 5;
        assert_eq!(config, want);
        let file = written(dir.path(), "c.toml", "[model]\nrestarts = 2\n");
        want.model.restarts = 2;
        assert_eq!(choice("default", Some(&file), Some(settings)).unwrap(), want);
        // A field inside a section is given whole.
        let file = written(dir.path(), "t.toml", "[model.train]\nmax_iterations = 3\n");
        let e = format!("{:#}", choice("default", Some(&file), None).unwrap_err());
        assert!(e.contains("t.toml is not a valid configuration"), "{e}");
    }

    #[test]
    fn what_no_configuration_has_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        for (text, says) in [
            ("[model]\nsates = 3\n", "no configuration has the field model.sates"),
            ("[modle]\nstates = 3\n", "modle is no section of a configuration"),
            (
                "[model.states]\nrule = \"fixed\"\nstates = 5\ncount = 5\n",
                "unknown field `count`",
            ),
            ("model = 3\n", "model is a section"),
            ("preset = \"papr\"\n", "unknown preset \"papr\""),
        ] {
            let file = written(dir.path(), "bad.toml", text);
            let e = format!("{:#}", choice("default", Some(&file), None).unwrap_err());
            assert!(e.contains(says), "{text:?}: {e}");
        }
        let toml = written(
            dir.path(),
            "toml.json",
            &render(&Preset::Default.config(), Preset::Default, false).unwrap(),
        );
        let e = format!("{:#}", choice("default", Some(&toml), None).unwrap_err());
        assert!(e.contains("it reads as TOML"), "{e}");
        let e = format!(
            "{:#}",
            choice("default", None, Some("[learning]\nmax_examples = 1\n")).unwrap_err()
        );
        assert!(
            e.contains("s.toml is not a valid configuration") && e.contains("max_examples"),
            "{e}"
        );
    }
}
