//! One door (DESIGN §10): Zenoh is a way around the REST API's tokens, since a
//! session that reaches a bridge can publish `cmd`. Every service, started the
//! documented ways (flags as docker-compose.yml runs them, and the shipped
//! deploy/zenoh-client.json5), listens on no socket beyond what it was told, so
//! the router (with its TLS and access control, deploy/zenoh-router.json5) is the
//! only way in. The listening sockets are read from the kernel (/proc), per
//! process.

use std::collections::BTreeSet;
use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::path::Path;
use std::time::Duration;

use serde_json::Value;
use support::{free_port, until, Procs};

mod support;

const TOKEN: &str = "one-door-test-operator-token-0001";

/// The TCP sockets process `pid` listens on: its socket inodes (/proc/PID/fd)
/// matched against the kernel's LISTEN entries (/proc/net/tcp, tcp6).
fn listening(pid: u32) -> BTreeSet<SocketAddr> {
    let mut inodes = BTreeSet::new();
    if let Ok(fds) = std::fs::read_dir(format!("/proc/{pid}/fd")) {
        for fd in fds.flatten() {
            if let Ok(target) = std::fs::read_link(fd.path()) {
                let t = target.display().to_string();
                if let Some(i) = t.strip_prefix("socket:[").and_then(|r| r.strip_suffix(']')) {
                    inodes.insert(i.to_string());
                }
            }
        }
    }
    let mut out = BTreeSet::new();
    for (file, v6) in [("/proc/net/tcp", false), ("/proc/net/tcp6", true)] {
        let Ok(table) = std::fs::read_to_string(file) else {
            continue;
        };
        for line in table.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            // sl local rem st tx:rx tr:when retrnsmt uid timeout inode
            if f.len() < 10 || f[3] != "0A" || !inodes.contains(f[9]) {
                continue;
            }
            if let Some(addr) = parse_addr(f[1], v6) {
                out.insert(addr);
            }
        }
    }
    out
}

/// "0100007F:1F90" (IPv4) or 32 hex digits:port (IPv6), as the kernel prints
/// them: each 32-bit word in host (little-endian) order.
fn parse_addr(s: &str, v6: bool) -> Option<SocketAddr> {
    let (ip, port) = s.split_once(':')?;
    let port = u16::from_str_radix(port, 16).ok()?;
    let word = |i: usize| u32::from_str_radix(&ip[8 * i..8 * i + 8], 16).map(u32::from_be);
    let ip = if v6 {
        let mut b = [0u8; 16];
        for i in 0..4 {
            b[4 * i..4 * i + 4].copy_from_slice(&word(i).ok()?.to_be_bytes());
        }
        IpAddr::V6(Ipv6Addr::from(b))
    } else {
        IpAddr::V4(Ipv4Addr::from(word(0).ok()?.to_be_bytes()))
    };
    Some(SocketAddr::new(ip, port))
}

fn http(port: u16, method: &str, path: &str, body: Option<&str>) -> (u16, Value) {
    let (status, body) = support::http(port, method, path, body, Some(TOKEN));
    (status, serde_json::from_str(&body).unwrap_or(Value::Null))
}

/// This test's services all get the operator token.
trait SpawnShoal {
    fn spawn(&mut self, name: &str, args: &[String], logs: &Path) -> u32;
}

impl SpawnShoal for Procs {
    fn spawn(&mut self, name: &str, args: &[String], logs: &Path) -> u32 {
        self.spawn_shoal(name, args, &[("SHOAL_OPERATOR_TOKEN", TOKEN)], logs)
    }
}

/// The whole system is wired: the gateway sees the fish with its link up and a
/// twin, and a mission sent through REST runs (so the missions service reaches
/// the bridge through the router).
fn system_works(http_port: u16) {
    until(Duration::from_secs(40), "fish 1 up with a twin", || {
        let (s, f) = http(http_port, "GET", "/api/fish/1", None);
        (s == 200 && f["link"]["state"] == "up" && !f["twin"].is_null()).then_some(())
    });
    let mission = r#"{"kind":"swim","frequency_hz":1,"amplitude_deg":20,"duration_s":2}"#;
    let id = until(Duration::from_secs(20), "a mission accepted", || {
        let (s, m) = http(http_port, "POST", "/api/fish/1/missions", Some(mission));
        (s == 201).then(|| m["id"].as_str().unwrap().to_string())
    });
    until(Duration::from_secs(20), "the mission to run", || {
        let (_, m) = http(http_port, "GET", &format!("/api/missions/{id}"), None);
        matches!(m["state"].as_str(), Some("running" | "succeeded")).then_some(())
    });
}

/// The router listens on its port and the gateway on its HTTP port; every
/// other service on nothing.
fn only_the_router_and_the_gateway_listen(p: &Procs, router: u16, http_port: u16) {
    let none = BTreeSet::new();
    check_listeners(
        p,
        &[
            ("router", BTreeSet::from([router])),
            ("sim", none.clone()),
            ("bridge", none.clone()),
            ("twin", none.clone()),
            ("missions", none.clone()),
            ("gateway", BTreeSet::from([http_port])),
            ("recorder", none),
        ],
    );
}

fn check_listeners(p: &Procs, expected: &[(&str, BTreeSet<u16>)]) {
    for (name, ports) in expected {
        let got = listening(p.pid(name));
        let got_ports: BTreeSet<u16> = got.iter().map(|a| a.port()).collect();
        assert_eq!(
            &got_ports, ports,
            "{name} listens on {got:?}; it was told to listen on {ports:?} only"
        );
    }
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

#[test]
fn services_started_with_flags_listen_nowhere_but_where_told() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (router, http_port) = (free_port(), free_port());
    let connect = format!("tcp/127.0.0.1:{router}");
    let fleet = s(&d.join("fleet.toml"));
    let mut p = Procs(Vec::new());
    let a = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();

    p.spawn(
        "router",
        &a(&["router", "--listen", &connect, "--no-multicast-scouting"]),
        d,
    );
    // As docker-compose.yml runs them (client), and with the defaults (peer,
    // only --connect): neither kind may open a listener of its own.
    p.spawn(
        "sim",
        &a(&[
            "sim",
            "--fish",
            "1",
            "--fleet-file",
            &fleet,
            "--port-dir",
            &s(&d.join("ports")),
            "--connect",
            &connect,
        ]),
        d,
    );
    until(Duration::from_secs(15), "the fleet file", || {
        d.join("fleet.toml").exists().then_some(())
    });
    p.spawn(
        "bridge",
        &a(&["bridge", "--fleet-file", &fleet, "--connect", &connect]),
        d,
    );
    p.spawn("twin", &a(&["twin", "--connect", &connect]), d);
    p.spawn(
        "missions",
        &a(&[
            "missions",
            "--mode",
            "client",
            "--connect",
            &connect,
            "--no-multicast-scouting",
        ]),
        d,
    );
    p.spawn(
        "gateway",
        &a(&[
            "gateway",
            "--http",
            &format!("127.0.0.1:{http_port}"),
            "--mode",
            "client",
            "--connect",
            &connect,
        ]),
        d,
    );
    p.spawn(
        "recorder",
        &a(&[
            "record",
            "--dir",
            &s(&d.join("logs")),
            "--connect",
            &connect,
        ]),
        d,
    );
    system_works(http_port);
    p.all_alive(d);
    only_the_router_and_the_gateway_listen(&p, router, http_port);
}

/// The shipped files with this test's paths: certificates in `dir`, the router
/// on `localhost:port`. Nothing else in them is changed.
fn shipped(file: &str, dir: &Path, cn: &str, port: u16) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy")
        .join(file);
    let text = std::fs::read_to_string(&path).unwrap();
    let tls = format!("{}/", s(dir));
    let text = text
        .replace("/etc/shoal/tls/service.", &format!("{tls}{cn}."))
        .replace("/etc/shoal/tls/", &tls)
        .replace("router.tank.lan:7447", &format!("localhost:{port}"));
    let out = dir.join(format!("{cn}.json5"));
    std::fs::write(&out, text).unwrap();
    s(&out)
}

#[test]
fn with_the_shipped_tls_configs_the_router_is_the_only_door() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cns = ["sim", "bridge", "twin", "missions", "gateway", "recorder"];
    shoal_e2e::tls::make_certs(d, &cns);
    let (router, http_port) = (free_port(), free_port());
    let fleet = s(&d.join("fleet.toml"));
    let mut p = Procs(Vec::new());
    let a = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    let client = |cn: &str| shipped("zenoh-client.json5", d, cn, router);

    let router_file = shipped("zenoh-router.json5", d, "router", router);
    p.spawn(
        "router",
        &a(&[
            "router",
            "--zenoh-config",
            &router_file,
            "--listen",
            &format!("tls/localhost:{router}"),
        ]),
        d,
    );
    std::thread::sleep(Duration::from_millis(300));
    p.spawn(
        "sim",
        &a(&[
            "sim",
            "--fish",
            "1",
            "--fleet-file",
            &fleet,
            "--port-dir",
            &s(&d.join("ports")),
            "--zenoh-config",
            &client("sim"),
        ]),
        d,
    );
    until(Duration::from_secs(15), "the fleet file", || {
        d.join("fleet.toml").exists().then_some(())
    });
    p.spawn(
        "bridge",
        &a(&[
            "bridge",
            "--fleet-file",
            &fleet,
            "--zenoh-config",
            &client("bridge"),
        ]),
        d,
    );
    p.spawn("twin", &a(&["twin", "--zenoh-config", &client("twin")]), d);
    p.spawn(
        "missions",
        &a(&["missions", "--zenoh-config", &client("missions")]),
        d,
    );
    p.spawn(
        "gateway",
        &a(&[
            "gateway",
            "--http",
            &format!("127.0.0.1:{http_port}"),
            "--zenoh-config",
            &client("gateway"),
        ]),
        d,
    );
    p.spawn(
        "recorder",
        &a(&[
            "record",
            "--dir",
            &s(&d.join("logs")),
            "--zenoh-config",
            &client("recorder"),
        ]),
        d,
    );
    system_works(http_port);
    p.all_alive(d);
    only_the_router_and_the_gateway_listen(&p, router, http_port);

    // The one door is locked to strangers: plain TCP to the TLS port, and TLS
    // without a client certificate, get no session.
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        for (what, endpoint, tls) in [
            ("plain TCP", format!("tcp/127.0.0.1:{router}"), false),
            (
                "TLS without a client certificate",
                format!("tls/localhost:{router}"),
                true,
            ),
        ] {
            let mut c = zenoh::Config::default();
            c.insert_json5("mode", r#""client""#).unwrap();
            c.insert_json5("connect/endpoints", &format!(r#"["{endpoint}"]"#))
                .unwrap();
            c.insert_json5("scouting/multicast/enabled", "false")
                .unwrap();
            if tls {
                c.insert_json5(
                    "transport/link/tls/root_ca_certificate",
                    &format!("{:?}", s(&d.join("ca.pem"))),
                )
                .unwrap();
            }
            let session = tokio::time::timeout(Duration::from_secs(10), zenoh::open(c)).await;
            assert!(
                !matches!(session, Ok(Ok(_))),
                "a stranger's session ({what}) joined the router"
            );
        }
    });
}
