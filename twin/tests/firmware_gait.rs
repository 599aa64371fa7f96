//! The fish firmware's gait generator (firmware/src/gait.c, fixed-point C for
//! the ATmega328P) equals this crate's `gait.rs` sample for sample, to the
//! radio's 0.1 deg, for every gait kind, transitions mid-cycle, interrupted
//! blends, the failsafe blend, long runs and many random command sequences.
//!
//! The C is compiled here with the host's `cc` (integer-only C: it computes the
//! same bits on the AVR) into a harness (firmware/host/gait_harness.c) that
//! reads a command script and prints every sample with its unquantised value.
//! A sample may differ by one step only where the true angle sits on a rounding
//! boundary (x.x5 deg) closer than the C's fixed-point error; such ties are
//! counted and must stay rare.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use shoal_twin::gait::{Gait, GaitGenerator, TurnDirection};
use shoal_twin::ActiveBodyParams;

/// The harness's raw values are in 2^-21 decidegree.
const RAW_PER_DD: f64 = (1u64 << 21) as f64;
/// Largest distance from a rounding boundary at which the C may round the other
/// way: its fixed-point error is a few 1e-7 dd; allow 1e-5 dd (1e-6 deg).
const TIE_EPS_DD: f64 = 1e-5;

#[derive(Debug, Clone, Copy)]
enum Cmd {
    Swim {
        centihz: u16,
        amp_dd: u16,
        bias_dd: i16,
    },
    Turn {
        right: bool,
        beat_dd: u16,
        beat_ms: u16,
        restore_ms: u16,
    },
    Servo {
        dd: i16,
    },
    Stop,
    Failsafe,
}

impl Cmd {
    fn script(&self) -> String {
        match *self {
            Cmd::Swim {
                centihz,
                amp_dd,
                bias_dd,
            } => format!("swim {centihz} {amp_dd} {bias_dd}"),
            Cmd::Turn {
                right,
                beat_dd,
                beat_ms,
                restore_ms,
            } => {
                format!("turn {} {beat_dd} {beat_ms} {restore_ms}", u8::from(right))
            }
            Cmd::Servo { dd } => format!("servo {dd}"),
            Cmd::Stop => "stop".into(),
            Cmd::Failsafe => "failsafe".into(),
        }
    }

    /// The gait the Rust fish runs for this radio command (as
    /// shoal_proto::wire::WireGait::to_gait / Message::commanded_gait do).
    fn gait(&self) -> Gait {
        match *self {
            Cmd::Swim {
                centihz,
                amp_dd,
                bias_dd,
            } => Gait::Swim {
                frequency_hz: f64::from(centihz) / 100.0,
                amplitude_deg: f64::from(amp_dd) / 10.0,
                bias_deg: f64::from(bias_dd) / 10.0,
            },
            Cmd::Turn {
                right,
                beat_dd,
                beat_ms,
                restore_ms,
            } => Gait::Turn {
                direction: if right {
                    TurnDirection::Right
                } else {
                    TurnDirection::Left
                },
                beat_angle_deg: f64::from(beat_dd) / 10.0,
                beat_s: f64::from(beat_ms) / 1000.0,
                restore_s: f64::from(restore_ms) / 1000.0,
            },
            Cmd::Servo { dd } => Gait::Servo {
                servo_deg: f64::from(dd) / 10.0,
            },
            Cmd::Stop | Cmd::Failsafe => Gait::Stop,
        }
    }
}

/// Build the harness once per test binary run.
fn harness() -> Option<PathBuf> {
    static BUILT: std::sync::OnceLock<Option<PathBuf>> = std::sync::OnceLock::new();
    BUILT
        .get_or_init(|| {
            let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../firmware");
            // One file per process: test runners that run each test in a
            // process of its own (nextest) build it at once, and a harness
            // being written cannot be run.
            let out = Path::new(env!("CARGO_TARGET_TMPDIR"))
                .join(format!("shoal_gait_harness.{}", std::process::id()));
            let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
            let status = Command::new(&cc)
                .args(["-std=gnu11", "-O2", "-Wall", "-Wextra", "-Werror", "-o"])
                .arg(&out)
                .arg(root.join("host/gait_harness.c"))
                .arg(root.join("src/gait.c"))
                .status();
            match status {
                Ok(s) if s.success() => Some(out),
                Ok(s) => panic!("{cc} failed to build the gait harness: {s}"),
                Err(e) => {
                    eprintln!(
                        "SKIPPED: no C compiler ({cc}: {e}); the firmware's gait generator \
                         was NOT compared with gait.rs"
                    );
                    None
                }
            }
        })
        .clone()
}

fn run_c(script: &str) -> Vec<(u64, i32, i64)> {
    let exe = harness().expect("harness");
    let mut child = Command::new(exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("run harness");
    let mut stdin = child.stdin.take().unwrap();
    let script = script.to_owned();
    let writer = std::thread::spawn(move || stdin.write_all(script.as_bytes()));
    let out = child.wait_with_output().expect("harness output");
    writer.join().unwrap().unwrap();
    assert!(out.status.success(), "harness failed: {:?}", out.status);
    String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| {
            let mut it = l.split(' ').map(|x| x.parse::<i64>().unwrap());
            (
                it.next().unwrap() as u64,
                it.next().unwrap() as i32,
                it.next().unwrap(),
            )
        })
        .collect()
}

fn run_rust(cmds: &[(u64, Cmd)], ticks: u64) -> Vec<i32> {
    let mut g = GaitGenerator::new(ActiveBodyParams::default());
    let mut out = Vec::with_capacity(ticks as usize);
    let mut next = cmds.iter().peekable();
    for t in 0..ticks {
        while let Some((at, c)) = next.peek() {
            if *at != t {
                break;
            }
            match c {
                Cmd::Failsafe => g.set_with_blend(Gait::Stop, 0.5),
                c => g.set(c.gait()),
            }
            next.next();
        }
        out.push((g.next_servo_deg() * 10.0).round() as i32);
    }
    out
}

#[derive(Default, Debug)]
struct Tally {
    samples: u64,
    ties: u64,
}

/// Run both on the same commands; every sample equal, or a tie at a boundary.
fn compare(name: &str, cmds: &[(u64, Cmd)], ticks: u64, tally: &mut Tally) {
    let body = ActiveBodyParams::default();
    let mut script = String::new();
    for (at, c) in cmds {
        assert!(
            c.gait()
                .validate(shoal_twin::gait::max_servo_deg(&body))
                .is_ok(),
            "{name}: test command {c:?} is not a valid gait"
        );
        script += &format!("at {at} {}\n", c.script());
    }
    script += &format!("run {ticks}\n");
    let c = run_c(&script);
    let r = run_rust(cmds, ticks);
    assert_eq!(c.len(), r.len(), "{name}: sample count");
    for (i, ((tick, c_dd, raw), r_dd)) in c.iter().zip(&r).enumerate() {
        assert_eq!(*tick, i as u64);
        tally.samples += 1;
        if c_dd == r_dd {
            continue;
        }
        let boundary = (f64::from(*c_dd) + f64::from(*r_dd)) / 2.0;
        let off = (*raw as f64 / RAW_PER_DD - boundary).abs();
        assert!(
            (c_dd - r_dd).abs() == 1 && off <= TIE_EPS_DD,
            "{name}: tick {i}: firmware {c_dd} dd (raw {:.7} dd), gait.rs {r_dd} dd; \
             commands {cmds:?}",
            *raw as f64 / RAW_PER_DD
        );
        tally.ties += 1;
        eprintln!(
            "{name}: tie at tick {i}: raw {:.9} dd",
            *raw as f64 / RAW_PER_DD
        );
    }
}

/// A named command sequence and how many ticks to run it.
type Case = (&'static str, Vec<(u64, Cmd)>, u64);

fn swim(centihz: u16, amp_dd: u16, bias_dd: i16) -> Cmd {
    Cmd::Swim {
        centihz,
        amp_dd,
        bias_dd,
    }
}
fn turn(right: bool, beat_dd: u16, beat_ms: u16, restore_ms: u16) -> Cmd {
    Cmd::Turn {
        right,
        beat_dd,
        beat_ms,
        restore_ms,
    }
}

#[test]
fn every_gait_kind_and_transition() {
    if harness().is_none() {
        return;
    }
    let mut tally = Tally::default();
    let cases: Vec<Case> = vec![
        ("idle", vec![], 100),
        ("swim", vec![(0, swim(100, 300, 0))], 400),
        ("swim fastest widest", vec![(3, swim(350, 800, 0))], 400),
        (
            "swim biased",
            vec![(0, swim(250, 500, 50)), (200, swim(137, 420, -380))],
            600,
        ),
        (
            "swim zero frequency",
            vec![(0, swim(0, 800, 0)), (40, swim(0, 0, -800))],
            200,
        ),
        (
            "paper turn left",
            vec![(0, turn(false, 800, 167, 541))],
            600,
        ),
        (
            "paper turn right",
            vec![(0, turn(true, 800, 167, 541))],
            600,
        ),
        (
            "turn extremes",
            vec![
                (0, turn(false, 800, 40, 40)),
                (300, turn(true, 1, 2000, 5000)),
            ],
            1000,
        ),
        (
            "servo holds",
            vec![
                (0, Cmd::Servo { dd: 398 }),
                (60, Cmd::Servo { dd: -398 }),
                (120, Cmd::Servo { dd: 0 }),
            ],
            200,
        ),
        (
            "stop from a swim mid-cycle",
            vec![(0, swim(200, 600, 0)), (37, Cmd::Stop)],
            120,
        ),
        (
            "failsafe from a swim crest",
            vec![(0, swim(100, 800, 0)), (113, Cmd::Failsafe)],
            200,
        ),
        (
            "failsafe from a turn beat",
            vec![(0, turn(true, 800, 167, 541)), (53, Cmd::Failsafe)],
            200,
        ),
        (
            "failsafe from a servo hold",
            vec![(0, Cmd::Servo { dd: 300 }), (50, Cmd::Failsafe)],
            150,
        ),
        (
            "interrupted blends",
            vec![
                (0, swim(100, 800, 0)),
                (37, Cmd::Failsafe),
                (45, turn(true, 800, 167, 541)),
                (50, Cmd::Servo { dd: -200 }),
                (51, swim(333, 123, 45)),
                (300, Cmd::Servo { dd: -200 }),
            ],
            500,
        ),
        (
            "back to back commands",
            (0..40)
                .map(|i| {
                    (
                        i,
                        if i % 2 == 0 {
                            swim(300, 700, 0)
                        } else {
                            turn(i % 4 == 1, 700, 100, 200)
                        },
                    )
                })
                .collect(),
            200,
        ),
    ];
    for (name, cmds, ticks) in &cases {
        compare(name, cmds, *ticks, &mut tally);
    }
    eprintln!("fixed cases: {tally:?}");
    assert!(tally.ties * 1000 <= tally.samples, "{tally:?}");
}

#[test]
fn long_runs_do_not_drift() {
    if harness().is_none() {
        return;
    }
    // 300,000 ticks = 100 minutes at 50 Hz: an f32 phase would be off by
    // degrees by now; the firmware's integer phase is exact.
    let mut tally = Tally::default();
    compare("long swim", &[(0, swim(349, 800, 0))], 300_000, &mut tally);
    compare(
        "long turn",
        &[(0, turn(false, 800, 167, 541))],
        100_000,
        &mut tally,
    );
    eprintln!("long runs: {tally:?}");
    assert!(tally.ties * 1000 <= tally.samples, "{tally:?}");
}

/// splitmix64: a seeded, dependency-free generator for the random sequences.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % (hi - lo + 1) as u64) as i64
    }
}

fn random_cmd(rng: &mut Rng) -> Cmd {
    match rng.range(0, 9) {
        0..=3 => {
            let amp = rng.range(0, 800);
            let room = 800 - amp;
            swim(
                rng.range(0, 350) as u16,
                amp as u16,
                rng.range(-room, room) as i16,
            )
        }
        4..=6 => turn(
            rng.range(0, 1) == 1,
            rng.range(0, 800) as u16,
            rng.range(40, 2000) as u16,
            rng.range(40, 5000) as u16,
        ),
        7 => Cmd::Servo {
            dd: rng.range(-398, 398) as i16,
        },
        8 => Cmd::Stop,
        _ => Cmd::Failsafe,
    }
}

#[test]
fn random_sequences() {
    if harness().is_none() {
        return;
    }
    let body = ActiveBodyParams::default();
    let mut rng = Rng(0x5_0a1_u64 + 16);
    let mut tally = Tally::default();
    for seq in 0..300 {
        let mut cmds = Vec::new();
        let mut t = rng.range(0, 20) as u64;
        let ticks = rng.range(200, 1500) as u64;
        while t < ticks {
            let c = random_cmd(&mut rng);
            // The exact |bias| + amplitude = 80 deg boundary is refused by some
            // of gait.rs's f64 comparisons; the Rust fish would refuse those.
            if c.gait()
                .validate(shoal_twin::gait::max_servo_deg(&body))
                .is_ok()
            {
                cmds.push((t, c));
            }
            // Gaps shorter than the 15- and 25-tick blends interrupt them.
            t += match rng.range(0, 3) {
                0 => rng.range(1, 14),
                1 => rng.range(15, 30),
                _ => rng.range(31, 300),
            } as u64;
        }
        compare(&format!("random sequence {seq}"), &cmds, ticks, &mut tally);
    }
    eprintln!("random sequences: {tally:?}");
    assert!(tally.samples > 200_000);
    assert!(tally.ties * 1000 <= tally.samples, "{tally:?}");
}

/// The firmware refuses exactly what gait.rs refuses (out of range, never
/// clamped), but for gait.rs's f64 rounding at the |bias| + amplitude = 80 deg
/// boundary, which the firmware accepts.
#[test]
fn range_checks_agree() {
    if harness().is_none() {
        return;
    }
    let body = ActiveBodyParams::default();
    let mut rng = Rng(7);
    let mut cmds = Vec::new();
    for _ in 0..20_000 {
        let c = match rng.range(0, 2) {
            0 => swim(
                rng.range(0, 400) as u16,
                rng.range(0, 900) as u16,
                rng.range(-900, 900) as i16,
            ),
            1 => turn(
                rng.range(0, 1) == 1,
                rng.range(0, 900) as u16,
                rng.range(0, 2100) as u16,
                rng.range(0, 5100) as u16,
            ),
            _ => Cmd::Servo {
                dd: rng.range(-420, 420) as i16,
            },
        };
        cmds.push(c);
    }
    // The edges themselves.
    for amp in 0..=800u16 {
        let b = (800 - amp) as i16;
        cmds.extend([swim(350, amp, b), swim(351, amp, -b), swim(0, amp, b + 1)]);
    }
    for ms in [39u16, 40, 2000, 2001, 5000, 5001] {
        cmds.extend([
            turn(false, 800, ms, 100),
            turn(true, 801, 100, ms),
            turn(true, 0, 100, ms),
        ]);
    }
    cmds.extend([398, 399, -398, -399].map(|dd| Cmd::Servo { dd }));
    let script: String = cmds
        .iter()
        .map(|c| format!("check {}\n", c.script()))
        .collect();
    let exe = harness().unwrap();
    let mut child = Command::new(exe)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stdin = child.stdin.take().unwrap();
    let w = std::thread::spawn(move || stdin.write_all(script.as_bytes()));
    let out = child.wait_with_output().unwrap();
    w.join().unwrap().unwrap();
    let verdicts: Vec<String> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(String::from)
        .collect();
    assert_eq!(verdicts.len(), cmds.len());
    let mut f64_boundary = 0;
    for (c, v) in cmds.iter().zip(&verdicts) {
        let rust_ok = c
            .gait()
            .validate(shoal_twin::gait::max_servo_deg(&body))
            .is_ok();
        let c_ok = v == "valid";
        if rust_ok == c_ok {
            continue;
        }
        match *c {
            Cmd::Swim {
                amp_dd,
                bias_dd,
                centihz,
            } if c_ok
                && !rust_ok
                && centihz <= 350
                && u32::from(amp_dd) + u32::from(bias_dd.unsigned_abs()) == 800 =>
            {
                f64_boundary += 1
            }
            _ => panic!("{c:?}: firmware says {v}, gait.rs says {rust_ok}"),
        }
    }
    eprintln!("range checks agree but for {f64_boundary} exact-boundary swims gait.rs refuses by f64 rounding");
}
