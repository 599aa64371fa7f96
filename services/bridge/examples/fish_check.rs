//! Check one fish through a running `shoal bridge`: its link status, its
//! telemetry, and one gait command's outcome. For a real fish after flashing
//! (docs/firmware.md) or an emulated one (firmware/simavr):
//!
//! ```text
//! shoal bridge --fleet-file fleet.toml --listen tcp/127.0.0.1:7447 --no-multicast-scouting &
//! cargo run -p shoal-bridge --example fish_check -- tcp/127.0.0.1:7447 1 \
//!     '{"kind":"swim","frequency_hz":1.0,"amplitude_deg":30.0}'
//! ```
//!
//! Prints the command's outcome, then 3 s of link status and telemetry as they
//! arrive (JSON, one per line), and exits 1 if the command was not acked.

use std::time::{Duration, Instant};

use shoal_proto::keys::Topic;
use shoal_proto::{FishId, Keys};

#[tokio::main]
async fn main() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let mut args = std::env::args().skip(1);
    let endpoint = args.next().unwrap_or_else(|| "tcp/127.0.0.1:7447".into());
    let fish = FishId::new(args.next().map(|s| s.parse()).transpose()?.unwrap_or(1))
        .map_err(|e| format!("fish id: {e}"))?;
    let gait = args
        .next()
        .unwrap_or_else(|| r#"{"kind":"swim","frequency_hz":1.0,"amplitude_deg":30.0}"#.into());

    let mut config = zenoh::Config::default();
    config.insert_json5("mode", r#""client""#)?;
    config.insert_json5("connect/endpoints", &format!(r#"["{endpoint}"]"#))?;
    config.insert_json5("scouting/multicast/enabled", "false")?;
    let session = zenoh::open(config).await?;
    let keys = Keys::new("shoal")?;
    let link = session
        .declare_subscriber(keys.fish(fish, Topic::Link))
        .await?;
    let telemetry = session
        .declare_subscriber(keys.fish(fish, Topic::Telemetry))
        .await?;

    // The command: a Zenoh query on the fish's cmd key, answered with its outcome
    // once the fish has acked (or refused, or the retries ran out).
    let key = keys.fish(fish, Topic::Cmd);
    let deadline = Instant::now() + Duration::from_secs(10);
    let outcome = loop {
        let replies = session
            .get(&key)
            .payload(gait.clone())
            .timeout(Duration::from_secs(8))
            .await?;
        if let Ok(reply) = replies.recv_async().await {
            match reply.result() {
                Ok(sample) => {
                    break String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned()
                }
                Err(e) => {
                    break format!(
                        "error: {}",
                        String::from_utf8_lossy(&e.payload().to_bytes())
                    )
                }
            }
        }
        if Instant::now() > deadline {
            break "no answer from the bridge".into();
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    println!("outcome {outcome}");

    let end = Instant::now() + Duration::from_secs(3);
    while Instant::now() < end {
        tokio::select! {
            Ok(s) = link.recv_async() => println!("link {}", String::from_utf8_lossy(&s.payload().to_bytes())),
            Ok(s) = telemetry.recv_async() => println!("telemetry {}", String::from_utf8_lossy(&s.payload().to_bytes())),
            _ = tokio::time::sleep_until(end.into()) => {}
        }
    }
    let _ = session.close().await;
    std::process::exit(if outcome.contains("\"acked\"") { 0 } else { 1 });
}
