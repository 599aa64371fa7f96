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

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use fantoccini::{ClientBuilder, Locator};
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn dashboard_swims_and_estops_three_fish() {
    if !Path::new(CHROMEDRIVER).exists() {
        let msg = format!(
            "\n\n!!!!!!!! BROWSER TEST SKIPPED: {CHROMEDRIVER} is missing. \
             Run scripts/test (it installs chromium and chromium-driver). !!!!!!!!\n"
        );
        if std::env::var_os("CI").is_some() {
            panic!("{msg} In CI the browser test must run.");
        }
        eprintln!("{msg}");
        return;
    }

    let _ = rustls::crypto::aws_lc_rs::default_provider().install_default();
    // Three simulated fish (physics, overhead tracker), the bridge, and the real
    // twin and missions services.
    let rig = Rig::start_tracked(3, ChannelConfig::default(), shoal_e2e::timing()).await;
    let twin = TwinService::start(
        shoal_twin_service::TwinConfig::default(),
        rig.client.clone(),
    );
    let missions = rig.start_missions().await;

    // The real gateway on a real socket, on the other Zenoh session.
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
    let server = tokio::spawn(shoal_gateway::serve(state.clone(), listener, stop.clone()));

    // chromedriver, and a headless Chromium with a fresh profile.
    let port = free_port();
    let driver = Driver(
        std::process::Command::new(CHROMEDRIVER)
            .arg(format!("--port={port}"))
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
                "--no-first-run", "--window-size=1400,1000",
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
            let mut b = ClientBuilder::rustls().expect("rustls");
            b.capabilities(caps.clone());
            let url = webdriver.clone();
            async move { b.connect(&url).await.ok() }
        },
    )
    .await;

    let result = run_dashboard(&client, &rig, &format!("http://{addr}")).await;
    // Screenshot whatever the outcome, then clean up, then report.
    if let Ok(png) = client.screenshot().await {
        let _ = std::fs::write(artifacts().join("dashboard-final.png"), png);
    }
    let _ = client.close().await;
    drop(driver);
    stop.cancel();
    let _ = tokio::time::timeout(Duration::from_secs(5), server).await;
    twin.stop().await;
    missions.stop().await;
    rig.shutdown().await;
    if let Err(e) = result {
        panic!("{e}");
    }
}

/// chromedriver, ended (by its own pid) when the test ends, even by a panic.
struct Driver(std::process::Child);

impl Drop for Driver {
    fn drop(&mut self) {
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

    // A turn the fence refuses says so, and offers what fits instead as a
    // button that sends it: a 180 deg turn-around fits nowhere near the walls
    // of the paper's tank (README "The fish glides far"). Asked of a fish at
    // rest: one still gliding at a wall may have no way out but to stop.
    client
        .execute(
            "document.getElementById('target').value = '1';
             document.getElementById('turn-direction').value = 'right';
             document.getElementById('turn-angle').value = '180';",
            vec![],
        )
        .await
        .map_err(|e| e.to_string())?;
    let before = 0;
    click(client, "#turn-submit").await?;
    let refused = eventually(Duration::from_secs(10), "the turn refused", || async {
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
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let last = text(client, &css).await;
            if last == "no mission" {
                break;
            }
            if Instant::now() > deadline {
                return Err(format!(
                    "fish {i} still shows a mission after the e-stop: {last:?}"
                ));
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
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

    // Goto: a click in the tank picks the point (the canvas centre is (1, 0.5) m).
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
