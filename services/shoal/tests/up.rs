//! `shoal up` as a user runs it: the real binary as a child process, three
//! simulated fish, and everything else in it; the test talks to it only over its
//! HTTP port (raw HTTP/1.1 on a TcpStream, and the WebSocket stream), then stops
//! it with SIGINT, as Ctrl-C would.

use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures::StreamExt;
use serde_json::Value;
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::net::TcpStream;
use tokio::process::{Child, Command};
use tokio::time::{timeout, Instant};

/// The child, killed (SIGKILL, by tokio's kill_on_drop) if the test ends without
/// stopping it; its stderr is printed if the test fails.
struct Up {
    child: Child,
    stderr: Arc<Mutex<String>>,
}

impl Up {
    /// Keep `child` (spawned with piped stdout and stderr): its stderr is
    /// collected for a failure report, its stdout handed back to read.
    fn watch(mut child: Child) -> (Up, tokio::process::ChildStdout) {
        let stdout = child.stdout.take().expect("stdout piped");
        let stderr_pipe = child.stderr.take().expect("stderr piped");
        let stderr = Arc::new(Mutex::new(String::new()));
        let collected = stderr.clone();
        tokio::spawn(async move {
            let mut lines = BufReader::new(stderr_pipe).lines();
            while let Ok(Some(l)) = lines.next_line().await {
                let mut s = collected.lock().unwrap();
                s.push_str(&l);
                s.push('\n');
            }
        });
        (Up { child, stderr }, stdout)
    }
}

impl Up {
    /// `shoal up --http <free port> --no-zenoh-listen <args>`, until it prints
    /// its dashboard line: the child, the address, the operator token, and the
    /// lines it printed before (its stdout is drained from then on).
    async fn start(args: &[&std::ffi::OsStr]) -> (Up, String, String, Vec<String>) {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .unwrap()
            .port();
        let addr = format!("127.0.0.1:{port}");
        let child = Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["up", "--http", &addr, "--no-zenoh-listen"])
            .args(args)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .kill_on_drop(true)
            .spawn()
            .expect("shoal up starts");
        let (up, stdout) = Up::watch(child);
        let mut lines = BufReader::new(stdout).lines();
        let mut before = Vec::new();
        let token = timeout(Duration::from_secs(30), async {
            while let Some(l) = lines.next_line().await.expect("stdout") {
                if let Some(url) = l.strip_prefix("dashboard: ") {
                    assert!(url.starts_with(&format!("http://{addr}/")), "{l}");
                    let (_, t) = url.split_once("#token=").expect("a token in the URL");
                    return t.to_string();
                }
                before.push(l);
            }
            panic!("shoal up ended its stdout without a dashboard line");
        })
        .await
        .expect("a dashboard line within 30 s");
        // Keep draining stdout, so the child never blocks on a full pipe.
        tokio::spawn(async move { while let Ok(Some(_)) = lines.next_line().await {} });
        (up, addr, token, before)
    }

    /// Ctrl-C, and a clean exit within 10 s.
    async fn interrupt(mut self) {
        let pid = self.child.id().expect("still running") as i32;
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(pid), nix::sys::signal::SIGINT)
            .expect("SIGINT");
        let status = timeout(Duration::from_secs(10), self.child.wait())
            .await
            .expect("shoal up exits within 10 s of SIGINT")
            .expect("wait");
        assert!(status.success(), "shoal up exited with {status}");
    }
}

impl Drop for Up {
    fn drop(&mut self) {
        if std::thread::panicking() {
            eprintln!("---- shoal up stderr ----\n{}", self.stderr.lock().unwrap());
        }
        let _ = self.child.start_kill();
    }
}

struct Reply {
    status: u16,
    body: Value,
    text: String,
}

/// One HTTP/1.1 request (Connection: close), the whole answer read.
async fn http(
    addr: &str,
    method: &str,
    path: &str,
    token: Option<&str>,
    body: Option<&str>,
) -> std::io::Result<Reply> {
    let mut s = TcpStream::connect(addr).await?;
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n");
    if let Some(t) = token {
        req.push_str(&format!("Authorization: Bearer {t}\r\n"));
    }
    let body = body.unwrap_or("");
    if !body.is_empty() {
        req.push_str("Content-Type: application/json\r\n");
    }
    req.push_str(&format!("Content-Length: {}\r\n\r\n{body}", body.len()));
    s.write_all(req.as_bytes()).await?;
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).await?;
    let raw = String::from_utf8_lossy(&raw).to_string();
    let (head, rest) = raw
        .split_once("\r\n\r\n")
        .ok_or_else(|| std::io::Error::other(format!("no HTTP head in {raw:?}")))?;
    let status = head
        .split(' ')
        .nth(1)
        .and_then(|s| s.parse().ok())
        .ok_or_else(|| std::io::Error::other(format!("no status in {head:?}")))?;
    let chunked = head
        .lines()
        .any(|l| l.to_ascii_lowercase() == "transfer-encoding: chunked");
    let text = if chunked {
        dechunk(rest)
    } else {
        rest.to_string()
    };
    let body = serde_json::from_str(&text).unwrap_or(Value::Null);
    Ok(Reply { status, body, text })
}

fn dechunk(mut s: &str) -> String {
    let mut out = String::new();
    while let Some((size, rest)) = s.split_once("\r\n") {
        let n = usize::from_str_radix(size.trim(), 16).unwrap_or(0);
        if n == 0 || rest.len() < n {
            break;
        }
        out.push_str(&rest[..n]);
        s = rest[n..].trim_start_matches("\r\n");
    }
    out
}

fn moved(a: &Value, b: &Value) -> f64 {
    let d = |k: &str| b[k].as_f64().unwrap() - a[k].as_f64().unwrap();
    d("x_m").hypot(d("y_m"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn up_serves_three_sim_fish_that_swim_and_stops_on_sigint() {
    let args = ["--sim", "3"].map(std::ffi::OsStr::new);
    let (up, addr, token, _) = Up::start(&args).await;
    assert!(token.len() >= 16, "{token:?}");

    // Three fish, links up.
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(r) = http(&addr, "GET", "/api/fish", None, None).await {
            let up_links = r
                .body
                .as_array()
                .map(|a| a.iter().filter(|f| f["link"]["state"] == "up").count())
                .unwrap_or(0);
            if r.status == 200 && up_links == 3 {
                break;
            }
        }
        assert!(Instant::now() < deadline, "no three fish with links up");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // The twin of fish 1, before it swims.
    let deadline = Instant::now() + Duration::from_secs(10);
    let before = loop {
        let r = http(&addr, "GET", "/api/fish/1/twin", None, None)
            .await
            .unwrap();
        if r.status == 200 {
            break r.body;
        }
        assert!(Instant::now() < deadline, "no twin for fish 1: {}", r.text);
        tokio::time::sleep(Duration::from_millis(200)).await;
    };

    // The event stream, the token as the subprotocol.
    use tokio_tungstenite::tungstenite::client::IntoClientRequest;
    let mut req = format!("ws://{addr}/api/stream")
        .into_client_request()
        .unwrap();
    req.headers_mut().insert(
        "Sec-WebSocket-Protocol",
        format!("shoal, shoal.bearer.{token}").parse().unwrap(),
    );
    let (mut ws, resp) = tokio_tungstenite::connect_async(req)
        .await
        .expect("the stream connects");
    assert_eq!(resp.headers()["Sec-WebSocket-Protocol"], "shoal");

    // Predictions over REST (a read): a mission, and a program of gaits run
    // open loop, both flown ahead on fish 2's live twin; a bad program is
    // named.
    let r = http(
        &addr,
        "POST",
        "/api/fish/2/predict?horizon_s=20",
        None,
        Some(r#"{"kind":"swim","frequency_hz":2,"amplitude_deg":40,"duration_s":1}"#),
    )
    .await
    .unwrap();
    assert_eq!(r.status, 200, "{}", r.text);
    assert_eq!(r.body["from"], "twin", "{}", r.text);
    // Planned clear of the other two fish (resting: their reservations come
    // from the missions service), as a submission would be.
    let avoided: Vec<u64> = r.body["avoided"]
        .as_array()
        .map(|a| a.iter().filter_map(|f| f.as_u64()).collect())
        .unwrap_or_default();
    assert_eq!(avoided, vec![1, 3], "{}", r.text);
    let program = r#"{"gaits":[{"gait":{"kind":"swim","frequency_hz":2,"amplitude_deg":40},"duration_s":1},{"gait":{"kind":"stop"},"duration_s":0.5}]}"#;
    let g = http(&addr, "POST", "/api/fish/2/predict", None, Some(program))
        .await
        .unwrap();
    assert_eq!(g.status, 200, "{}", g.text);
    assert_eq!(g.body["outcome"], "succeeded", "{}", g.text);
    assert!(
        g.body["path"].as_array().is_some_and(|p| p.len() > 10),
        "{}",
        g.text
    );
    let bad = r#"{"gaits":[{"gait":{"kind":"swim","frequency_hz":2,"amplitude_deg":40},"duration_s":-1}]}"#;
    let b = http(&addr, "POST", "/api/fish/2/predict", None, Some(bad))
        .await
        .unwrap();
    assert_eq!(b.status, 400, "{}", b.text);
    assert!(
        b.body["detail"]
            .as_str()
            .is_some_and(|d| d.contains("gaits[0].duration_s = -1")),
        "{}",
        b.text
    );

    // Writes need the token.
    let swim = r#"{"kind":"swim","frequency_hz":2,"amplitude_deg":40,"duration_s":3}"#;
    let r = http(&addr, "POST", "/api/fish/1/missions", None, Some(swim))
        .await
        .unwrap();
    assert_eq!(r.status, 401, "{}", r.text);
    let r = http(
        &addr,
        "POST",
        "/api/fish/1/missions",
        Some(&token),
        Some(swim),
    )
    .await
    .unwrap();
    assert_eq!(r.status, 201, "{}", r.text);
    assert_eq!(r.body["fish"], 1, "{}", r.text);
    assert_eq!(r.body["kind"], "swim", "{}", r.text);

    // Over the stream: fish 1's twin moves more than 5 cm.
    timeout(Duration::from_secs(15), async {
        let mut first: Option<Value> = None;
        loop {
            let m = ws.next().await.expect("stream open").expect("a frame");
            let Ok(t) = m.to_text() else { continue };
            let Ok(ev) = serde_json::from_str::<Value>(t) else {
                continue;
            };
            if ev["type"] != "twin" || ev["fish"] != 1 {
                continue;
            }
            match &first {
                None => first = Some(ev["data"].clone()),
                Some(f) if moved(f, &ev["data"]) > 0.05 => return,
                Some(_) => {}
            }
        }
    })
    .await
    .expect("fish 1's twin moves over the stream within 15 s");

    // Over REST, too.
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let r = http(&addr, "GET", "/api/fish/1/twin", None, None)
            .await
            .unwrap();
        assert_eq!(r.status, 200, "{}", r.text);
        if moved(&before, &r.body) > 0.05 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "fish 1's twin did not move: {before} -> {}",
            r.body
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    drop(ws);

    // The twin for any moment: the latest says which moment it is for (a
    // now-cast: published a moment ago, carried past the last servo sample);
    // a second ago from the history, a second ahead predicted, an hour ago
    // refused naming what is known, a range as a list.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let r = http(&addr, "GET", "/api/fish/1/twin", None, None)
        .await
        .unwrap();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    let at = r.body["moment"]["at_s"].as_f64().expect("a moment");
    assert!((now - at).abs() < 1.0, "{}", r.text);
    assert!(
        r.body["moment"]["ahead_of_servo_s"]
            .as_f64()
            .is_some_and(|a| a > 0.0),
        "{}",
        r.text
    );
    let get = |q: String| {
        let addr = addr.clone();
        async move {
            http(&addr, "GET", &format!("/api/fish/1/twin?{q}"), None, None)
                .await
                .unwrap()
        }
    };
    let past = get(format!("at={}", now - 0.3)).await;
    assert_eq!(past.status, 200, "{}", past.text);
    assert_eq!(past.body["from"], "history", "{}", past.text);
    let ahead = get(format!("at={}", now + 1.0)).await;
    assert_eq!(ahead.status, 200, "{}", ahead.text);
    assert_eq!(ahead.body["from"], "predicted", "{}", ahead.text);
    let long_ago = get(format!("at={}", now - 3600.0)).await;
    assert_eq!(long_ago.status, 404, "{}", long_ago.text);
    assert!(long_ago.text.contains("is known from"), "{}", long_ago.text);
    let range = get(format!("from={}&to={}&step=0.1", now - 0.45, now - 0.25)).await;
    assert_eq!(range.status, 200, "{}", range.text);
    assert_eq!(
        range.body.as_array().map(Vec::len),
        Some(3),
        "{}",
        range.text
    );
    let bad = get("at=soon".into()).await;
    assert_eq!(bad.status, 400, "{}", bad.text);
    assert!(bad.text.contains("at = soon"), "{}", bad.text);

    // Ctrl-C: a clean exit, within 10 s.
    up.interrupt().await;
}

/// `shoal up --firmware`: the same system with the fish's real firmware on
/// emulated Nanos (one simavr runner each). A swim mission succeeds, the fish
/// swims, and SIGINT stops the runners too. Builds the firmware (make is
/// incremental); skips, saying so, only if it cannot be built here.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn up_with_firmware_swims_emulated_nanos_and_stops_their_runners() {
    // Built by the e2e rig's helper: make, once, under its file lock.
    let build = match shoal_e2e::firmware_build() {
        Ok(b) => b,
        Err(why) => {
            eprintln!("SKIPPED: the firmware cannot be built here: {why}");
            return;
        }
    };
    let args = [
        std::ffi::OsStr::new("--sim"),
        "2".as_ref(),
        "--firmware".as_ref(),
        build.elf.as_os_str(),
    ];
    let (mut up, addr, token, printed) = Up::start(&args).await;
    let pids: Vec<u32> = printed
        .iter()
        .filter_map(|l| {
            l.strip_suffix(')')
                .and_then(|l| l.split_once("(emulated Nano, runner pid "))
        })
        .map(|(_, pid)| pid.parse::<u32>().expect("a pid"))
        .collect();
    assert_eq!(pids.len(), 2, "one runner per fish");

    let deadline = Instant::now() + Duration::from_secs(20);
    let before = loop {
        if let Ok(r) = http(&addr, "GET", "/api/fish/1", None, None).await {
            if r.status == 200 && r.body["link"]["state"] == "up" && r.body["observed"].is_object()
            {
                break r.body;
            }
        }
        assert!(Instant::now() < deadline, "fish 1's link never came up");
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let swim = r#"{"kind":"swim","frequency_hz":2,"amplitude_deg":40,"duration_s":2}"#;
    let r = http(
        &addr,
        "POST",
        "/api/fish/1/missions",
        Some(&token),
        Some(swim),
    )
    .await
    .unwrap();
    assert!(
        r.status == 201 || r.status == 200,
        "{} {}",
        r.status,
        r.text
    );
    let id = r.body["id"].as_str().expect("a mission id").to_string();
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let r = http(&addr, "GET", &format!("/api/missions/{id}"), None, None)
            .await
            .unwrap();
        if r.body["state"] == "succeeded" {
            break;
        }
        assert!(
            Instant::now() < deadline && r.body["state"] != "failed",
            "{}",
            r.text
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let after = http(&addr, "GET", "/api/fish/1", None, None)
        .await
        .unwrap()
        .body;
    let dx =
        after["observed"]["x_m"].as_f64().unwrap() - before["observed"]["x_m"].as_f64().unwrap();
    assert!(dx > 0.2, "the emulated Nano's fish swam {dx} m");

    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(up.child.id().unwrap() as i32),
        nix::sys::signal::Signal::SIGINT,
    )
    .unwrap();
    let status = timeout(Duration::from_secs(15), up.child.wait())
        .await
        .expect("shoal up stops on SIGINT")
        .unwrap();
    assert!(status.success(), "{status}");
    for pid in pids {
        assert!(
            !std::path::Path::new(&format!("/proc/{pid}")).exists(),
            "runner {pid} stopped with shoal up"
        );
    }
}

/// `shoal up --camera`: the camera in the loop, as a user starts it. The
/// fish's `observed` comes from `shoal track` reading the simulated camera's
/// frames (a FIFO in the run directory); a swim mission moves fish 1, and the
/// camera sees it move.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn up_with_camera_tracks_the_fish_in_the_frames() {
    let args = ["--sim", "2", "--camera"].map(std::ffi::OsStr::new);
    let (up, addr, token, _) = Up::start(&args).await;

    // Both fish seen by the tracker, where the sim started them.
    let observed = |body: &Value, id: u64| {
        body.as_array()
            .and_then(|a| a.iter().find(|f| f["fish"] == id))
            .map(|f| f["observed"].clone())
            .filter(|o| o["source"] == "shoal-track")
    };
    let deadline = Instant::now() + Duration::from_secs(20);
    let start = loop {
        let r = http(&addr, "GET", "/api/fish", None, None).await;
        if let Some((a, b)) = r
            .ok()
            .and_then(|r| Some((observed(&r.body, 1)?, observed(&r.body, 2)?)))
        {
            break (a, b);
        }
        assert!(
            Instant::now() < deadline,
            "no poses from the tracker for both fish"
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    for (o, y) in [(&start.0, 1.0 / 3.0), (&start.1, 2.0 / 3.0)] {
        let (x_m, y_m) = (o["x_m"].as_f64().unwrap(), o["y_m"].as_f64().unwrap());
        assert!((x_m - 0.3).abs() < 0.01 && (y_m - y).abs() < 0.01, "{o}");
        assert!(o["quality"].as_f64().is_some_and(|q| q > 0.5), "{o}");
    }
    let swim = r#"{"kind":"swim","frequency_hz":2,"amplitude_deg":40,"duration_s":2}"#;
    let r = http(
        &addr,
        "POST",
        "/api/fish/1/missions",
        Some(&token),
        Some(swim),
    )
    .await
    .unwrap();
    assert_eq!(r.status, 201, "{}", r.text);
    let deadline = Instant::now() + Duration::from_secs(15);
    loop {
        let r = http(&addr, "GET", "/api/fish", None, None).await.unwrap();
        if let Some(o) = observed(&r.body, 1) {
            if o["x_m"].as_f64().unwrap() > 0.45 {
                break;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the camera never saw fish 1 swim: {}",
            r.text
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    up.interrupt().await;
}
