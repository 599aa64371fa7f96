//! The dashboard (web-ui/), embedded in the binary so it works in a tank hall with
//! no internet. Plain files, no build step.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

const INDEX_HTML: &str = include_str!("../../../web-ui/index.html");
const APP_JS: &str = include_str!("../../../web-ui/app.js");
const STYLE_CSS: &str = include_str!("../../../web-ui/style.css");

/// Only our own scripts and styles; the page talks to this origin alone.
const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'";

fn file(body: &'static str, content_type: &'static str) -> Response {
    let mut r = (StatusCode::OK, body).into_response();
    let h = r.headers_mut();
    h.insert(header::CONTENT_TYPE, HeaderValue::from_static(content_type));
    h.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(CSP),
    );
    // The token lives in the URL fragment; never leak the URL elsewhere.
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    r
}

pub async fn index() -> Response {
    file(INDEX_HTML, "text/html; charset=utf-8")
}

pub async fn app_js() -> Response {
    file(APP_JS, "text/javascript; charset=utf-8")
}

pub async fn style_css() -> Response {
    file(STYLE_CSS, "text/css; charset=utf-8")
}
