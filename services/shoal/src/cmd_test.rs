//! `shoal test FILE|DIR...`: multi-fish mission tests from scenario files,
//! played on the fleet's own code in virtual time (`shoal-scenario`), or
//! with `--real-time` through the real stack on the wall clock
//! (`crate::real_stage`).

use std::io::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use shoal_scenario::report;
use shoal_scenario::suite::{self, SuiteConfig};

use crate::real_stage::{self, RealTimeOptions};

#[derive(Debug, Args)]
pub struct TestArgs {
    /// Scenario files (TOML), or directories of them (`scenarios/`).
    #[arg(required = true)]
    pub paths: Vec<PathBuf>,
    /// Play with this seed (default: each scenario's own `seed`).
    #[arg(long, conflicts_with = "seeds")]
    pub seed: Option<u64>,
    /// Play with each of these seeds: `1..100`, `1,5,9`; the report gives
    /// each expectation's pass rate and its worst seed.
    #[arg(long)]
    pub seeds: Option<String>,
    /// Runs at once (default: the machine's cores).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Write JUnit XML here (for CI).
    #[arg(long)]
    pub junit: Option<PathBuf>,
    /// Write each run as DIR/{scenario}-seed{N}.mcap (`shoal replay`,
    /// the dashboard's log timeline, Foxglove).
    #[arg(long)]
    pub mcap: Option<PathBuf>,
    /// Print every run's lines (with many seeds, only failing runs are
    /// printed otherwise).
    #[arg(long)]
    pub verbose: bool,
    /// Play through the real stack in wall-clock time: simulated fish on
    /// PTYs, the bridge, twin, missions and gateway on Zenoh, the actions
    /// through the REST API. One run at a time.
    #[arg(long)]
    pub real_time: bool,
    /// With --real-time: where the gateway listens, to watch the run in
    /// the dashboard (default: a free loopback port, printed).
    #[arg(long, requires = "real_time", value_name = "ADDR")]
    pub http: Option<std::net::SocketAddr>,
}

pub fn run(args: TestArgs) -> anyhow::Result<ExitCode> {
    // The services' own logs (links up, fences, warnings) only when asked:
    // the verdicts are the output.
    if std::env::var_os("RUST_LOG").is_some() {
        tracing_subscriber::fmt()
            .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
            .with_writer(std::io::stderr)
            .init();
    }
    let seeds = match (&args.seed, &args.seeds) {
        (Some(s), _) => Some(vec![*s]),
        (None, Some(s)) => Some(suite::parse_seeds(s).map_err(anyhow::Error::msg)?),
        (None, None) => None,
    };
    let many = seeds.as_ref().is_some_and(|s| s.len() > 1);
    let config = SuiteConfig {
        paths: args.paths.clone(),
        seeds,
        jobs: args
            .jobs
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get())),
        mcap_dir: args.mcap.clone(),
    };
    let runs = if args.real_time {
        let options = RealTimeOptions {
            http: args
                .http
                .unwrap_or_else(|| std::net::SocketAddr::from(([127, 0, 0, 1], 0))),
        };
        // One run at a time: two real stacks would share the cores and
        // each other's timing.
        let config = SuiteConfig { jobs: 1, ..config };
        let player = move |s: &_, seed, record| real_stage::play(s, seed, record, &options);
        suite::run_with(&config, &player, &|_| {}).map_err(anyhow::Error::msg)?
    } else {
        suite::run(&config, &|_| {}).map_err(anyhow::Error::msg)?
    };
    let mut out = std::io::stdout().lock();
    for r in &runs {
        if !many || args.verbose || !r.passed() {
            write!(out, "{}", report::lines(r))?;
        }
    }
    if many {
        writeln!(
            out,
            "over {} seed(s), each expectation:",
            runs.len()
                / runs
                    .iter()
                    .map(|r| &r.path)
                    .collect::<std::collections::BTreeSet<_>>()
                    .len()
                    .max(1)
        )?;
        write!(out, "{}", report::over_seeds(&runs))?;
    }
    if let Some(path) = &args.junit {
        std::fs::write(path, report::junit(&runs))
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
    }
    if let Some(dir) = &args.mcap {
        writeln!(out, "MCAP files in {}", dir.display())?;
    }
    writeln!(out, "{}", report::summary(&runs))?;
    let t = report::totals(&runs);
    Ok(if t.failed == 0 && t.errors == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
