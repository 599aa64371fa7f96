//! The dashboard in headless Chromium (fantoccini + /usr/bin/chromedriver), served
//! by the real gateway over a real HTTP server on 127.0.0.1:0, fed by three real
//! simulated fish on PTYs with physics and an overhead tracker, the real bridge
//! (`Rig::start_tracked(3, ...)`), the real twin service and the real missions
//! service: every part is the one `shoal up` runs.
//!
//! The test opens the dashboard with the operator token in the URL fragment, sees
//! three fish, shows an API error in words, starts a swim for all fish from the
//! form (the fish really swim: the simulated firmware runs the gait), sees the
//! missions running, presses E-STOP and sees the fish stop (the bridge stops them:
//! the simulated servos return to 0). Screenshots go to tests/artifacts/.
//!
//! Without /usr/bin/chromedriver it skips with a loud message, except under CI
//! (CI set), where it fails: scripts/test installs chromium and chromium-driver.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use fantoccini::{ClientBuilder, Locator};
use hyper_util::client::legacy::connect::HttpConnector;
use serde_json::json;
use shoal_e2e::{free_port, wait_fish, Rig, TwinService};
use shoal_gateway::{AppState, GatewayConfig, Token};
use shoal_proto::messages::MissionState;
use shoal_proto::Gait;
use shoal_sim::ChannelConfig;
use tokio::time::Instant;
use tokio_util::sync::CancellationToken;

const CHROMEDRIVER: &str = "/usr/bin/chromedriver";
const CHROMIUM: &str = "/usr/bin/chromium";
const OPERATOR: &str = "browser-test-operator-token-42";

fn artifacts() -> PathBuf {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("artifacts");
    std::fs::create_dir_all(&dir).expect("tests/artifacts");
    dir
}

/// Poll `f` until it returns Some, within `within`, or fail saying `what`.
async fn eventually<T, F, Fut>(within: Duration, what: &str, mut f: F) -> T
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let deadline = Instant::now() + within;
    loop {
        if let Some(v) = f().await {
            return v;
        }
        assert!(Instant::now() < deadline, "not within {within:?}: {what}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// The browser tests of this file run one at a time: each has its own fish,
/// services and Chromium, and two at once on two cores would time each other out.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// False (after saying so loudly) when there is no chromedriver; under CI that
/// is a failure: scripts/test installs it.
fn have_chromedriver() -> bool {
    if Path::new(CHROMEDRIVER).exists() {
        return true;
    }
    let msg = format!(
        "\n\n!!!!!!!! BROWSER TEST SKIPPED: {CHROMEDRIVER} is missing. \
         Run scripts/test (it installs chromium and chromium-driver). !!!!!!!!\n"
    );
    if std::env::var_os("CI").is_some() {
        panic!("{msg} In CI the browser test must run.");
    }
    eprintln!("{msg}");
    false
}

/// chromedriver and a headless Chromium with a fresh profile, at `size`.
async fn launch(size: (u32, u32)) -> (fantoccini::Client, Driver, tempfile::TempDir) {
    let port = free_port();
    let driver = Driver(
        std::process::Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
            // Its own process group, with the Chromium it starts: a test that
            // fails (panics) kills them all on the way out (Driver's drop);
            // killing chromedriver alone left Chromium running, busy.
            .process_group(0)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts"),
    );
    let profile = tempfile::tempdir().unwrap();
    let caps = json!({
        "browserName": "chrome",
        "goog:chromeOptions": {
            "binary": CHROMIUM,
            "args": [
                "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--no-first-run", format!("--window-size={},{}", size.0, size.1),
                format!("--user-data-dir={}", profile.path().display()),
            ]
        }
    });
    let caps = caps.as_object().unwrap().clone();
    let webdriver = format!("http://127.0.0.1:{port}");
    let client = eventually(
        Duration::from_secs(20),
        "chromedriver accepts a session",
        || {
            let mut b = ClientBuilder::new(HttpConnector::new());
            b.capabilities(caps.clone());
            let url = webdriver.clone();
            async move { b.connect(&url).await.ok() }
        },
    )
    .await;
    (client, driver, profile)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_swims_and_estops_three_fish() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    if !have_chromedriver() {
        return;
    }

    let stack = Stack::start(3).await;
    let (client, driver, _profile) = launch((1400, 1000)).await;

    let result = run_dashboard(&client, &stack.rig, &stack.base()).await;
    // Screenshot whatever the outcome, then clean up, then report.
    if let Ok(png) = client.screenshot().await {
        let _ = std::fs::write(artifacts().join("dashboard-final.png"), png);
    }
    let _ = client.close().await;
    drop(driver);
    stack.stop().await;
    if let Err(e) = result {
        panic!("{e}");
    }
}

/// Simulated fish (physics, overhead tracker) on PTYs, the bridge, the real
/// twin and missions services, and the real gateway on a real socket (on the
/// other Zenoh session): every part `shoal up` runs.
struct Stack {
    rig: Rig,
    twin: TwinService,
    missions: shoal_e2e::MissionsHandle,
    stop: CancellationToken,
    server: Option<tokio::task::JoinHandle<Result<(), shoal_gateway::GatewayError>>>,
    addr: std::net::SocketAddr,
    /// The recorder, writing into `_logs` (the dashboard's timeline reads it).
    recorder: Option<shoal_recorder::RecorderHandle>,
    _logs: tempfile::TempDir,
}

impl Stack {
    async fn start(fish: u8) -> Stack {
        let rig = Rig::start_tracked(fish, ChannelConfig::default(), shoal_e2e::timing()).await;
        let twin = TwinService::start(
            shoal_twin_service::TwinConfig::default(),
            rig.client.clone(),
        );
        let missions = rig.start_missions().await;
        let logs = tempfile::tempdir().unwrap();
        let recorder = shoal_recorder::start(
            shoal_recorder::RecorderConfig::new(logs.path()),
            rig.client.clone(),
        )
        .await
        .expect("the recorder starts");
        let stop = CancellationToken::new();
        let config = GatewayConfig::new(
            "127.0.0.1:0".parse().unwrap(),
            Token::new(OPERATOR).unwrap(),
        );
        let state = AppState::connect(config, rig.client.clone(), stop.clone())
            .await
            .unwrap();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = listener.local_addr().unwrap();
        let server = tokio::spawn(shoal_gateway::serve(state, listener, stop.clone()));
        Stack {
            rig,
            twin,
            missions,
            stop,
            server: Some(server),
            addr,
            recorder: Some(recorder),
            _logs: logs,
        }
    }

    fn base(&self) -> String {
        format!("http://{}", self.addr)
    }

    /// The gateway alone goes away (as when shoal is stopped under an open tab).
    async fn stop_gateway(&mut self) {
        self.stop.cancel();
        if let Some(server) = self.server.take() {
            let _ = tokio::time::timeout(Duration::from_secs(5), server).await;
        }
    }

    async fn stop(mut self) {
        self.stop_gateway().await;
        if let Some(r) = self.recorder.take() {
            let _ = r.stop().await;
        }
        self.twin.stop().await;
        self.missions.stop().await;
        self.rig.shutdown().await;
    }
}

/// chromedriver, ended (by its own pid) when the test ends, even by a panic.
struct Driver(std::process::Child);

impl Drop for Driver {
    fn drop(&mut self) {
        // The whole group: chromedriver and every Chromium process under it.
        let group = format!("-{}", self.0.id());
        let _ = std::process::Command::new("kill")
            .args(["-KILL", "--", &group])
            .status();
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

type R = Result<(), String>;

// Read the DOM in one script: the fleet list and the mission table are re-rendered
// a few times a second, so an element found now may be replaced before it is read.
async fn count(client: &fantoccini::Client, css: &str) -> usize {
    client
        .execute(
            "return document.querySelectorAll(arguments[0]).length",
            vec![json!(css)],
        )
        .await
        .ok()
        .and_then(|v| v.as_u64())
        .unwrap_or(0) as usize
}

async fn text(client: &fantoccini::Client, css: &str) -> String {
    client
        .execute(
            "const e = document.querySelector(arguments[0]); return e ? e.textContent : ''",
            vec![json!(css)],
        )
        .await
        .ok()
        .and_then(|v| v.as_str().map(String::from))
        .unwrap_or_default()
}

async fn text_value(client: &fantoccini::Client, css: &str) -> f64 {
    client
        .execute(
            "return Number(document.querySelector(arguments[0]).value)",
            vec![json!(css)],
        )
        .await
        .ok()
        .and_then(|v| v.as_f64())
        .unwrap_or(f64::NAN)
}

async fn set(client: &fantoccini::Client, css: &str, value: &str) -> R {
    let e = client
        .find(Locator::Css(css))
        .await
        .map_err(|e| format!("{css}: {e}"))?;
    e.clear().await.map_err(|e| format!("clear {css}: {e}"))?;
    e.send_keys(value)
        .await
        .map_err(|e| format!("type in {css}: {e}"))
}

async fn click(client: &fantoccini::Client, css: &str) -> R {
    client
        .find(Locator::Css(css))
        .await
        .map_err(|e| format!("{css}: {e}"))?
        .click()
        .await
        .map_err(|e| format!("click {css}: {e}"))
}

async fn run_dashboard(client: &fantoccini::Client, rig: &Rig, base: &str) -> R {
    client
        .goto(&format!("{base}/#token={OPERATOR}"))
        .await
        .map_err(|e| format!("open the dashboard: {e}"))?;

    // Three fish, labelled "Fish N", links up, drawn from their twins.
    eventually(
        Duration::from_secs(20),
        "three fish with links up in the fleet list",
        || async { (count(client, "#fleet li[data-link=up]").await == 3).then_some(()) },
    )
    .await;
    for i in 1..=3 {
        let t = text(client, &format!("#fleet li[data-fish=\"{i}\"] .name")).await;
        if t != format!("Fish {i}") {
            return Err(format!("fleet list entry {i} is labelled {t:?}"));
        }
    }
    eventually(
        Duration::from_secs(10),
        "the live stream connects",
        || async { (text(client, "#conn").await == "live").then_some(()) },
    )
    .await;
    let auth = text(client, "#auth").await;
    if auth != "operator" {
        return Err(format!(
            "the token from #token= was not picked up: {auth:?}"
        ));
    }
    // The token left the address bar.
    let url = client.current_url().await.map_err(|e| e.to_string())?;
    if url.as_str().contains("token") {
        return Err(format!("the token is still in the URL: {url}"));
    }

    // An API error is shown in words: amplitude beyond the 80 deg limit.
    set(client, "#swim-frequency", "2").await?;
    set(client, "#swim-amplitude", "120").await?;
    set(client, "#swim-duration", "").await?;
    click(client, "#swim-submit").await?;
    let msg = eventually(
        Duration::from_secs(5),
        "an error message for amplitude 120",
        || async {
            let t = text(client, "#message").await;
            t.contains("amplitude_deg").then_some(t)
        },
    )
    .await;
    if !(msg.contains("120") && msg.contains("80")) {
        return Err(format!("the error does not say what was wrong: {msg:?}"));
    }
    let known = rig.missions().await;
    if !known.is_empty() {
        return Err(format!(
            "an out-of-range mission reached the missions service: {known:?}"
        ));
    }

    // A mission nothing fits says so, and offers what fits instead as a
    // button that sends it: a goto to the corner of the margin, 3 cm off
    // both walls, where no plan can leave the fish at rest (its head is 3 cm
    // wide each side of O', its nose 12 cm ahead). Asked of a
    // fish at rest: one still gliding at a wall may have no way out but to
    // stop. (A 180 deg turn-around was the refused mission here before the
    // planner: now it is planned.)
    client
        .execute(
            "document.getElementById('target').value = '1';
             document.getElementById('goto-x').value = '0.03';
             document.getElementById('goto-y').value = '0.03';",
            vec![],
        )
        .await
        .map_err(|e| e.to_string())?;
    let before = 0;
    click(client, "#goto-submit").await?;
    let refused = eventually(Duration::from_secs(10), "the goto refused", || async {
        let t = text(client, "#message").await;
        t.starts_with("Not sent: fish 1").then_some(t)
    })
    .await;
    if !refused.contains("fits") {
        return Err(format!("the refusal gives no advice: {refused:?}"));
    }
    if count(client, "#message-action").await != 1 {
        return Err(format!("no button to take the advice: {refused:?}"));
    }
    let offered = text(client, "#message-action").await;
    click(client, "#message-action").await?;
    let created = eventually(Duration::from_secs(10), "the advice sent", || async {
        let known = rig.missions().await;
        (known.len() > before).then_some(known)
    })
    .await;
    // The advised mission runs its plan, and the tank draws it under the
    // fish (every accepted mission carries its plan, one step or more).
    eventually(
        Duration::from_secs(10),
        "the advised mission's plan drawn",
        || async {
            let drawn = js(
                client,
                "return document.getElementById('tank').dataset.plans || '0'",
            )
            .await;
            (drawn
                .as_str()
                .and_then(|d| d.parse::<u32>().ok())
                .unwrap_or(0)
                >= 1)
                .then_some(())
        },
    )
    .await;
    let advised = &created[created.len() - 1];
    let kind = serde_json::to_value(advised.request).map_err(|e| e.to_string())?["kind"].clone();
    let word = match kind.as_str().unwrap_or("?") {
        "goto" => "go to",
        k => k,
    };
    if advised.fish.get() != 1 || !offered.to_lowercase().contains(word) {
        return Err(format!(
            "the button offered {offered:?} and sent {advised:?}"
        ));
    }

    client
        .execute("document.getElementById('target').value = 'all';", vec![])
        .await
        .map_err(|e| e.to_string())?;

    // Swim, all fish, until stopped: slowly, so the fence lets it run long
    // enough (a 2 Hz / 40 deg swim from the start poses is cut to ~3 s, and
    // on a loaded machine it had ended before the e-stop below).
    set(client, "#swim-frequency", "1").await?;
    set(client, "#swim-amplitude", "20").await?;
    click(client, "#swim-submit").await?;
    eventually(
        Duration::from_secs(10),
        "three running missions in the history",
        || async {
            (count(client, "#missions tbody tr[data-state=running]").await == 3).then_some(())
        },
    )
    .await;
    {
        // One fleet mission for all three fish, running (the bridge acked each).
        let known: Vec<_> = rig
            .missions()
            .await
            .into_iter()
            .filter(|m| {
                matches!(
                    m.request,
                    shoal_proto::messages::MissionRequest::Swim { .. }
                )
            })
            .collect();
        let fish: Vec<u8> = known.iter().map(|m| m.fish.get()).collect();
        if fish != [1, 2, 3]
            || known.iter().any(|m| m.state != MissionState::Running)
            || known[0].group.is_none()
            || known.iter().any(|m| m.group != known[0].group)
        {
            return Err(format!(
                "the swim is not one running fleet mission for fish 1-3: {known:?}"
            ));
        }
    }
    for i in 1..=3u8 {
        let fish = rig.fish(i);
        wait_fish(fish, Duration::from_secs(10), "swimming", |s| {
            matches!(s.firmware.gait, Some(Gait::Swim { .. })) && s.firmware.servo_deg.abs() > 1.0
        })
        .await;
    }
    let current = text(client, "#fleet li[data-fish=\"1\"] .mission").await;
    if !current.starts_with("running: Swim 1 Hz, 20°") {
        return Err(format!("fish 1's current mission reads {current:?}"));
    }
    // Let the twins swim a little, for the picture. The tracker corrects
    // them: each fish's entry shows the twin's uncertainty and its distance
    // from the camera's fish.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let facts = text(client, "#fleet li[data-fish=\"1\"] .facts").await;
    if !(facts.contains("twin \u{b1}") && facts.contains(" mm") && facts.contains("vs camera")) {
        return Err(format!(
            "fish 1's entry does not show the twin's estimate: {facts:?}"
        ));
    }
    let png = client.screenshot().await.map_err(|e| e.to_string())?;
    std::fs::write(artifacts().join("dashboard-swimming.png"), png).map_err(|e| e.to_string())?;

    // E-STOP: the bridge stops every fish; the missions abort.
    click(client, "#estop").await?;
    for i in 1..=3u8 {
        wait_fish(
            rig.fish(i),
            Duration::from_secs(5),
            "stopped by the e-stop",
            |s| s.firmware.gait == Some(Gait::Stop) && s.firmware.servo_deg.abs() < 0.05,
        )
        .await;
    }
    eventually(
        Duration::from_secs(10),
        "the e-stop confirmed and missions aborted",
        || async {
            // Nothing runs on: every swim still running was aborted (one the
            // fence cut short may have ended first, succeeded: fish 1 swims
            // from where the advised mission left it). Said on the page.
            let aborted = count(client, "#missions tbody tr[data-state=aborted]").await;
            let msg = text(client, "#message").await;
            let known = rig.missions().await;
            let swims: Vec<_> = known
                .iter()
                .filter(|m| {
                    matches!(
                        m.request,
                        shoal_proto::messages::MissionRequest::Swim { .. }
                    )
                })
                .collect();
            let ended = swims.len() == 3
                && swims
                    .iter()
                    .all(|m| matches!(m.state, MissionState::Aborted | MissionState::Succeeded))
                && swims.iter().any(|m| m.state == MissionState::Aborted)
                && known.iter().all(|m| m.state.is_final());
            if !ended || aborted == 0 || !msg.contains("E-STOP sent") {
                eprintln!(
                    "after the e-stop: {aborted} aborted rows, message {msg:?}, missions {:?}",
                    known
                        .iter()
                        .map(|m| (m.fish.get(), m.state, m.reason.clone()))
                        .collect::<Vec<_>>()
                );
            }
            (aborted >= 1 && ended && msg.contains("E-STOP sent")).then_some(())
        },
    )
    .await;
    // Every fish's entry follows (the page hears the aborts by the stream a
    // moment after the missions service has them; a mission list read
    // before the e-stop must not bring a swim back: the CI run saw that).
    for i in 1..=3u8 {
        let css = format!("#fleet li[data-fish=\"{i}\"] .mission");
        let what = format!("fish {i}'s entry shows no mission after the e-stop");
        eventually(Duration::from_secs(5), &what, || async {
            (text(client, &css).await == "no mission").then_some(())
        })
        .await;
    }
    // The e-stop latches: the page says so until the operator resets it.
    let latch_hidden = || async {
        client
            .execute("return document.getElementById('latch').hidden", vec![])
            .await
            .ok()
            .and_then(|v| v.as_bool())
    };
    eventually(Duration::from_secs(10), "the latch shown", || async {
        (latch_hidden().await == Some(false)
            && text(client, "#latch-text").await.contains("E-STOPPED"))
        .then_some(())
    })
    .await;
    let png = client.screenshot().await.map_err(|e| e.to_string())?;
    std::fs::write(artifacts().join("dashboard-estop.png"), png).map_err(|e| e.to_string())?;
    click(client, "#latch-reset").await?;
    eventually(Duration::from_secs(10), "the latch reset", || async {
        (latch_hidden().await == Some(true) && text(client, "#message").await.contains("reset"))
            .then_some(())
    })
    .await;

    // Goto: a click in the tank picks the point (the canvas centre is (1, 0.5) m;
    // the field holds another value first: (1, 0.5) is also the default).
    set(client, "#goto-x", "1.7").await?;
    set(client, "#goto-y", "0.2").await?;
    click(client, "#tank").await?;
    let (x, y) = (
        text_value(client, "#goto-x").await,
        text_value(client, "#goto-y").await,
    );
    if (x - 1.0).abs() > 0.02 || (y - 0.5).abs() > 0.02 {
        return Err(format!("a click at the tank's centre picked ({x}, {y}) m"));
    }

    // A tablet in portrait: one column, the E-STOP still on screen.
    client
        .set_window_size(820, 1180)
        .await
        .map_err(|e| format!("resize: {e}"))?;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let layout = client
        .execute(
            "const e = document.getElementById('estop').getBoundingClientRect();
             const t = document.getElementById('tank').getBoundingClientRect();
             const f = document.getElementById('fleet').getBoundingClientRect();
             return [e.top >= 0 && e.bottom <= innerHeight && e.right <= innerWidth,
                     t.width <= innerWidth, f.top > t.bottom];",
            vec![],
        )
        .await
        .map_err(|e| e.to_string())?;
    if layout != json!([true, true, true]) {
        return Err(format!(
            "tablet layout (estop visible, tank fits, fleet below tank): {layout}"
        ));
    }
    let png = client.screenshot().await.map_err(|e| e.to_string())?;
    std::fs::write(artifacts().join("dashboard-tablet.png"), png).map_err(|e| e.to_string())?;
    Ok(())
}

/// An operator at the tank, as issue 15 tells it: a tab left open across a
/// restart (a token the gateway no longer takes), picking fish from the list,
/// answers beside the controls, a predicted path before sending, a fish off
/// the tank, a readable page, and the gateway going away under the open tab.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_tells_the_operator_the_truth() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    if !have_chromedriver() {
        return;
    }
    let mut stack = Stack::start(2).await;
    let (client, driver, _profile) = launch((1400, 1000)).await;
    let result = run_operator(&client, &mut stack).await;
    if let Ok(png) = client.screenshot().await {
        let _ = std::fs::write(artifacts().join("dashboard-operator-final.png"), png);
    }
    let _ = client.close().await;
    drop(driver);
    stack.stop().await;
    if let Err(e) = result {
        panic!("{e}");
    }
}

/// The mission id of a running swim's row in the missions table, but those
/// in `not`.
async fn running_swim(client: &fantoccini::Client, not: &[String]) -> Option<String> {
    let not = serde_json::to_string(not).unwrap_or_default();
    let script = format!(
        "const not = {not}; \
         const r = [...document.querySelectorAll('#missions tbody tr[data-state=running]')] \
           .find((r) => r.children[2].textContent.startsWith('Swim') && !not.includes(r.dataset.mission)); \
         return r ? r.dataset.mission : null"
    );
    js(client, &script).await.as_str().map(str::to_string)
}

async fn js(client: &fantoccini::Client, script: &str) -> serde_json::Value {
    client
        .execute(script, vec![])
        .await
        .unwrap_or(serde_json::Value::Null)
}

async fn run_operator(client: &fantoccini::Client, stack: &mut Stack) -> R {
    let base = stack.base();
    // A tab from before a restart: its token is not the gateway's.
    client
        .goto(&format!("{base}/#token=the-token-of-the-last-run"))
        .await
        .map_err(|e| format!("open the dashboard: {e}"))?;
    eventually(
        Duration::from_secs(15),
        "the stale token seen as expired",
        || async {
            (text(client, "#auth").await.contains("token expired")
                && count(client, "#fleet li[data-fish]").await == 2)
                .then_some(())
        },
    )
    .await;
    // The new URL pasted into the same tab: only the fragment changes, and the
    // page takes the token without a reload.
    js(client, "window.sameDocument = 1").await;
    client
        .execute(
            "location.hash = '#token=' + arguments[0]",
            vec![json!(OPERATOR)],
        )
        .await
        .map_err(|e| e.to_string())?;
    eventually(Duration::from_secs(10), "the new token taken", || async {
        (text(client, "#auth").await == "operator" && text(client, "#conn").await == "live")
            .then_some(())
    })
    .await;
    if js(client, "return window.sameDocument").await != json!(1) {
        return Err("the page reloaded to take the new token".into());
    }

    // No camera tracker: no camera pill. Then one reports fish 2 lost: the
    // pill says so, and the event log names the fish.
    if js(client, "return document.getElementById('camera').hidden").await != json!(true) {
        return Err("a camera pill without a camera tracker".into());
    }
    let tracker = shoal_proto::messages::TrackerStatus {
        frames: 500,
        fps: 25.0,
        latency_ms_p50: 8.0,
        latency_ms_max: 15.0,
        dropped: 0,
        fish: [(1, "tracked", 0), (2, "lost", 9)]
            .map(
                |(id, state, lost_frames)| shoal_proto::messages::FishTrackStatus {
                    fish: shoal_proto::FishId::new(id).unwrap(),
                    state: state.into(),
                    lost_frames,
                    quality: Some(0.9),
                },
            )
            .to_vec(),
        calibration_rms_mm: Some(0.4),
        ended: None,
        t_s: 1.0,
    };
    let key = shoal_proto::Keys::default().tracker_status();
    eventually(
        Duration::from_secs(10),
        "the camera pill naming fish 2 lost",
        || async {
            shoal_e2e::gateway_support::put_json(&stack.rig.client, &key, &tracker).await;
            tokio::time::sleep(Duration::from_millis(300)).await;
            let pill = text(client, "#camera").await;
            let logged = text(client, "#events").await;
            (pill.contains("lost: fish 2")
                && pill.contains("25 fps")
                && logged.contains("Camera: fish 2 lost"))
            .then_some(())
        },
    )
    .await;

    // Selecting a fish in the list selects it for commands; by mouse and by
    // keyboard; no click lost to the list's refreshes (14 of 40 were).
    let mut lost = Vec::new();
    for i in 0..20 {
        let id = 1 + i % 2;
        click(client, &format!("#fleet li[data-fish=\"{id}\"]")).await?;
        let target = js(client, "return document.getElementById('target').value").await;
        if target != json!(id.to_string()) {
            let at = js(client, &format!(
                "const r = document.querySelector('#fleet li[data-fish=\"{id}\"]').getBoundingClientRect();
                 const e = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
                 return [Math.round(r.y), Math.round(r.height), e ? e.tagName + '.' + e.className : null]"
            )).await;
            lost.push((i, target, at));
        }
        tokio::time::sleep(Duration::from_millis(120)).await;
    }
    if !lost.is_empty() {
        return Err(format!("clicks on the fleet list did not select: {lost:?}"));
    }
    client
        .find(Locator::Css("#fleet li[data-fish=\"1\"]"))
        .await
        .map_err(|e| e.to_string())?
        .send_keys("\u{e007}") // Enter
        .await
        .map_err(|e| e.to_string())?;
    let target = js(client, "return document.getElementById('target').value").await;
    if target != json!("1") {
        return Err(format!("Enter on fish 1's entry selected {target}"));
    }

    // A refusal: the answer beside the Swim button, the field marked, the
    // event log keeps it, and the page does not move.
    let top =
        "return Math.round(document.querySelector('.tank-panel').getBoundingClientRect().top)";
    let before = js(client, top).await;
    set(client, "#swim-frequency", "1").await?;
    set(client, "#swim-amplitude", "120").await?;
    set(client, "#swim-duration", "").await?;
    click(client, "#swim-submit").await?;
    let answer = eventually(
        Duration::from_secs(5),
        "the refusal beside Swim",
        || async {
            let t = text(client, "#swim-feedback").await;
            t.contains("amplitude_deg").then_some(t)
        },
    )
    .await;
    if !answer.contains("120") {
        return Err(format!("the answer does not name the value: {answer:?}"));
    }
    if js(
        client,
        "return document.getElementById('swim-amplitude').getAttribute('aria-invalid')",
    )
    .await
        != json!("true")
    {
        return Err("the amplitude field is not marked".into());
    }
    if !text(client, "#events li").await.contains("Not sent") {
        return Err("the event log does not keep the refusal".into());
    }
    if js(client, top).await != before {
        return Err(format!(
            "the page moved when the answer came: {before} -> {}",
            js(client, top).await
        ));
    }
    // A negative duration is not "until stopped": refused on the page.
    set(client, "#swim-amplitude", "20").await?;
    set(client, "#swim-duration", "-5").await?;
    click(client, "#swim-submit").await?;
    let answer = text(client, "#swim-feedback").await;
    if !answer.contains("more than 0 s")
        || js(
            client,
            "return document.getElementById('swim-duration').getAttribute('aria-invalid')",
        )
        .await
            != json!("true")
    {
        return Err(format!(
            "a negative duration was not refused on the page: {answer:?}"
        ));
    }
    if !stack.rig.missions().await.is_empty() {
        return Err("a refused mission reached the missions service".into());
    }

    // Look before you send: editing a goto shows the twin's predicted path.
    set(client, "#goto-x", "1.0").await?;
    set(client, "#goto-y", "0.5").await?;
    let said = eventually(
        Duration::from_secs(10),
        "a prediction of the goto",
        || async {
            let t = text(client, "#goto-predicted").await;
            let v = js(
                client,
                "return document.getElementById('tank').dataset.prediction || ''",
            )
            .await;
            (t.starts_with("Fish 1, predicted:") && v.as_str().is_some_and(|v| !v.is_empty()))
                .then_some((t, v))
        },
    )
    .await;
    let want = if said.0.contains("refused") {
        "refused"
    } else if said.0.contains("cut short") {
        "cut_short"
    } else {
        "fits"
    };
    if said.1 != json!(want) {
        return Err(format!(
            "the overlay shows {} but the words say {:?}",
            said.1, said.0
        ));
    }

    // A swim ended by the operator's Stop reads "stopped", not a red "aborted".
    set(client, "#swim-duration", "").await?;
    click(client, "#swim-submit").await?;
    let first_swim = eventually(Duration::from_secs(10), "the swim running", || async {
        running_swim(client, &[]).await
    })
    .await;
    click(client, "#stop").await?;
    eventually(
        Duration::from_secs(10),
        "the swim shown stopped",
        || async {
            (count(client, "#missions td.state-stopped").await == 1
                && text(client, "#stop-feedback")
                    .await
                    .starts_with("Stop sent"))
            .then_some(())
        },
    )
    .await;

    // The abort button of a running mission's row (rows are kept, not
    // rebuilt, so the click lands). The swim's own row: the Stop above is a
    // mission too, running for a moment (CI once clicked its row's button as
    // the Stop ended and the button hid).
    click(client, "#swim-submit").await?;
    let running = eventually(Duration::from_secs(10), "a second swim running", || async {
        running_swim(client, std::slice::from_ref(&first_swim)).await
    })
    .await;
    let row = format!("#missions tbody tr[data-mission=\"{running}\"]");
    click(client, &format!("{row} button")).await?;
    eventually(
        Duration::from_secs(10),
        "the swim aborted from its row",
        || async {
            let state = js(
                client,
                &format!(
                    "const r = document.querySelector('{row}'); return r ? r.dataset.state : null"
                ),
            )
            .await;
            (state == json!("aborted")).then_some(())
        },
    )
    .await;

    // A fish off the tank is drawn at the edge and its entry says where.
    use shoal_e2e::gateway_support::{link_status, put_json, twin_snapshot};
    let rig = &stack.rig;
    put_json(
        &rig.client,
        &rig.key(9, shoal_proto::Topic::Link),
        &link_status(9),
    )
    .await;
    put_json(
        &rig.client,
        &rig.key(9, shoal_proto::Topic::Twin),
        &twin_snapshot(9, 2.4, 0.5, 0.0),
    )
    .await;
    let warn = eventually(
        Duration::from_secs(10),
        "fish 9 said to be off the tank",
        || async {
            let t = text(client, "#fleet li[data-fish=\"9\"] .warn").await;
            t.contains("outside the tank").then_some(t)
        },
    )
    .await;
    if !warn.contains("0.40 m past x = 2") {
        return Err(format!("fish 9's warning does not say where: {warn:?}"));
    }

    // Readable and reachable: text of the page's main controls at WCAG AA
    // contrast, every control reachable by keyboard, no text under 11 px on
    // a phone, canvases drawn at their size on screen, the favicon served.
    // Both themes: the theme button steps auto -> light -> dark.
    for theme in ["light", "dark"] {
        for _ in 0..3 {
            if js(client, "return document.documentElement.dataset.theme").await == json!(theme)
                && text(client, "#theme").await == format!("theme: {theme}")
            {
                break;
            }
            click(client, "#theme").await?;
        }
        let contrast = js(client, CONTRAST_JS).await;
        if contrast.as_array().is_none_or(|a| !a.is_empty()) {
            return Err(format!(
                "{theme} theme below 4.5:1 (element, ratio): {contrast}"
            ));
        }
        let png = client.screenshot().await.map_err(|e| e.to_string())?;
        std::fs::write(artifacts().join(format!("dashboard-{theme}.png")), png)
            .map_err(|e| e.to_string())?;
    }
    let unreachable = js(
        client,
        "return [...document.querySelectorAll('button, input, select, #fleet li[data-fish]')]
        .filter((e) => e.tabIndex < 0 && !e.hidden).map((e) => e.id || e.outerHTML.slice(0, 40))",
    )
    .await;
    if unreachable.as_array().is_none_or(|a| !a.is_empty()) {
        return Err(format!("not reachable by keyboard: {unreachable}"));
    }
    if js(client, "return fetch('/favicon.svg').then((r) => r.status)").await != json!(200) {
        return Err("no favicon".into());
    }
    client
        .set_window_size(390, 844)
        .await
        .map_err(|e| e.to_string())?;
    // Laid out for the phone, every canvas redrawn at its new size.
    eventually(Duration::from_secs(5), "the page laid out for a phone", || async {
        let narrow = js(
            client,
            "return innerWidth <= 400 && [...document.querySelectorAll('canvas')].every((c) =>
                c.offsetParent === null || Math.abs(c.width - Math.round(c.clientWidth * devicePixelRatio)) <= 1)",
        )
        .await;
        (narrow == json!(true)).then_some(())
    })
    .await;
    let small = js(client, "return [...document.querySelectorAll('body *')]
        .filter((e) => e.offsetParent !== null && [...e.childNodes].some((n) => n.nodeType === 3 && n.textContent.trim()))
        .filter((e) => parseFloat(getComputedStyle(e).fontSize) < 11)
        .map((e) => e.tagName + '.' + e.className + ' ' + getComputedStyle(e).fontSize)").await;
    if small.as_array().is_none_or(|a| !a.is_empty()) {
        return Err(format!("text under 11 px on a phone: {small}"));
    }
    // The E-STOP is on screen and nothing covers it (the banner once did).
    let estop = js(
        client,
        "const r = document.getElementById('estop').getBoundingClientRect();
        const e = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
        return r.bottom <= innerHeight && !!e && !!e.closest('#estop')",
    )
    .await;
    if estop != json!(true) {
        return Err("on a phone the E-STOP is off screen or covered".into());
    }
    let canvases = js(client, "return [...document.querySelectorAll('canvas')]
        .filter((c) => c.offsetParent !== null && Math.abs(c.width - Math.round(c.clientWidth * devicePixelRatio)) > 1).map((c) => c.id)").await;
    if canvases.as_array().is_none_or(|a| !a.is_empty()) {
        return Err(format!(
            "canvases not drawn at their size on screen (labels shrink): {canvases}"
        ));
    }
    let png = client.screenshot().await.map_err(|e| e.to_string())?;
    std::fs::write(artifacts().join("dashboard-phone.png"), png).map_err(|e| e.to_string())?;
    client
        .set_window_size(1400, 1000)
        .await
        .map_err(|e| e.to_string())?;

    // Driving by hand: W held swims fish 1 (one drive mission, renewed in
    // place), released it stops.
    click(client, "#fleet li[data-fish=\"1\"]").await?;
    click(client, "#drive-toggle").await?;
    if js(
        client,
        "return document.getElementById('drive-toggle').getAttribute('aria-pressed')",
    )
    .await
        != json!("true")
    {
        return Err("the drive toggle did not switch on".into());
    }
    let before = stack.rig.missions().await.len();
    // WebDriver runs one command at a time: what the page showed while W was
    // held is kept by the page itself, read after.
    js(client, "window.driveSeen = []; const o = document.getElementById('drive-state');
        new MutationObserver(() => driveSeen.push(o.textContent)).observe(o, {childList: true, characterData: true, subtree: true})").await;
    use fantoccini::actions::{InputSource, KeyAction, KeyActions};
    let hold = KeyActions::new("keyboard".into())
        .then(KeyAction::Down { value: 'w' })
        .then(KeyAction::Pause {
            duration: Duration::from_millis(2500),
        })
        .then(KeyAction::Up { value: 'w' });
    let watch = async {
        let fish = stack.rig.fish(1);
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if matches!(fish.status().firmware.gait, Some(Gait::Swim { .. })) {
                return true;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        false
    };
    let (held, swam) = tokio::join!(client.perform_actions(hold), watch);
    held.map_err(|e| format!("hold W: {e}"))?;
    if !swam {
        let drives: Vec<_> = stack
            .rig
            .missions()
            .await
            .into_iter()
            .skip(before)
            .map(|m| (m.request, m.state, m.reason))
            .collect();
        return Err(format!(
            "fish 1 was not swimming while W was held (at {:?}); the missions since: {drives:?}",
            stack.rig.fish(1).status().pose
        ));
    }
    let shown = js(client, "return window.driveSeen").await;
    let said: Vec<&str> = shown
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|v| v.as_str())
        .collect();
    // (A renewal refused by the fence as the fish nears the far wall may be
    // answered after the release, so "let go" need not be the last word.)
    if !said.iter().any(|t| t.starts_with("DRIVING Fish 1"))
        || !said.iter().any(|t| t.starts_with("Not driving (let go)"))
    {
        return Err(format!(
            "driving was not shown while W was held, then let go: {said:?}"
        ));
    }
    wait_fish(
        stack.rig.fish(1),
        Duration::from_secs(5),
        "stopped when W is released",
        |s| s.firmware.gait == Some(Gait::Stop) && s.firmware.servo_deg.abs() < 0.05,
    )
    .await;
    let new: Vec<_> = stack
        .rig
        .missions()
        .await
        .into_iter()
        .skip(before)
        .collect();
    let drives = new
        .iter()
        .filter(|m| {
            matches!(
                m.request,
                shoal_proto::messages::MissionRequest::Drive { .. }
            )
        })
        .count();
    if drives != 1 || !new.iter().all(|m| m.state.is_final()) {
        return Err(format!(
            "2.5 s of driving should be one drive mission, then a stop: {new:?}"
        ));
    }
    // The gamepad, as the browser's Gamepad API would give one (headless
    // Chromium has none): the stick up swims, sideways steers, centred stops.
    // Fish 2, still at its start pose (fish 1 has swum towards the far wall).
    click(client, "#fleet li[data-fish=\"2\"]").await?;
    js(client, "window.fakePad = {connected: true, axes: [0, -0.5], buttons: [{pressed: false}]};
        Object.defineProperty(navigator, 'getGamepads', {value: () => [window.fakePad], configurable: true})").await;
    wait_fish(
        stack.rig.fish(2),
        Duration::from_secs(5),
        "swimming on the stick",
        |s| matches!(s.firmware.gait, Some(Gait::Swim { bias_deg, .. }) if bias_deg == 0.0),
    )
    .await;
    js(client, "window.fakePad.axes = [-0.5, -0.5]").await;
    wait_fish(
        stack.rig.fish(2),
        Duration::from_secs(5),
        "steering left on the stick",
        |s| matches!(s.firmware.gait, Some(Gait::Swim { bias_deg, .. }) if bias_deg > 10.0),
    )
    .await;
    js(client, "window.fakePad.axes = [0, 0]").await;
    wait_fish(
        stack.rig.fish(2),
        Duration::from_secs(5),
        "stopped when the stick is let go",
        |s| s.firmware.gait == Some(Gait::Stop) && s.firmware.servo_deg.abs() < 0.05,
    )
    .await;
    click(client, "#drive-toggle").await?;

    // Look back: the recorder's log of this very session, replayed beside
    // the live view, scrubbed to its end, shows the fish and the drive.
    click(client, "#logs-refresh").await?;
    eventually(Duration::from_secs(10), "the log listed", || async {
        (count(client, "#logs li[data-log] button").await == 1).then_some(())
    })
    .await;
    click(client, "#logs li[data-log] button").await?;
    eventually(Duration::from_secs(20), "the log opened", || async {
        (js(client, "return document.getElementById('replay').hidden").await == json!(false)
            && text(client, "#replay-clock").await.contains(" s of "))
        .then_some(())
    })
    .await;
    js(client, "const r = document.getElementById('replay-time'); r.value = r.max; r.dispatchEvent(new Event('input'))").await;
    let (drawn, missions) = eventually(Duration::from_secs(5), "the replay at its end", || async {
        let drawn = js(
            client,
            "return Number(document.getElementById('replay-tank').dataset.fish || 0)",
        )
        .await;
        let missions = text(client, "#replay-missions").await;
        missions.contains("Drive").then_some((drawn, missions))
    })
    .await;
    if drawn.as_u64().unwrap_or(0) < 2 {
        return Err(format!(
            "the replay draws {drawn} fish at its end; missions: {missions:?}"
        ));
    }
    if !text(client, "#conn").await.contains("live") {
        return Err("the live view stopped for the replay".into());
    }
    let png = client.screenshot().await.map_err(|e| e.to_string())?;
    std::fs::write(artifacts().join("dashboard-replay.png"), png).map_err(|e| e.to_string())?;
    // The file itself, as the "Download for Foxglove" link gives it: an MCAP.
    let got = client
        .execute_async(
            "const done = arguments[arguments.length - 1];
             fetch(document.querySelector('#logs li[data-log] a').href)
               .then((r) => r.arrayBuffer().then((b) => done([r.status, b.byteLength,
                 String.fromCharCode(...new Uint8Array(b.slice(1, 5)))])))
               .catch((e) => done(String(e)));",
            vec![],
        )
        .await
        .map_err(|e| e.to_string())?;
    if got[0] != json!(200) || got[1].as_u64().unwrap_or(0) < 1000 || got[2] != json!("MCAP") {
        return Err(format!("the log's download is not an MCAP file: {got}"));
    }

    // shoal stopped under the open tab: nothing is shown as live.
    stack.stop_gateway().await;
    eventually(
        Duration::from_secs(10),
        "the page says the data is stale",
        || async {
            let conn = text(client, "#conn").await;
            let bad = count(client, "#fleet li[data-health=bad][data-twin=stale]").await;
            let warn = text(client, "#fleet li[data-fish=\"1\"] .warn").await;
            (conn.contains("no live stream") && bad == 3 && warn.contains("no live stream"))
                .then_some(())
        },
    )
    .await;
    let png = client.screenshot().await.map_err(|e| e.to_string())?;
    std::fs::write(artifacts().join("dashboard-stale.png"), png).map_err(|e| e.to_string())?;
    Ok(())
}

/// Elements whose text falls below WCAG AA (4.5:1) on the colour behind
/// them (the first ancestor with an opaque background), as [id, ratio].
const CONTRAST_JS: &str = r#"
const rgb = (c) => (c.match(/[\d.]+/g) || []).map(Number);
const lum = ([r, g, b]) => { const f = (v) => { v /= 255; return v <= 0.03928 ? v / 12.92 : ((v + 0.055) / 1.055) ** 2.4; };
  return 0.2126 * f(r) + 0.7152 * f(g) + 0.0722 * f(b); };
const behind = (e) => { for (; e; e = e.parentElement) { const c = rgb(getComputedStyle(e).backgroundColor);
  if (c.length === 3 || (c.length === 4 && c[3] > 0.9)) return c.slice(0, 3); } return [255, 255, 255]; };
const ids = ['estop', 'swim-submit', 'turn-submit', 'goto-submit', 'stop', 'conn', 'auth', 'theme'];
const out = [];
for (const e of [...ids.map((i) => document.getElementById(i)), ...document.querySelectorAll('.fleet .facts span, h2 small, .legend')]) {
  if (!e) continue;
  const a = lum(rgb(getComputedStyle(e).color)), b = lum(behind(e));
  const ratio = (Math.max(a, b) + 0.05) / (Math.min(a, b) + 0.05);
  if (ratio < 4.5) out.push([e.id || e.className, Math.round(ratio * 100) / 100]);
}
return out;
"#;

/// Issue 17: the camera calibrated on the dashboard. The simulated world's
/// camera films the tank (tilted, rolled, a distorting lens) into a FIFO,
/// `shoal track`'s service reads it; the page takes a still from the tracker,
/// the operator clicks the nine tank points on it, the gateway fits them, and
/// the page offers the file `shoal track --calibration` reads.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_calibrates_the_camera_on_a_still() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    if !have_chromedriver() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("camera.y4m");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    let tank = [2.0, 1.0];
    let camera = shoal_sim::world_camera::mounted(tank);
    let rig = Rig::start_filmed(
        1,
        ChannelConfig::default(),
        shoal_e2e::timing(),
        shoal_sim::PhysicsConfig::default(),
        shoal_sim::world_camera::WorldCameraConfig {
            path: fifo.clone(),
            rate_hz: 10,
            camera: camera.clone(),
            tank_m: tank,
            seed: 2,
        },
    )
    .await;
    let stop = CancellationToken::new();
    let (model, _) =
        shoal_track::camera::fit(&shoal_track::camera::calibration_of(&camera, tank)).unwrap();
    let tracker = tokio::spawn(shoal_track::service::run(
        shoal_track::service::TrackServiceConfig {
            input: fifo,
            camera: model,
            fish: vec![shoal_track::FishMarkers {
                id: shoal_proto::FishId::new(1).unwrap(),
                colour: shoal_sim::world_camera::colour_of(shoal_proto::FishId::new(1).unwrap()).1,
            }],
            tracker: shoal_track::TrackerConfig::default(),
            keys: shoal_proto::Keys::default(),
            calibration_rms_mm: None,
        },
        rig.client.clone(),
        stop.clone(),
    ));
    let config = GatewayConfig::new(
        "127.0.0.1:0".parse().unwrap(),
        Token::new(OPERATOR).unwrap(),
    );
    let state = AppState::connect(config, rig.client.clone(), stop.clone())
        .await
        .unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let server = tokio::spawn(shoal_gateway::serve(state, listener, stop.clone()));
    let (client, driver, _profile) = launch((1400, 1000)).await;

    let result: R = async {
        client
            .goto(&format!("http://{addr}/#token={OPERATOR}"))
            .await
            .map_err(|e| format!("open the dashboard: {e}"))?;
        // The tracker sees the fish: the camera pill is up.
        eventually(Duration::from_secs(20), "the camera pill", || async {
            text(&client, "#camera").await.contains("1 tracked").then_some(())
        })
        .await;
        click(&client, "#cal-still").await?;
        let shown = tokio::time::timeout(Duration::from_secs(15), async {
            while js(&client, "return document.getElementById('cal').hidden").await != json!(false) {
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
        })
        .await;
        if shown.is_err() {
            return Err(format!("no still frame shown: {}", text(&client, "#cal-result").await));
        }
        // Click the nine points where this camera shows them (a click is
        // where the mouse is, to the CSS pixel's fraction).
        let pts = shoal_track::camera::calibration_of(&camera, tank);
        for p in &pts.points {
            client
                .execute(
                    "const c = document.getElementById('cal-image'), r = c.getBoundingClientRect();
                     c.dispatchEvent(new MouseEvent('click', { bubbles: true,
                       clientX: r.left + arguments[0] * r.width / 1280, clientY: r.top + arguments[1] * r.height / 720 }));",
                    vec![json!(p.px[0]), json!(p.px[1])],
                )
                .await
                .map_err(|e| e.to_string())?;
        }
        if count(&client, "#cal-points li").await != 9 {
            return Err(format!("{} points listed, 9 clicked", count(&client, "#cal-points li").await));
        }
        click(&client, "#cal-fit").await?;
        let fit = eventually(Duration::from_secs(10), "the fit", || async {
            let t = text(&client, "#cal-result").await;
            t.contains("Fits to").then_some(t)
        })
        .await;
        let rms: f64 = fit
            .split("Fits to ")
            .nth(1)
            .and_then(|r| r.split(" mm").next())
            .and_then(|v| v.parse().ok())
            .ok_or(format!("no rms in {fit:?}"))?;
        if rms > 1.0 {
            return Err(format!("clicked exactly, the fit is {rms} mm off: {fit}"));
        }
        let href = js(&client, "return decodeURIComponent(document.getElementById('cal-download').href)").await;
        let href = href.as_str().unwrap_or_default();
        let toml_text = href.split_once(',').map(|(_, t)| t).unwrap_or_default();
        let cal: shoal_proto::messages::CameraCalibration =
            toml::from_str(toml_text).map_err(|e| format!("the download is not a calibration: {e}: {toml_text}"))?;
        let (_, again) = shoal_track::camera::fit(&cal).map_err(|e| e.to_string())?;
        if cal.points.len() != 9 || again.rms_mm > 1.0 {
            return Err(format!("the downloaded file fits to {} mm over {} points", again.rms_mm, cal.points.len()));
        }
        if let Ok(png) = client.screenshot().await {
            let _ = std::fs::write(artifacts().join("dashboard-calibration.png"), png);
        }
        Ok(())
    }
    .await;
    let _ = client.close().await;
    drop(driver);
    stop.cancel();
    let _ = tokio::time::timeout(Duration::from_secs(5), server).await;
    let _ = tokio::time::timeout(Duration::from_secs(5), tracker).await;
    rig.shutdown().await;
    if let Err(e) = result {
        panic!("{e}");
    }
}
