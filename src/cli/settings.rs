//! Settings files: `--settings FILE.toml`, for any command. A section per command holds its
//! settings, keyed by the command's long flag names:
//!
//! ```toml
//! [serve]
//! listen = "0.0.0.0:7878"
//! still-ms = 400
//! action-target = ["10.0.0.5:9000"]
//!
//! [collect]
//! port = "/dev/ttyUSB0"
//! poll = true
//! ```
//!
//! Keys outside a section apply to every command that has such a flag. The sections
//! [preprocess], [model], [decision] and [learning] are the recognizer's configuration, as
//! `gestured config` prints it, for every command that takes one. Each setting becomes
//! the flag's default before clap parses the command line, so clap checks its value as it
//! checks a flag's, and a flag given on the command line (or its environment variable) wins.

use std::ffi::OsString;
use std::path::Path;

use anyhow::{bail, Context};
use clap::{ArgAction, Command};

use super::preset::{Overlay, SECTIONS};

/// The file `--settings` names in `args` (`--settings FILE` or `--settings=FILE`), if any:
/// it must be read before clap parses, since it changes what clap parses with.
pub fn named(args: &[OsString]) -> Option<OsString> {
    args.iter().enumerate().find_map(|(i, a)| {
        let a = a.to_str()?;
        match a.strip_prefix("--settings") {
            Some("") => args.get(i + 1).cloned(),
            Some(rest) => rest.strip_prefix('=').map(OsString::from),
            None => None,
        }
    })
}

/// `cli` with the settings of the file at `path` as its subcommands' defaults, and the
/// file's configuration sections.
pub fn apply(cli: Command, path: &Path) -> anyhow::Result<(Command, Option<Overlay>)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read settings {}", path.display()))?;
    let table: toml::Table = text
        .parse()
        .with_context(|| format!("{} is not valid TOML", path.display()))?;
    let overlay = Overlay::from_settings(&table, path)
        .with_context(|| format!("{} is not a valid configuration", path.display()))?;
    let mut cli = cli;
    let mut loose = Vec::new();
    for (key, value) in table {
        if SECTIONS.contains(&key.as_str()) {
            continue;
        }
        match value {
            toml::Value::Table(section) => {
                if cli.find_subcommand(&key).is_none() {
                    bail!("{}: [{key}] names no command of gestured", path.display());
                }
                for (flag, value) in section {
                    cli = set(cli, &key, &flag, &value, path)?;
                }
            }
            other => loose.push((key, other)),
        }
    }
    for (flag, value) in loose {
        let long = flag.replace('_', "-");
        let names: Vec<String> = cli
            .get_subcommands()
            .filter(|sub| sub.get_arguments().any(|a| a.get_long() == Some(long.as_str())))
            .map(|sub| sub.get_name().to_string())
            .collect();
        if names.is_empty() {
            bail!(
                "{}: {flag} is the long flag of no command (a section per command, as [serve], holds its settings)",
                path.display()
            );
        }
        for name in names {
            cli = set(cli, &name, &flag, &value, path)?;
        }
    }
    Ok((cli, overlay))
}

/// Sets one setting as the default of subcommand `name`'s flag `--key`.
fn set(cli: Command, name: &str, key: &str, value: &toml::Value, path: &Path) -> anyhow::Result<Command> {
    let long = key.replace('_', "-");
    let sub = cli.find_subcommand(name).expect("a subcommand of gestured");
    let Some(arg) = sub.get_arguments().find(|a| a.get_long() == Some(long.as_str())) else {
        bail!("{}: {name} has no flag --{long}", path.display());
    };
    let id = arg.get_id().clone();
    let flag = matches!(arg.get_action(), ArgAction::SetTrue | ArgAction::SetFalse);
    let values: Vec<String> = match value {
        toml::Value::Array(items) => items.iter().map(scalar).collect::<Option<_>>(),
        v => scalar(v).map(|s| vec![s]),
    }
    .with_context(|| format!("{}: {key} = {value} is not a flag's value", path.display()))?;
    if flag && !matches!(value, toml::Value::Boolean(_)) {
        bail!("{}: --{long} is a switch: {key} = true or false", path.display());
    }
    // A setting gives a required flag its value, as the command line would.
    Ok(cli.mut_subcommand(name, |sub| {
        sub.mut_arg(id, |a| a.default_values(values).required(false))
    }))
}

/// A TOML scalar as a flag's value.
fn scalar(v: &toml::Value) -> Option<String> {
    match v {
        toml::Value::String(s) => Some(s.clone()),
        toml::Value::Integer(n) => Some(n.to_string()),
        toml::Value::Float(x) => Some(x.to_string()),
        toml::Value::Boolean(b) => Some(b.to_string()),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    fn parse(file: &str, args: &[&str]) -> anyhow::Result<clap::ArgMatches> {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("s.toml");
        std::fs::write(&f, file).unwrap();
        let (cli, _) = apply(super::super::TestCli::command(), &f)?;
        let args: Vec<&str> = ["gestured"].iter().chain(args).copied().collect();
        Ok(cli.try_get_matches_from(args)?)
    }

    #[test]
    fn sections_set_each_commands_defaults_and_flags_win() {
        let file = "[serve]\nlisten = \"127.0.0.1:9\"\nstill-ms = 400\naction-target = [\"a:1\", \"b:2\"]\nno_auto_learn = true\n\n[collect]\nport = \"/dev/ttyX\"\npoll = true\nrate = 50\n";
        let m = parse(file, &["serve", "--still-ms", "300"]).unwrap();
        let (_, serve) = m.subcommand().unwrap();
        assert_eq!(serve.get_one::<String>("listen").unwrap(), "127.0.0.1:9");
        assert_eq!(*serve.get_one::<f64>("still_ms").unwrap(), 300.0, "the flag wins");
        let targets: Vec<&String> = serve.get_many::<String>("action_targets").unwrap().collect();
        assert_eq!(targets, ["a:1", "b:2"]);
        assert!(serve.get_flag("no_auto_learn"));
        // The same file serves collect, whose required --port it gives.
        let m = parse(file, &["collect"]).unwrap();
        let (_, collect) = m.subcommand().unwrap();
        assert!(collect.get_flag("poll"));
        assert_eq!(*collect.get_one::<f64>("rate").unwrap(), 50.0);
    }

    #[test]
    fn keys_outside_sections_go_to_every_command_with_the_flag() {
        let m = parse("server = \"127.0.0.1:9\"\n", &["client"]).unwrap();
        assert_eq!(
            m.subcommand().unwrap().1.get_one::<String>("server").unwrap(),
            "127.0.0.1:9"
        );
        let m = parse("server = \"127.0.0.1:9\"\n", &["collect", "--port", "p"]).unwrap();
        assert_eq!(
            m.subcommand().unwrap().1.get_one::<String>("server").unwrap(),
            "127.0.0.1:9"
        );
    }

    #[test]
    fn what_no_flag_takes_is_refused_by_name() {
        let e = parse("[serve]\nstil-ms = 400\n", &["serve"]).unwrap_err().to_string();
        assert!(e.contains("serve has no flag --stil-ms"), "{e}");
        let e = parse("[srve]\nlisten = \"x\"\n", &["serve"]).unwrap_err().to_string();
        assert!(e.contains("[srve] names no command"), "{e}");
        let e = parse("stil-ms = 400\n", &["serve"]).unwrap_err().to_string();
        assert!(e.contains("stil-ms is the long flag of no command"), "{e}");
        let e = parse("[serve]\nno-auto-learn = 1\n", &["serve"])
            .unwrap_err()
            .to_string();
        assert!(e.contains("is a switch"), "{e}");
        // A value clap cannot parse is refused as a flag's would be.
        assert!(parse("[serve]\nstill-ms = \"soon\"\n", &["serve"]).is_err());
    }

    #[test]
    fn the_file_is_found_in_either_form() {
        let args = |a: &[&str]| a.iter().map(OsString::from).collect::<Vec<_>>();
        assert_eq!(
            named(&args(&["g", "serve", "--settings", "f.toml"])),
            Some("f.toml".into())
        );
        assert_eq!(
            named(&args(&["g", "serve", "--settings=f.toml"])),
            Some("f.toml".into())
        );
        assert_eq!(named(&args(&["g", "serve"])), None);
    }
}
