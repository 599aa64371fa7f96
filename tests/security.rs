//! Zenoh between machines: TLS with client certificates and access control, with
//! the router and client configs shipped in deploy/ (zenoh-router.json5,
//! zenoh-client.json5), on loopback with throw-away certificates. Only the missions service and the gateway may command
//! fish: an unauthorised session's `cmd` never reaches a fish.

use std::path::Path;
use std::time::Duration;

use shoal_bridge::{BridgeConfig, FishLinkConfig};
use shoal_e2e::tls::make_certs;
use shoal_e2e::{free_port, init_logs, wait_fish};
use shoal_proto::messages::{CmdOutcome, CmdState, Telemetry};
use shoal_proto::{FishId, Keys, Topic};
use shoal_sim::{ChannelConfig, FirmwareConfig, SimFishConfig};
use tokio_util::sync::CancellationToken;

const SECOND: Duration = Duration::from_secs(1);

fn set(c: &mut zenoh::Config, key: &str, value: &str) {
    c.insert_json5(key, value)
        .unwrap_or_else(|e| panic!("{key} = {value}: {e}"));
}

fn quoted(p: &Path) -> String {
    format!("{:?}", p.display().to_string())
}

/// The shipped router config, with this test's certificates and port.
fn router_config(dir: &Path, port: u16) -> zenoh::Config {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh-router.json5");
    let mut c = zenoh::Config::from_file(&file).expect("deploy/zenoh-router.json5 parses");
    set(
        &mut c,
        "listen/endpoints",
        &format!(r#"["tls/localhost:{port}"]"#),
    );
    set(
        &mut c,
        "transport/link/tls/root_ca_certificate",
        &quoted(&dir.join("ca.pem")),
    );
    set(
        &mut c,
        "transport/link/tls/listen_certificate",
        &quoted(&dir.join("router.pem")),
    );
    set(
        &mut c,
        "transport/link/tls/listen_private_key",
        &quoted(&dir.join("router.key")),
    );
    c
}

/// A client session as deployed: the shipped deploy/zenoh-client.json5, with
/// this test's certificate paths and router port (and, for `cn: None`, without
/// a client certificate at all). Nothing else in the file is changed.
fn client_config(dir: &Path, port: u16, cn: Option<&str>) -> zenoh::Config {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/zenoh-client.json5");
    let tls = format!("{}/", dir.display());
    let mut text = std::fs::read_to_string(&file)
        .expect("deploy/zenoh-client.json5")
        .replace(
            "/etc/shoal/tls/service.",
            &format!("{tls}{}.", cn.unwrap_or("none")),
        )
        .replace("/etc/shoal/tls/", &tls)
        .replace("router.tank.lan:7447", &format!("localhost:{port}"));
    if cn.is_none() {
        text = text
            .lines()
            .filter(|l| !l.contains("connect_certificate") && !l.contains("connect_private_key"))
            .collect::<Vec<_>>()
            .join("\n");
    }
    let out = dir.join(format!("client-{}.json5", cn.unwrap_or("none")));
    std::fs::write(&out, text).unwrap();
    let c = zenoh::Config::from_file(&out).expect("the shipped client config parses");
    // The shipped file is a client that never listens and does not scout.
    assert_eq!(c.get_json("mode").unwrap(), "\"client\"");
    c
}

async fn query_cmd(session: &zenoh::Session, key: &str, gait: &str) -> Option<CmdOutcome> {
    let replies = session
        .get(key)
        .payload(gait)
        .timeout(3 * SECOND)
        .await
        .ok()?;
    let reply = replies.recv_async().await.ok()?;
    let sample = reply.result().ok()?;
    serde_json::from_slice(&sample.payload().to_bytes()).ok()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_missions_and_the_gateway_may_command_a_fish() {
    init_logs();
    let dir = tempfile::tempdir().unwrap();
    make_certs(dir.path(), &["bridge", "missions", "viewer", "stranger"]);
    let port = free_port();
    let router = zenoh::open(router_config(dir.path(), port))
        .await
        .expect("router with TLS and ACL");

    // A simulated fish and the bridge, which joins as CN=bridge.
    let stop = CancellationToken::new();
    let id = FishId::new(1).unwrap();
    let key = shoal_proto::FishKey::generate().expect("a random key");
    let port_link = dir.path().join("fish-1");
    let fish = shoal_sim::fish::spawn(
        SimFishConfig {
            id,
            key: key.clone(),
            port_link: port_link.clone(),
            channel: ChannelConfig::default(),
            firmware: FirmwareConfig::default(),
            seed: 1,
        },
        stop.clone(),
    )
    .unwrap();
    let bridge_session = zenoh::open(client_config(dir.path(), port, Some("bridge")))
        .await
        .expect("bridge joins");
    let config = BridgeConfig::new(vec![FishLinkConfig {
        id,
        port: port_link.display().to_string(),
        baud: 9600,
        key,
    }]);
    let bridge = tokio::spawn(shoal_bridge::run(
        config,
        bridge_session.clone(),
        stop.clone(),
    ));

    let keys = Keys::default();
    let cmd = keys.fish(id, Topic::Cmd);
    let servo_20 = r#"{"kind":"servo","servo_deg":20.0}"#;

    // A viewer (valid certificate, not a commander) reads telemetry...
    let viewer = zenoh::open(client_config(dir.path(), port, Some("viewer")))
        .await
        .expect("viewer joins");
    let telemetry = viewer
        .declare_subscriber(keys.fish(id, Topic::Telemetry))
        .await
        .unwrap();
    let t = tokio::time::timeout(5 * SECOND, telemetry.recv_async())
        .await
        .expect("the viewer sees telemetry")
        .unwrap();
    let t: Telemetry = serde_json::from_slice(&t.payload().to_bytes()).unwrap();
    assert_eq!(t.fish, id);
    // ... but its commands, put or queried, and its e-stop go nowhere.
    for _ in 0..5 {
        viewer.put(&cmd, servo_20).await.unwrap();
    }
    assert!(
        query_cmd(&viewer, &cmd, servo_20).await.is_none(),
        "the viewer's cmd query was answered"
    );
    viewer.put(keys.estop(), "{}").await.unwrap();
    // Nor can it pretend to be the fish.
    viewer
        .put(keys.fish(id, Topic::Servo), r#"{"forged":true}"#)
        .await
        .unwrap();

    // A certificate the ACL does not know gets nothing at all.
    let stranger = zenoh::open(client_config(dir.path(), port, Some("stranger")))
        .await
        .expect("stranger connects");
    stranger.put(&cmd, servo_20).await.unwrap();
    assert!(query_cmd(&stranger, &cmd, servo_20).await.is_none());

    // No client certificate: no session.
    let anonymous = zenoh::open(client_config(dir.path(), port, None)).await;
    assert!(
        anonymous.is_err(),
        "a session without a client certificate must not connect"
    );

    tokio::time::sleep(SECOND).await;
    let s = fish.status();
    assert_eq!(
        s.firmware.commands_applied, 0,
        "an unauthorised command reached the fish: {s:?}"
    );

    // The missions service may.
    let missions = zenoh::open(client_config(dir.path(), port, Some("missions")))
        .await
        .expect("missions joins");
    let outcome = {
        let deadline = tokio::time::Instant::now() + 5 * SECOND;
        loop {
            if let Some(o) = query_cmd(&missions, &cmd, servo_20).await {
                break o;
            }
            assert!(
                tokio::time::Instant::now() < deadline,
                "the missions service could not command the fish"
            );
        }
    };
    assert_eq!(outcome.state, CmdState::Acked, "{outcome:?}");
    wait_fish(&fish, 3 * SECOND, "commanded", |s| {
        s.firmware.commands_applied == 1
    })
    .await;

    stop.cancel();
    let _ = bridge.await;
    fish.join().await;
    for s in [viewer, stranger, missions, bridge_session, router] {
        let _ = s.close().await;
    }
}
