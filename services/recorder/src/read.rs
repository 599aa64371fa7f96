//! Reading logs back, streaming (memory bounded by one chunk, not the file), and
//! tolerant of a file cut by a crash: every message before the cut is read.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use mcap::sans_io::LinearReaderOptions;
use mcap::Message;
use serde::Serialize;

#[derive(Debug, thiserror::Error)]
pub enum ReadError {
    #[error("cannot open {path}: {source}")]
    Open {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path} is not an MCAP file (no MCAP magic at its start)")]
    NotMcap { path: PathBuf },
    #[error("cannot write {path}: {detail}")]
    Write { path: PathBuf, detail: String },
    #[error("{path} already exists; give another output or remove it")]
    Exists { path: PathBuf },
}

/// Every message of `path` in file order, and what stopped the reading early
/// (`Some(error)` for a file cut by a crash: the messages before the cut are
/// all delivered first).
pub fn for_each_message(
    path: &Path,
    mut each: impl FnMut(Message<'static>),
) -> Result<Option<String>, ReadError> {
    let file = File::open(path).map_err(|source| ReadError::Open {
        path: path.into(),
        source,
    })?;
    let mut head = [0u8; 8];
    {
        use std::io::Read;
        let mut f = &file;
        let n = f.read(&mut head).map_err(|source| ReadError::Open {
            path: path.into(),
            source,
        })?;
        if n < 8 || head != mcap::MAGIC[..8] {
            return Err(ReadError::NotMcap { path: path.into() });
        }
    }
    let file = File::open(path).map_err(|source| ReadError::Open {
        path: path.into(),
        source,
    })?;
    // The data end record closes the data section: messages after it do not
    // exist, and a cut file has no end magic anyway.
    let reader = mcap::io::MessageReader::new_with_options(
        BufReader::with_capacity(256 * 1024, file),
        LinearReaderOptions::default().with_skip_end_magic(true),
    );
    for m in reader {
        match m {
            Ok(m) => each(m),
            Err(e) => return Ok(Some(describe(&e))),
        }
    }
    // A file cut at a record boundary reads cleanly to its end: only the
    // closing magic tells a finished file.
    if !ends_with_magic(path) {
        return Ok(Some(
            "the file ends without its summary and footer (the recorder did not finish it)".into(),
        ));
    }
    Ok(None)
}

fn ends_with_magic(path: &Path) -> bool {
    use std::io::{Read, Seek, SeekFrom};
    let Ok(mut f) = File::open(path) else {
        return false;
    };
    let mut tail = [0u8; 8];
    f.seek(SeekFrom::End(-8)).is_ok() && f.read_exact(&mut tail).is_ok() && tail == mcap::MAGIC[..8]
}

fn describe(e: &mcap::McapError) -> String {
    let mut s = e.to_string();
    let mut src = std::error::Error::source(e);
    while let Some(inner) = src {
        s.push_str(": ");
        s.push_str(&inner.to_string());
        src = inner.source();
    }
    s
}

/// One channel of a log.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ChannelInfo {
    pub topic: String,
    pub message_encoding: String,
    /// Schema name, if the channel has one.
    pub schema: Option<String>,
    pub schema_encoding: Option<String>,
    pub messages: u64,
    pub first_sequence: u32,
    pub last_sequence: u32,
}

/// What `shoal log info` says about a file.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LogInfo {
    pub file: String,
    /// True when the file reads to its data end cleanly (a recovered file or a
    /// finished recording); false for a file cut by a crash.
    pub complete: bool,
    /// Why reading stopped early, when it did.
    pub error: Option<String>,
    pub messages: u64,
    /// First and last log time, nanoseconds since the UNIX epoch.
    pub start_ns: Option<u64>,
    pub end_ns: Option<u64>,
    pub duration_s: f64,
    pub channels: Vec<ChannelInfo>,
    /// Schema names, each once.
    pub schemas: Vec<String>,
    /// The messages' schema version the recorder wrote
    /// (`shoal_proto::SCHEMA_VERSION`); None: a file from before versions
    /// were recorded (version 1).
    pub schema_version: Option<u32>,
}

/// The metadata record the recorder writes first in every file.
pub fn schema_metadata() -> mcap::records::Metadata {
    mcap::records::Metadata {
        name: "shoal".into(),
        metadata: [
            (
                "schema_version".to_string(),
                shoal_proto::SCHEMA_VERSION.to_string(),
            ),
            ("shoal".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ]
        .into_iter()
        .collect(),
    }
}

/// The schema version in a file's `shoal` metadata record (written right
/// after its header, so the first 64 KiB hold it; a cut file has it too).
pub fn schema_version(path: &Path) -> Option<u32> {
    use std::io::Read;
    let mut head = Vec::new();
    File::open(path)
        .ok()?
        .take(64 * 1024)
        .read_to_end(&mut head)
        .ok()?;
    let reader = mcap::read::LinearReader::new_with_options(
        &head,
        mcap::read::Options::IgnoreEndMagic.into(),
    )
    .ok()?;
    for record in reader {
        match record {
            Ok(mcap::records::Record::Metadata(m)) if m.name == "shoal" => {
                return m.metadata.get("schema_version")?.parse().ok();
            }
            // The metadata comes before any data: past the first chunk, none.
            Ok(mcap::records::Record::Chunk { .. }) | Err(_) => return None,
            Ok(_) => {}
        }
    }
    None
}

pub fn info(path: &Path) -> Result<LogInfo, ReadError> {
    let mut channels: BTreeMap<(String, u16), ChannelInfo> = BTreeMap::new();
    let (mut start, mut end) = (None::<u64>, None::<u64>);
    let mut messages = 0;
    let error = for_each_message(path, |m| {
        messages += 1;
        start = Some(start.map_or(m.log_time, |s| s.min(m.log_time)));
        end = Some(end.map_or(m.log_time, |e| e.max(m.log_time)));
        let c = channels
            .entry((m.channel.topic.clone(), m.channel.id))
            .or_insert_with(|| ChannelInfo {
                topic: m.channel.topic.clone(),
                message_encoding: m.channel.message_encoding.clone(),
                schema: m.channel.schema.as_ref().map(|s| s.name.clone()),
                schema_encoding: m.channel.schema.as_ref().map(|s| s.encoding.clone()),
                messages: 0,
                first_sequence: m.sequence,
                last_sequence: m.sequence,
            });
        c.messages += 1;
        c.last_sequence = m.sequence;
    })?;
    let channels: Vec<ChannelInfo> = channels.into_values().collect();
    let mut schemas: Vec<String> = channels.iter().filter_map(|c| c.schema.clone()).collect();
    schemas.sort();
    schemas.dedup();
    Ok(LogInfo {
        file: path.display().to_string(),
        complete: error.is_none(),
        error,
        messages,
        start_ns: start,
        end_ns: end,
        duration_s: match (start, end) {
            (Some(s), Some(e)) => (e - s) as f64 * 1e-9,
            _ => 0.0,
        },
        channels,
        schemas,
        schema_version: schema_version(path),
    })
}

/// What `shoal log recover` did.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RecoverReport {
    pub input: String,
    pub output: String,
    pub messages: u64,
    pub channels: usize,
    /// Where the input was cut (None: it was complete).
    pub input_error: Option<String>,
}

/// Rewrite every intact message of `input` (a file cut by a crash, say) into a
/// new, finished MCAP file `output`, keeping channels, schemas, sequence numbers
/// and times. Refuses to overwrite `output`.
pub fn recover(input: &Path, output: &Path) -> Result<RecoverReport, ReadError> {
    if output.exists() {
        return Err(ReadError::Exists {
            path: output.into(),
        });
    }
    let werr = |detail: String| ReadError::Write {
        path: output.into(),
        detail,
    };
    let file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(output)
        .map_err(|e| werr(e.to_string()))?;
    let mut out = mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .library(format!(
            "shoal-recorder/{} (recover)",
            env!("CARGO_PKG_VERSION")
        ))
        .create(BufWriter::new(file))
        .map_err(|e| werr(describe(&e)))?;
    // The input's schema version goes with its messages.
    if let Some(v) = schema_version(input) {
        let mut meta = schema_metadata();
        meta.metadata.insert("schema_version".into(), v.to_string());
        out.write_metadata(&meta).map_err(|e| werr(describe(&e)))?;
    }
    let mut messages = 0u64;
    let mut channels = std::collections::HashSet::new();
    let mut write_error = None;
    let input_error = for_each_message(input, |m| {
        if write_error.is_some() {
            return;
        }
        channels.insert(m.channel.id);
        match out.write(&m) {
            Ok(()) => messages += 1,
            Err(e) => write_error = Some(describe(&e)),
        }
    })?;
    if let Some(e) = write_error {
        return Err(werr(e));
    }
    out.finish().map_err(|e| werr(describe(&e)))?;
    out.into_inner().flush().map_err(|e| werr(e.to_string()))?;
    Ok(RecoverReport {
        input: input.display().to_string(),
        output: output.display().to_string(),
        messages,
        channels: channels.len(),
        input_error,
    })
}

/// `run-1.mcap` -> `run-1.recovered.mcap`
pub fn recovered_name(input: &Path) -> PathBuf {
    let stem = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "log".into());
    input.with_file_name(format!("{stem}.recovered.mcap"))
}
