//! The emulated fish's driver against real processes: the firmware's runner
//! (built here with make, under the e2e rig's lock file) and runners that
//! fail. The radio side (the bridge, acks, failsafe) is tests/radio_link.rs.

use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

use shoal_sim::{ChannelConfig, EmulatorConfig, FirmwareConfig, SimConfig, SimError, Tank};
use tokio_util::sync::CancellationToken;

/// The ELF and the runner, or why they cannot be built (then the test skips).
fn build() -> Result<(PathBuf, PathBuf), String> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../firmware")
        .canonicalize()
        .map_err(|e| e.to_string())?;
    std::fs::create_dir_all(dir.join("build")).map_err(|e| e.to_string())?;
    let lock =
        std::fs::File::create(dir.join("build/.test-build.lock")).map_err(|e| e.to_string())?;
    lock.lock().map_err(|e| e.to_string())?;
    for target in [None, Some("sim")] {
        let out = std::process::Command::new("make")
            .arg("-s")
            .arg("-C")
            .arg(&dir)
            .args(target)
            .output()
            .map_err(|e| e.to_string())?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).into_owned());
        }
    }
    Ok((
        dir.join("build/shoal_fish.elf"),
        dir.join("build/shoal-simavr"),
    ))
}

fn config(dir: &Path, count: u8, emu: EmulatorConfig) -> SimConfig {
    SimConfig {
        count,
        fleet_file: dir.join("fleet.toml"),
        port_dir: dir.join("ports"),
        channel: ChannelConfig::default(),
        firmware: FirmwareConfig::default(),
        emulator: Some(emu),
        tank: Tank::default(),
        camera: None,
        seed: 1,
    }
}

/// A script standing in for the runner: the real one for fish 1, a failing
/// one (a message on stderr, exit 3) for every other fish.
fn fails_after_fish_1(dir: &Path, real: &Path) -> PathBuf {
    let path = dir.join("runner.sh");
    std::fs::write(
        &path,
        format!(
            "#!/bin/sh\n[ \"$2\" = 1 ] && exec '{}' \"$@\"\necho \"no servo on fish $2\" >&2\nexit 3\n",
            real.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).unwrap();
    path
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_fleet_whose_second_runner_dies_at_start_says_why_and_stops_the_first() {
    let (elf, runner) = match build() {
        Ok(b) => b,
        Err(why) => {
            eprintln!("SKIPPED: the firmware cannot be built here: {why}");
            return;
        }
    };
    let dir = tempfile::tempdir().unwrap();
    let mut emu = EmulatorConfig::new(&elf, dir.path().join("state"));
    emu.runner = fails_after_fish_1(dir.path(), &runner);
    let shutdown = CancellationToken::new();
    let err = match shoal_sim::start(&config(dir.path(), 2, emu), None, &shutdown).await {
        Ok(_) => panic!("fish 2's runner fails"),
        Err(e) => e,
    };
    let text = err.to_string();
    eprintln!("{text}");
    assert!(matches!(err, SimError::Emulator(_)), "{err:?}");
    assert!(
        text.contains("fish 2")
            && text.contains("exit status: 3")
            && text.contains("no servo on fish 2"),
        "{text}"
    );
    // Fish 1's runner was started, then stopped again: it quit (removing its
    // port link and saving its EEPROM); no fleet file names a fish that is
    // not there.
    assert!(std::fs::symlink_metadata(dir.path().join("ports/fish-1")).is_err());
    assert_eq!(
        std::fs::metadata(dir.path().join("state/fish-1.eeprom"))
            .unwrap()
            .len(),
        1024
    );
    assert!(!dir.path().join("fleet.toml").exists());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_runner_that_is_not_the_runner_is_refused_with_its_first_line() {
    let dir = tempfile::tempdir().unwrap();
    let elf = dir.path().join("fish.elf");
    std::fs::write(&elf, b"\x7fELF, enough for the check").unwrap();
    let mut emu = EmulatorConfig::new(&elf, dir.path().join("state"));
    // echo prints its arguments: a first line that is not `pty <path>`.
    emu.runner = PathBuf::from("/bin/echo");
    let shutdown = CancellationToken::new();
    let err = match shoal_sim::start(&config(dir.path(), 1, emu), None, &shutdown).await {
        Ok(_) => panic!("echo is no runner"),
        Err(e) => e.to_string(),
    };
    assert!(err.contains("not `pty <path>`"), "{err}");
    // The key travels in the environment, never on the command line.
    assert!(err.contains("--key-env SHOAL_FISH_KEY"), "{err}");
    let fleet_key_hex_len = 64;
    assert!(
        !err.split_whitespace()
            .any(|w| w.len() == fleet_key_hex_len && w.chars().all(|c| c.is_ascii_hexdigit())),
        "{err}"
    );
}
