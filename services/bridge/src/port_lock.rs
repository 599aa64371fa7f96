//! Who holds a serial port. tokio-serial (serialport) opens a port exclusively:
//! `TIOCEXCL`, which turns away any later opener that is not root, and an
//! exclusive `flock`, which turns away every opener that asks for one (another
//! bridge, `shoal sim`, minicom and most serial tools). When the lock is taken,
//! this module finds the process that holds it in `/proc/locks`, so the error
//! says "in use by PID 1234 (shoal)" rather than "Unable to acquire exclusive
//! lock".
//!
//! Known limitation: a root process that opens the port without asking for a
//! lock (`cat /dev/ttyUSB0` as root) cannot be kept out by the kernel; it steals
//! bytes from the bridge. Nothing here can see it until it takes a lock.

use std::os::unix::fs::MetadataExt;
use std::path::Path;

/// The PID and command name of the process holding a `flock` on `port`, if
/// `/proc/locks` names one (Linux only; `None` elsewhere or when unreadable).
pub fn lock_holder(port: &Path) -> Option<(u32, String)> {
    let meta = std::fs::metadata(port).ok()?;
    let locks = std::fs::read_to_string("/proc/locks").ok()?;
    let pid = holder_in(&locks, meta.dev(), meta.ino())?;
    let comm = std::fs::read_to_string(format!("/proc/{pid}/comm"))
        .map(|c| c.trim().to_string())
        .unwrap_or_else(|_| "?".into());
    Some((pid, comm))
}

/// Parse `/proc/locks` ("1: FLOCK ADVISORY WRITE 1234 00:18:3 0 EOF") for the
/// holder of a lock on the file with device `dev` and inode `ino`. The device
/// is written as hex major:minor, as the kernel prints it.
fn holder_in(locks: &str, dev: u64, ino: u64) -> Option<u32> {
    let (major, minor) = (libc_major(dev), libc_minor(dev));
    locks.lines().find_map(|line| {
        let fields: Vec<&str> = line.split_whitespace().collect();
        // "->" marks a waiter, not a holder: it shifts the fields by one.
        if fields.get(1) == Some(&"->") {
            return None;
        }
        let pid: u32 = fields.get(4)?.parse().ok()?;
        let mut file = fields.get(5)?.split(':');
        let maj = u64::from_str_radix(file.next()?, 16).ok()?;
        let min = u64::from_str_radix(file.next()?, 16).ok()?;
        let inode: u64 = file.next()?.parse().ok()?;
        (maj == major && min == minor && inode == ino).then_some(pid)
    })
}

/// glibc's `major()`/`minor()` for a Linux `dev_t`.
fn libc_major(dev: u64) -> u64 {
    ((dev >> 32) & 0xffff_f000) | ((dev >> 8) & 0x0000_0fff)
}
fn libc_minor(dev: u64) -> u64 {
    ((dev >> 12) & 0xffff_ff00) | (dev & 0x0000_00ff)
}

/// An open error in words a person can act on: a taken lock names its holder.
pub fn explain_open_error(port: &str, e: &tokio_serial::Error) -> String {
    let locked = e.kind == tokio_serial::ErrorKind::NoDevice
        && e.description.contains("exclusive lock")
        || e.kind == tokio_serial::ErrorKind::Io(std::io::ErrorKind::ResourceBusy);
    if !locked {
        return e.to_string();
    }
    match lock_holder(Path::new(port)) {
        Some((pid, comm)) => format!(
            "port {port} is in use by PID {pid} ({comm}): two programs on one radio \
             garble it; stop the other one"
        ),
        None => format!(
            "port {port} is in use by another program (which one could not be told): \
             two programs on one radio garble it; stop the other one"
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_line_names_its_holder() {
        // /dev/pts/3 on devpts (0:25) has inode 6; a waiter line is skipped.
        let dev = (0u64 << 8) | 25;
        let locks = "1: POSIX  ADVISORY  WRITE 99 00:19:6 0 EOF\n\
                     2: FLOCK  ADVISORY  WRITE 4242 00:19:6 0 EOF\n\
                     2: -> FLOCK  ADVISORY  WRITE 77 00:19:6 0 EOF\n";
        assert_eq!(holder_in(locks, dev, 6), Some(99));
        assert_eq!(holder_in(locks, dev, 7), None);
        let locks = "2: FLOCK  ADVISORY  WRITE 4242 00:19:6 0 EOF\n";
        assert_eq!(holder_in(locks, dev, 6), Some(4242));
    }
}

#[cfg(test)]
mod pty_tests {
    use tokio_serial::SerialPortBuilderExt;

    /// The bridge's own way of opening a port, twice: the second opener is
    /// refused, and told who holds it (this test's own process).
    #[tokio::test]
    async fn a_second_opener_is_told_the_port_is_in_use_and_by_whom() {
        let (_master, slave) = tokio_serial::SerialStream::pair().expect("a PTY pair");
        let path = tokio_serial::SerialPort::name(&slave).expect("the slave has a name");
        drop(slave);
        let _first = tokio_serial::new(&path, 9600)
            .open_native_async()
            .expect("the first open");
        let e = tokio_serial::new(&path, 9600)
            .open_native_async()
            .expect_err("a second open of one port must fail");
        let text = super::explain_open_error(&path, &e);
        assert!(
            text.contains("in use") && text.contains(&format!("PID {}", std::process::id())),
            "{text}"
        );
    }
}
