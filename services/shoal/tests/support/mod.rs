//! What the tests that run `shoal` as child processes share: a free port, a
//! set of children killed however the test ends, a blocking HTTP/1.1 request,
//! and polling until a condition holds.

#![allow(dead_code)] // each test file uses its own subset

use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Every child is killed when the test ends, however it ends.
pub struct Procs(pub Vec<(String, Child)>);

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Procs {
    /// Start `shoal` with `args` and `env`, its stderr to `logs/{name}.log`.
    pub fn spawn_shoal(
        &mut self,
        name: &str,
        args: &[String],
        env: &[(&str, &str)],
        logs: &Path,
    ) -> u32 {
        let log = std::fs::File::create(logs.join(format!("{name}.log"))).unwrap();
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_shoal"));
        cmd.args(args).env("RUST_LOG", "info,zenoh=warn");
        for (k, v) in env {
            cmd.env(k, v);
        }
        let child = cmd
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .unwrap_or_else(|e| panic!("start {name}: {e}"));
        let pid = child.id();
        self.0.push((name.to_string(), child));
        pid
    }

    pub fn pid(&self, name: &str) -> u32 {
        self.0
            .iter()
            .find(|(n, _)| n == name)
            .expect("a process of that name")
            .1
            .id()
    }

    pub fn take(&mut self, name: &str) -> Child {
        let i = self
            .0
            .iter()
            .position(|(n, _)| n == name)
            .expect("a process of that name");
        self.0.remove(i).1
    }

    /// Every process is still running; one that exited is reported with its log.
    pub fn all_alive(&mut self, logs: &Path) {
        for (name, c) in &mut self.0 {
            if let Ok(Some(status)) = c.try_wait() {
                let log = std::fs::read_to_string(logs.join(format!("{name}.log")));
                panic!("{name} exited ({status}): {}", log.unwrap_or_default());
            }
        }
    }
}

/// A blocking HTTP/1.1 request (Connection: close), with `token` as the bearer
/// if given: the status (0 if the server cannot be reached) and the body.
pub fn http(
    port: u16,
    method: &str,
    path: &str,
    body: Option<&str>,
    token: Option<&str>,
) -> (u16, String) {
    let Ok(mut s) = TcpStream::connect(("127.0.0.1", port)) else {
        return (0, String::new());
    };
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let body = body.unwrap_or("");
    let auth = token
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    let req = format!(
        "{method} {path} HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n{auth}\
         Content-Type: application/json\r\nContent-Length: {}\r\n\r\n{body}",
        body.len()
    );
    if s.write_all(req.as_bytes()).is_err() {
        return (0, String::new());
    }
    let mut raw = String::new();
    let _ = s.read_to_string(&mut raw);
    let status = raw
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = raw
        .split_once("\r\n\r\n")
        .map(|(_, b)| b.to_string())
        .unwrap_or_default();
    (status, body)
}

/// Poll `f` every 100 ms until it gives Some, or panic after `within`.
pub fn until<T>(within: Duration, what: &str, mut f: impl FnMut() -> Option<T>) -> T {
    let end = Instant::now() + within;
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}
