//! shoal as separate processes joined by a Zenoh router, on loopback, the way a
//! tank is deployed: router, sim, bridge, twin, missions, gateway and recorder.
//! A mission runs end to end through REST; the twin process is SIGKILLed and
//! restarted and resumes every fish from its last state; the gateway is killed
//! and the mission goes on, a new gateway shows it; the recorder's file holds
//! the whole run.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;
use support::{free_port, until, Procs};

mod support;

const TOKEN: &str = "multiprocess-test-operator-token";

/// Start a service as a Zenoh client of the router on `router` (the router
/// itself listens), with the operator token.
trait SpawnService {
    fn spawn(&mut self, name: &str, args: &[&str], router: u16, log: &Path);
}

impl SpawnService for Procs {
    fn spawn(&mut self, name: &str, args: &[&str], router: u16, log: &Path) {
        let mut all: Vec<String> = args.iter().map(|a| a.to_string()).collect();
        if name != "router" {
            all.extend([
                "--mode".into(),
                "client".into(),
                "--connect".into(),
                format!("tcp/127.0.0.1:{router}"),
                "--no-multicast-scouting".into(),
            ]);
        }
        self.spawn_shoal(name, &all, &[("SHOAL_OPERATOR_TOKEN", TOKEN)], log);
    }
}

fn http(port: u16, method: &str, path: &str, body: Option<&Value>, token: bool) -> (u16, String) {
    let body = body.map(|b| b.to_string());
    support::http(port, method, path, body.as_deref(), token.then_some(TOKEN))
}

fn get_json(port: u16, path: &str) -> Option<Value> {
    let (status, body) = http(port, "GET", path, None, false);
    if status == 200 {
        serde_json::from_str(&body).ok()
    } else {
        None
    }
}

fn twin(port: u16, fish: u32) -> Option<Value> {
    get_json(port, &format!("/api/fish/{fish}/twin"))
}

#[test]
fn the_system_as_separate_processes_survives_a_twin_crash_and_a_gateway_restart() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = |p: PathBuf| p.display().to_string();
    let (router, http_a, http_b) = (free_port(), free_port(), free_port());
    let fleet = s(d.join("fleet.toml"));
    let ports = s(d.join("ports"));
    let twin_state = s(d.join("twin"));
    let logs = d.join("logs");
    let mut p = Procs(Vec::new());

    p.spawn(
        "router",
        &[
            "router",
            "--listen",
            &format!("tcp/127.0.0.1:{router}"),
            "--no-multicast-scouting",
        ],
        router,
        d,
    );
    std::thread::sleep(Duration::from_millis(500));
    p.spawn(
        "recorder",
        &["record", "--dir", &s(logs.clone())],
        router,
        d,
    );
    p.spawn(
        "sim",
        &[
            "sim",
            "--fish",
            "2",
            "--fleet-file",
            &fleet,
            "--port-dir",
            &ports,
            "--seed",
            "7",
        ],
        router,
        d,
    );
    until(Duration::from_secs(10), "the fleet file", || {
        d.join("fleet.toml").exists().then_some(())
    });
    p.spawn("bridge", &["bridge", "--fleet-file", &fleet], router, d);
    p.spawn("twin", &["twin", "--state-dir", &twin_state], router, d);
    p.spawn("missions", &["missions"], router, d);
    p.spawn(
        "gateway-a",
        &["gateway", "--http", &format!("127.0.0.1:{http_a}")],
        router,
        d,
    );

    // Both fish up, with twins.
    until(
        Duration::from_secs(30),
        "two fish with links up and twins",
        || {
            let fish = get_json(http_a, "/api/fish")?;
            let fish = fish.as_array()?;
            (fish.len() == 2
                && fish
                    .iter()
                    .all(|f| f["link"]["state"] == "up" && !f["twin"].is_null()))
            .then_some(())
        },
    );

    // A mission through REST.
    let (status, _) = http(
        http_a,
        "POST",
        "/api/fish/1/missions",
        Some(&serde_json::json!({"kind": "stop"})),
        false,
    );
    assert_eq!(status, 401, "writes need the operator token");
    // ~0.2 m/s for 6 s: about 1.2 m from x = 0.3, inside the 2 m tank.
    let swim = serde_json::json!({"kind": "swim", "frequency_hz": 1.5, "amplitude_deg": 30.0, "duration_s": 6.0});
    // The missions process learns of a fish from the bridge's link status (1 Hz),
    // on its own subscription: it may not know fish 1 yet although the gateway
    // does (404 "no bridge has reported it"). Anything else is a failure.
    let (status, body) = until(
        Duration::from_secs(5),
        "the missions service to know fish 1",
        || {
            let (status, body) = http(http_a, "POST", "/api/fish/1/missions", Some(&swim), true);
            (status != 404 || !body.contains("no bridge has reported it")).then_some((status, body))
        },
    );
    assert_eq!(status, 201, "{body}");
    let mission: Value = serde_json::from_str(&body).unwrap();
    let id = mission["id"].as_str().unwrap().to_string();
    let start = twin(http_a, 1).unwrap();
    let moving = until(Duration::from_secs(10), "the twin to move", || {
        let t = twin(http_a, 1)?;
        let dx = t["x_m"].as_f64()? - start["x_m"].as_f64()?;
        (dx > 0.1).then_some(t)
    });

    // SIGKILL the twin, start it again: it resumes from its last state, not the origin.
    let mut killed = p.take("twin");
    killed.kill().unwrap();
    killed.wait().unwrap();
    let before = twin(http_a, 1).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    let restarted = Instant::now();
    p.spawn("twin", &["twin", "--state-dir", &twin_state], router, d);
    let resumed = until(
        Duration::from_secs(10),
        "the restarted twin's first state",
        || {
            let t = twin(http_a, 1)?;
            (t["t_s"].as_f64()? > before["t_s"].as_f64()?).then_some(t)
        },
    );
    let took = restarted.elapsed();
    eprintln!(
        "twin resumed {took:?} after restart: x {:.3} -> {:.3} m",
        before["x_m"], resumed["x_m"]
    );
    assert!(
        took < Duration::from_secs(3),
        "the twin took {took:?} to come back (process start included)"
    );
    let x = resumed["x_m"].as_f64().unwrap();
    assert!(
        x >= moving["x_m"].as_f64().unwrap() - 0.05,
        "resumed from its last state, not the origin: x = {x}"
    );

    // Kill the gateway: the mission goes on; a new gateway shows it.
    let mut gw = p.take("gateway-a");
    let gateway_killed_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs_f64();
    gw.kill().unwrap();
    gw.wait().unwrap();
    std::thread::sleep(Duration::from_secs(1));
    p.spawn(
        "gateway-b",
        &["gateway", "--http", &format!("127.0.0.1:{http_b}")],
        router,
        d,
    );
    let m = until(
        Duration::from_secs(15),
        "the new gateway to show the mission",
        || {
            let m = get_json(http_b, &format!("/api/missions/{id}"))?;
            (m["id"] == id.as_str()).then_some(m)
        },
    );
    assert!(m["state"] == "running" || m["state"] == "succeeded", "{m}");
    let done = until(Duration::from_secs(20), "the mission to end", || {
        let m = get_json(http_b, &format!("/api/missions/{id}"))?;
        (m["state"] != "running" && m["state"] != "queued").then_some(m)
    });
    assert_eq!(done["state"], "succeeded", "{done}");
    assert!(
        done["ended_s"].as_f64().unwrap() > gateway_killed_s,
        "the mission ran on while no gateway was up: {done}"
    );

    // Stop the recorder cleanly; its file holds the whole run.
    let mut rec = p.take("recorder");
    Command::new("kill")
        .args(["-TERM", &rec.id().to_string()])
        .status()
        .unwrap();
    let status = rec.wait().unwrap();
    assert!(
        status.success(),
        "the recorder finished its file: {status:?}"
    );
    let file = std::fs::read_dir(&logs)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["log", "info", &s(file.clone())])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let info: Value = serde_json::from_str(stdout.lines().last().unwrap()).unwrap();
    let text = info.to_string();
    // (Commands travel as Zenoh queries, which the recorder does not see: their
    // effect is on record in `mission`, `servo` and `radio/tx`.)
    for topic in [
        "shoal/fish/1/servo",
        "shoal/fish/1/twin",
        "shoal/fish/1/mission",
        "shoal/fish/1/radio/tx",
        "shoal/fish/2/telemetry",
    ] {
        assert!(text.contains(topic), "{topic} is not in the log: {text}");
    }
    assert_eq!(info["complete"], true);
    assert_eq!(
        info["schema_version"],
        shoal_proto::SCHEMA_VERSION,
        "{text}"
    );
    let (start_s, end_s) = (
        info["start_ns"].as_f64().unwrap() / 1e9,
        info["end_ns"].as_f64().unwrap() / 1e9,
    );
    let (created, ended) = (
        done["created_s"].as_f64().unwrap(),
        done["ended_s"].as_f64().unwrap(),
    );
    assert!(
        start_s < created && end_s > ended,
        "the log ({start_s}..{end_s}) covers the mission ({created}..{ended})"
    );
    eprintln!("recorded: {}", &text[..text.len().min(600)]);

    // `shoal calibrate` on that log, as an operator would: parameters a
    // `shoal twin --params` takes, a report, and an output it will not
    // overwrite.
    let toml_out = d.join("fish1.toml");
    let report = d.join("fit.json");
    let calibrate = |out: &PathBuf| {
        Command::new(env!("CARGO_BIN_EXE_shoal"))
            .args(["calibrate", &s(file.clone()), "--fish", "1", "--out"])
            .arg(out)
            .arg("--report")
            .arg(&report)
            .output()
            .unwrap()
    };
    let out = calibrate(&toml_out);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "calibrate failed: {stderr}");
    eprintln!("calibrate: {stderr}");
    let fit: Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    assert_eq!(fit["factors"].as_array().unwrap().len(), 6, "{fit}");
    let (before, after) = (
        fit["before"]["rms_position_mm"].as_f64().unwrap(),
        fit["after"]["rms_position_mm"].as_f64().unwrap(),
    );
    assert!(
        after.is_finite() && after <= before * 1.05,
        "{before} -> {after} mm"
    );
    // What `shoal twin --params` does with the file (cmd_twin::load_params).
    let text = std::fs::read_to_string(&toml_out).unwrap();
    let params: shoal_twin::FishParams = toml::from_str(&text).unwrap();
    params.validate().unwrap();
    let drag = &fit["factors"][0];
    assert_eq!(drag["field"], "hydro.surge_drag_coefficient");
    assert_eq!(
        params.hydro.surge_drag_coefficient,
        drag["value"].as_f64().unwrap()
    );
    let again = calibrate(&toml_out);
    let err = String::from_utf8_lossy(&again.stderr);
    assert!(
        !again.status.success() && err.contains("fish1.toml") && err.contains("exists"),
        "{err}"
    );

    // Whatever happened, no process died on its own.
    for (name, c) in &mut p.0 {
        assert!(
            c.try_wait().unwrap().is_none(),
            "{name} exited early (see its log in the temp dir)"
        );
    }
}
