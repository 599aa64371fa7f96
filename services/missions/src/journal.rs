//! The missions a service has known, kept on disk (`missions.json` in the state
//! directory), so a restarted service still lists them, and knows which ones a
//! crash left queued or running: those fish were swimming with no controller
//! watching the walls (see [`crate::service`] for what it does with them).
//!
//! Writes are atomic (a temporary file, fsync, rename), so a crash mid-write
//! leaves the previous journal. A journal that cannot be read is not deleted:
//! it is moved aside (`missions.json.unreadable-<unix seconds>`) and named in the
//! error, and the service starts with an empty one.

use std::path::{Path, PathBuf};

use shoal_proto::messages::{EstopLatch, Mission};

pub const FILE_NAME: &str = "missions.json";
/// The e-stop latch, beside the journal.
pub const LATCH_FILE_NAME: &str = "estop.json";

#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    #[error("missions journal {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("missions journal {path} is not readable ({why}); moved it to {moved_to} and started afresh")]
    Unreadable {
        path: PathBuf,
        why: String,
        moved_to: PathBuf,
    },
}

#[derive(Debug, Clone)]
pub struct Journal {
    path: PathBuf,
}

impl Journal {
    /// The journal in `dir` (created if missing).
    pub fn open(dir: &Path) -> Result<Self, JournalError> {
        std::fs::create_dir_all(dir).map_err(|source| JournalError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        Ok(Self {
            path: dir.join(FILE_NAME),
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The missions saved last, oldest first; none if there is no journal yet.
    pub fn load(&self) -> Result<Vec<Mission>, JournalError> {
        let bytes = match std::fs::read(&self.path) {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(source) => {
                return Err(JournalError::Io {
                    path: self.path.clone(),
                    source,
                })
            }
        };
        serde_json::from_slice(&bytes).or_else(|e| {
            let stamp = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_millis())
                .unwrap_or(0);
            // Never over an earlier unreadable journal.
            let mut moved_to = self
                .path
                .with_file_name(format!("{FILE_NAME}.unreadable-{stamp}"));
            let mut n = 1;
            while moved_to.exists() {
                moved_to = self
                    .path
                    .with_file_name(format!("{FILE_NAME}.unreadable-{stamp}-{n}"));
                n += 1;
            }
            std::fs::rename(&self.path, &moved_to).map_err(|source| JournalError::Io {
                path: self.path.clone(),
                source,
            })?;
            Err(JournalError::Unreadable {
                path: self.path.clone(),
                why: e.to_string(),
                moved_to,
            })
        })
    }

    /// The e-stop latch kept beside the journal (`estop.json`), so a restarted
    /// service stays latched; unlatched if there is none or it is unreadable
    /// (said in the log: an unreadable latch file is moved aside like a journal).
    pub fn load_latch(&self) -> EstopLatch {
        let path = self.latch_path();
        match std::fs::read(&path) {
            Ok(b) => serde_json::from_slice(&b).unwrap_or_else(|e| {
                let moved = path.with_extension("json.unreadable");
                tracing::error!(
                    "e-stop latch {} is not readable ({e}); moved to {}, starting LATCHED \
                     to be safe: reset it once the fleet is checked",
                    path.display(),
                    moved.display()
                );
                let _ = std::fs::rename(&path, &moved);
                EstopLatch {
                    latched: true,
                    source: Some("missions service".into()),
                    reason: Some(format!("unreadable latch file {}", path.display())),
                    since_s: None,
                }
            }),
            Err(_) => EstopLatch::default(),
        }
    }

    /// Keep the latch, atomically and durably (as the journal).
    pub fn save_latch(&self, latch: &EstopLatch) -> Result<(), JournalError> {
        let json = serde_json::to_vec(latch).unwrap_or_default();
        write_durably(&self.latch_path(), &json)
    }

    fn latch_path(&self) -> PathBuf {
        self.path.with_file_name(LATCH_FILE_NAME)
    }

    /// Replace the journal with `missions`, atomically and durably: the data is
    /// synced before the rename, and the directory after it, so a power cut
    /// leaves either the old journal or the new one. (Blocking, on the caller's
    /// thread: a journal of 1000 missions is a few hundred kB.)
    pub fn save(&self, missions: &[&Mission]) -> Result<(), JournalError> {
        let io = |source| JournalError::Io {
            path: self.path.clone(),
            source,
        };
        let json = serde_json::to_vec(missions).map_err(|e| io(std::io::Error::other(e)))?;
        write_durably(&self.path, &json)
    }
}

/// A temporary file, synced, renamed over `path`, then the directory synced: a
/// power cut leaves the old file or the new one (shoal-proto's one rule).
fn write_durably(path: &Path, bytes: &[u8]) -> Result<(), JournalError> {
    shoal_proto::files::write_atomically(path, bytes, shoal_proto::files::Access::Shared).map_err(
        |source| JournalError::Io {
            path: path.to_path_buf(),
            source,
        },
    )
}

#[cfg(test)]
mod latch_tests {
    use super::*;

    #[test]
    fn the_latch_survives_a_restart_and_an_unreadable_one_latches() {
        let dir = tempfile::tempdir().unwrap();
        let j = Journal::open(dir.path()).unwrap();
        assert!(!j.load_latch().latched, "no file: unlatched");
        let l = EstopLatch {
            latched: true,
            source: Some("gateway".into()),
            reason: Some("pump".into()),
            since_s: Some(12.5),
        };
        j.save_latch(&l).unwrap();
        assert_eq!(Journal::open(dir.path()).unwrap().load_latch(), l);
        std::fs::write(dir.path().join(LATCH_FILE_NAME), b"{not json").unwrap();
        assert!(j.load_latch().latched, "unreadable: latched, to be safe");
        assert!(dir.path().join("estop.json.unreadable").exists());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shoal_proto::messages::{MissionRequest, MissionState};
    use shoal_proto::FishId;

    fn mission(id: &str, state: MissionState) -> Mission {
        Mission {
            id: id.into(),
            fish: FishId::new(1).unwrap(),
            request: MissionRequest::Stop,
            state,
            reason: None,
            created_s: 1.0,
            started_s: None,
            ended_s: None,
            group: None,
            plan: None,
            replans: 0,
        }
    }

    #[test]
    fn saves_and_loads_in_order_and_starts_empty() {
        let dir = tempfile::tempdir().unwrap();
        let j = Journal::open(&dir.path().join("state")).unwrap();
        assert!(j.load().unwrap().is_empty());
        let a = mission("m1", MissionState::Succeeded);
        let b = mission("m2", MissionState::Running);
        j.save(&[&a, &b]).unwrap();
        assert_eq!(j.load().unwrap(), vec![a, b]);
        assert!(!j.path().with_extension("json.tmp").exists());
    }

    #[test]
    fn an_unreadable_journal_is_moved_aside_and_named() {
        let dir = tempfile::tempdir().unwrap();
        let j = Journal::open(dir.path()).unwrap();
        std::fs::write(j.path(), b"{ not json").unwrap();
        let e = j.load().unwrap_err().to_string();
        assert!(
            e.contains("missions.json") && e.contains("unreadable-"),
            "{e}"
        );
        // Nothing lost: the bad file is kept beside, and the journal starts empty.
        let kept: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains("unreadable"))
            .collect();
        assert_eq!(kept.len(), 1);
        assert_eq!(std::fs::read(kept[0].path()).unwrap(), b"{ not json");
        assert!(j.load().unwrap().is_empty());
    }
}
