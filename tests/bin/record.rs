//! A recorder as its own process, for the crash tests (a test cannot SIGKILL a
//! task): `shoal-test-record DIR PORT FLUSH_S` listens for Zenoh peers on
//! tcp/127.0.0.1:PORT and records `shoal/**` into DIR until SIGTERM or SIGINT
//! (or SIGKILL, which is the point).

use std::time::Duration;

use shoal_recorder::RecorderConfig;
use tokio_util::sync::CancellationToken;

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 4 {
        eprintln!("usage: shoal-test-record DIR PORT FLUSH_S");
        std::process::exit(2);
    }
    let port: u16 = args[2].parse().expect("PORT");
    let flush: f64 = args[3].parse().expect("FLUSH_S");
    let mut c = zenoh::Config::default();
    c.insert_json5("mode", r#""peer""#).unwrap();
    c.insert_json5("scouting/multicast/enabled", "false")
        .unwrap();
    c.insert_json5("scouting/gossip/enabled", "false").unwrap();
    c.insert_json5("listen/endpoints", &format!(r#"["tcp/127.0.0.1:{port}"]"#))
        .unwrap();
    shoal_recorder::enable_timestamping(&mut c).unwrap();
    let session = zenoh::open(c).await.expect("zenoh session");
    let mut config = RecorderConfig::new(&args[1]);
    config.flush_every = Duration::from_secs_f64(flush);
    config.status_every = Duration::from_millis(200);
    let shutdown = CancellationToken::new();
    let s = shutdown.clone();
    tokio::spawn(async move {
        let mut term =
            tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).unwrap();
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        s.cancel();
    });
    let status = shoal_recorder::run(config, session, shutdown)
        .await
        .expect("recorder");
    println!("{}", serde_json::to_string(&status).unwrap());
}
