//! The missions a service has known, kept on disk (`missions.json` in the state
//! directory), so a restarted service still lists them, and knows which ones a
//! crash left queued or running: those fish were swimming with no controller
//! watching the walls (see [`crate::service`] for what it does with them).
//!
//! Writes are atomic (a temporary file, fsync, rename), so a crash mid-write
//! leaves the previous journal. A journal that cannot be read is not deleted:
//! it is moved aside (`missions.json.unreadable-<unix seconds>`) and named in the
//! error, and the service starts with an empty one.

use std::io::Write;
use std::path::{Path, PathBuf};

use shoal_proto::messages::Mission;

pub const FILE_NAME: &str = "missions.json";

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
        let tmp = self.path.with_extension("json.tmp");
        let mut f = std::fs::File::create(&tmp).map_err(io)?;
        f.write_all(&json).map_err(io)?;
        f.sync_all().map_err(io)?;
        std::fs::rename(&tmp, &self.path).map_err(io)?;
        if let Some(dir) = self.path.parent() {
            std::fs::File::open(dir)
                .and_then(|d| d.sync_all())
                .map_err(io)?;
        }
        Ok(())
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
