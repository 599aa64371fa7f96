//! The deployment files: docker-compose.yml validates offline with Debian's
//! docker-compose 1.29 (no Docker engine needed), for every profile, and names
//! the services the README describes. scripts/test installs docker-compose.

use std::path::PathBuf;
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn compose(args: &[&str]) -> std::process::Output {
    Command::new("docker-compose")
        .arg("-f")
        .arg(repo().join("docker-compose.yml"))
        .args(args)
        .env("SHOAL_OPERATOR_TOKEN", "test-token")
        .output()
        .expect("docker-compose is installed (scripts/test installs it)")
}

#[test]
fn compose_file_is_valid_for_every_profile() {
    for profile in [None, Some("sim"), Some("radio"), Some("tls")] {
        let mut args = Vec::new();
        if let Some(p) = profile {
            args.extend(["--profile", p]);
        }
        args.extend(["config", "-q"]);
        let out = compose(&args);
        assert!(
            out.status.success(),
            "profile {profile:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn compose_defines_every_service() {
    let out = compose(&[
        "--profile",
        "sim",
        "--profile",
        "radio",
        "config",
        "--services",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let services = String::from_utf8_lossy(&out.stdout);
    for s in [
        "router", "bridge", "twin", "missions", "gateway", "recorder", "sim",
    ] {
        assert!(
            services.lines().any(|l| l.trim() == s),
            "no service {s} in {services}"
        );
    }
}

#[test]
fn the_gateway_refuses_to_start_without_an_operator_token() {
    let out = Command::new("docker-compose")
        .arg("-f")
        .arg(repo().join("docker-compose.yml"))
        .args(["config", "-q"])
        .env_remove("SHOAL_OPERATOR_TOKEN")
        .output()
        .expect("docker-compose");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("SHOAL_OPERATOR_TOKEN"));
}
