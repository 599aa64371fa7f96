//! `shoal test`'s work: scenario files (or the `*.toml` in directories),
//! each played with each seed on a pool of threads, reported in a fixed
//! order whatever finished first.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use crate::file::{read, Scenario};
use crate::play::{play, PlayError, Played};
use crate::report::RunReport;

/// What plays one scenario with one seed (`record`: keep the log for an
/// MCAP file): [`play`] on the virtual fleet, or another engine.
pub type Player = dyn Fn(&Scenario, u64, bool) -> Result<Played, PlayError> + Sync;

/// What to play and how.
#[derive(Debug, Clone)]
pub struct SuiteConfig {
    pub paths: Vec<PathBuf>,
    /// None: each scenario's own seed.
    pub seeds: Option<Vec<u64>>,
    pub jobs: usize,
    /// Write each run as `{dir}/{scenario}-seed{N}.mcap`.
    pub mcap_dir: Option<PathBuf>,
}

/// The scenario files named: files as given, directories' `*.toml` sorted.
pub fn scenario_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    let mut files = Vec::new();
    for p in paths {
        if p.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| format!("{}: {e}", p.display()))?
                .flatten()
                .map(|e| e.path())
                .filter(|f| f.extension().is_some_and(|x| x == "toml"))
                .collect();
            found.sort();
            if found.is_empty() {
                return Err(format!("{}: no scenario files (*.toml) in it", p.display()));
            }
            files.extend(found);
        } else if p.exists() {
            files.push(p.clone());
        } else {
            return Err(format!("{}: no such file or directory", p.display()));
        }
    }
    Ok(files)
}

fn stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scenario".into())
}

/// Play every scenario with every seed on the virtual fleet; `progress`
/// hears each run as it ends.
pub fn run(
    config: &SuiteConfig,
    progress: &(dyn Fn(&RunReport) + Sync),
) -> Result<Vec<RunReport>, String> {
    run_with(config, &play, progress)
}

/// Play every scenario with every seed by `player`.
pub fn run_with(
    config: &SuiteConfig,
    player: &Player,
    progress: &(dyn Fn(&RunReport) + Sync),
) -> Result<Vec<RunReport>, String> {
    let files = scenario_files(&config.paths)?;
    let mut work: Vec<(PathBuf, Result<Scenario, String>, u64)> = Vec::new();
    for f in files {
        match read(&f) {
            Ok(s) => {
                let seeds = config.seeds.clone().unwrap_or_else(|| vec![s.seed]);
                for seed in seeds {
                    work.push((f.clone(), Ok(s.clone()), seed));
                }
            }
            Err(e) => work.push((f.clone(), Err(e.to_string()), 0)),
        }
    }
    let results: Vec<Mutex<Option<RunReport>>> = work.iter().map(|_| Mutex::new(None)).collect();
    let next = AtomicUsize::new(0);
    let jobs = config.jobs.clamp(1, 64).min(work.len().max(1));
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some((path, scenario, seed)) = work.get(i) else {
                    break;
                };
                let report = one(path, scenario, *seed, config.mcap_dir.as_deref(), player);
                progress(&report);
                if let Ok(mut slot) = results[i].lock() {
                    *slot = Some(report);
                }
            });
        }
    });
    Ok(results
        .into_iter()
        .filter_map(|m| m.into_inner().ok().flatten())
        .collect())
}

fn one(
    path: &Path,
    scenario: &Result<Scenario, String>,
    seed: u64,
    mcap: Option<&Path>,
    player: &Player,
) -> RunReport {
    let shown = path.display().to_string();
    let s = match scenario {
        Ok(s) => s,
        Err(e) => {
            return RunReport {
                path: shown,
                name: stem(path),
                seed,
                virtual_s: 0.0,
                wall_s: 0.0,
                error: Some(e.clone()),
                verdicts: Vec::new(),
                timeline: Vec::new(),
            }
        }
    };
    let mut report = RunReport {
        path: shown,
        name: s.name.clone(),
        seed,
        virtual_s: s.duration.as_secs_f64(),
        wall_s: 0.0,
        error: None,
        verdicts: Vec::new(),
        timeline: Vec::new(),
    };
    match player(s, seed, mcap.is_some()) {
        Ok(played) => {
            report.wall_s = played.took.as_secs_f64();
            report.verdicts = played.verdicts;
            report.timeline = played.timeline;
            if let Some(dir) = mcap {
                let file = dir.join(format!("{}-seed{seed}.mcap", stem(path)));
                if let Err(e) = crate::log::write_mcap(&played.log, &file) {
                    report.error = Some(format!("cannot write {}: {e}", file.display()));
                }
            }
        }
        Err(e) => report.error = Some(e.to_string()),
    }
    report
}

/// `1..100` (inclusive), `7`, or `1,5,9`.
pub fn parse_seeds(s: &str) -> Result<Vec<u64>, String> {
    let bad = || format!("--seeds {s:?}: give a range A..B, a list A,B,C or one seed");
    if let Some((a, b)) = s.split_once("..") {
        let a: u64 = a.trim().parse().map_err(|_| bad())?;
        let b: u64 = b
            .trim()
            .trim_start_matches('=')
            .parse()
            .map_err(|_| bad())?;
        if b < a || b - a >= 100_000 {
            return Err(format!(
                "--seeds {s:?}: the range must run upwards, at most 100,000 seeds"
            ));
        }
        return Ok((a..=b).collect());
    }
    s.split(',')
        .map(|p| p.trim().parse::<u64>().map_err(|_| bad()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::parse_seeds;

    #[test]
    fn seeds_are_a_range_a_list_or_one() {
        assert_eq!(parse_seeds("1..4").unwrap(), vec![1, 2, 3, 4]);
        assert_eq!(parse_seeds("3,9").unwrap(), vec![3, 9]);
        assert_eq!(parse_seeds("7").unwrap(), vec![7]);
        assert!(parse_seeds("5..2").unwrap_err().contains("upwards"));
        assert!(parse_seeds("x").unwrap_err().contains("\"x\""));
    }
}
