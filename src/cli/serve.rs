//! `gestured serve`: the recognizer service.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context};
use gestured::core::bank::{LearningConfig, Segmentation};
use gestured::core::encoder::Encoder;
use gestured::server::recognizer::RecognizerConfig;
use gestured::server::{self, ServerConfig};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Address to listen on, HOST:PORT (a name such as localhost is resolved). Anything but
    /// loopback needs --token.
    #[arg(long, default_value = "127.0.0.1:7878")]
    listen: String,
    /// Also serve the web page (to watch and teach) at http://HOST:PORT/, with the protocol
    /// over a WebSocket at /ws. Anything but loopback needs --token, as for --listen.
    #[arg(long, value_name = "HOST:PORT")]
    http: Option<String>,
    /// Also take readings as OSC messages over UDP on HOST:PORT (/gestured/reading STREAM
    /// values…, /gestured/start STREAM, /gestured/end STREAM, Wekinator's /wek/inputs;
    /// proto/PROTOCOL.md). OSC carries no token: packets from other hosts than this one are
    /// dropped unless --osc-allow names them.
    #[arg(long, value_name = "HOST:PORT")]
    osc_in: Option<String>,
    /// A host whose OSC packets --osc-in takes (repeatable); needed to bind beyond loopback.
    #[arg(long = "osc-allow", value_name = "IP")]
    osc_allow: Vec<std::net::IpAddr>,
    /// The stream that Wekinator's /wek/inputs readings belong to.
    #[arg(long, default_value = "osc-1")]
    osc_stream: String,
    /// Also send each classification, query and action as an OSC message over UDP to
    /// HOST:PORT (/gestured/classified STREAM GESTURE DECISION [V], /gestured/query,
    /// /gestured/action).
    #[arg(long, value_name = "HOST:PORT")]
    osc_out: Option<String>,
    /// Codebook file made by `gestured codebook` (default: the embedded one for the
    /// 22-sensor CyberGlove).
    #[arg(long)]
    codebook: Option<PathBuf>,
    #[command(flatten)]
    pub(super) configuration: super::preset::Choice,
    /// Directory of the gesture bank (default: $XDG_DATA_HOME/gestured/bank or
    /// ~/.local/share/gestured/bank).
    #[arg(long)]
    bank: Option<PathBuf>,
    /// Shared token that clients must give in hello (at least 16 bytes); required to listen
    /// beyond loopback. Until its hello, a connection receives nothing but the server's hello.
    #[arg(long, env = "GESTURED_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// With --token: close a connection that has not said hello with it this many seconds
    /// after connecting.
    #[arg(long, default_value_t = 5.0)]
    hello_timeout_s: f64,
    /// With --token: most connections waiting to say hello (beside --max-connections); one
    /// more closes the one waiting longest.
    #[arg(long, default_value_t = 64)]
    max_unauthenticated: usize,
    /// Where to send actions that name no target (host:port of a robot controller).
    #[arg(long, value_name = "HOST:PORT")]
    action_endpoint: Option<String>,
    /// Another endpoint that clients' actions may name as their target (repeatable); an
    /// action naming any other is refused with target_not_allowed.
    #[arg(long = "action-target", value_name = "HOST:PORT")]
    action_targets: Vec<String>,
    /// Most simultaneous connections.
    #[arg(long, default_value_t = 1024)]
    max_connections: usize,
    /// Most glove streams followed at once; a reading that would start one more is refused
    /// (`too_many_streams`). A stream is forgotten after 600 s without readings.
    #[arg(long, default_value_t = RecognizerConfig::default().max_streams)]
    max_streams: usize,
    /// Most streams one connection may own at once (`too_many_streams` past it).
    #[arg(long, default_value_t = RecognizerConfig::default().max_streams_per_connection)]
    max_streams_per_connection: usize,
    /// Most readings held for gestures under way, over all streams; past it, the stream
    /// whose reading passed it loses its gesture under way (`too_many_readings`).
    #[arg(long, default_value_t = RecognizerConfig::default().max_held_readings)]
    max_held_readings: usize,
    /// Most gestures in the bank; a new one past it is refused (`bank_full`).
    #[arg(long, default_value_t = RecognizerConfig::default().max_gestures)]
    max_gestures: usize,
    /// Longest accepted line, bytes.
    #[arg(long, default_value_t = gestured::protocol::DEFAULT_MAX_LINE)]
    max_line: usize,
    /// Close connections silent for this many seconds (0: never).
    #[arg(long, default_value_t = 600)]
    idle_timeout_s: u64,
    /// Unanswered queries expire after this many seconds.
    #[arg(long, default_value_t = 120)]
    query_ttl_s: u64,
    /// A gesture ends after the hand is still this long, ms.
    #[arg(long, default_value_t = 500.0)]
    still_ms: f64,
    /// Take each stream's motion threshold from its own noise: moving when its speed
    /// exceeds this many times how fast it seems to move in its stiller seconds (2 suits
    /// the sets measured), after a first second of calibration. For a sensor whose units or
    /// noise the codebook's scales do not match [default: the fixed --speed-threshold].
    #[arg(long)]
    noise_factor: Option<f64>,
    /// Moving when a stream's speed exceeds this many of the codebook's channel scales per
    /// second.
    #[arg(long, default_value_t = 1.0)]
    speed_threshold: f64,
    /// Also cut gestures where the hand speeds up sharply after slowing (scale units/s²).
    #[arg(long)]
    accel_threshold: Option<f64>,
    /// Spot taught gestures as they flow, with no pause between them (stillness still cuts
    /// the gestures spotting does not know, to ask about them). A client's `segmentation`
    /// request, kept with the bank, wins over it.
    #[arg(long)]
    spotting: bool,
    /// Do not learn from certain recognitions, only from answered queries (clients can also
    /// switch it per gesture or for the bank with auto_learn).
    #[arg(long)]
    no_auto_learn: bool,
    /// Do not retrain changed gestures in batch from random starts when the streams are
    /// idle (paper section 7); models are then exactly what incremental training made.
    #[arg(long)]
    no_batch_retrain: bool,
    /// Most of one core that learning from certain recognitions may use (0.05-1): the rest
    /// stays for readings and replies when the machine is busy.
    #[arg(long, default_value_t = RecognizerConfig::default().learn_cpu)]
    learn_cpu: f64,
    /// Most examples a gesture keeps; past it the oldest auto-added one goes first
    /// [default: the configuration's `learning.max_examples`, 40 in the presets].
    #[arg(long)]
    max_examples: Option<usize>,
    /// Drift safeguard: drop a gesture's auto-added examples when they lower its user-given
    /// examples' mean log-likelihood per symbol by more than this, nats [default: the
    /// configuration's `learning.drift_margin`, 1 in the presets].
    #[arg(long)]
    drift_margin: Option<f64>,
    /// Turn the drift safeguard off.
    #[arg(long, conflicts_with = "drift_margin")]
    no_drift_guard: bool,
    /// Admission gate: refuse an auto-added example that a model of the gesture's
    /// user-given examples alone explains worse than the worst of them by more than this,
    /// nats per symbol [default: the configuration's `learning.admit_margin`, 3 in the
    /// presets].
    #[arg(long)]
    admit_margin: Option<f64>,
    /// Turn the admission gate off.
    #[arg(long, conflicts_with = "admit_margin")]
    no_admit_gate: bool,
    /// Snapshot the bank after this many changes.
    #[arg(long, default_value_t = 100)]
    snapshot_every: usize,
}

/// Loads the codebook file, or the embedded default.
pub fn load_encoder(path: Option<&PathBuf>) -> anyhow::Result<Encoder> {
    match path {
        None => Ok(gestured::assets::default_encoder()),
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("cannot read codebook {}", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("{} is not a valid codebook file", p.display()))
        }
    }
}

/// The configuration's learning settings, with the flags that were given in their place.
fn learning(a: &Args, mut learning: LearningConfig) -> anyhow::Result<LearningConfig> {
    if let Some(n) = a.max_examples {
        learning.max_examples = n;
    }
    for (flag, value, off, setting) in [
        (
            "--drift-margin",
            a.drift_margin,
            a.no_drift_guard,
            &mut learning.drift_margin,
        ),
        (
            "--admit-margin",
            a.admit_margin,
            a.no_admit_gate,
            &mut learning.admit_margin,
        ),
    ] {
        if let Some(m) = value {
            super::finite_non_negative(flag, m)?;
            *setting = Some(m);
        }
        if off {
            *setting = None;
        }
    }
    learning
        .check()
        .map_err(|e| anyhow::anyhow!("{e} (see --max-examples)"))?;
    Ok(learning)
}

/// The address a listening flag names: the first its host resolves to.
fn resolve(flag: &str, listen: &str) -> anyhow::Result<SocketAddr> {
    use std::net::ToSocketAddrs;
    listen
        .to_socket_addrs()
        .with_context(|| format!("{flag} {listen:?} is not HOST:PORT of this machine"))?
        .next()
        .with_context(|| format!("{flag} {listen:?} resolves to no address"))
}

/// The shortest `--max-line` accepted, bytes.
const MIN_MAX_LINE: usize = 1024;

pub fn run(a: Args) -> anyhow::Result<()> {
    let listen = resolve("--listen", &a.listen)?;
    let http = a.http.as_deref().map(|h| resolve("--http", h)).transpose()?;
    for (flag, addr) in std::iter::once(("--listen", listen)).chain(http.map(|h| ("--http", h))) {
        if !addr.ip().is_loopback() && a.token.as_deref().is_none_or(str::is_empty) {
            bail!("{flag} {addr} reaches beyond this machine, so it needs --token or GESTURED_TOKEN");
        }
    }
    let osc_in = a.osc_in.as_deref().map(|o| resolve("--osc-in", o)).transpose()?;
    let osc_out = a.osc_out.as_deref().map(|o| resolve("--osc-out", o)).transpose()?;
    if let Some(addr) = osc_in.filter(|addr| !addr.ip().is_loopback() && a.osc_allow.is_empty()) {
        bail!("--osc-in {addr} reaches beyond this machine, and OSC carries no token: name the hosts it may take packets from with --osc-allow IP");
    }
    if a.osc_stream.is_empty() || a.osc_stream.len() > gestured::protocol::MAX_ID_LEN {
        bail!("--osc-stream must be 1-{} bytes", gestured::protocol::MAX_ID_LEN);
    }
    let chosen = a.configuration.load_described()?;
    let (model, configuration) = (chosen.config, chosen.described);
    let learning = learning(&a, model.learning)?;
    let encoder = Arc::new(load_encoder(a.codebook.as_ref())?);
    let mut config = ServerConfig::new(a.bank.unwrap_or_else(server::default_bank_dir));
    config.token = a.token.filter(|t| !t.is_empty());
    for target in a.action_endpoint.iter().chain(&a.action_targets) {
        let probe = gestured::core::bank::Action {
            command: "probe".into(),
            target: Some(target.clone()),
        };
        probe
            .check()
            .map_err(|e| anyhow::anyhow!("--action-endpoint, --action-target: {e}"))?;
    }
    config.action_endpoint = a.action_endpoint;
    config.action_targets = a.action_targets;
    // Refused rather than raised without a word: each of these would leave the server
    // unable to do its work (a reading line of 22 values is some 200-500 bytes).
    for (flag, value, least) in [
        ("--max-connections", a.max_connections, 1),
        ("--max-unauthenticated", a.max_unauthenticated, 1),
        ("--max-streams", a.max_streams, 1),
        ("--max-streams-per-connection", a.max_streams_per_connection, 1),
        ("--max-held-readings", a.max_held_readings, 1),
        ("--max-gestures", a.max_gestures, 1),
        ("--max-line", a.max_line, MIN_MAX_LINE),
        ("--snapshot-every", a.snapshot_every, 1),
        ("--query-ttl-s", a.query_ttl_s as usize, 1),
    ] {
        if value < least {
            bail!("{flag} must be at least {least} (got {value})");
        }
    }
    if !(a.hello_timeout_s.is_finite() && a.hello_timeout_s >= 0.1) {
        bail!("--hello-timeout-s must be at least 0.1 (got {})", a.hello_timeout_s);
    }
    config.hello_timeout = Duration::from_secs_f64(a.hello_timeout_s);
    config.max_unauthenticated = a.max_unauthenticated;
    config.max_connections = a.max_connections;
    config.max_line = a.max_line;
    config.recognizer.max_streams = a.max_streams;
    config.recognizer.max_streams_per_connection = a.max_streams_per_connection;
    config.recognizer.max_held_readings = a.max_held_readings;
    config.recognizer.max_gestures = a.max_gestures;
    config.idle_timeout = (a.idle_timeout_s > 0).then(|| Duration::from_secs(a.idle_timeout_s));
    config.snapshot_every = a.snapshot_every;
    config.recognizer.query_ttl = Duration::from_secs(a.query_ttl_s);
    config.recognizer.segmenter.still_ms = a.still_ms;
    config.recognizer.segmenter.accel_threshold = a.accel_threshold;
    config.recognizer.segmenter.speed_threshold = a.speed_threshold;
    config.recognizer.segmenter.noise_factor = a.noise_factor;
    config.recognizer.auto_learn = !a.no_auto_learn;
    config.recognizer.batch_retrain = !a.no_batch_retrain;
    config.recognizer.segmentation = if a.spotting {
        Segmentation::Spotting
    } else {
        Segmentation::Stillness
    };
    config.recognizer.learn_cpu = a.learn_cpu.clamp(0.05, 1.0);
    config.recognizer.learning = learning;
    config.recognizer.segmenter.check().map_err(|e| {
        anyhow::anyhow!("segmenter: {e} (see --still-ms, --speed-threshold, --noise-factor, --accel-threshold)")
    })?;
    super::finite_non_negative("--learn-cpu", a.learn_cpu)?;
    // Before listening: a client must not reach a server that is about to stop.
    if config.bank_dir.exists() && !config.bank_dir.is_dir() {
        bail!("the bank {} is not a directory", config.bank_dir.display());
    }
    config.recognizer.fit_codebook = a.codebook.is_none();
    let bank_dir = config.bank_dir.clone();
    // What is in force, said once at start: the codebook decides the preprocessing, the
    // configuration the models and decisions, and a contradiction between them is named.
    let codebook = a
        .codebook
        .as_ref()
        .map_or("the embedded CyberGlove codebook".to_string(), |p| {
            p.display().to_string()
        });
    let (theirs, ours) = (encoder.config(), &model.preprocess);
    let same_preprocessing = theirs.streams == ours.streams
        && theirs.normalization == ours.normalization
        && (theirs.window, theirs.hop) == (ours.window, ours.hop);
    let server = server::Server::load(encoder, &model, config)?;
    let channels = server.opened().channels;
    let codebook = match server.opened().fitted_on {
        Some(0) => "the bank's own codebook, to be fitted on its first example".to_string(),
        Some(n) => format!("the bank's own codebook, fitted on {n} examples"),
        None => codebook,
    };
    eprintln!(
        "gestured: {codebook} ({channels} channels); {configuration}; bank {} ({} gestures)",
        bank_dir.display(),
        server.gestures()
    );
    if a.codebook.is_none() && server.opened().fitted_on.is_none() && server.gestures() == 0 {
        eprintln!("gestured: a device of other channels, declared to this empty bank, gets a codebook fitted from its examples");
    }
    if !same_preprocessing && server.opened().fitted_on.is_none() {
        eprintln!(
            "gestured: note: {configuration} preprocesses otherwise than the codebook, whose preprocessing is in force; \
             the configuration's models and decisions apply (`gestured codebook` with the same configuration fits a codebook for it)"
        );
    }
    let runtime = tokio::runtime::Runtime::new().context("cannot start the async runtime")?;
    runtime.block_on(async move {
        let listener = tokio::net::TcpListener::bind(listen)
            .await
            .with_context(|| format!("cannot listen on {listen}"))?;
        tracing::info!(
            addr = %listener.local_addr()?,
            channels,
            gestures = server.gestures(),
            bank = %bank_dir.display(),
            "gestured serving"
        );
        eprintln!("gestured: listening on {}", listener.local_addr()?);
        let server = match http {
            None => server,
            Some(addr) => {
                let web = tokio::net::TcpListener::bind(addr)
                    .await
                    .with_context(|| format!("cannot listen on {addr} (--http)"))?;
                eprintln!("gestured: the web page is at http://{}/", web.local_addr()?);
                server.with_http(web)
            }
        };
        let input = match osc_in {
            None => None,
            Some(addr) => {
                let socket =
                    std::net::UdpSocket::bind(addr).with_context(|| format!("cannot bind {addr} (--osc-in)"))?;
                eprintln!("gestured: OSC in on udp {}", socket.local_addr()?);
                Some(gestured::osc::OscIn {
                    socket,
                    allow: a.osc_allow,
                    wek_stream: a.osc_stream,
                })
            }
        };
        let server = server.with_osc(gestured::osc::Osc { input, output: osc_out });
        server.serve(listener, super::shutdown_signal()).await?;
        Ok(())
    })
}
