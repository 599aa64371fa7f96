//! Verdicts as a person and a CI read them: one line per expectation (pass
//! or fail, the value measured, the limit), a summary, JUnit XML; and over
//! many seeds, each expectation's pass rate with its worst seed named.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::expect::Verdict;

/// One scenario played with one seed, as reported.
#[derive(Debug, Clone)]
pub struct RunReport {
    pub path: String,
    pub name: String,
    pub seed: u64,
    pub virtual_s: f64,
    pub wall_s: f64,
    /// Why it could not be played at all (then no verdicts).
    pub error: Option<String>,
    pub verdicts: Vec<Verdict>,
    /// What happened, for a failing run.
    pub timeline: Vec<String>,
}

impl RunReport {
    pub fn passed(&self) -> bool {
        self.error.is_none() && self.verdicts.iter().all(|v| v.pass)
    }
}

/// The lines of one run: a header, then one line per expectation.
pub fn lines(r: &RunReport) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{} ({}), seed {}: {:.0} s of fleet in {:.2} s",
        r.path, r.name, r.seed, r.virtual_s, r.wall_s
    );
    if let Some(e) = &r.error {
        let _ = writeln!(out, "  ERROR {e}");
    }
    if !r.passed() && !r.timeline.is_empty() {
        let _ = writeln!(out, "  what happened:");
        for l in &r.timeline {
            let _ = writeln!(out, "    {l}");
        }
    }
    for v in &r.verdicts {
        let _ = writeln!(
            out,
            "  {} {}:{}  {}: {} (limit {})",
            if v.pass { "pass" } else { "FAIL" },
            r.path,
            v.line,
            v.label,
            v.measured,
            v.limit
        );
    }
    out
}

/// Counts over runs: expectations passed and failed, runs that errored.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Totals {
    pub passed: usize,
    pub failed: usize,
    pub errors: usize,
}

pub fn totals(runs: &[RunReport]) -> Totals {
    let mut t = Totals::default();
    for r in runs {
        if r.error.is_some() {
            t.errors += 1;
        }
        for v in &r.verdicts {
            if v.pass {
                t.passed += 1;
            } else {
                t.failed += 1;
            }
        }
    }
    t
}

/// The closing line: `scenarios: N passed, N failed` (errors count as failed).
pub fn summary(runs: &[RunReport]) -> String {
    let t = totals(runs);
    let scenarios: std::collections::BTreeSet<&str> =
        runs.iter().map(|r| r.path.as_str()).collect();
    let seeds: std::collections::BTreeSet<u64> = runs.iter().map(|r| r.seed).collect();
    let wall: f64 = runs.iter().map(|r| r.wall_s).sum();
    let virt: f64 = runs.iter().map(|r| r.virtual_s).sum();
    format!(
        "{} scenario(s) x {} seed(s), {:.0} s of fleet in {:.1} s of compute; {} run(s) could not be played\nscenarios: {} passed, {} failed",
        scenarios.len(),
        seeds.len(),
        virt,
        wall,
        t.errors,
        t.passed,
        t.failed + t.errors
    )
}

/// Over several seeds: each expectation's pass rate, and the seed where it
/// fared worst (failed, or came closest to its limit), to rerun alone.
pub fn over_seeds(runs: &[RunReport]) -> String {
    #[derive(Default)]
    struct Rate {
        label: String,
        passed: usize,
        runs: usize,
        worst: Option<(bool, f64, u64, String)>,
    }
    let mut rates: BTreeMap<(String, usize), Rate> = BTreeMap::new();
    for r in runs {
        for v in &r.verdicts {
            let e = rates.entry((r.path.clone(), v.line)).or_default();
            e.label = v.label.clone();
            e.runs += 1;
            e.passed += usize::from(v.pass);
            // Worse: a fail before a pass, then the smaller margin.
            let score = (
                v.pass,
                v.margin.unwrap_or(if v.pass { f64::MAX } else { f64::MIN }),
            );
            let worse = e
                .worst
                .as_ref()
                .is_none_or(|(p, m, _, _)| (score.0, score.1) < (*p, *m));
            if worse {
                e.worst = Some((score.0, score.1, r.seed, v.measured.clone()));
            }
        }
    }
    let mut out = String::new();
    for ((path, line), rate) in &rates {
        let worst = rate
            .worst
            .as_ref()
            .map(|(_, _, seed, m)| format!("; worst seed {seed}: {m}"))
            .unwrap_or_default();
        let _ = writeln!(
            out,
            "  {:5.1} %  {path}:{line}  {} ({}/{}){worst}",
            100.0 * rate.passed as f64 / rate.runs.max(1) as f64,
            rate.label,
            rate.passed,
            rate.runs
        );
    }
    out
}

fn xml(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// JUnit XML: a test suite per scenario and seed, a test case per expectation.
pub fn junit(runs: &[RunReport]) -> String {
    let t = totals(runs);
    let mut out = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n");
    let _ = writeln!(
        out,
        "<testsuites name=\"shoal test\" tests=\"{}\" failures=\"{}\" errors=\"{}\">",
        t.passed + t.failed,
        t.failed,
        t.errors
    );
    for r in runs {
        let failures = r.verdicts.iter().filter(|v| !v.pass).count();
        let _ = writeln!(
            out,
            "  <testsuite name=\"{} seed {}\" tests=\"{}\" failures=\"{}\" errors=\"{}\" time=\"{:.3}\">",
            xml(&r.name),
            r.seed,
            r.verdicts.len(),
            failures,
            usize::from(r.error.is_some()),
            r.wall_s
        );
        if let Some(e) = &r.error {
            let _ = writeln!(
                out,
                "    <testcase name=\"play\" classname=\"{}\"><error message=\"{}\"/></testcase>",
                xml(&r.path),
                xml(e)
            );
        }
        for v in &r.verdicts {
            let _ = write!(
                out,
                "    <testcase name=\"{}:{} {}\" classname=\"{}\">",
                xml(&r.path),
                v.line,
                xml(&v.label),
                xml(&r.path)
            );
            if !v.pass {
                let _ = write!(
                    out,
                    "<failure message=\"{} (limit {})\"/>",
                    xml(&v.measured),
                    xml(&v.limit)
                );
            }
            out.push_str("</testcase>\n");
        }
        out.push_str("  </testsuite>\n");
    }
    out.push_str("</testsuites>\n");
    out
}
