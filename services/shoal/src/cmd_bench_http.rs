//! `shoal bench http` and `shoal bench ws`: the gateway under load, in one process
//! (the load generator shares the machine's cores with the server, so the numbers
//! are a floor for what a separate client machine would see).
//!
//! - http: N keep-alive HTTP/1.1 connections issue `GET /api/fish/{id}/twin` back to
//!   back for S seconds (a minimal client on a raw TcpStream, so the client costs
//!   little); reports requests/s and latency percentiles.
//! - ws: C WebSocket clients on /api/stream while twin states of F fish are
//!   published on Zenoh at R Hz each; reports events delivered per client and the
//!   publish-to-client latency.

use std::net::SocketAddr;
use std::time::{Duration, Instant};

use anyhow::{bail, Context};
use futures::StreamExt;
use shoal_gateway::{AppState, GatewayConfig, Token};
use shoal_proto::messages::{TwinSnapshot, TwinSource};
use shoal_proto::{FishId, Keys, Topic};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio_util::sync::CancellationToken;

use crate::cmd_bench::private_session;

use shoal_proto::now_s;
use shoal_proto::stats::percentile;

/// A twin state the size the twin service publishes (11 midline points).
fn snapshot(id: FishId, t_s: f64) -> TwinSnapshot {
    TwinSnapshot {
        fish: id,
        t_s,
        tick: 500,
        x_m: 1.0,
        y_m: 0.5,
        heading_deg: 12.5,
        speed_m_s: 0.31,
        speed_bl_s: 1.0,
        yaw_rate_deg_s: 3.0,
        servo_deg: 20.1,
        phi_deg: 40.2,
        theta_deg: [1.0, 2.0, 3.0],
        midline_m: (0..11)
            .map(|i| [1.0 - 0.031 * f64::from(i), 0.5 + 0.001 * f64::from(i)])
            .collect(),
        strouhal: 0.39,
        reynolds: 2.1e5,
        froude_efficiency: 0.86,
        tail_amplitude_pp_m: 0.08,
        source: TwinSource::Confirmed,
        estimate: None,
        moment: None,
    }
}

struct Served {
    addr: SocketAddr,
    session: zenoh::Session,
    state: AppState,
    stop: CancellationToken,
    server: tokio::task::JoinHandle<()>,
}

async fn serve_gateway(shutdown: &CancellationToken) -> anyhow::Result<Served> {
    let session = private_session().await?;
    let token = Token::new(format!("bench-{:032x}", rand_u128())).map_err(anyhow::Error::msg)?;
    let config = GatewayConfig::new("127.0.0.1:0".parse()?, token);
    let stop = shutdown.child_token();
    let state = AppState::connect(config, session.clone(), stop.clone()).await?;
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = listener.local_addr()?;
    let (st, sp) = (state.clone(), stop.clone());
    let server = tokio::spawn(async move {
        if let Err(e) = shoal_gateway::serve(st, listener, sp).await {
            tracing::error!("gateway: {e}");
        }
    });
    Ok(Served {
        addr,
        session,
        state,
        stop,
        server,
    })
}

fn rand_u128() -> u128 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u128(Instant::now().elapsed().as_nanos());
    (u128::from(h.finish()) << 64) | u128::from(std::process::id())
}

async fn publish_twins(served: &Served, fish: u8) -> anyhow::Result<()> {
    let keys = Keys::default();
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        for i in 1..=fish {
            let id = FishId::new(i)?;
            let body = serde_json::to_vec(&snapshot(id, now_s()))?;
            served
                .session
                .put(keys.fish(id, Topic::Twin), body)
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
        }
        if served.state.fleet().ids().len() == usize::from(fish) {
            return Ok(());
        }
        if Instant::now() > deadline {
            bail!("the gateway never saw the twin states it was sent");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// One keep-alive connection: requests back to back until `until`; latencies in us.
async fn http_client(addr: SocketAddr, fish: u8, until: Instant) -> anyhow::Result<Vec<u32>> {
    let mut s = TcpStream::connect(addr).await?;
    s.set_nodelay(true)?;
    let mut lat = Vec::with_capacity(100_000);
    let mut buf = vec![0u8; 16 * 1024];
    let mut n = 0u64;
    while Instant::now() < until {
        let id = (n % u64::from(fish)) as u8 + 1;
        n += 1;
        let req = format!("GET /api/fish/{id}/twin HTTP/1.1\r\nHost: bench\r\n\r\n");
        let t0 = Instant::now();
        s.write_all(req.as_bytes()).await?;
        // Read the head, then exactly Content-Length bytes of body.
        let mut have = 0usize;
        let (head_end, body_len) = loop {
            let r = s.read(&mut buf[have..]).await?;
            if r == 0 {
                bail!("the gateway closed the connection");
            }
            have += r;
            if let Some(p) = buf[..have].windows(4).position(|w| w == b"\r\n\r\n") {
                let head = std::str::from_utf8(&buf[..p]).context("response head")?;
                if !head.starts_with("HTTP/1.1 200") {
                    bail!("unexpected answer: {}", head.lines().next().unwrap_or(""));
                }
                let len = head
                    .lines()
                    .find_map(|l| {
                        let (k, v) = l.split_once(':')?;
                        k.eq_ignore_ascii_case("content-length")
                            .then(|| v.trim().parse::<usize>().ok())
                            .flatten()
                    })
                    .context("no content-length")?;
                break (p + 4, len);
            }
        };
        while have < head_end + body_len {
            let r = s.read(&mut buf[have..]).await?;
            if r == 0 {
                bail!("the gateway closed the connection mid-body");
            }
            have += r;
        }
        lat.push(t0.elapsed().as_micros().min(u128::from(u32::MAX)) as u32);
    }
    Ok(lat)
}

pub async fn http(
    seconds: f64,
    connections: usize,
    fish: u8,
    wrk: Option<std::path::PathBuf>,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        seconds > 0.0 && seconds <= 600.0,
        "--seconds {seconds} must be within 0..=600"
    );
    anyhow::ensure!(
        (1..=512).contains(&connections),
        "--connections {connections} must be within 1..=512"
    );
    anyhow::ensure!(
        (1..=250).contains(&fish),
        "--fish {fish} must be within 1..=250"
    );
    let served = serve_gateway(&shutdown).await?;
    publish_twins(&served, fish).await?;
    if let Some(wrk) = wrk {
        // wrk drives one URL: fish 1's twin. Its report goes to stdout as is.
        let url = format!("http://{}/api/fish/1/twin", served.addr);
        let args = vec![
            "-t2".to_string(),
            format!("-c{connections}"),
            format!("-d{}s", seconds.ceil()),
            "--latency".to_string(),
            url,
        ];
        let out = tokio::task::spawn_blocking(move || {
            std::process::Command::new(&wrk).args(&args).output()
        })
        .await?
        .context("running wrk")?;
        print!("{}", String::from_utf8_lossy(&out.stdout));
        eprint!("{}", String::from_utf8_lossy(&out.stderr));
        served.stop.cancel();
        let _ = served.server.await;
        let _ = served.session.close().await;
        anyhow::ensure!(out.status.success(), "wrk failed: {}", out.status);
        return Ok(());
    }
    // Warm up for half a second, then measure.
    let warm = Instant::now() + Duration::from_millis(500);
    let _ = http_client(served.addr, fish, warm).await?;
    let start = Instant::now();
    let until = start + Duration::from_secs_f64(seconds);
    let tasks: Vec<_> = (0..connections)
        .map(|_| tokio::spawn(http_client(served.addr, fish, until)))
        .collect();
    let mut all = Vec::new();
    for t in tasks {
        all.extend(t.await??);
    }
    let elapsed = start.elapsed().as_secs_f64();
    // Latencies were kept in microseconds; reported in milliseconds.
    let mut all_ms: Vec<f64> = all.iter().map(|&us| f64::from(us) / 1e3).collect();
    let result = serde_json::json!({
        "bench": "http_get_twin",
        "connections": connections,
        "fish": fish,
        "seconds": elapsed,
        "requests": all.len(),
        "requests_per_s": (all.len() as f64 / elapsed).round(),
        "latency_ms": {
            "p50": percentile(&mut all_ms, 0.50),
            "p90": percentile(&mut all_ms, 0.90),
            "p99": percentile(&mut all_ms, 0.99),
            "p999": percentile(&mut all_ms, 0.999),
            "max": percentile(&mut all_ms, 1.0),
        },
        "cores": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
    });
    println!("{result}");
    served.stop.cancel();
    let _ = served.server.await;
    let _ = served.session.close().await;
    Ok(())
}

pub async fn ws(
    seconds: f64,
    clients: usize,
    fish: u8,
    rate_hz: f64,
    shutdown: CancellationToken,
) -> anyhow::Result<()> {
    anyhow::ensure!(
        seconds > 0.0 && seconds <= 600.0,
        "--seconds {seconds} must be within 0..=600"
    );
    anyhow::ensure!(
        (1..=1000).contains(&clients),
        "--clients {clients} must be within 1..=1000"
    );
    anyhow::ensure!(
        (1..=250).contains(&fish),
        "--fish {fish} must be within 1..=250"
    );
    anyhow::ensure!(
        rate_hz > 0.0 && rate_hz <= 1000.0,
        "--rate-hz {rate_hz} must be within 0..=1000"
    );
    let served = serve_gateway(&shutdown).await?;
    publish_twins(&served, fish).await?;
    let url = format!("ws://{}/api/stream", served.addr);
    let until = Instant::now() + Duration::from_secs_f64(seconds + 1.0);
    // Count only states published from here on (not the catch-up ones on connect).
    let measure_start = now_s();
    let mut readers = Vec::new();
    for _ in 0..clients {
        let (mut ws, _) = tokio_tungstenite::connect_async(&url)
            .await
            .with_context(|| format!("connecting to {url}"))?;
        readers.push(tokio::spawn(async move {
            // (twin events, lagged events missed, latencies us)
            let mut got = 0u64;
            let mut missed = 0u64;
            let mut lat: Vec<u32> = Vec::new();
            while let Ok(Some(Ok(m))) = tokio::time::timeout_at(until.into(), ws.next()).await {
                let tokio_tungstenite::tungstenite::Message::Text(t) = m else {
                    continue;
                };
                let Ok(v) = serde_json::from_str::<serde_json::Value>(&t) else {
                    continue;
                };
                match v["type"].as_str() {
                    Some("twin") => {
                        if let Some(sent) = v["data"]["t_s"].as_f64() {
                            if sent >= measure_start {
                                got += 1;
                                lat.push(((now_s() - sent) * 1e6).clamp(0.0, 4e9) as u32);
                            }
                        }
                    }
                    Some("lagged") => missed += v["missed"].as_u64().unwrap_or(0),
                    _ => {}
                }
            }
            (got, missed, lat)
        }));
    }
    // Publish F fish at R Hz each for S seconds, as the twin service would.
    let keys = Keys::default();
    let period = Duration::from_secs_f64(1.0 / rate_hz);
    let mut tick = tokio::time::interval(period);
    let start = Instant::now();
    let mut published = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        tick.tick().await;
        for i in 1..=fish {
            let id = FishId::new(i)?;
            let body = serde_json::to_vec(&snapshot(id, now_s()))?;
            served
                .session
                .put(keys.fish(id, Topic::Twin), body)
                .await
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            published += 1;
        }
    }
    let mut per_client = Vec::new();
    let mut missed = 0;
    let mut lat = Vec::new();
    for r in readers {
        let (g, m, l) = r.await?;
        per_client.push(g);
        missed += m;
        lat.extend(l);
    }
    let mut lat_ms: Vec<f64> = lat.iter().map(|&us| f64::from(us) / 1e3).collect();
    let min = per_client.iter().min().copied().unwrap_or(0);
    let result = serde_json::json!({
        "bench": "ws_fanout",
        "clients": clients,
        "fish": fish,
        "rate_hz_per_fish": rate_hz,
        "seconds": seconds,
        "published": published,
        "events_per_s_to_all_clients": ((published * clients as u64) as f64 / seconds).round(),
        "delivered_min_per_client": min,
        "delivered_fraction_min": min as f64 / published.max(1) as f64,
        "lagged_missed": missed,
        "latency_ms": {
            "p50": percentile(&mut lat_ms, 0.50),
            "p99": percentile(&mut lat_ms, 0.99),
            "max": percentile(&mut lat_ms, 1.0),
        },
    });
    println!("{result}");
    served.stop.cancel();
    let _ = served.server.await;
    let _ = served.session.close().await;
    Ok(())
}
