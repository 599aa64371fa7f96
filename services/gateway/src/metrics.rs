//! `/metrics` in the Prometheus text format, every name prefixed `shoal_`: per-fish
//! link counters and twin freshness (from the latest Zenoh samples), missions by
//! state, WebSocket clients, and a latency histogram of the HTTP routes (measured
//! by [`track`], a middleware).

use std::collections::BTreeMap;
use std::fmt::Write;
use std::sync::Mutex;
use std::time::Instant;

use axum::extract::{MatchedPath, Request, State};
use axum::http::{header, HeaderValue, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};

use crate::auth::Reader;
use crate::AppState;

/// Upper bounds of the latency buckets, seconds.
const BUCKETS_S: [f64; 12] = [
    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.5, 2.5,
];

#[derive(Default, Clone)]
struct Histogram {
    counts: [u64; BUCKETS_S.len()],
    count: u64,
    sum_s: f64,
}

/// HTTP request latencies by (method, route, status).
#[derive(Default)]
pub struct HttpMetrics {
    by_route: Mutex<BTreeMap<(String, String, u16), Histogram>>,
}

impl HttpMetrics {
    fn observe(&self, method: &str, route: &str, status: u16, s: f64) {
        let mut m = self.by_route.lock().unwrap_or_else(|e| e.into_inner());
        let h = m
            .entry((method.to_string(), route.to_string(), status))
            .or_default();
        for (i, b) in BUCKETS_S.iter().enumerate() {
            if s <= *b {
                h.counts[i] += 1;
            }
        }
        h.count += 1;
        h.sum_s += s;
    }
}

/// Middleware: time every request, by its route template (not its path, so fish
/// ids and mission ids do not make one series each).
pub async fn track(State(state): State<AppState>, req: Request, next: Next) -> Response {
    let start = Instant::now();
    // The method is a label: only the standard ones, so a client inventing
    // methods cannot create series without limit (routes are templates already,
    // statuses are three digits).
    let method = match req.method().as_str() {
        m @ ("GET" | "HEAD" | "POST" | "PUT" | "DELETE" | "PATCH" | "OPTIONS") => m,
        _ => "other",
    }
    .to_owned();
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|p| p.as_str().to_owned())
        .unwrap_or_else(|| "unmatched".to_owned());
    let resp = next.run(req).await;
    state.inner.http.observe(
        &method,
        &route,
        resp.status().as_u16(),
        start.elapsed().as_secs_f64(),
    );
    resp
}

fn label(s: &str) -> String {
    s.replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

pub async fn metrics(_: Reader, State(state): State<AppState>) -> Response {
    let mut out = String::with_capacity(8192);
    render(&state, &mut out);
    (
        StatusCode::OK,
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        out,
    )
        .into_response()
}

fn render(state: &AppState, out: &mut String) {
    let fleet = &state.inner.fleet;
    let rows = fleet.metric_rows();

    let _ = writeln!(out, "# HELP shoal_fish_known Fish the gateway has seen.");
    let _ = writeln!(out, "# TYPE shoal_fish_known gauge");
    let _ = writeln!(out, "shoal_fish_known {}", rows.len());

    let _ = writeln!(
        out,
        "# HELP shoal_link_up 1 while the fish's radio link is up."
    );
    let _ = writeln!(out, "# TYPE shoal_link_up gauge");
    for r in &rows {
        let _ = writeln!(
            out,
            "shoal_link_up{{fish=\"{}\"}} {}",
            r.id,
            u8::from(r.link_up)
        );
    }
    type Field = fn(&shoal_proto::messages::LinkStatus) -> u64;
    let counters: [(&str, &str, Field); 13] = [
        ("frames_rx", "Valid frames received from the fish.", |l| {
            l.counters.frames_rx
        }),
        ("frames_tx", "Frames sent to the fish.", |l| {
            l.counters.frames_tx
        }),
        (
            "frames_lost",
            "Frames the fish sent that never arrived.",
            |l| l.counters.frames_lost,
        ),
        ("bytes_rx", "Bytes received from the radio.", |l| {
            l.counters.bytes_rx
        }),
        ("bytes_tx", "Bytes sent on the radio.", |l| {
            l.counters.bytes_tx
        }),
        ("framing_errors", "Frames dropped for bad framing.", |l| {
            l.counters.framing_errors
        }),
        ("crc_errors", "Frames dropped for a bad CRC.", |l| {
            l.counters.crc_errors
        }),
        ("mac_rejects", "Frames dropped for a bad MAC.", |l| {
            l.counters.mac_rejects
        }),
        ("replay_rejects", "Frames dropped as replays.", |l| {
            l.counters.replay_rejects
        }),
        ("cmds_sent", "Commands sent.", |l| l.counters.cmds_sent),
        ("cmds_acked", "Commands acknowledged.", |l| {
            l.counters.cmds_acked
        }),
        ("cmds_failed", "Commands never acknowledged.", |l| {
            l.counters.cmds_failed
        }),
        ("retries", "Command retries.", |l| l.counters.retries),
    ];
    for (name, help, get) in counters {
        let _ = writeln!(out, "# HELP shoal_link_{name}_total {help}");
        let _ = writeln!(out, "# TYPE shoal_link_{name}_total counter");
        for r in &rows {
            if let Some(l) = &r.link {
                let _ = writeln!(
                    out,
                    "shoal_link_{name}_total{{fish=\"{}\"}} {}",
                    r.id,
                    get(l)
                );
            }
        }
    }
    let _ = writeln!(
        out,
        "# HELP shoal_fish_battery_volts Battery voltage from telemetry."
    );
    let _ = writeln!(out, "# TYPE shoal_fish_battery_volts gauge");
    for r in &rows {
        if let Some(v) = r.battery_v {
            let _ = writeln!(out, "shoal_fish_battery_volts{{fish=\"{}\"}} {v}", r.id);
        }
    }
    let _ = writeln!(out, "# HELP shoal_twin_states_total Twin states received.");
    let _ = writeln!(out, "# TYPE shoal_twin_states_total counter");
    for r in &rows {
        let _ = writeln!(
            out,
            "shoal_twin_states_total{{fish=\"{}\"}} {}",
            r.id, r.twin_count
        );
    }
    let _ = writeln!(
        out,
        "# HELP shoal_twin_age_seconds Seconds since the latest twin state."
    );
    let _ = writeln!(out, "# TYPE shoal_twin_age_seconds gauge");
    for r in &rows {
        if let Some(a) = r.twin_age_s {
            let _ = writeln!(out, "shoal_twin_age_seconds{{fish=\"{}\"}} {a:.6}", r.id);
        }
    }
    let _ = writeln!(
        out,
        "# HELP shoal_twin_step_interval_seconds Time between the last two twin states of a fish, as received."
    );
    let _ = writeln!(out, "# TYPE shoal_twin_step_interval_seconds gauge");
    for r in &rows {
        if let Some(a) = r.twin_interval_s {
            let _ = writeln!(
                out,
                "shoal_twin_step_interval_seconds{{fish=\"{}\"}} {a:.6}",
                r.id
            );
        }
    }

    let by_state = fleet.missions_by_state();
    let _ = writeln!(
        out,
        "# HELP shoal_missions Missions known to the gateway, by state."
    );
    let _ = writeln!(out, "# TYPE shoal_missions gauge");
    for (s, n) in by_state {
        let _ = writeln!(out, "shoal_missions{{state=\"{s}\"}} {n}");
    }

    let _ = writeln!(
        out,
        "# HELP shoal_stream_clients WebSocket clients on /api/stream."
    );
    let _ = writeln!(out, "# TYPE shoal_stream_clients gauge");
    let _ = writeln!(out, "shoal_stream_clients {}", fleet.clients());

    let _ = writeln!(
        out,
        "# HELP shoal_gateway_samples_total Zenoh samples taken in, by topic and outcome."
    );
    let _ = writeln!(out, "# TYPE shoal_gateway_samples_total counter");
    {
        let s = fleet.samples.lock().unwrap_or_else(|e| e.into_inner());
        for (topic, (ok, bad)) in s.iter() {
            let _ = writeln!(
                out,
                "shoal_gateway_samples_total{{topic=\"{topic}\",outcome=\"ok\"}} {ok}"
            );
            let _ = writeln!(
                out,
                "shoal_gateway_samples_total{{topic=\"{topic}\",outcome=\"unreadable\"}} {bad}"
            );
        }
    }

    let _ = writeln!(
        out,
        "# HELP shoal_http_request_duration_seconds HTTP request latency, by route."
    );
    let _ = writeln!(out, "# TYPE shoal_http_request_duration_seconds histogram");
    let hist = state
        .inner
        .http
        .by_route
        .lock()
        .unwrap_or_else(|e| e.into_inner())
        .clone();
    for ((method, route, status), h) in hist {
        let l = format!(
            "method=\"{}\",route=\"{}\",status=\"{status}\"",
            label(&method),
            label(&route)
        );
        for (i, b) in BUCKETS_S.iter().enumerate() {
            let _ = writeln!(
                out,
                "shoal_http_request_duration_seconds_bucket{{{l},le=\"{b}\"}} {}",
                h.counts[i]
            );
        }
        let _ = writeln!(
            out,
            "shoal_http_request_duration_seconds_bucket{{{l},le=\"+Inf\"}} {}",
            h.count
        );
        let _ = writeln!(
            out,
            "shoal_http_request_duration_seconds_sum{{{l}}} {}",
            h.sum_s
        );
        let _ = writeln!(
            out,
            "shoal_http_request_duration_seconds_count{{{l}}} {}",
            h.count
        );
    }
}
