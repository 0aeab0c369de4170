//! Settings files for `serve` and `collect`: `--settings FILE.toml`, whose keys are the
//! command's long flag names (`listen = "0.0.0.0:7878"`, `still-ms = 400`, `poll = true`).
//! Flags on the command line win over the file.

use std::ffi::OsString;

use anyhow::{bail, Context};

/// Expands `--settings FILE` into the flags it holds, placed right after the subcommand so
/// that flags given on the command line (later, so they win) override them.
pub fn expand(args: Vec<OsString>) -> anyhow::Result<Vec<OsString>> {
    let Some(i) = args.iter().position(|a| a == "--settings") else {
        return Ok(args);
    };
    let Some(path) = args.get(i + 1).cloned() else {
        bail!("--settings needs a file");
    };
    let Some(sub) = args.iter().position(|a| a == "serve" || a == "collect") else {
        bail!("--settings is for serve and collect");
    };
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("cannot read settings {}", path.to_string_lossy()))?;
    let table: toml::Table = text
        .parse()
        .with_context(|| format!("{} is not valid TOML", path.to_string_lossy()))?;
    let mut flags: Vec<OsString> = Vec::new();
    for (key, value) in table {
        let flag = OsString::from(format!("--{}", key.replace('_', "-")));
        match value {
            toml::Value::Boolean(true) => flags.push(flag),
            toml::Value::Boolean(false) => {}
            toml::Value::String(s) => flags.extend([flag, s.into()]),
            toml::Value::Integer(n) => flags.extend([flag, n.to_string().into()]),
            toml::Value::Float(x) => flags.extend([flag, x.to_string().into()]),
            other => bail!("{}: {key} = {other} is not a flag value", path.to_string_lossy()),
        }
    }
    let mut out: Vec<OsString> = args[..=sub].to_vec();
    out.extend(flags);
    out.extend(
        args[sub + 1..]
            .iter()
            .enumerate()
            .filter(|(j, _)| sub + 1 + j != i && sub + 1 + j != i + 1)
            .map(|(_, a)| a.clone()),
    );
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn file_flags_come_first_so_command_line_flags_win() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("s.toml");
        std::fs::write(
            &f,
            "listen = \"127.0.0.1:9\"\nstill_ms = 400\npoll = true\nquiet = false\n",
        )
        .unwrap();
        let args: Vec<OsString> = ["gestured", "collect", "--settings", f.to_str().unwrap(), "--rate", "50"]
            .iter()
            .map(OsString::from)
            .collect();
        let out: Vec<String> = expand(args)
            .unwrap()
            .iter()
            .map(|a| a.to_string_lossy().into_owned())
            .collect();
        assert_eq!(out[..2], ["gestured", "collect"]);
        assert!(out.windows(2).any(|w| w == ["--listen", "127.0.0.1:9"]));
        assert!(out.windows(2).any(|w| w == ["--still-ms", "400"]));
        assert!(out.contains(&"--poll".to_string()));
        assert!(!out.contains(&"--quiet".to_string()));
        assert_eq!(out[out.len() - 2..], ["--rate", "50"]);
        assert!(!out.contains(&"--settings".to_string()));
    }
}
