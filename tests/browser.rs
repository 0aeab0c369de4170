//! The web page in a real browser: Debian's headless Chromium, driven over the DevTools
//! protocol, against a server taught by what the page clicks. Screenshots of the main
//! views are saved under the test target's tmp dir (the path is printed).

mod common;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use chromiumoxide::browser::{Browser, BrowserConfig};
use chromiumoxide::cdp::browser_protocol::emulation::SetDeviceMetricsOverrideParams;
use chromiumoxide::page::ScreenshotParams;
use chromiumoxide::Page;
use common::{letter_stream, send_readings, Client, TestServer};
use futures_util::StreamExt;
use gestured::server::ServerConfig;
use serde_json::Value;

const CHROMIUM: &str = "/usr/bin/chromium";

/// A headless Chromium with a profile of its own, and the task that drives its protocol.
struct Chromium {
    browser: Browser,
    _driver: tokio::task::JoinHandle<()>,
    _profile: tempfile::TempDir,
}

impl Chromium {
    /// `None` (having said so) where this machine has no Chromium; under CI that fails.
    async fn launch() -> Option<Self> {
        if !Path::new(CHROMIUM).exists() {
            common::skip(&format!(
                "{CHROMIUM} is absent (Debian's chromium package; .ci/run installs it)"
            ));
            return None;
        }
        let profile = tempfile::tempdir().unwrap();
        let config = BrowserConfig::builder()
            .chrome_executable(CHROMIUM)
            .no_sandbox()
            .user_data_dir(profile.path())
            .window_size(1280, 1000)
            .viewport(chromiumoxide::handler::viewport::Viewport {
                width: 1200,
                height: 900,
                device_scale_factor: Some(1.0),
                emulating_mobile: false,
                is_landscape: true,
                has_touch: false,
            })
            // Without these, Chromium keeps trying to reach Google's hosts.
            .args([
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
            ])
            .build()
            .unwrap();
        let (browser, mut handler) = Browser::launch(config).await.expect("Chromium starts");
        // Events this crate's protocol types do not know come back as errors: not ours.
        let driver = tokio::spawn(async move { while handler.next().await.is_some() {} });
        Some(Self {
            browser,
            _driver: driver,
            _profile: profile,
        })
    }

    async fn open(&self, url: &str) -> Page {
        self.browser.new_page(url).await.expect("the page opens")
    }
}

/// Evaluates `js` until it gives something other than null or false; that.
async fn wait_for(page: &Page, js: &str, what: &str) -> Value {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let v = match page.evaluate(js).await {
            Ok(r) => r.into_value::<Value>().unwrap_or(Value::Null),
            Err(_) => Value::Null,
        };
        if !v.is_null() && v != Value::Bool(false) {
            return v;
        }
        if Instant::now() > deadline {
            let status = page
                .evaluate("document.querySelector('#status').textContent")
                .await
                .ok()
                .and_then(|r| r.into_value::<String>().ok());
            panic!("timed out waiting for {what} (status: {status:?})");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn status(page: &Page) -> String {
    wait_for(page, "document.querySelector('#status').textContent", "the status")
        .await
        .as_str()
        .unwrap()
        .to_string()
}

/// Waits for the status to be `up` (connected), `down` or `connecting`, and to say `says`.
async fn wait_status(page: &Page, kind: &str, says: &str) {
    let js = format!(
        "(s => s.classList.contains({kind:?}) && s.textContent.includes({says:?}))(document.querySelector('#status'))"
    );
    wait_for(page, &js, &format!("the status to be {kind} and say {says:?}")).await;
}

async fn click(page: &Page, selector: &str) {
    page.find_element(selector)
        .await
        .unwrap_or_else(|e| panic!("{selector}: {e}"))
        .click()
        .await
        .unwrap();
}

async fn type_into(page: &Page, selector: &str, text: &str) {
    let field = page
        .find_element(selector)
        .await
        .unwrap_or_else(|e| panic!("{selector}: {e}"));
    field.click().await.unwrap();
    field.type_str(text).await.unwrap();
}

fn shots() -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("screenshots");
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

async fn screenshot(page: &Page, name: &str) {
    let path = shots().join(name);
    page.save_screenshot(ScreenshotParams::builder().full_page(true).build(), &path)
        .await
        .expect("a screenshot");
    eprintln!("screenshot: {}", path.display());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gesture_is_taught_with_clicks_recognised_next_time_and_the_page_outlives_a_restart() {
    let Some(chromium) = Chromium::launch().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let server = TestServer::start_web(ServerConfig::new(dir.path().into())).await;
    let (tcp, http) = (server.addr, server.http.unwrap());
    let page = chromium.open(&format!("http://{http}/")).await;
    wait_status(&page, "up", "connected").await;

    // A letter nobody taught: the page asks, and is answered with a name, typed and clicked.
    let mut glove = Client::collector(server.addr, "glove-1").await;
    let seq = send_readings(&mut glove, "glove-1", &letter_stream("L", 1, 10, 0.0), 0).await;
    wait_for(
        &page,
        "document.querySelector('.query:not(.answered)')?.dataset.qid ?? null",
        "the query",
    )
    .await;
    wait_for(
        &page,
        "document.querySelector('.stream[data-stream=\"glove-1\"]') !== null",
        "the stream's plot",
    )
    .await;
    type_into(&page, ".query:not(.answered) input.label", "halt").await;
    type_into(&page, ".query:not(.answered) input.command", "STOP arm1").await;
    click(&page, ".query:not(.answered) button.teach").await;
    let answer = wait_for(
        &page,
        "document.querySelector('.query.answered .answer')?.textContent || null",
        "the answer's outcome",
    )
    .await;
    assert!(answer.as_str().unwrap().contains("halt has 1 example"), "{answer}");
    let bank = wait_for(
        &page,
        "document.querySelector('#bank .gesture[data-name=\"halt\"] .count')?.textContent ?? null",
        "halt in the bank",
    )
    .await;
    assert!(bank.as_str().unwrap().contains("1 example"), "{bank}");

    // The same letter again: recognised as certain, its action sent and shown.
    send_readings(&mut glove, "glove-1", &letter_stream("L", 1, 11, 10_000.0), seq).await;
    let recognised = wait_for(
        &page,
        "document.querySelector('.classified[data-decision=\"certain\"] .gesture')?.textContent ?? null",
        "a certain recognition",
    )
    .await;
    assert_eq!(recognised, "halt");
    let action = wait_for(
        &page,
        "document.querySelector('#actions .action')?.textContent ?? null",
        "the action",
    )
    .await;
    assert!(action.as_str().unwrap().contains("STOP arm1"), "{action}");
    // The bank view: the examples, each plotted from the server's copy of its readings.
    click(&page, "#bank .gesture[data-name=\"halt\"] button.toggle").await;
    let examples = wait_for(
        &page,
        "document.querySelectorAll('#bank .gesture[data-name=\"halt\"] figure.example').length || null",
        "the example plots",
    )
    .await;
    assert_eq!(examples, 2, "the named example and the recognition learned from");

    // A second letter, taught by pressing Enter in the name field; then the first again,
    // now with a V (two gestures), which the segment's label and the learning curve show.
    let seq = send_readings(&mut glove, "glove-1", &letter_stream("A", 1, 20, 20_000.0), seq + 1000).await;
    wait_for(
        &page,
        "document.querySelector('.query:not(.answered)') !== null",
        "the second query",
    )
    .await;
    type_into(&page, ".query:not(.answered) input.label", "wave").await;
    page.find_element(".query:not(.answered) input.label")
        .await
        .unwrap()
        .press_key("Enter")
        .await
        .unwrap();
    wait_for(
        &page,
        "document.querySelector('#bank .gesture[data-name=\"wave\"]') !== null",
        "wave in the bank",
    )
    .await;
    send_readings(&mut glove, "glove-1", &letter_stream("L", 1, 13, 30_000.0), seq).await;
    let v = wait_for(&page, "(c => c.length >= 2 ? c[0].textContent : null)(document.querySelectorAll('.classified[data-decision=\"certain\"]'))", "the second certain recognition").await;
    assert!(v.as_str().unwrap().starts_with("certain halt on glove-1 · V -"), "{v}");
    // The counters follow the pushes.
    wait_for(
        &page,
        "Number(document.querySelector('[data-stat=\"certain\"]')?.textContent) >= 2",
        "the counters",
    )
    .await;
    screenshot(&page, "page-taught.png").await;

    // Undo, clicked: the server says what it took back.
    click(&page, ".classified[data-decision=\"certain\"] button.undo").await;
    let said = wait_for(
        &page,
        "(n => n.textContent.includes('undone') ? n.textContent : null)(document.querySelector('#notice'))",
        "the undo's outcome",
    )
    .await;
    assert!(said.as_str().unwrap().contains("undone on glove-1: halt"), "{said}");

    // The server restarts; the page reconnects by itself and finds the bank as it was.
    server.stop().await;
    wait_status(&page, "down", "disconnected").await;
    let server = TestServer::start_full(
        &tcp.to_string(),
        Some(&http.to_string()),
        ServerConfig::new(dir.path().into()),
    )
    .await;
    wait_status(&page, "up", "connected").await;
    let seen = "document.querySelectorAll('#feed .classified, #feed .query').length";
    let before = wait_for(&page, seen, "the feed").await;
    let mut glove = Client::collector(server.addr, "glove-1").await;
    send_readings(&mut glove, "glove-1", &letter_stream("L", 1, 10, 20_000.0), 0).await;
    tokio::time::sleep(Duration::from_secs(1)).await;
    wait_for(&page, &format!("{seen} > {before}"), "a recognition after the restart").await;
    let bank = wait_for(
        &page,
        "document.querySelector('#bank .gesture[data-name=\"halt\"] .count')?.textContent ?? null",
        "halt in the bank",
    )
    .await;
    assert!(bank.as_str().unwrap().contains("example"), "{bank}");
    // The new run's clock began again below the old one's: the plot shows the new gesture
    // on the new clock, and none of the old run's.
    let spans = wait_for(
        &page,
        "(s => s && s.t.length && s.t[0] >= 20000 ? JSON.stringify(s.segments.map(g => g.start_ms)) : null)(state.streams.get('glove-1'))",
        "the plot on the new clock",
    )
    .await;
    let starts: Vec<f64> = serde_json::from_str(spans.as_str().unwrap()).unwrap();
    assert!(
        !starts.is_empty() && starts.iter().all(|&t| (20_000.0..30_000.0).contains(&t)),
        "{starts:?}"
    );
    screenshot(&page, "page-after-restart.png").await;

    // On a tablet held upright, the page fits its width: nothing to scroll sideways.
    page.execute(SetDeviceMetricsOverrideParams::new(820, 1180, 1.0, true))
        .await
        .unwrap();
    let fits = wait_for(
        &page,
        "document.documentElement.scrollWidth <= window.innerWidth ? true : document.documentElement.scrollWidth",
        "the layout",
    )
    .await;
    assert_eq!(fits, true, "the page is wider than a tablet");
    screenshot(&page, "page-tablet.png").await;
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_missing_or_wrong_token_is_asked_for_by_the_page_in_words() {
    let Some(chromium) = Chromium::launch().await else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let token = "a-token-of-20-bytes!";
    let mut config = ServerConfig::new(dir.path().into());
    config.token = Some(token.into());
    let server = TestServer::start_web(config).await;
    let http = server.http.unwrap();
    let page = chromium.open(&format!("http://{http}/")).await;
    wait_status(&page, "down", "needs its token").await;
    type_into(&page, "#token", "not-the-right-token!").await;
    click(&page, "#token-form button").await;
    wait_status(&page, "down", "wrong or missing token").await;
    screenshot(&page, "page-wrong-token.png").await;
    page.evaluate("document.querySelector('#token').value = ''")
        .await
        .unwrap();
    // The wrong token spaces this address's checks 200 ms apart.
    tokio::time::sleep(Duration::from_millis(300)).await;
    type_into(&page, "#token", token).await;
    click(&page, "#token-form button").await;
    wait_status(&page, "up", "connected").await;
    assert!(status(&page).await.contains("22 channels"));
    // A token in the address's fragment is taken, and dropped from the address.
    let page = chromium.open(&format!("http://{http}/#token={token}")).await;
    wait_status(&page, "up", "connected").await;
    let url = page.url().await.unwrap().unwrap_or_default();
    assert!(!url.contains(token), "{url}");
    server.stop().await;
}
