//! A pseudo-terminal that stands in for the USB serial adapter of a real radio.
//!
//! The bridge opens the slave side with tokio-serial, exactly as it opens
//! `/dev/ttyUSB0`. The slave's `/dev/pts/N` name changes each time a PTY is made,
//! so the fish's port is a stable symlink to it (as udev's `/dev/serial/by-id/`
//! links are for real adapters): "unplug" closes the PTY and removes the link,
//! "replug" makes a new PTY and points the link at it.

use std::fs::File;
// std's Read/Write only here: this module uses no tokio I/O traits (E0034).
use std::io::{self, Read, Write};
use std::os::fd::OwnedFd;
use std::path::{Path, PathBuf};

use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::pty::openpty;
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
use std::os::fd::AsRawFd;
use tokio::io::unix::AsyncFd;

pub struct Pty {
    master: AsyncFd<File>,
    /// Held open so the master never reads EIO while no bridge has the port open.
    _slave: OwnedFd,
    slave_path: PathBuf,
    link: PathBuf,
}

impl Pty {
    /// Make a PTY in raw mode and point `link` at its slave.
    pub fn open(link: &Path) -> io::Result<Pty> {
        let pty = openpty(None, None).map_err(io::Error::from)?;
        let mut t = tcgetattr(&pty.slave).map_err(io::Error::from)?;
        cfmakeraw(&mut t);
        tcsetattr(&pty.slave, SetArg::TCSANOW, &t).map_err(io::Error::from)?;
        let flags = OFlag::from_bits_truncate(
            fcntl(pty.master.as_raw_fd(), FcntlArg::F_GETFL).map_err(io::Error::from)?,
        );
        fcntl(
            pty.master.as_raw_fd(),
            FcntlArg::F_SETFL(flags | OFlag::O_NONBLOCK),
        )
        .map_err(io::Error::from)?;
        let slave_path = nix::unistd::ttyname(&pty.slave).map_err(io::Error::from)?;

        // Replace the link atomically: a bridge retrying its open sees either
        // no port or the new one, never a dangling half-made link.
        let tmp = link.with_extension("new");
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&slave_path, &tmp)?;
        std::fs::rename(&tmp, link)?;

        // SAFETY: the File owns the master fd and lives inside the AsyncFd until it
        // is dropped; nothing else closes or replaces that fd.
        let master =
            unsafe { AsyncFd::register(File::from(pty.master)) }.map_err(io::Error::from)?;
        Ok(Pty {
            master,
            _slave: pty.slave,
            slave_path,
            link: link.to_path_buf(),
        })
    }

    /// The `/dev/pts/N` behind the link.
    pub fn slave_path(&self) -> &Path {
        &self.slave_path
    }

    /// Bytes the bridge wrote to the port.
    pub async fn read(&self, buf: &mut [u8]) -> io::Result<usize> {
        loop {
            let mut guard = self.master.readable().await?;
            match guard.try_io(|f| f.get_ref().read(buf)) {
                Ok(r) => return r,
                Err(_would_block) => continue,
            }
        }
    }

    /// Write what the radio received to the port, without waiting: bytes the
    /// bridge is not reading fast enough are dropped, as a UART would overrun.
    /// Returns how many were written.
    pub fn write_now(&self, bytes: &[u8]) -> usize {
        let mut f = self.master.get_ref();
        let mut done = 0;
        while done < bytes.len() {
            match f.write(&bytes[done..]) {
                Ok(0) => break,
                Ok(n) => done += n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(_) => break,
            }
        }
        done
    }

    /// Unplug: close the PTY and remove the link.
    pub fn close(self) {
        let _ = std::fs::remove_file(&self.link);
    }
}
