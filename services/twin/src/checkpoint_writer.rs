//! Checkpoints to disk off the service loop. Writing and fsyncing one file per
//! fish per second on the loop that steps the twins would stall them (100 fish
//! on an SD card: about a second of fsync a second). Instead the loop hands the
//! newest batch of every fish's checkpoint to one writer thread and goes on.
//!
//! Newest wins: if the writer is still busy with the last batch when the next
//! one comes, the waiting batch is replaced (and counted), never queued, so a
//! slow disk costs staleness on disk, never memory or twin time. Each file is
//! written whole to a temporary name, synced, renamed over the old one, and the
//! directory is synced once per batch, so a crash leaves the old checkpoint or
//! the new one, never a torn one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

use shoal_proto::FishId;

/// One JSON document per fish.
pub type Batch = BTreeMap<FishId, Vec<u8>>;

#[derive(Default)]
struct Mailbox {
    batch: Option<Batch>,
    closed: bool,
}

#[derive(Default)]
struct Shared {
    mailbox: Mutex<Mailbox>,
    wake: Condvar,
    /// Batches replaced before the writer got to them.
    superseded: AtomicU64,
    /// Batches written.
    written: AtomicU64,
    /// Files that could not be written.
    errors: AtomicU64,
}

/// The handle the service loop holds.
pub struct CheckpointWriter {
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

/// What the writer has done so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct WriterStats {
    pub written: u64,
    pub superseded: u64,
    pub errors: u64,
}

impl CheckpointWriter {
    /// Start the writer thread for checkpoints in `dir` (`fish-{id}.json`).
    pub fn start(dir: PathBuf) -> std::io::Result<CheckpointWriter> {
        let shared = Arc::new(Shared::default());
        let s = Arc::clone(&shared);
        let thread = std::thread::Builder::new()
            .name("twin-checkpoints".into())
            .spawn(move || writer_loop(&dir, &s))?;
        Ok(CheckpointWriter {
            shared,
            thread: Some(thread),
        })
    }

    /// Hand over the newest checkpoints; returns at once.
    pub fn submit(&self, batch: Batch) {
        let mut m = self
            .shared
            .mailbox
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        if m.batch.replace(batch).is_some() {
            self.shared.superseded.fetch_add(1, Ordering::Relaxed);
        }
        self.shared.wake.notify_one();
    }

    pub fn stats(&self) -> WriterStats {
        WriterStats {
            written: self.shared.written.load(Ordering::Relaxed),
            superseded: self.shared.superseded.load(Ordering::Relaxed),
            errors: self.shared.errors.load(Ordering::Relaxed),
        }
    }

    /// Write what is waiting, then stop: the last checkpoints reach the disk
    /// before the service exits.
    pub fn finish(mut self) -> WriterStats {
        self.close();
        self.stats()
    }

    fn close(&mut self) {
        {
            let mut m = self
                .shared
                .mailbox
                .lock()
                .unwrap_or_else(|p| p.into_inner());
            m.closed = true;
            self.shared.wake.notify_one();
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for CheckpointWriter {
    fn drop(&mut self) {
        self.close();
    }
}

fn writer_loop(dir: &Path, shared: &Shared) {
    loop {
        let batch = {
            let mut m = shared.mailbox.lock().unwrap_or_else(|p| p.into_inner());
            loop {
                if let Some(b) = m.batch.take() {
                    break b;
                }
                if m.closed {
                    return;
                }
                m = shared.wake.wait(m).unwrap_or_else(|p| p.into_inner());
            }
        };
        for (id, json) in &batch {
            if let Err(e) = write_atomically(&checkpoint_path(dir, *id), json) {
                shared.errors.fetch_add(1, Ordering::Relaxed);
                tracing::warn!(fish = %id, "cannot write checkpoint to {}: {e}", dir.display());
            }
        }
        shared.written.fetch_add(1, Ordering::Relaxed);
    }
}

pub fn checkpoint_path(dir: &Path, id: FishId) -> PathBuf {
    dir.join(format!("fish-{id}.json"))
}

/// Atomically and durably (shoal-proto's one rule for every file shoal writes).
fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    shoal_proto::files::write_atomically(path, bytes, shoal_proto::files::Access::Shared)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(v: u8) -> Batch {
        (1..=3)
            .map(|i| (FishId::new(i).unwrap(), vec![b'0' + v]))
            .collect()
    }

    #[test]
    fn the_newest_batch_reaches_the_disk_and_finish_waits_for_it() {
        let dir = tempfile::tempdir().unwrap();
        let w = CheckpointWriter::start(dir.path().to_path_buf()).unwrap();
        for v in 0..50 {
            w.submit(batch(v % 10));
        }
        w.submit(batch(7));
        let stats = w.finish();
        for i in 1..=3 {
            let got = std::fs::read(checkpoint_path(dir.path(), FishId::new(i).unwrap())).unwrap();
            assert_eq!(got, b"7", "fish {i} has the newest checkpoint");
        }
        assert_eq!(stats.errors, 0);
        // Every batch was either written or replaced by a newer one.
        assert_eq!(stats.written + stats.superseded, 51, "{stats:?}");
        assert!(!dir.path().join("fish-1.json.tmp").exists());
    }

    #[test]
    fn a_directory_that_cannot_be_written_is_counted_not_fatal() {
        let dir = tempfile::tempdir().unwrap();
        let gone = dir.path().join("gone");
        let w = CheckpointWriter::start(gone).unwrap();
        w.submit(batch(1));
        let stats = w.finish();
        assert_eq!(stats.errors, 3, "{stats:?}");
    }
}
