//! The `shoal` binary's command-line contracts, run as a user would run them.

use std::os::unix::fs::PermissionsExt;
use std::process::Command;

fn shoal(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(args)
        .output()
        .expect("shoal runs")
}

/// The last line of stdout, parsed as the one JSON object the contract promises.
fn last_json(out: &std::process::Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let last = stdout.lines().last().expect("some output");
    serde_json::from_str(last).unwrap_or_else(|e| panic!("last line is not JSON ({e}): {last}"))
}

#[test]
fn model_beam_swim_and_turn_print_their_contract_fields() {
    let beam = last_json(&shoal(&[
        "model",
        "beam",
        "--load",
        "tip-force",
        "--value",
        "1",
        "--stiffness",
        "su2009",
    ]));
    // Bisshopp & Drucker 1945: v/L = 0.30172 at PL^2/EI = 1; the 3R PRBM within 2.5%.
    let v = beam["tip_y_over_l"].as_f64().unwrap();
    assert!((v - 0.30172).abs() / 0.30172 < 0.025, "{beam}");
    assert!(beam["tip_x_over_l"].is_number() && beam["tip_angle_deg"].is_number());

    let swim = last_json(&shoal(&[
        "model",
        "swim",
        "--frequency-hz",
        "3",
        "--amplitude-deg",
        "60",
        "--seconds",
        "10",
    ]));
    for f in [
        "speed_bl_s",
        "speed_m_s",
        "strouhal",
        "reynolds",
        "froude_efficiency",
        "tail_amplitude_pp_m",
    ] {
        assert!(swim[f].is_number(), "{f} missing in {swim}");
    }
    let bl = swim["speed_bl_s"].as_f64().unwrap();
    assert!(
        (bl - 2.15).abs() / 2.15 < 0.10,
        "2.15 BL/s at 3 Hz, 60 deg: {bl}"
    );

    let turn = last_json(&shoal(&[
        "model",
        "turn",
        "--direction",
        "left",
        "--cycles",
        "2",
    ]));
    for f in [
        "beat_heading_change_deg",
        "beat_duration_s",
        "beat_yaw_rate_deg_s",
        "cycle_heading_change_deg",
        "mean_yaw_rate_deg_s",
        "peak_yaw_rate_deg_s",
        "heading_change_deg",
    ] {
        assert!(turn[f].is_number(), "{f} missing in {turn}");
    }
    assert!(
        turn["beat_heading_change_deg"].as_f64().unwrap() > 0.0,
        "a left turn turns left: {turn}"
    );
}

#[test]
fn model_sweep_is_csv_and_midline_and_design_are_json() {
    let out = shoal(&["model", "sweep"]);
    assert!(out.status.success());
    let csv = String::from_utf8_lossy(&out.stdout);
    let mut lines = csv.lines();
    assert_eq!(
        lines.next(),
        Some("frequency_hz,amplitude_deg,speed_bl_s,speed_m_s")
    );
    assert_eq!(
        lines.count(),
        7 * 8,
        "Fig. 14: 7 frequencies x 8 amplitudes"
    );

    let m = last_json(&shoal(&[
        "model",
        "midline",
        "--frequency-hz",
        "1",
        "--amplitude-deg",
        "30",
        "--phases",
        "8",
    ]));
    assert_eq!(m["phases"].as_array().unwrap().len(), 8);
    let d = last_json(&shoal(&["model", "design"]));
    assert!(
        d["k_n_m_per_rad"].as_array().is_some_and(|k| k.len() == 3),
        "{d}"
    );
}

#[test]
fn bad_values_are_refused_by_name() {
    let out = shoal(&[
        "model",
        "swim",
        "--frequency-hz",
        "2",
        "--amplitude-deg",
        "120",
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("amplitude") && err.contains("120") && err.contains("80"),
        "{err}"
    );

    let out = shoal(&[
        "sim",
        "--fish",
        "2",
        "--fleet-file",
        "/tmp/never.toml",
        "--loss",
        "1.5",
    ]);
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--loss 1.5"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn fleet_add_writes_private_files_and_refuses_duplicates() {
    let dir = tempfile::tempdir().unwrap();
    let fleet = dir.path().join("fleet.toml");
    let header = dir.path().join("fish1_key.h");
    let f = fleet.to_str().unwrap();
    let out = shoal(&[
        "fleet",
        "add",
        "--fleet-file",
        f,
        "--fish",
        "1",
        "--port",
        "/dev/shoal-fish-1",
        "--firmware-header",
        header.to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for p in [&fleet, &header] {
        assert_eq!(
            std::fs::metadata(p).unwrap().permissions().mode() & 0o777,
            0o600,
            "{}",
            p.display()
        );
    }
    // The header and the fleet file hold the same key; stdout holds none of it.
    let text = std::fs::read_to_string(&fleet).unwrap();
    let key_hex = text
        .lines()
        .find_map(|l| l.strip_prefix("key = "))
        .unwrap()
        .trim_matches('"')
        .to_string();
    let h = std::fs::read_to_string(&header).unwrap();
    assert!(h.contains(&format!("0x{}", &key_hex[..2])));
    assert!(!String::from_utf8_lossy(&out.stdout).contains(&key_hex[..16]));

    let again = shoal(&[
        "fleet",
        "add",
        "--fleet-file",
        f,
        "--fish",
        "1",
        "--port",
        "/dev/x",
    ]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("fish 1"));

    let listed = last_json(&shoal(&["fleet", "list", "--fleet-file", f]));
    assert_eq!(listed["fish"][0]["port"], "/dev/shoal-fish-1");
    assert!(
        !listed.to_string().contains(&key_hex[..16]),
        "list never shows keys"
    );

    // A fleet file others can read is refused.
    std::fs::set_permissions(&fleet, std::fs::Permissions::from_mode(0o644)).unwrap();
    let out = shoal(&["fleet", "list", "--fleet-file", f]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("chmod 600"));
}

#[test]
fn one_config_file_feeds_every_service_and_flags_override_it() {
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, text: &str, mode: u32| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(mode)).unwrap();
        p.to_str().unwrap().to_string()
    };
    let run = |args: &[&str]| {
        let out = shoal(args);
        (
            out.status.success(),
            String::from_utf8_lossy(&out.stderr).to_string(),
        )
    };

    // A value from the file is checked as the flag it stands for, and named so.
    let c = write("tank.toml", "[tank]\nlength_m = -1\n", 0o644);
    let (ok, err) = run(&["--config", &c, "missions"]);
    assert!(!ok && err.contains("--tank-length-m -1"), "{err}");
    // The same [tank] is the simulated world's walls.
    let fleet = dir.path().join("fleet.toml");
    let (ok, err) = run(&[
        "--config",
        &c,
        "sim",
        "--fleet-file",
        fleet.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("--tank-length-m -1"), "{err}");
    assert!(!fleet.exists(), "nothing started");
    // And the twins' walls: refused before any Zenoh session opens.
    let (ok, err) = run(&["--config", &c, "twin"]);
    assert!(!ok && err.contains("--tank-length-m -1"), "{err}");
    // And `shoal up`'s one tank (world, twins, fence), before anything starts.
    let (ok, err) = run(&["--config", &c, "up", "--no-zenoh-listen"]);
    assert!(!ok && err.contains("--tank-length-m -1"), "{err}");
    // And calibration's walls (checked once the log is read: a missing log
    // is named first).
    let (ok, err) = run(&[
        "--config",
        &c,
        "calibrate",
        "/nonexistent.mcap",
        "--fish",
        "1",
    ]);
    assert!(!ok && err.contains("/nonexistent.mcap"), "{err}");

    // An unknown setting is named, with what was expected.
    let c = write("typo.toml", "[tank]\nlenght_m = 2\n", 0o644);
    let (ok, err) = run(&["--config", &c, "missions"]);
    assert!(
        !ok && err.contains("lenght_m") && err.contains("length_m"),
        "{err}"
    );

    // The bridge takes its fleet file from the config; a flag overrides it.
    let public = write("public-fleet.toml", "", 0o644);
    let c = write(
        "bridge.toml",
        &format!("[bridge]\nfleet_file = {public:?}\n"),
        0o644,
    );
    let (ok, err) = run(&["--config", &c, "bridge"]);
    assert!(
        !ok && err.contains("public-fleet.toml") && err.contains("chmod 600"),
        "{err}"
    );
    let (ok, err) = run(&[
        "--config",
        &c,
        "bridge",
        "--fleet-file",
        "/nonexistent/fleet.toml",
    ]);
    assert!(
        !ok && err.contains("/nonexistent/fleet.toml") && !err.contains("public-fleet"),
        "{err}"
    );

    // A config holding a token must be private; its token is never echoed.
    let c = write(
        "token.toml",
        "[gateway]\noperator_token = \"abcdefabcdefabcdef12\"\n",
        0o644,
    );
    let (ok, err) = run(&["--config", &c, "gateway"]);
    assert!(
        !ok && err.contains("chmod 600") && !err.contains("abcdefabcdef"),
        "{err}"
    );
}

#[test]
fn firmware_flags_name_a_missing_elf_or_runner_and_how_to_build_them() {
    let hint = "make -C firmware && make -C firmware sim";
    for args in [
        &[
            "sim",
            "--firmware",
            "/nonexistent/fish.elf",
            "--fleet-file",
            "/tmp/never.toml",
        ][..],
        &[
            "up",
            "--firmware",
            "/nonexistent/fish.elf",
            "--no-zenoh-listen",
        ][..],
    ] {
        let out = shoal(args);
        assert!(!out.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains("/nonexistent/fish.elf") && err.contains(hint),
            "{args:?}: {err}"
        );
    }
    // An ELF but no runner beside it.
    let dir = tempfile::tempdir().unwrap();
    let elf = dir.path().join("fish.elf");
    std::fs::write(&elf, b"\x7fELF not really").unwrap();
    let out = shoal(&[
        "sim",
        "--firmware",
        elf.to_str().unwrap(),
        "--fleet-file",
        "/tmp/never.toml",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("shoal-simavr") && err.contains(hint), "{err}");
    // The channel emulator's flags do not apply to the emulated UART.
    let out = shoal(&[
        "sim",
        "--firmware",
        elf.to_str().unwrap(),
        "--fleet-file",
        "/tmp/never.toml",
        "--loss",
        "0.1",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("--loss") && err.contains("channel emulator"),
        "{err}"
    );
}

/// `shoal sim --firmware`: N runners, their PTYs behind the fleet file's
/// ports, all gone after SIGTERM. Builds the firmware (make is incremental);
/// skips, saying so, only if it cannot be built here.
#[test]
fn sim_with_firmware_runs_one_emulated_nano_per_fish_and_stops_them() {
    // Built by the e2e rig's helper: make, once, under its file lock.
    let build = match shoal_e2e::firmware_build() {
        Ok(b) => b,
        Err(why) => {
            eprintln!("SKIPPED: the firmware cannot be built here: {why}");
            return;
        }
    };
    let elf = build.elf;
    let dir = tempfile::tempdir().unwrap();
    let fleet = dir.path().join("fleet.toml");
    let ports = dir.path().join("ports");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .unwrap()
        .port();
    let mut child = Command::new(env!("CARGO_BIN_EXE_shoal"))
        .args(["sim", "--fish", "2", "--listen"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .arg("--firmware")
        .arg(&elf)
        .arg("--fleet-file")
        .arg(&fleet)
        .arg("--port-dir")
        .arg(&ports)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let mut lines = std::io::BufRead::lines(std::io::BufReader::new(stdout));
    let mut pids = Vec::new();
    while pids.len() < 2 {
        let line = lines.next().expect("a line per fish").unwrap();
        if let Some(pid) = line.strip_suffix(')').and_then(|l| l.rsplit(' ').next()) {
            if line.contains("emulated Nano") {
                pids.push(pid.parse::<i32>().unwrap());
            }
        }
    }
    let text = std::fs::read_to_string(&fleet).unwrap();
    for n in [1, 2] {
        let port = ports.join(format!("fish-{n}"));
        assert!(text.contains(port.to_str().unwrap()), "{text}");
        let target = std::fs::read_link(&port).unwrap();
        assert!(target.starts_with("/dev/pts"), "{target:?}");
    }
    for pid in &pids {
        assert!(std::path::Path::new(&format!("/proc/{pid}")).exists());
    }
    nix::sys::signal::kill(
        nix::unistd::Pid::from_raw(child.id() as i32),
        nix::sys::signal::Signal::SIGTERM,
    )
    .unwrap();
    let status = child.wait().unwrap();
    assert!(status.success(), "{status}");
    for pid in &pids {
        assert!(
            !std::path::Path::new(&format!("/proc/{pid}")).exists(),
            "runner {pid} stopped with shoal sim"
        );
    }
    for n in [1, 2] {
        assert!(std::fs::symlink_metadata(ports.join(format!("fish-{n}"))).is_err());
        assert!(std::fs::metadata(ports.join(format!("fish-{n}.eeprom"))).is_ok());
    }
}

/// `shoal test` as CI runs it: a passing and a failing scenario, one line
/// per expectation, the summary, exit 1, JUnit with the failure in it, an
/// MCAP per run; a bad file is an error that names its line; `--seeds`
/// gives pass rates and the worst seed.
#[test]
fn shoal_test_judges_scenarios_writes_junit_and_mcap_and_exits_by_the_verdicts() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = |name: &str, near_x: f64| {
        let path = dir.path().join(format!("{name}.toml"));
        std::fs::write(
            &path,
            format!(
                r#"name = "{name}"
duration_s = 8

[[fish]]
id = 1
start = {{ x_m = 0.3, y_m = 0.5 }}

[[action]]
name = "swim"
at_s = 0.5
fish = 1
mission = {{ kind = "swim", frequency_hz = 2, amplitude_deg = 25, duration_s = 3 }}

[[expect]]
mission = "swim"
state = "succeeded"

[[expect]]
name = "where the swim took it"
fish = 1
by_s = 8
near = {{ x_m = {near_x}, y_m = 0.5 }}
within_m = 0.1
"#
            ),
        )
        .unwrap();
        path
    };
    let good = scenario("good", 1.1);
    let bad = scenario("bad", 1.5);
    let junit = dir.path().join("junit.xml");
    let mcap = dir.path().join("runs");
    let arg = |p: &std::path::Path| p.to_str().unwrap().to_string();
    let out = shoal(&[
        "test",
        &arg(&good),
        &arg(&bad),
        "--junit",
        &arg(&junit),
        "--mcap",
        &arg(&mcap),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("good.toml:14  mission swim succeeded"),
        "{stdout}"
    );
    assert!(
        stdout.lines().any(|l| l.starts_with("  FAIL")
            && l.contains("bad.toml:18  where the swim took it")
            && l.contains("(limit <= 0.100 m)")),
        "{stdout}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("  pass") && l.contains("good.toml:18")),
        "{stdout}"
    );
    assert!(stdout.contains("scenarios: 3 passed, 1 failed"), "{stdout}");
    let xml = std::fs::read_to_string(&junit).unwrap();
    assert!(
        xml.contains("tests=\"4\"") && xml.contains("failures=\"1\""),
        "{xml}"
    );
    assert!(xml.contains("<failure"), "{xml}");
    for f in ["good-seed1.mcap", "bad-seed1.mcap"] {
        let info = shoal(&["log", "info", &arg(&mcap.join(f))]);
        assert!(
            info.status.success(),
            "{f}: {}",
            String::from_utf8_lossy(&info.stderr)
        );
    }

    let out = shoal(&["test", &arg(&good), "--seeds", "1..4", "--jobs", "2"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("over 4 seed(s), each expectation:"),
        "{stdout}"
    );
    assert!(stdout.contains("100.0 %"), "{stdout}");
    assert!(stdout.contains("scenarios: 8 passed, 0 failed"), "{stdout}");

    let broken = dir.path().join("broken.toml");
    std::fs::write(&broken, "duration_s = 5\n[[fish]]\nid = 1\nspeed = 3\n").unwrap();
    let out = shoal(&["test", &arg(&broken)]);
    let all = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_ne!(out.status.code(), Some(0), "{all}");
    assert!(
        all.contains("broken.toml:4") && all.contains("speed"),
        "{all}"
    );
}

/// `shoal bench missions` on the virtual fleet: the same seed, the same
/// report; another seed, another campaign; `--seeds` gives one report per
/// seed, in order, the same as each seed alone.
#[test]
fn bench_missions_on_the_virtual_fleet_is_the_same_for_a_seed() {
    let one = |seed: &str| {
        let out = shoal(&["bench", "missions", "--seconds", "12", "--seed", seed]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stdout = String::from_utf8_lossy(&out.stdout).to_string();
        stdout.lines().last().unwrap().to_string()
    };
    let (a, b, c) = (one("3"), one("3"), one("4"));
    assert_eq!(a, b, "seed 3 twice");
    assert_ne!(a, c, "seed 4");
    let report: serde_json::Value = serde_json::from_str(&a).unwrap();
    assert_eq!(report["fish"], 3);
    assert!(report["submitted"].as_u64().unwrap() >= 3, "{report}");
    assert!(report["twin_pairs"].as_u64().unwrap() > 500, "{report}");

    let out = shoal(&[
        "bench",
        "missions",
        "--seconds",
        "12",
        "--seeds",
        "3..4",
        "--jobs",
        "2",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines, [a.as_str(), c.as_str()]);
}

/// The verdicts of a `shoal test` run: (line of the expectation, passed).
fn verdicts(stdout: &str) -> Vec<(String, bool)> {
    stdout
        .lines()
        .filter_map(|l| {
            let (pass, rest) = if let Some(r) = l.strip_prefix("  pass ") {
                (true, r)
            } else {
                (false, l.strip_prefix("  FAIL ")?)
            };
            Some((rest.split_whitespace().next()?.to_string(), pass))
        })
        .collect()
}

/// One scenario, both engines: the virtual fleet, and the real stack in
/// real time (fish on PTYs, the services on Zenoh, the e-stop, the missions
/// and the reset through the REST API). The same verdict for every
/// expectation; the real run's MCAP file opens as a recording does.
#[test]
fn one_scenario_gets_the_same_verdicts_from_both_engines() {
    let scenario = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../scenarios/estop_latches.toml"
    );
    let virtual_run = shoal(&["test", scenario]);
    let dir = tempfile::tempdir().unwrap();
    let mcap = dir.path().join("runs");
    let real_run = shoal(&[
        "test",
        "--real-time",
        scenario,
        "--mcap",
        mcap.to_str().unwrap(),
    ]);
    let (v, r) = (
        String::from_utf8_lossy(&virtual_run.stdout),
        String::from_utf8_lossy(&real_run.stdout),
    );
    let (vv, rv) = (verdicts(&v), verdicts(&r));
    assert_eq!(vv.len(), 4, "{v}");
    assert_eq!(
        vv,
        rv,
        "virtual:\n{v}\nreal time:\n{r}\n{}",
        String::from_utf8_lossy(&real_run.stderr)
    );
    assert_eq!(virtual_run.status.code(), real_run.status.code());
    assert!(
        r.contains("20 s of fleet in 2") && r.contains("every fish stops within 0.3 s"),
        "{r}"
    );
    let file = mcap.join("estop_latches-seed1.mcap");
    let info = shoal(&["log", "info", file.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&info.stdout);
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    for topic in ["fish/1/twin", "fish/1/mission", "estop"] {
        assert!(text.contains(topic), "{topic} not in the log:\n{text}");
    }
}
