//! The emulated fish: the fish's real firmware (`firmware/`, the compiled ELF
//! for the ATmega328P) running on simavr at 16 MHz in the runner
//! `firmware/build/shoal-simavr`, one runner process per fish, in place of the
//! Rust firmware of [`crate::fish`].
//!
//! To the rest of the system it has the same shape as a Rust simulated fish:
//! - its radio is a PTY (the runner's, the AVR's UART on it at simavr's 9600
//!   baud timing) behind the same stable port link, so the fleet file and the
//!   bridge are unchanged and the bridge cannot tell the two apart;
//! - its servo pulse drives the same [`Physics`] (perturbed body, servo
//!   errors, the tank's walls): the runner prints the pulse of every 20 ms
//!   servo period (`period <t> <us>` with `--periods`, one line per Timer1
//!   overflow, in emulated CPU cycles), and each line is one servo frame of
//!   `(us - 1500) / 10` degrees, exactly what the fish reports in telemetry;
//! - the same overhead camera publishes `observed` and `sim/truth`.
//!
//! What differs, on purpose:
//! - There is no radio channel emulator between the PTY and the firmware: the
//!   bridge talks to the AVR's UART directly. No loss, bit flips, bursts,
//!   latency, half duplex, unplug or injection ([`crate::channel`] is the
//!   Rust fish's); the tests of those stay with the Rust fish.
//! - What the fish knows of itself (counters, gait) is only what it says on
//!   the radio (telemetry, decoded by whoever holds the key); the driver sees
//!   the pins (the servo pulse) and the runner's load and stack reports.
//!
//! Provisioning: the fish's id and key from the fleet file go into the
//! emulated EEPROM's provisioning block at start (`--fish N --key-env VAR`:
//! the key travels in the runner's environment, which only its user can read,
//! never on its command line, which anyone can), so one ELF serves every fish.
//! The EEPROM is a file per fish (`--eeprom`, mode 0600 in a 0700 state
//! directory: it holds the key), so the boot counter and the ground's replay
//! window survive reboots (`reset`) and restarts of `shoal sim`.
//!
//! Lifetime: the runner is a child process. At shutdown it gets `quit` on its
//! stdin (it saves the EEPROM and removes the port link), then is killed by its
//! PID if it has not gone within [`QUIT_GRACE`]; `kill_on_drop` covers a task
//! that is dropped (a panicking test). A runner that dies on its own is
//! reported with its exit status and the tail of its stderr, in the log and in
//! [`EmulatedStatus::exit`]. Nothing the runner prints can panic the driver:
//! lines are bounded, unknown lines are ignored (the runner's protocol says
//! more may come), malformed ones are counted.

use std::collections::VecDeque;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use shoal_proto::{FishId, FishKey};
use tokio::io::{AsyncBufReadExt, AsyncReadExt, AsyncWriteExt, BufReader};
use tokio::process::{Child, ChildStdin, ChildStdout, Command};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;
use tokio_util::sync::CancellationToken;

use crate::camera::Camera;
use crate::fish::Tracker;
use crate::physics::{Physics, PhysicsConfig, TruePose};

/// How to build what the emulated fish needs, for error messages.
pub const BUILD_HINT: &str = "build them with `make -C firmware && make -C firmware sim`";

/// The runner's file name, as `make -C firmware sim` writes it beside the ELF.
pub const RUNNER_NAME: &str = "shoal-simavr";

/// How long a runner may take to save its EEPROM and exit after `quit`.
pub const QUIT_GRACE: Duration = Duration::from_secs(3);

/// How long a runner may take to print its PTY after it starts.
const PTY_TIMEOUT: Duration = Duration::from_secs(10);

/// The environment variable that carries the key to the runner (`--key-env`).
const KEY_ENV: &str = "SHOAL_FISH_KEY";

/// simavr's clock: the ATmega328P at 16 MHz.
const CYCLES_PER_S: f64 = 16e6;
/// One servo period (Timer1 at 50 Hz) in CPU cycles.
const PERIOD_CYCLES: u64 = 320_000;
const PERIOD_S: f64 = 0.02;

/// A runner line longer than this is not the protocol: dropped and counted.
const MAX_LINE: usize = 512;
/// stderr lines kept for the report of a runner that died.
const STDERR_TAIL: usize = 20;

/// Pulses a hobby servo reads (us). Anything else (0: no pulse yet) leaves
/// the horn where it was, as a servo without a valid pulse does.
const PULSE_MIN_US: f64 = 500.0;
const PULSE_MAX_US: f64 = 2500.0;

/// What runs an emulated fish: the firmware ELF, the simavr runner, and where
/// the fish's EEPROM files live.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorConfig {
    /// The compiled firmware (`firmware/build/shoal_fish.elf`).
    pub elf: PathBuf,
    /// The runner (`firmware/build/shoal-simavr`).
    pub runner: PathBuf,
    /// One `fish-N.eeprom` per fish (created 0700).
    pub state_dir: PathBuf,
    /// Battery voltage the ADC sees at start, mV.
    pub battery_mv: u32,
}

impl EmulatorConfig {
    /// The ELF, with the runner beside it (where `make -C firmware sim` puts
    /// it) and the EEPROM files in `state_dir`.
    pub fn new(elf: impl Into<PathBuf>, state_dir: impl Into<PathBuf>) -> Self {
        let elf = elf.into();
        let runner = elf
            .parent()
            .map(|d| d.join(RUNNER_NAME))
            .unwrap_or_else(|| PathBuf::from(RUNNER_NAME));
        Self {
            elf,
            runner,
            state_dir: state_dir.into(),
            battery_mv: 8200,
        }
    }

    /// The ELF is an ELF file and the runner an executable file, or an error
    /// naming the bad path and how to build it.
    pub fn check(&self) -> Result<(), EmulatorError> {
        let elf_err = |reason: String| EmulatorError::Elf {
            path: self.elf.clone(),
            reason,
        };
        let mut magic = [0u8; 4];
        match std::fs::File::open(&self.elf) {
            Ok(mut f) => {
                use std::io::Read as _;
                if f.read_exact(&mut magic).is_err() || magic != *b"\x7fELF" {
                    return Err(elf_err("is not an ELF file".into()));
                }
            }
            Err(e) => return Err(elf_err(e.to_string())),
        }
        let runner_err = |reason: String| EmulatorError::Runner {
            path: self.runner.clone(),
            reason,
        };
        match std::fs::metadata(&self.runner) {
            Ok(m) if !m.is_file() => return Err(runner_err("is not a file".into())),
            Ok(m) if m.permissions().mode() & 0o111 == 0 => {
                return Err(runner_err("is not executable".into()))
            }
            Ok(_) => {}
            Err(e) => return Err(runner_err(e.to_string())),
        }
        Ok(())
    }

    /// Where fish `id` keeps its EEPROM.
    pub fn eeprom_path(&self, id: FishId) -> PathBuf {
        self.state_dir.join(format!("fish-{id}.eeprom"))
    }
}

#[derive(Debug, thiserror::Error)]
pub enum EmulatorError {
    #[error("firmware ELF {path}: {reason}; {BUILD_HINT}", path = .path.display())]
    Elf { path: PathBuf, reason: String },
    #[error("simavr runner {path}: {reason}; {BUILD_HINT} (or give the runner's path)", path = .path.display())]
    Runner { path: PathBuf, reason: String },
    #[error("could not prepare the emulated EEPROM at {path}: {source}", path = .path.display())]
    State {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("could not start the runner {runner} for fish {id}: {source}", runner = .runner.display())]
    Spawn {
        id: FishId,
        runner: PathBuf,
        source: std::io::Error,
    },
    #[error("the runner of fish {id} gave no PTY: {detail}")]
    NoPty { id: FishId, detail: String },
    #[error("fish {id}'s physics: {reason}")]
    Physics { id: FishId, reason: String },
}

#[derive(Debug, Clone)]
pub struct EmulatedFishConfig {
    pub id: FishId,
    /// The fish's key (the fleet file's), provisioned into its EEPROM.
    pub key: FishKey,
    /// The stable port path (a symlink to the runner's PTY) the bridge opens.
    pub port_link: PathBuf,
    pub emulator: EmulatorConfig,
    /// Seeds the physics' randomness (servo errors, camera), as a Rust fish's.
    pub seed: u64,
}

/// Things a test or the console can do to an emulated fish.
#[derive(Debug, Clone, PartialEq)]
pub enum EmulatedControl {
    /// A power cycle (the runner's `reset`): RAM and registers lost, EEPROM
    /// kept, so the boot counter moves on.
    Reset,
    /// The battery voltage the ADC sees, mV.
    Battery(u32),
}

/// What an emulated fish shows of itself: its pins and its runner.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EmulatedStatus {
    /// The runner's process id, while it runs.
    pub pid: Option<u32>,
    /// The runner's PTY behind the port link.
    pub pty: Option<PathBuf>,
    /// Servo periods seen (50 Hz frames that stepped the physics).
    pub periods: u64,
    /// The servo angle of the last period's pulse, degrees.
    pub servo_deg: f64,
    pub pulse_us: f64,
    /// Emulated time of the last line, seconds since power-up.
    pub emulated_s: f64,
    /// From the runner's `load` lines: CPU awake in the last emulated second,
    /// and in the busiest 20 ms servo period so far, per cent.
    pub busy_pct: Option<f64>,
    pub worst_period_busy_pct: Option<f64>,
    /// The stack's high water, bytes below RAMEND.
    pub stack_used_bytes: Option<u32>,
    /// Resets sent (the firmware's boots after the first).
    pub resets: u32,
    /// Periods whose pulse no servo reads (none yet, or out of range).
    pub invalid_pulses: u64,
    /// Runner lines that were too long, not UTF-8, or malformed.
    pub bad_lines: u64,
    /// Why the runner is gone, if it is: its `exit` line, status and stderr.
    pub exit: Option<String>,
    /// The fish's true pose (its physics).
    pub pose: TruePose,
}

pub struct EmulatedFishHandle {
    pub id: FishId,
    pub port_link: PathBuf,
    /// The runner's process id.
    pub pid: u32,
    /// The fish's EEPROM file.
    pub eeprom: PathBuf,
    control: mpsc::UnboundedSender<EmulatedControl>,
    status: watch::Receiver<EmulatedStatus>,
    task: JoinHandle<()>,
}

impl EmulatedFishHandle {
    pub fn control(&self, c: EmulatedControl) {
        // The task only ends at shutdown; a control sent then has nothing to act on.
        let _ = self.control.send(c);
    }

    pub fn status(&self) -> EmulatedStatus {
        self.status.borrow().clone()
    }

    pub fn watch(&self) -> watch::Receiver<EmulatedStatus> {
        self.status.clone()
    }

    /// Wait until the task has finished (after the shutdown token fired): the
    /// runner has then exited.
    pub async fn join(self) {
        let _ = self.task.await;
    }
}

/// One line of the runner's stdout (firmware/README.md, "stdout protocol").
#[derive(Debug, Clone, PartialEq)]
pub enum RunnerLine {
    Pty(PathBuf),
    /// `servo_us <t> <us>`: OCR1A changed (takes effect at the next period).
    Servo {
        t: u64,
        pulse_us: f64,
    },
    /// `period <t> <us>`: a servo period starts with this pulse.
    Period {
        t: u64,
        pulse_us: f64,
    },
    Load {
        t: u64,
        busy_pct: f64,
        worst_pct: f64,
    },
    Stack {
        t: u64,
        used: u32,
    },
    Exit {
        t: u64,
        reason: String,
    },
    /// A line this driver does not use (`stat`, `span`, future lines).
    Other,
    /// A known line with fields that do not parse.
    Bad,
}

/// Parse one line (without its newline). Never panics.
pub fn parse_line(line: &str) -> RunnerLine {
    let mut w = line.split_ascii_whitespace();
    let Some(word) = w.next() else {
        return RunnerLine::Other;
    };
    let rest: Vec<&str> = w.collect();
    let num = |i: usize| rest.get(i).and_then(|s| s.parse::<u64>().ok());
    let real = |i: usize| {
        rest.get(i)
            .and_then(|s| s.parse::<f64>().ok())
            .filter(|v| v.is_finite())
    };
    let parsed = match word {
        "pty" => match rest.as_slice() {
            [p] if p.starts_with('/') => Some(RunnerLine::Pty(PathBuf::from(p))),
            _ => None,
        },
        "servo_us" => num(0)
            .zip(real(1))
            .map(|(t, pulse_us)| RunnerLine::Servo { t, pulse_us }),
        "period" => num(0)
            .zip(real(1))
            .map(|(t, pulse_us)| RunnerLine::Period { t, pulse_us }),
        "load" => match (num(0), real(1), real(2)) {
            (Some(t), Some(busy_pct), Some(worst_pct)) => Some(RunnerLine::Load {
                t,
                busy_pct,
                worst_pct,
            }),
            _ => None,
        },
        "stack" => num(0).zip(num(1)).map(|(t, used)| RunnerLine::Stack {
            t,
            used: u32::try_from(used).unwrap_or(u32::MAX),
        }),
        "exit" => num(0).map(|t| RunnerLine::Exit {
            t,
            reason: rest.get(1).copied().unwrap_or("unknown").to_string(),
        }),
        _ => return RunnerLine::Other,
    };
    parsed.unwrap_or(RunnerLine::Bad)
}

/// Splits the runner's stdout into lines of at most [`MAX_LINE`] bytes: a
/// longer run (a runner gone mad) is dropped up to its newline, so memory
/// stays bounded whatever arrives.
#[derive(Debug, Default)]
pub struct LineSplitter {
    buf: Vec<u8>,
    discarding: bool,
}

/// A line out of the splitter: text, or a line that was not (too long, or not UTF-8).
#[derive(Debug, Clone, PartialEq)]
pub enum Split {
    Line(String),
    Bad,
}

impl LineSplitter {
    pub fn push(&mut self, bytes: &[u8], out: &mut Vec<Split>) {
        for &b in bytes {
            if b == b'\n' {
                if self.discarding {
                    out.push(Split::Bad);
                } else {
                    match std::str::from_utf8(&self.buf) {
                        Ok(s) => out.push(Split::Line(s.trim_end_matches('\r').to_string())),
                        Err(_) => out.push(Split::Bad),
                    }
                }
                self.buf.clear();
                self.discarding = false;
            } else if !self.discarding {
                if self.buf.len() >= MAX_LINE {
                    self.buf.clear();
                    self.discarding = true;
                } else {
                    self.buf.push(b);
                }
            }
        }
    }
}

/// A valid pulse's servo angle, degrees (1 us = 0.1 deg about 1500 us).
pub fn pulse_to_deg(pulse_us: f64) -> Option<f64> {
    (PULSE_MIN_US..=PULSE_MAX_US)
        .contains(&pulse_us)
        .then(|| (pulse_us - 1500.0) / 10.0)
}

/// Start an emulated fish: the runner, provisioned with the fish's id and key,
/// its PTY behind `config.port_link`, its pulses stepping `physics`, and the
/// camera publishing on `tracker` when given. The port exists when this returns.
pub async fn spawn(
    config: EmulatedFishConfig,
    physics: PhysicsConfig,
    tracker: Option<Tracker>,
    shutdown: CancellationToken,
) -> Result<EmulatedFishHandle, EmulatorError> {
    let id = config.id;
    let emu = &config.emulator;
    emu.check()?;
    let physics = Physics::new(physics, config.seed)
        .map_err(|reason| EmulatorError::Physics { id, reason })?;
    let eeprom = prepare_eeprom(emu, id)?;

    let mut cmd = Command::new(&emu.runner);
    cmd.arg("--fish")
        .arg(id.get().to_string())
        .arg("--key-env")
        .arg(KEY_ENV)
        .env(KEY_ENV, config.key.to_hex())
        .arg("--eeprom")
        .arg(&eeprom)
        .arg("--battery-mv")
        .arg(emu.battery_mv.to_string())
        .arg("--link")
        .arg(&config.port_link)
        .arg("--periods")
        .arg(&emu.elf)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true);
    let mut child = cmd.spawn().map_err(|source| EmulatorError::Spawn {
        id,
        runner: emu.runner.clone(),
        source,
    })?;
    let pid = child.id().unwrap_or(0);
    let stderr_tail = Arc::new(Mutex::new(VecDeque::new()));
    if let Some(err) = child.stderr.take() {
        tokio::spawn(collect_stderr(id, err, stderr_tail.clone()));
    }
    let mut stdout = child.stdout.take().expect("stdout is piped");
    let stdin = child.stdin.take();

    // The first line is the PTY; the port link exists once it is printed.
    let mut splitter = LineSplitter::default();
    let pty = match tokio::time::timeout(PTY_TIMEOUT, first_line(&mut stdout, &mut splitter)).await
    {
        Ok(Some(line)) => match parse_line(&line) {
            RunnerLine::Pty(p) => p,
            _ => {
                let _ = child.kill().await;
                return Err(EmulatorError::NoPty {
                    id,
                    detail: format!("its first line was {line:?}, not `pty <path>`"),
                });
            }
        },
        Ok(None) => {
            let status = child.wait().await.ok();
            // Let the stderr reader take the last words.
            tokio::time::sleep(Duration::from_millis(50)).await;
            return Err(EmulatorError::NoPty {
                id,
                detail: died(status, &stderr_tail),
            });
        }
        Err(_) => {
            let _ = child.kill().await;
            return Err(EmulatorError::NoPty {
                id,
                detail: format!("nothing within {PTY_TIMEOUT:?}"),
            });
        }
    };
    tracing::info!(fish = %id, pid, pty = %pty.display(), "emulated Nano running {}", emu.elf.display());

    let (control, control_rx) = mpsc::unbounded_channel();
    let pty_path = pty.clone();
    let (status_tx, status) = watch::channel(EmulatedStatus {
        pid: Some(pid),
        pty: Some(pty),
        pose: physics.pose(),
        ..EmulatedStatus::default()
    });
    let runner = Runner {
        id,
        port_link: config.port_link.clone(),
        pty: pty_path.clone(),
        child,
        stdin,
        stdout: Some(stdout),
        splitter,
        stderr_tail,
    };
    let task = tokio::spawn(run(
        runner, physics, tracker, control_rx, status_tx, shutdown,
    ));
    Ok(EmulatedFishHandle {
        id,
        port_link: config.port_link,
        pid,
        eeprom,
        control,
        status,
        task,
    })
}

/// The fish's EEPROM file: its directory 0700 and the file 0600 (it will hold
/// the key), created empty if new (the runner then starts from an erased
/// EEPROM and saves it at exit).
fn prepare_eeprom(emu: &EmulatorConfig, id: FishId) -> Result<PathBuf, EmulatorError> {
    let state_err = |path: &Path| {
        let path = path.to_path_buf();
        move |source| EmulatorError::State { path, source }
    };
    std::fs::create_dir_all(&emu.state_dir).map_err(state_err(&emu.state_dir))?;
    std::fs::set_permissions(&emu.state_dir, std::fs::Permissions::from_mode(0o700))
        .map_err(state_err(&emu.state_dir))?;
    let path = emu.eeprom_path(id);
    let f = std::fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .open(&path)
        .map_err(state_err(&path))?;
    f.set_permissions(std::fs::Permissions::from_mode(0o600))
        .map_err(state_err(&path))?;
    Ok(path)
}

async fn first_line(stdout: &mut ChildStdout, splitter: &mut LineSplitter) -> Option<String> {
    let mut buf = [0u8; 256];
    let mut lines = Vec::new();
    loop {
        // Read byte by byte until the first newline, so nothing after it is
        // taken before the main loop owns the stream.
        let n = stdout.read(&mut buf[..1]).await.ok()?;
        if n == 0 {
            return None;
        }
        splitter.push(&buf[..n], &mut lines);
        if let Some(l) = lines.pop() {
            return Some(match l {
                Split::Line(s) => s,
                Split::Bad => "<not a line of text>".into(),
            });
        }
    }
}

async fn collect_stderr(
    id: FishId,
    err: tokio::process::ChildStderr,
    tail: Arc<Mutex<VecDeque<String>>>,
) {
    let mut r = BufReader::new(err);
    let mut line = Vec::new();
    loop {
        line.clear();
        // Bounded like stdout: a line is cut at MAX_LINE bytes.
        match (&mut r)
            .take(MAX_LINE as u64)
            .read_until(b'\n', &mut line)
            .await
        {
            Ok(0) | Err(_) => return,
            Ok(_) => {
                let s = String::from_utf8_lossy(&line).trim_end().to_string();
                tracing::debug!(fish = %id, "runner: {s}");
                if let Ok(mut t) = tail.lock() {
                    if t.len() == STDERR_TAIL {
                        t.pop_front();
                    }
                    t.push_back(s);
                }
            }
        }
    }
}

/// Why a runner is gone, in words: its exit status and its last stderr lines.
fn died(status: Option<std::process::ExitStatus>, tail: &Arc<Mutex<VecDeque<String>>>) -> String {
    let status = match status {
        Some(s) => s.to_string(),
        None => "exit status unknown".into(),
    };
    let tail = tail
        .lock()
        .map(|t| t.iter().cloned().collect::<Vec<_>>().join(" | "))
        .unwrap_or_default();
    if tail.is_empty() {
        format!("runner {status}, nothing on stderr")
    } else {
        format!("runner {status}; stderr: {tail}")
    }
}

struct Runner {
    id: FishId,
    port_link: PathBuf,
    /// The runner's PTY, the port link's target.
    pty: PathBuf,
    child: Child,
    stdin: Option<ChildStdin>,
    /// None after EOF: the runner closed its stdout (it is exiting).
    stdout: Option<ChildStdout>,
    splitter: LineSplitter,
    stderr_tail: Arc<Mutex<VecDeque<String>>>,
}

async fn read_some(stdout: Option<&mut ChildStdout>, buf: &mut [u8]) -> std::io::Result<usize> {
    match stdout {
        Some(s) => s.read(buf).await,
        None => std::future::pending().await,
    }
}

/// The servo side of the driver: the last period seen and the pulse held.
struct Servo {
    last_period_t: Option<u64>,
    held_deg: f64,
    exit_line: Option<String>,
}

impl Servo {
    /// Apply one runner line to the physics and the status.
    fn line(&mut self, line: RunnerLine, physics: &mut Physics, s: &mut EmulatedStatus) {
        let cycles_to_s = |t: u64| t as f64 / CYCLES_PER_S;
        match line {
            RunnerLine::Period { t, pulse_us } => {
                // Each period line is one 20 ms servo frame. If the runner's
                // clock jumped (a reset restarts Timer1), the horn held its
                // angle over the missing frames.
                let frames = match self.last_period_t {
                    // A later line is at least one frame (a period right
                    // after a reset can come early).
                    Some(prev) if t > prev => {
                        (((t - prev) as f64 / PERIOD_CYCLES as f64).round() as u64).max(1)
                    }
                    Some(_) => 0, // not after the last: a stale or repeated line
                    None => 1,
                }
                .min(50);
                if frames == 0 {
                    s.bad_lines += 1;
                    return;
                }
                self.last_period_t = Some(t);
                for _ in 1..frames {
                    physics.step(self.held_deg, PERIOD_S);
                }
                match pulse_to_deg(pulse_us) {
                    Some(deg) => self.held_deg = deg,
                    None => s.invalid_pulses += 1,
                }
                physics.step(self.held_deg, PERIOD_S);
                s.periods += 1;
                s.pulse_us = pulse_us;
                s.servo_deg = self.held_deg;
                s.emulated_s = cycles_to_s(t);
                s.pose = physics.pose();
            }
            RunnerLine::Load {
                t,
                busy_pct,
                worst_pct,
            } => {
                s.busy_pct = Some(busy_pct);
                s.worst_period_busy_pct = Some(worst_pct);
                s.emulated_s = cycles_to_s(t);
            }
            RunnerLine::Stack { used, .. } => s.stack_used_bytes = Some(used),
            RunnerLine::Exit { t, reason } => {
                self.exit_line = Some(format!("exit at {:.3} s: {reason}", cycles_to_s(t)));
            }
            RunnerLine::Bad => s.bad_lines += 1,
            // servo_us: the period lines carry the pulse actually output.
            RunnerLine::Servo { .. } | RunnerLine::Pty(_) | RunnerLine::Other => {}
        }
    }
}

async fn run(
    mut runner: Runner,
    mut physics: Physics,
    tracker: Option<Tracker>,
    mut control: mpsc::UnboundedReceiver<EmulatedControl>,
    status: watch::Sender<EmulatedStatus>,
    shutdown: CancellationToken,
) {
    let id = runner.id;
    let mut camera = Camera::new(tracker.as_ref(), id, physics.config().tracker_rate_hz).await;
    let mut servo = Servo {
        last_period_t: None,
        held_deg: 0.0,
        exit_line: None,
    };
    let mut buf = vec![0u8; 4096];
    let mut lines = Vec::new();
    let mut alive = true;
    loop {
        tokio::select! {
            _ = shutdown.cancelled() => break,
            r = read_some(runner.stdout.as_mut(), &mut buf) => match r {
                Ok(n) if n > 0 => {
                    runner.splitter.push(&buf[..n], &mut lines);
                    status.send_modify(|s| {
                        for l in lines.drain(..) {
                            match l {
                                Split::Line(l) => servo.line(parse_line(&l), &mut physics, s),
                                Split::Bad => s.bad_lines += 1,
                            }
                        }
                    });
                    camera.sample(&physics);
                }
                // EOF (or a broken pipe): the runner is going; wait() says how.
                _ => runner.stdout = None,
            },
            w = runner.child.wait(), if alive => {
                alive = false;
                // Let the stderr reader take the last words.
                tokio::time::sleep(Duration::from_millis(50)).await;
                let mut why = died(w.ok(), &runner.stderr_tail);
                if let Some(e) = &servo.exit_line {
                    why = format!("{e}; {why}");
                }
                tracing::error!(fish = %id, "the emulated Nano's runner died: {why}");
                // Its PTY went with it: take the link away too (a clean exit
                // does), so the bridge sees a missing port, not a dead one.
                if std::fs::read_link(&runner.port_link).ok().as_deref() == Some(runner.pty.as_path()) {
                    let _ = std::fs::remove_file(&runner.port_link);
                }
                status.send_modify(|s| {
                    s.pid = None;
                    s.pty = None;
                    s.exit = Some(why);
                });
            },
            _ = camera.frame() => camera.publish(&mut physics, None).await,
            Some(c) = control.recv() => {
                let line = match &c {
                    EmulatedControl::Reset => "reset\n".to_string(),
                    EmulatedControl::Battery(mv) => format!("battery {mv}\n"),
                };
                let sent = match runner.stdin.as_mut() {
                    Some(stdin) if alive => stdin.write_all(line.as_bytes()).await.is_ok(),
                    _ => false,
                };
                if !sent {
                    tracing::warn!(fish = %id, "{c:?} not sent: the runner is gone");
                } else if c == EmulatedControl::Reset {
                    status.send_modify(|s| s.resets += 1);
                }
            }
        }
    }
    if alive {
        stop_runner(&mut runner, &mut servo, &mut physics, &status).await;
    }
}

/// `quit` on stdin (the runner saves the EEPROM and removes the link), then
/// kill it by its PID if it is still there after [`QUIT_GRACE`].
async fn stop_runner(
    runner: &mut Runner,
    servo: &mut Servo,
    physics: &mut Physics,
    status: &watch::Sender<EmulatedStatus>,
) {
    let id = runner.id;
    if let Some(stdin) = runner.stdin.as_mut() {
        let _ = stdin.write_all(b"quit\n").await;
        let _ = stdin.flush().await;
    }
    let mut buf = vec![0u8; 4096];
    let mut lines = Vec::new();
    let deadline = tokio::time::Instant::now() + QUIT_GRACE;
    let exited = loop {
        tokio::select! {
            w = runner.child.wait() => break w.ok(),
            // Keep reading stdout, so a runner printing its statistics never
            // blocks on a full pipe.
            r = read_some(runner.stdout.as_mut(), &mut buf) => match r {
                Ok(n) if n > 0 => {
                    runner.splitter.push(&buf[..n], &mut lines);
                    status.send_modify(|s| {
                        for l in lines.drain(..) {
                            if let Split::Line(l) = l {
                                servo.line(parse_line(&l), physics, s);
                            }
                        }
                    });
                }
                _ => runner.stdout = None,
            },
            _ = tokio::time::sleep_until(deadline) => break None,
        }
    };
    if exited.is_none() {
        tracing::warn!(fish = %id, "the runner did not quit within {QUIT_GRACE:?}; killing it");
        let _ = runner.child.kill().await;
    }
    status.send_modify(|s| {
        s.pid = None;
        s.pty = None;
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runner_lines_parse() {
        assert_eq!(
            parse_line("pty /dev/pts/3"),
            RunnerLine::Pty("/dev/pts/3".into())
        );
        assert_eq!(
            parse_line("period 324394 1512.5"),
            RunnerLine::Period {
                t: 324394,
                pulse_us: 1512.5
            }
        );
        assert_eq!(
            parse_line("servo_us 4383 1500"),
            RunnerLine::Servo {
                t: 4383,
                pulse_us: 1500.0
            }
        );
        assert_eq!(
            parse_line("load 48000001 8.05 36.69 0"),
            RunnerLine::Load {
                t: 48000001,
                busy_pct: 8.05,
                worst_pct: 36.69
            }
        );
        assert_eq!(
            parse_line("exit 48087691 signal"),
            RunnerLine::Exit {
                t: 48087691,
                reason: "signal".into()
            }
        );
        assert_eq!(parse_line("stat seal 30 1 2 3"), RunnerLine::Other);
        assert_eq!(parse_line("a future line"), RunnerLine::Other);
        assert_eq!(parse_line(""), RunnerLine::Other);
        for bad in [
            "period",
            "period x 1500",
            "period 1 nan",
            "period 1 inf",
            "period -5 1500",
            "pty",
            "pty relative/path",
            "load 1 2",
            "stack 1",
            "exit",
        ] {
            assert_eq!(parse_line(bad), RunnerLine::Bad, "{bad:?}");
        }
    }

    #[test]
    fn pulses_map_to_angles_and_nonsense_holds() {
        assert_eq!(pulse_to_deg(1500.0), Some(0.0));
        assert_eq!(pulse_to_deg(1898.0), Some(39.8));
        assert_eq!(pulse_to_deg(1102.0), Some(-39.8));
        assert_eq!(pulse_to_deg(1512.5), Some(1.25));
        assert_eq!(pulse_to_deg(0.0), None, "no pulse yet");
        assert_eq!(pulse_to_deg(9000.0), None);
    }

    #[test]
    fn the_splitter_bounds_lines_and_survives_anything() {
        let mut s = LineSplitter::default();
        let mut out = Vec::new();
        s.push(b"pty /dev/pts/1\nperiod 1 15", &mut out);
        s.push(b"00\r\n", &mut out);
        assert_eq!(
            out,
            vec![
                Split::Line("pty /dev/pts/1".into()),
                Split::Line("period 1 1500".into())
            ]
        );
        out.clear();
        s.push(&vec![b'x'; 10_000], &mut out);
        s.push(b"\n\xff\xfe\nok\n", &mut out);
        assert_eq!(out, vec![Split::Bad, Split::Bad, Split::Line("ok".into())]);
        // Random bytes: never a panic, never a line over the bound.
        let mut x: u32 = 7;
        for _ in 0..200 {
            let chunk: Vec<u8> = (0..97)
                .map(|_| {
                    x = x.wrapping_mul(1_103_515_245).wrapping_add(12_345);
                    (x >> 16) as u8
                })
                .collect();
            out.clear();
            s.push(&chunk, &mut out);
            for l in &out {
                if let Split::Line(l) = l {
                    assert!(l.len() <= MAX_LINE);
                    let _ = parse_line(l);
                }
            }
        }
    }

    #[test]
    fn the_servo_steps_one_frame_per_period_and_holds_over_gaps() {
        let mut physics = Physics::new(PhysicsConfig::default(), 1).unwrap();
        let mut s = EmulatedStatus::default();
        let mut servo = Servo {
            last_period_t: None,
            held_deg: 0.0,
            exit_line: None,
        };
        servo.line(parse_line("period 324394 0"), &mut physics, &mut s);
        assert_eq!((s.periods, s.invalid_pulses, s.servo_deg), (1, 1, 0.0));
        servo.line(parse_line("period 644394 1600"), &mut physics, &mut s);
        assert_eq!((s.periods, s.servo_deg), (2, 10.0));
        // A repeated line is not a frame.
        servo.line(parse_line("period 644394 1600"), &mut physics, &mut s);
        assert_eq!((s.periods, s.bad_lines), (2, 1));
        // Five periods later (a reset): four frames held at 10 deg, then this one.
        let t0 = physics.pose().t_s;
        servo.line(parse_line("period 2244394 1500"), &mut physics, &mut s);
        assert!((physics.pose().t_s - t0 - 0.1).abs() < 1e-9);
        assert_eq!(s.servo_deg, 0.0);
    }

    #[test]
    fn missing_files_are_named_with_the_build_command() {
        let dir = std::env::temp_dir().join(format!("shoal-emu-check-{}", std::process::id()));
        let cfg = EmulatorConfig::new(dir.join("nope.elf"), &dir);
        let e = cfg.check().unwrap_err().to_string();
        assert!(e.contains("nope.elf"), "{e}");
        assert!(
            e.contains("make -C firmware && make -C firmware sim"),
            "{e}"
        );
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("fake.elf"), b"\x7fELF....").unwrap();
        let cfg = EmulatorConfig::new(dir.join("fake.elf"), &dir);
        let e = cfg.check().unwrap_err().to_string();
        assert!(e.contains(RUNNER_NAME), "{e}");
        std::fs::write(dir.join("text.elf"), b"hello").unwrap();
        let e = EmulatorConfig::new(dir.join("text.elf"), &dir)
            .check()
            .unwrap_err()
            .to_string();
        assert!(e.contains("not an ELF"), "{e}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
