//! The binary as a shell user runs it.

use std::path::Path;
use std::process::{Command, Stdio};

/// `gestured config | head -0`: the reader has gone before the report is written. An
/// offline subcommand ends as a Unix filter does (by SIGPIPE), not with a panic.
#[cfg(unix)]
#[test]
fn an_offline_report_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .arg("config")
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.signal(), Some(libc::SIGPIPE), "{:?}: {stderr}", out.status);
}

/// Runs `gestured` with `args`, which it must refuse with a message containing `says`;
/// returns its stderr.
fn refused(args: &[&str], says: &str) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(args)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} ran: {stderr}");
    assert!(stderr.contains(says), "{args:?}: {stderr}");
    stderr
}

/// A data set of 2 classes × 5 takes of 40 readings (975 ms), one rising, one falling.
fn two_classes_of_five() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    for class in 0..2 {
        for take in 0..5 {
            let mut csv = String::from("t_ms,x\n");
            for i in 0..40 {
                let x = i as f64 / 40.0 + 0.01 * take as f64;
                csv += &format!("{},{}\n", i * 25, if class == 0 { x } else { -x });
            }
            std::fs::write(dir.path().join(format!("c{class}__{take}.csv")), csv).unwrap();
        }
    }
    dir
}

/// `gestured eval` on a data set of 2 classes × 5 takes: the default ks that leave a class
/// no test take are left out, with a word on stderr; a k asked for by name is not; and a
/// rate raised for short takes is reported.
#[test]
fn eval_says_which_ks_it_left_out_and_at_what_rate_it_resampled() {
    let dir = two_classes_of_five();
    let eval = |extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_gestured"))
            .args(["eval", "--no-dtw", "--json", "--repeats", "1", "--data"])
            .arg(dir.path())
            .args(extra)
            .output()
            .unwrap()
    };
    let out = eval(&[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("k = 8 left out: class c0 has 5 takes"), "{stderr}");
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let ks: Vec<u64> = report["results"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r["k"].as_u64().unwrap())
        .collect();
    assert_eq!(ks, [1, 2, 4]);
    let out = eval(&["--examples", "2,8"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("k = 8 needs at least 9"));
    // Takes of 975 ms span 30 frames at 30 Hz: the codebooks were fitted at 40 Hz, and the
    // table says so.
    let out = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .args(["eval", "--no-dtw", "--repeats", "1", "--examples", "1", "--data"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("resampled at 40 Hz, not 30 Hz"), "{stdout}");
}

/// `gestured eval --write-splits` names the takes of every split as the files are named,
/// k per class to train on and the rest (up to --test-per-class) to test on, disjoint, and
/// the same splits for the same seed: what another tool needs to evaluate on them.
#[test]
fn eval_writes_its_splits_by_take_name() {
    let dir = two_classes_of_five();
    let out_dir = tempfile::tempdir().unwrap();
    let write = |seed: &str, file: &str| {
        let path = out_dir.path().join(file);
        let out = Command::new(env!("CARGO_BIN_EXE_gestured"))
            .args(["eval", "--examples", "1,2", "--repeats", "3", "--test-per-class", "2"])
            .args(["--seed", seed, "--write-splits"])
            .arg(&path)
            .arg("--data")
            .arg(dir.path())
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        assert!(out.stdout.is_empty(), "it writes the splits and stops");
        serde_json::from_slice::<serde_json::Value>(&std::fs::read(path).unwrap()).unwrap()
    };
    let doc = write("4", "a.json");
    let splits = doc["splits"].as_array().unwrap();
    assert_eq!(splits.len(), 3 * 2);
    let names = |v: &serde_json::Value| -> Vec<String> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|n| n.as_str().unwrap().to_string())
            .collect()
    };
    for split in splits {
        let k = split["k"].as_u64().unwrap() as usize;
        let (train, test) = (names(&split["train"]), names(&split["test"]));
        for (list, per_class) in [(&train, k), (&test, 2)] {
            for class in ["c0", "c1"] {
                let n = list.iter().filter(|n| n.starts_with(&format!("{class}__"))).count();
                assert_eq!(n, per_class, "{split}");
            }
        }
        for name in train.iter().chain(&test) {
            assert!(dir.path().join(format!("{name}.csv")).is_file(), "{name}");
        }
        assert!(train.iter().all(|n| !test.contains(n)), "{split}");
    }
    assert_eq!(write("4", "b.json"), doc);
    assert_ne!(write("5", "c.json")["splits"], doc["splits"]);
}

/// A protocol that would measure nothing (no repeats, no test takes, k = 0, a fraction of
/// wrong answers above 1) is refused with a word, and `tune` refuses it before it starts a
/// progress file that a corrected run would then be held to.
#[test]
fn protocols_that_measure_nothing_are_refused() {
    let data = two_classes_of_five();
    let data = data.path().to_str().unwrap();
    let run = |args: &[&str], says: &str| refused(&[args, &["--data", data]].concat(), says);
    for (args, says) in [
        (
            &["eval", "--no-dtw", "--repeats", "0"][..],
            "repeats must be at least 1",
        ),
        (
            &["eval", "--no-dtw", "--test-per-class", "0"],
            "test takes per class must be at least 1",
        ),
        (
            &["eval", "--no-dtw", "--examples", "1,0"],
            "every k (training takes per class) must be at least 1",
        ),
        (&["continual", "--wrong", "2"], "within 0 and 1"),
        (&["continual", "--every", "0"], "scoring interval must be at least 1"),
        (&["eval", "--curve", "0"], "--curve needs at least 1 example"),
    ] {
        run(args, says);
    }
    let out = tempfile::tempdir().unwrap();
    let tuned = out.path().join("tuned.json");
    run(
        &["tune", "--repeats", "0", "--output", tuned.to_str().unwrap()],
        "repeats must be at least 1",
    );
    assert_eq!(
        std::fs::read_dir(out.path()).unwrap().count(),
        0,
        "tune left a file behind"
    );
}

/// A configuration file that parses but fails its checks is refused with the file's name
/// and the reason, by every command that reads one.
#[test]
fn a_configuration_that_fails_its_checks_is_refused_by_name() {
    let data = two_classes_of_five();
    let dir = tempfile::tempdir().unwrap();
    let mut config: serde_json::Value = serde_json::to_value(gestured::core::config::Preset::Default.config()).unwrap();
    config["preprocess"]["streams"][2]["rank_weight"] = 0.into();
    let file = dir.path().join("weightless.json");
    std::fs::write(&file, config.to_string()).unwrap();
    let bank = dir.path().join("bank");
    let (file, bank) = (file.to_str().unwrap(), bank.to_str().unwrap());
    let data = data.path().to_str().unwrap();
    for args in [
        &["eval", "--no-dtw", "--data", data, "--config", file][..],
        &["serve", "--listen", "127.0.0.1:0", "--bank", bank, "--config", file],
    ] {
        let stderr = refused(args, "weightless.json is not a valid configuration");
        assert!(stderr.contains("rank_weight must be in 1..=8 (got 0)"), "{stderr}");
    }
    assert!(!dir.path().join("bank").exists(), "serve made its bank before refusing");
    let mut config: serde_json::Value = serde_json::to_value(gestured::core::config::Preset::Default.config()).unwrap();
    config["model"]["pace"] = 0.into();
    let file = dir.path().join("paceless.json");
    std::fs::write(&file, config.to_string()).unwrap();
    let stderr = refused(
        &["eval", "--no-dtw", "--data", data, "--config", file.to_str().unwrap()],
        "paceless.json is not a valid configuration",
    );
    assert!(stderr.contains("pace must be a number above 0"), "{stderr}");
}

/// `serve` with a setting that would leave it unable to work says so and stops before it
/// listens: a NaN stillness (no gesture would ever end), a threshold of 0, a bank path
/// that is a file.
#[test]
fn serve_refuses_settings_it_cannot_work_with_before_listening() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("not-a-dir");
    std::fs::write(&file, "").unwrap();
    let bank = dir.path().join("bank");
    let (bank, file) = (bank.to_str().unwrap(), file.to_str().unwrap());
    for (args, says) in [
        (
            vec!["--bank", bank, "--still-ms", "NaN"],
            "still_ms must be a finite number",
        ),
        (
            vec!["--bank", bank, "--still-ms=-5"],
            "still_ms must be a finite number",
        ),
        (
            vec!["--bank", bank, "--accel-threshold", "0"],
            "accel_threshold must be a finite number above 0",
        ),
        (
            vec!["--bank", bank, "--learn-cpu", "NaN"],
            "--learn-cpu must be a finite number",
        ),
        (vec!["--bank", file], "is not a directory"),
        (
            vec!["--bank", bank, "--max-line", "100"],
            "--max-line must be at least 1024",
        ),
        (
            vec!["--bank", bank, "--query-ttl-s", "0"],
            "--query-ttl-s must be at least 1",
        ),
        // The web page's listener is held to the TCP one's rule.
        (
            vec!["--bank", bank, "--http", "0.0.0.0:0"],
            "--http 0.0.0.0:0 reaches beyond this machine, so it needs --token",
        ),
        (
            vec!["--bank", bank, "--http", "no-port"],
            "--http \"no-port\" is not HOST:PORT",
        ),
    ] {
        let stderr = refused(&[&["serve", "--listen", "127.0.0.1:0"][..], &args].concat(), says);
        assert!(!stderr.contains("listening on"), "{args:?} listened first: {stderr}");
    }
    assert!(!Path::new(bank).exists(), "a refused start made the bank");
    refused(
        &["serve", "--bank", bank, "--listen", "0.0.0.0:0"],
        "--listen 0.0.0.0:0 reaches beyond this machine, so it needs --token",
    );
    // A key of a settings file that is no flag: the error names the file, the command and
    // the key.
    let settings = dir.path().join("serve.toml");
    std::fs::write(&settings, "[serve]\nlisten = \"127.0.0.1:0\"\nstil-ms = 400\n").unwrap();
    let stderr = refused(
        &["serve", "--settings", settings.to_str().unwrap()],
        "serve has no flag --stil-ms",
    );
    assert!(stderr.contains("serve.toml"), "{stderr}");
    // A value the flag cannot take: clap's error, and where the defaults came from.
    std::fs::write(&settings, "[serve]\nstill-ms = \"soon\"\n").unwrap();
    let stderr = refused(&["serve", "--settings", settings.to_str().unwrap()], "soon");
    assert!(stderr.contains("defaults include the settings of"), "{stderr}");
}

/// One settings file serves both commands of a glove host, and `--settings` is in their help.
#[test]
fn one_settings_file_has_a_section_per_command_and_is_in_the_help() {
    for command in ["serve", "collect", "client"] {
        let out = Command::new(env!("CARGO_BIN_EXE_gestured"))
            .args([command, "--help"])
            .output()
            .unwrap();
        let help = String::from_utf8_lossy(&out.stdout);
        assert!(help.contains("--settings"), "{command} --help: {help}");
    }
    let dir = tempfile::tempdir().unwrap();
    let settings = dir.path().join("host.toml");
    std::fs::write(
        &settings,
        "[serve]\nlisten = \"127.0.0.1:0\"\nmax-gestures = 0\n\n[collect]\nport = \"/dev/ttyUSB-gestured-none\"\nport-wait-s = 0.2\n",
    )
    .unwrap();
    let file = settings.to_str().unwrap();
    refused(&["serve", "--settings", file], "--max-gestures must be at least 1");
    refused(
        &["collect", "--settings", file],
        "cannot open /dev/ttyUSB-gestured-none",
    );
}

/// `collect` refuses a rate the glove cannot be asked for (NaN once reached a timer that
/// panics on it) and a stream name the recognizer would refuse reading by reading; `demo`
/// no rounds (it ran one) and a pause that is not a time; `replay` a speed that is not one
/// and a file with a bad line, before it sends any.
#[test]
fn collect_and_demo_refuse_settings_that_cannot_work() {
    let long = "x".repeat(65);
    for (args, says) in [
        (vec!["--rate", "0"], "--rate must be 1-1000"),
        (vec!["--rate", "NaN"], "--rate must be 1-1000"),
        (vec!["--stream", ""], "--stream must be 1-64 bytes"),
        (vec!["--stream", &long], "--stream must be 1-64 bytes"),
    ] {
        let collect = ["collect", "--port", "/nonexistent/glove", "--server", "127.0.0.1:9"];
        refused(&[&collect[..], &args].concat(), says);
    }
    refused(
        &["serve", "--osc-in", "0.0.0.0:0", "--bank", "/nonexistent"],
        "OSC carries no token: name the hosts it may take packets from with --osc-allow IP",
    );
    refused(&["collect"], "give --port PATH (a glove's serial port) or --stdin");
    refused(&["collect", "--stdin", "--channels", "a,a"], "named twice");
    refused(&["demo", "--rounds", "0"], "--rounds must be at least 1");
    refused(
        &["replay", "--speed", "NaN", "x.jsonl"],
        "--speed must be a finite number",
    );
    refused(&["demo", "--pause-ms", "NaN"], "--pause-ms must be a finite number");
    // A bad line is found before anything is sent: no recognizer is even reached.
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("script.jsonl");
    std::fs::write(&script, "{\"type\":\"ping\"}\nnot json\n").unwrap();
    let script = script.to_str().unwrap();
    refused(
        &["replay", "--server", "127.0.0.1:9", script],
        "script.jsonl:2: not JSON",
    );
}

/// `serve` takes its example bound and safeguards from the configuration's `learning`
/// section (of a --config file, or of the --settings file beside [serve]), a flag given
/// beside it wins, and settings out of range are refused by name.
#[test]
fn serve_learns_as_its_configuration_says_unless_a_flag_overrides_it() {
    use std::io::{BufRead, BufReader, Write};
    let dir = tempfile::tempdir().unwrap();
    let mut config = serde_json::to_value(gestured::core::config::Preset::Default.config()).unwrap();
    config["learning"]["max_examples"] = 7.into();
    config["learning"]["admit_margin"] = serde_json::Value::Null;
    let file = dir.path().join("learning.json");
    std::fs::write(&file, config.to_string()).unwrap();
    let file = file.to_str().unwrap();
    let stats = |flags: &[&str]| -> serde_json::Value {
        let bank = tempfile::tempdir().unwrap();
        let mut server = Command::new(env!("CARGO_BIN_EXE_gestured"))
            .args(["serve", "--listen", "127.0.0.1:0", "--bank"])
            .arg(bank.path())
            .args(flags)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let mut log = BufReader::new(server.stderr.take().unwrap());
        let addr = loop {
            let mut line = String::new();
            assert!(log.read_line(&mut line).unwrap() > 0, "serve ended before listening");
            if let Some(a) = line.trim().strip_prefix("gestured: listening on ") {
                break a.to_string();
            }
        };
        let mut conn = std::net::TcpStream::connect(addr).unwrap();
        conn.write_all(
            b"{\"type\":\"hello\",\"proto\":1,\"role\":\"client\",\"id\":\"h\"}\n{\"type\":\"stats\",\"id\":\"s\"}\n",
        )
        .unwrap();
        let replies = BufReader::new(conn.try_clone().unwrap());
        let stats = replies
            .lines()
            .map(|l| serde_json::from_str::<serde_json::Value>(&l.unwrap()).unwrap())
            .find(|m| m["re"] == "s")
            .expect("a reply to stats");
        server.kill().unwrap();
        server.wait().unwrap();
        stats
    };
    let from_file = stats(&["--config", file]);
    assert_eq!(from_file["max_examples"], 7, "{from_file}");
    assert_eq!(from_file["admit_margin"], serde_json::Value::Null, "{from_file}");
    assert_eq!(from_file["drift_margin"], 1.0, "{from_file}");
    let overridden = stats(&[
        "--config",
        file,
        "--admit-margin",
        "2.5",
        "--max-examples",
        "9",
        "--no-drift-guard",
    ]);
    assert_eq!(overridden["max_examples"], 9, "{overridden}");
    assert_eq!(overridden["admit_margin"], 2.5, "{overridden}");
    assert_eq!(overridden["drift_margin"], serde_json::Value::Null, "{overridden}");
    // The same sections in a settings file, beside its [serve]; a --config file's fields
    // are laid over them.
    let settings = dir.path().join("host.toml");
    std::fs::write(
        &settings,
        "[serve]\nmax-streams = 9\n\n[learning]\nmax_examples = 6\ndrift_margin = 0.5\n",
    )
    .unwrap();
    let settings = settings.to_str().unwrap();
    let from_settings = stats(&["--settings", settings]);
    assert_eq!(from_settings["max_examples"], 6, "{from_settings}");
    assert_eq!(from_settings["drift_margin"], 0.5, "{from_settings}");
    let partial = dir.path().join("partial.toml");
    std::fs::write(&partial, "[learning]\nmax_examples = 8\n").unwrap();
    let both = stats(&["--settings", settings, "--config", partial.to_str().unwrap()]);
    assert_eq!(both["max_examples"], 8, "{both}");
    assert_eq!(both["drift_margin"], 0.5, "{both}");

    let bank = dir.path().join("bank");
    let bank = bank.to_str().unwrap();
    for (args, says) in [
        (vec!["--admit-margin=-1"], "--admit-margin must be a finite number"),
        (vec!["--drift-margin", "NaN"], "--drift-margin must be a finite number"),
        (vec!["--max-examples", "1"], "max_examples must be at least 2"),
    ] {
        refused(
            &[&["serve", "--listen", "127.0.0.1:0", "--bank", bank][..], &args].concat(),
            says,
        );
    }
    config["learning"]["admit_margin"] = (-1.0).into();
    let bad = dir.path().join("negative.json");
    std::fs::write(&bad, config.to_string()).unwrap();
    let stderr = refused(
        &[
            "serve",
            "--listen",
            "127.0.0.1:0",
            "--bank",
            bank,
            "--config",
            bad.to_str().unwrap(),
        ],
        "negative.json is not a valid configuration",
    );
    assert!(stderr.contains("admit_margin must be a finite number"), "{stderr}");
    assert!(!Path::new(bank).exists(), "a refused start made the bank");
}

/// `gestured serve ARGS…` (its own bank, logs at error) until it listens: what it printed
/// before, and its "listening on" line, if it got there.
fn serve_until_listening(args: &[&str]) -> (Vec<String>, Option<String>) {
    use std::io::BufRead;
    let bank = tempfile::tempdir().unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_gestured"))
        .arg("serve")
        .args(args)
        .arg("--bank")
        .arg(bank.path())
        .env("RUST_LOG", "error")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut before = Vec::new();
    let mut listening = None;
    for line in std::io::BufReader::new(child.stderr.take().unwrap())
        .lines()
        .map_while(Result::ok)
    {
        if line.starts_with("gestured: listening on ") {
            listening = Some(line);
            break;
        }
        before.push(line);
    }
    let _ = child.kill();
    let _ = child.wait();
    (before, listening)
}

/// `serve --listen localhost:0` resolves the name (it was refused as bad syntax), and a
/// name that does not resolve is refused with what was given.
#[test]
fn serve_listens_on_a_host_name() {
    let (lines, listening) = serve_until_listening(&["--listen", "localhost:0"]);
    let line = listening.unwrap_or_else(|| panic!("never listened: {lines:?}"));
    // What is in force is said before it listens.
    assert!(
        lines
            .iter()
            .any(|l| l.contains("embedded CyberGlove codebook (22 channels); preset default")),
        "{lines:?}"
    );
    let addr: std::net::SocketAddr = line["gestured: listening on ".len()..].trim().parse().unwrap();
    assert!(addr.ip().is_loopback(), "{addr}");
    refused(
        &[
            "serve",
            "--listen",
            "no-such-host.invalid:7878",
            "--bank",
            "/nonexistent",
        ],
        "no-such-host.invalid:7878",
    );
}

/// `emulate --script A,b,Q` is checked before anything is performed: it stops at once,
/// naming the letter, with the hint that letters are upper case.
#[test]
fn an_emulator_script_is_checked_first() {
    let err = refused(&["emulate", "--script", "A,b,Q"], "cannot perform \"b\"");
    assert!(err.contains("letters are upper case: B"), "{err}");
}

/// `collect --port` naming no device gives up after `--port-wait-s`, saying which serial
/// ports there are, where it used to retry every 2 s for good.
#[test]
fn a_missing_serial_port_is_reported_not_retried_for_good() {
    let err = refused(
        &["collect", "--port", "/dev/ttyUSB-gestured-none", "--port-wait-s", "0.5"],
        "cannot open /dev/ttyUSB-gestured-none",
    );
    assert!(err.contains("serial ports"), "{err}");
}

/// A preset that preprocesses otherwise than the codebook is named at start, not run in
/// silence: the codebook's preprocessing is what runs.
#[test]
fn serve_says_when_its_configuration_and_codebook_disagree() {
    let (lines, listening) = serve_until_listening(&["--listen", "127.0.0.1:0", "--preset", "paper"]);
    assert!(listening.is_some(), "{lines:?}");
    assert!(
        lines
            .iter()
            .any(|l| l.contains("note: preset paper preprocesses otherwise than the codebook")),
        "{lines:?}"
    );
}
