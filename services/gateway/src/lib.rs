//! shoal-gateway: The operator surface: axum REST API, WebSocket stream, dashboard. (Being built.)
