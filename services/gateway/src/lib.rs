//! shoal-gateway: the operator surface. An axum REST API (DESIGN §6), a WebSocket
//! stream of twin, link and mission events, Prometheus metrics, and the dashboard
//! (web-ui/, embedded), all fed from Zenoh.
//!
//! The gateway holds no fleet state of its own beyond a cache of the latest sample
//! of each key: twin states come from the twin service (`{root}/fish/*/twin`), link
//! and telemetry from the bridges, observed poses from a tank tracker, missions
//! from the missions service (its queryables `{root}/missions/{new,list,abort}` and
//! status changes on `{root}/fish/*/mission`). The e-stop is a put on
//! `{root}/fleet/estop`.
//!
//! # Layout
//! - [`run`] / [`serve`]: the service: Zenoh ingest, HTTP server, graceful shutdown.
//! - `server`: hyper's HTTP/1.1 driver with timeouts, half-close and a
//!   connection limit; `tls`: rustls, when a certificate is configured.
//! - [`app`]: the router (tests call `app(state).oneshot(request)`).
//! - `api`: the REST handlers and their types; `openapi`: the document.
//! - `auth`: bearer tokens, compared in constant time.
//! - `fleet`: the cache of the latest samples per fish, and the event stream.
//! - `missions`: the missions service's queryables, seen from here.
//! - `validate`: request checks done before anything reaches Zenoh.
//! - `stream`: the WebSocket; `metrics`: `/metrics`; `ui`: the dashboard files.
//!
//! # Known limitations
//! - Mission reads (`GET /api/missions...`) ask the missions service each time; when
//!   it is down they answer 503 rather than from the gateway's cache.
//! - `GET /api/missions/{id}` lists every mission and picks one (the contract has no
//!   by-id query).
//! - The twin step time is not in the twin state; `/metrics` shows the interval
//!   between twin states as received instead.

pub mod api;
pub mod auth;
pub mod fleet;
mod metrics;
mod missions;
pub mod openapi;
pub mod problem;
pub mod server;
mod stream;
pub mod tls;
mod ui;
pub mod validate;

use std::net::SocketAddr;
use std::sync::Arc;
use std::time::{Duration, Instant};

use axum::http::StatusCode;
use axum::response::IntoResponse;
use axum::routing::{delete, get, post};
use axum::Router;
use shoal_proto::{Keys, Topic};
use tokio::net::TcpListener;
use tokio_util::sync::CancellationToken;
use zenoh::Session;

pub use auth::Token;
pub use fleet::Fleet;
pub use problem::Problem;

/// Who may read and write.
#[derive(Debug, Clone)]
pub struct AuthConfig {
    /// Needed for every write (missions, abort, e-stop).
    pub operator: Token,
    /// May read when reads need a token; refused (403) for writes.
    pub viewer: Option<Token>,
    /// Reads need the viewer (or operator) token; otherwise reads are open.
    pub reads_need_token: bool,
}

#[derive(Debug, Clone)]
pub struct GatewayConfig {
    /// Where the HTTP server listens.
    pub http: SocketAddr,
    pub auth: AuthConfig,
    /// The fleet's key root.
    pub keys: Keys,
    /// How long to wait for the missions service before answering 503.
    pub missions_timeout: Duration,
    /// A fish whose link status is older than this counts as lost (the bridge
    /// reports every second).
    pub link_stale: Duration,
    /// Timeouts and limits of the HTTP server.
    pub limits: server::ServerLimits,
    /// Serve HTTPS with this certificate and key (None: plain HTTP, for
    /// loopback or behind a TLS reverse proxy).
    pub tls: Option<tls::TlsFiles>,
}

impl GatewayConfig {
    pub fn new(http: SocketAddr, operator: Token) -> Self {
        GatewayConfig {
            http,
            auth: AuthConfig {
                operator,
                viewer: None,
                reads_need_token: false,
            },
            keys: Keys::default(),
            missions_timeout: Duration::from_secs(3),
            link_stale: Duration::from_secs(3),
            limits: server::ServerLimits::default(),
            tls: None,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum GatewayError {
    #[error("cannot listen on {addr}: {source}")]
    Bind {
        addr: SocketAddr,
        source: std::io::Error,
    },
    #[error("the HTTP server failed: {0}")]
    Serve(std::io::Error),
    #[error("zenoh: {0}")]
    Zenoh(zenoh::Error),
    #[error("{0}")]
    Tls(String),
}

/// Everything a handler needs; cheap to clone.
#[derive(Clone)]
pub struct AppState {
    inner: Arc<Inner>,
}

struct Inner {
    config: GatewayConfig,
    session: Session,
    fleet: Arc<Fleet>,
    http: metrics::HttpMetrics,
    started: Instant,
    /// Ends WebSocket streams (graceful shutdown waits for them).
    shutdown: CancellationToken,
    /// The tank the missions service published (`{root}/config/tank`), once it has.
    tank: std::sync::RwLock<Option<shoal_proto::Tank>>,
    /// The e-stop latch the missions service published (`{root}/missions/estop`).
    latch: std::sync::RwLock<Option<shoal_proto::messages::EstopLatch>>,
}

impl AppState {
    /// State fed from `session`: declares the subscribers and starts the ingest
    /// tasks (they stop with `shutdown`), and asks the twin service and the missions
    /// service for what they already know, so a gateway started late is not blank.
    pub async fn connect(
        config: GatewayConfig,
        session: Session,
        shutdown: CancellationToken,
    ) -> Result<AppState, GatewayError> {
        let fleet = Arc::new(Fleet::new(config.link_stale));
        for topic in [
            Topic::Twin,
            Topic::Link,
            Topic::Telemetry,
            Topic::Observed,
            Topic::Mission,
        ] {
            let sub = session
                .declare_subscriber(config.keys.every_fish(topic))
                .await
                .map_err(GatewayError::Zenoh)?;
            let fleet = fleet.clone();
            let keys = config.keys.clone();
            let stop = shutdown.clone();
            tokio::spawn(async move {
                loop {
                    tokio::select! {
                        _ = stop.cancelled() => break,
                        s = sub.recv_async() => {
                            let Ok(s) = s else { break };
                            if let Some((id, t)) = keys.parse_fish_key(s.key_expr().as_str()) {
                                if t == topic {
                                    fleet.ingest(id, t, &s.payload().to_bytes());
                                }
                            }
                        }
                    }
                }
            });
        }
        let state = AppState {
            inner: Arc::new(Inner {
                config,
                session,
                fleet,
                http: metrics::HttpMetrics::default(),
                started: Instant::now(),
                shutdown,
                tank: std::sync::RwLock::new(None),
                latch: std::sync::RwLock::new(None),
            }),
        };
        let latch_sub = state
            .inner
            .session
            .declare_subscriber(state.inner.config.keys.missions_estop())
            .await
            .map_err(GatewayError::Zenoh)?;
        let (s3, stop3) = (state.clone(), state.inner.shutdown.clone());
        tokio::spawn(async move {
            loop {
                tokio::select! {
                    _ = stop3.cancelled() => break,
                    sample = latch_sub.recv_async() => {
                        let Ok(sample) = sample else { break };
                        if let Ok(l) = serde_json::from_slice(&sample.payload().to_bytes()) {
                            s3.set_latch(l);
                        }
                    }
                }
            }
        });
        // The camera tracker's status, for `GET /api/tracker` and the stream.
        let tracker_sub = state
            .inner
            .session
            .declare_subscriber(state.inner.config.keys.tracker_status())
            .await
            .map_err(GatewayError::Zenoh)?;
        let (s4, stop4) = (state.clone(), state.inner.shutdown.clone());
        tokio::spawn(async move {
            loop {
                tokio::select! {
                    _ = stop4.cancelled() => break,
                    sample = tracker_sub.recv_async() => {
                        let Ok(sample) = sample else { break };
                        s4.inner.fleet.ingest_tracker(&sample.payload().to_bytes());
                    }
                }
            }
        });
        // The tank: latched by the missions service (a put, and a queryable).
        let tank_sub = state
            .inner
            .session
            .declare_subscriber(state.inner.config.keys.config_tank())
            .await
            .map_err(GatewayError::Zenoh)?;
        let (s2, stop) = (state.clone(), state.inner.shutdown.clone());
        tokio::spawn(async move {
            loop {
                tokio::select! {
                    _ = stop.cancelled() => break,
                    sample = tank_sub.recv_async() => {
                        let Ok(sample) = sample else { break };
                        s2.learn_tank(&sample.payload().to_bytes());
                    }
                }
            }
        });
        tokio::spawn(state.clone().catch_up());
        tokio::spawn(state.clone().ask_for_the_tank());
        Ok(state)
    }

    /// Until the missions service has said its tank, ask for it every second:
    /// its put at start can miss a subscriber its session does not know of yet
    /// (declarations propagate asynchronously), and a missions service that
    /// starts after the gateway is only heard that way.
    async fn ask_for_the_tank(self) {
        let inner = &self.inner;
        while !inner.shutdown.is_cancelled() && !self.tank().1 {
            if let Ok(replies) = inner
                .session
                .get(inner.config.keys.config_tank())
                .timeout(Duration::from_secs(1))
                .await
            {
                while let Ok(reply) = replies.recv_async().await {
                    if let Ok(s) = reply.result() {
                        self.learn_tank(&s.payload().to_bytes());
                    }
                }
            }
            tokio::select! {
                _ = inner.shutdown.cancelled() => break,
                _ = tokio::time::sleep(Duration::from_secs(1)) => {}
            }
        }
    }

    /// The tank to check missions against, and whether the missions service
    /// said it (else the default).
    pub fn tank(&self) -> (shoal_proto::Tank, bool) {
        match *self.inner.tank.read().unwrap_or_else(|p| p.into_inner()) {
            Some(t) => (t, true),
            None => (shoal_proto::Tank::default(), false),
        }
    }

    /// The e-stop latch, as the missions service last said.
    pub fn latch(&self) -> Option<shoal_proto::messages::EstopLatch> {
        self.inner
            .latch
            .read()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    fn set_latch(&self, l: shoal_proto::messages::EstopLatch) {
        *self.inner.latch.write().unwrap_or_else(|p| p.into_inner()) = Some(l);
    }

    fn learn_tank(&self, json: &[u8]) {
        match serde_json::from_slice::<shoal_proto::Tank>(json) {
            Ok(t) if t.validate().is_ok() => {
                *self.inner.tank.write().unwrap_or_else(|p| p.into_inner()) = Some(t);
            }
            Ok(t) => tracing::warn!("ignoring a published tank that is not one: {t:?}"),
            Err(e) => tracing::warn!("ignoring an unreadable published tank: {e}"),
        }
    }

    /// Late joiner: the e-stop latch, the latest twin of every fish, and every
    /// known mission (the tank: [`AppState::ask_for_the_tank`]).
    async fn catch_up(self) {
        let inner = &self.inner;
        if let Ok(l) = crate::missions::latch(
            &inner.session,
            &inner.config.keys.missions_estop(),
            Duration::from_secs(2),
        )
        .await
        {
            self.set_latch(l);
        }
        let twins = inner.config.keys.every_fish(Topic::Twin);
        if let Ok(replies) = inner
            .session
            .get(&twins)
            .timeout(Duration::from_secs(2))
            .await
        {
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(s) = reply.result() {
                    if let Some((id, Topic::Twin)) =
                        inner.config.keys.parse_fish_key(s.key_expr().as_str())
                    {
                        inner.fleet.ingest(id, Topic::Twin, &s.payload().to_bytes());
                    }
                }
            }
        }
        if let Ok(ms) = missions::list(
            &inner.session,
            &inner.config.keys.missions_list(),
            Duration::from_secs(2),
        )
        .await
        {
            inner.fleet.remember_missions(&ms);
        }
    }

    pub fn fleet(&self) -> &Fleet {
        &self.inner.fleet
    }
}

async fn not_found() -> axum::response::Response {
    Problem::not_found("no such route: see /api/openapi.json for the routes").into_response()
}

async fn method_not_allowed() -> axum::response::Response {
    Problem::new(
        StatusCode::METHOD_NOT_ALLOWED,
        "this route does not take that method: see /api/openapi.json",
    )
    .into_response()
}

/// The router: exactly the routes of DESIGN §6, and the dashboard's files.
pub fn app(state: AppState) -> Router {
    Router::new()
        .route("/api/health", get(api::health))
        .route("/api/fish", get(api::list_fish))
        .route("/api/fish/{id}", get(api::get_fish))
        .route("/api/fish/{id}/twin", get(api::get_twin))
        .route("/api/fish/{id}/missions", post(api::post_fish_mission))
        .route("/api/fish/{id}/predict", post(api::post_fish_predict))
        .route("/api/missions", get(api::list_missions))
        .route(
            "/api/missions/{mission_id}",
            get(api::get_mission).merge(delete(api::abort_mission)),
        )
        .route("/api/fleet/missions", post(api::post_fleet_mission))
        .route("/api/fleet/estop", post(api::estop))
        .route("/api/fleet/estop/reset", post(api::reset_estop))
        .route("/api/config", get(api::config))
        .route("/api/tracker", get(api::tracker))
        .route("/api/camera/still", get(api::camera_still))
        .route("/api/camera/calibration", post(api::camera_calibration))
        .route("/api/logs", get(api::list_logs))
        .route("/api/logs/{name}", get(api::download_log))
        .route("/api/logs/{name}/timeline", get(api::log_timeline))
        .route("/api/stream", get(stream::stream))
        .route("/api/openapi.json", get(api::openapi))
        .route("/metrics", get(metrics::metrics))
        .merge(ui::routes())
        .fallback(not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(axum::middleware::from_fn_with_state(
            state.inner.config.limits,
            server::buffer_bodies,
        ))
        .layer(axum::middleware::from_fn_with_state(
            state.clone(),
            metrics::track,
        ))
        .with_state(state)
}

/// Serve on `listener` until `shutdown`; WebSocket streams close first.
pub async fn serve(
    state: AppState,
    listener: TcpListener,
    shutdown: CancellationToken,
) -> Result<(), GatewayError> {
    let limits = state.inner.config.limits;
    let tls = match &state.inner.config.tls {
        Some(files) => Some(tls::acceptor(files).map_err(GatewayError::Tls)?),
        None => None,
    };
    let router = app(state);
    match tls {
        None => server::serve(
            router,
            listener,
            limits,
            shutdown,
            |tcp| async move { Ok(tcp) },
        )
        .await
        .map_err(GatewayError::Serve),
        Some(acceptor) => server::serve(router, listener, limits, shutdown, move |tcp| {
            let acceptor = acceptor.clone();
            async move { acceptor.accept(tcp).await }
        })
        .await
        .map_err(GatewayError::Serve),
    }
}

/// Run the gateway until `shutdown` is cancelled.
pub async fn run(
    config: GatewayConfig,
    session: Session,
    shutdown: CancellationToken,
) -> Result<(), GatewayError> {
    let addr = config.http;
    let listener = TcpListener::bind(addr)
        .await
        .map_err(|source| GatewayError::Bind { addr, source })?;
    let local = listener.local_addr().unwrap_or(addr);
    // A bad certificate is found before the service starts, not at the first client.
    if let Some(files) = &config.tls {
        tls::acceptor(files).map_err(GatewayError::Tls)?;
    }
    let scheme = if config.tls.is_some() {
        "https"
    } else {
        "http"
    };
    let state = AppState::connect(config, session, shutdown.clone()).await?;
    tracing::info!("gateway listening on {scheme}://{local}/");
    serve(state, listener, shutdown).await
}
