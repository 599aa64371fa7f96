//! The dashboard (web-ui/), embedded in the binary so it works in a tank hall with
//! no internet. Plain files, no build step.

use axum::http::{header, HeaderValue, StatusCode};
use axum::response::{IntoResponse, Response};

/// Every file of the dashboard: its path, its text and its type. The page
/// is a set of ES modules (app.js imports the others), so each is served at
/// its own path.
pub const FILES: &[(&str, &str, &str)] = &[
    (
        "/index.html",
        include_str!("../../../web-ui/index.html"),
        HTML,
    ),
    ("/style.css", include_str!("../../../web-ui/style.css"), CSS),
    ("/app.js", include_str!("../../../web-ui/app.js"), JS),
    ("/api.js", include_str!("../../../web-ui/api.js"), JS),
    ("/health.js", include_str!("../../../web-ui/health.js"), JS),
    ("/fleet.js", include_str!("../../../web-ui/fleet.js"), JS),
    ("/tank.js", include_str!("../../../web-ui/tank.js"), JS),
    ("/replay.js", include_str!("../../../web-ui/replay.js"), JS),
    ("/plots.js", include_str!("../../../web-ui/plots.js"), JS),
    ("/drive.js", include_str!("../../../web-ui/drive.js"), JS),
    ("/events.js", include_str!("../../../web-ui/events.js"), JS),
    ("/draw.js", include_str!("../../../web-ui/draw.js"), JS),
    (
        "/calibrate.js",
        include_str!("../../../web-ui/calibrate.js"),
        JS,
    ),
    (
        "/favicon.svg",
        include_str!("../../../web-ui/favicon.svg"),
        SVG,
    ),
];

const HTML: &str = "text/html; charset=utf-8";
const CSS: &str = "text/css; charset=utf-8";
const JS: &str = "text/javascript; charset=utf-8";
const SVG: &str = "image/svg+xml";

/// Only our own scripts and styles; the page talks to this origin alone.
const CSP: &str = "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data: blob:; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'";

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

/// The routes of the dashboard's files, `/` being the page.
pub fn routes<S: Clone + Send + Sync + 'static>() -> axum::Router<S> {
    let mut router =
        axum::Router::new().route("/", axum::routing::get(|| async { page("/index.html") }));
    for &(path, _, _) in FILES {
        router = router.route(path, axum::routing::get(move || async move { page(path) }));
    }
    router
}

fn page(path: &str) -> Response {
    match FILES.iter().find(|(p, _, _)| *p == path) {
        Some(&(_, body, content_type)) => file(body, content_type),
        None => StatusCode::NOT_FOUND.into_response(),
    }
}

#[cfg(test)]
mod tests {
    use super::FILES;

    fn served(path: &str) -> bool {
        FILES.iter().any(|(p, _, _)| *p == path)
    }

    /// Every module an ES module imports, and every file the page links, is
    /// one the gateway serves: a file added to web-ui/ but not to FILES would
    /// be a 404 and a blank page.
    #[test]
    fn every_file_the_page_asks_for_is_served() {
        for (path, body, kind) in FILES {
            let mut asked = Vec::new();
            for line in body.lines() {
                let line = line.trim();
                if let Some(rest) = line.strip_prefix("import ") {
                    if let Some(from) = rest.split("from \"./").nth(1) {
                        asked.push(format!("/{}", from.split('"').next().unwrap_or("")));
                    }
                }
                for attr in ["src=\"", "href=\""] {
                    for part in line.split(attr).skip(1) {
                        asked.push(format!("/{}", part.split('"').next().unwrap_or("")));
                    }
                }
            }
            for a in asked {
                assert!(served(&a), "{path} asks for {a}, which is not in ui::FILES");
            }
            if kind.contains("javascript") || kind.contains("html") || kind.contains("css") {
                assert!(
                    !body.contains("http://") && !body.contains("https://"),
                    "{path} loads something from outside"
                );
            }
        }
    }
}
