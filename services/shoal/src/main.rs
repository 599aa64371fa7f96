//! `shoal`: the fleet controller's one binary. Each subcommand runs one service
//! library; this file only parses arguments, sets up logging and shutdown.

mod bench_fleet;
mod bench_missions;
mod cmd_bench;
mod cmd_bench_http;
mod cmd_bridge;
mod cmd_calibrate;
mod cmd_fleet;
mod cmd_gateway;
mod cmd_log;
mod cmd_missions;
mod cmd_model;
mod cmd_record;
mod cmd_replay;
mod cmd_router;
mod cmd_sim;
mod cmd_test;
mod cmd_track;
mod cmd_twin;
mod cmd_up;
mod config;
mod real_stage;
mod zenoh_args;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use tokio_util::sync::CancellationToken;

#[derive(Debug, Parser)]
#[command(
    name = "shoal",
    version,
    about = "Fleet controller and digital twin for wire-driven robot fish",
    after_help = "Global option: --config FILE (before the subcommand, or SHOAL_CONFIG): one TOML file of settings for every service; flags and SHOAL_* environment variables override it (see README, Configuration)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Everything in one process: simulated fish, bridge, twin, missions, the
    /// dashboard (and the recorder with --record). The README's run command.
    Up(cmd_up::UpArgs),
    /// Simulated fish behind pseudo-terminals; writes a fleet file.
    Sim(cmd_sim::SimArgs),
    /// Link each fish's radio serial port to Zenoh.
    Bridge(cmd_bridge::BridgeArgs),
    /// Run missions (swim, turn, goto, stop, fleet, e-stop) on the fleet.
    Missions(cmd_missions::MissionsArgs),
    /// A Zenoh router for multi-process and multi-machine deployments.
    Router(cmd_router::RouterArgs),
    /// Provision fish: fleet file entries with fresh keys, firmware key headers.
    Fleet(cmd_fleet::FleetArgs),
    /// One twin per fish, stepped by its servo samples on Zenoh.
    Twin(cmd_twin::TwinArgs),
    /// The REST API, WebSocket stream and dashboard (token: SHOAL_OPERATOR_TOKEN).
    Gateway(cmd_gateway::GatewayArgs),
    /// The twin's model on its own: the paper's figures (JSON on the last line).
    Model(cmd_model::ModelArgs),
    /// Measure the running stack (see BENCHMARKS.md).
    Bench(cmd_bench::BenchArgs),
    /// Record everything under the key root into MCAP files.
    Record(cmd_record::RecordArgs),
    /// The overhead camera's frames (YUV4MPEG2) to `observed` poses.
    Track(cmd_track::TrackArgs),
    /// Inspect or repair MCAP logs (JSON on the last line of `info`).
    Log(cmd_log::LogArgs),
    /// Republish MCAP logs on Zenoh with their original timing; re-run the twin.
    Replay(cmd_replay::ReplayArgs),
    /// Fit a fish's twin parameters to a recorded session (TOML for `shoal twin --params`).
    Calibrate(cmd_calibrate::CalibrateArgs),
    /// Multi-fish mission tests: scenario files played on the fleet's own
    /// code in virtual time (exit code 1 if an expectation fails).
    Test(cmd_test::TestArgs),
}

/// Cancel `token` on Ctrl-C or SIGTERM.
fn cancel_on_signals(token: CancellationToken) {
    tokio::spawn(async move {
        let mut term =
            match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(s) => s,
                Err(e) => {
                    tracing::error!("cannot watch SIGTERM: {e}");
                    let _ = tokio::signal::ctrl_c().await;
                    token.cancel();
                    return;
                }
            };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        tracing::info!("shutting down");
        token.cancel();
    });
}

fn main() -> ExitCode {
    // `--config FILE` (before the subcommand) fills in flags the user did not give.
    let argv = match config::apply(std::env::args_os().collect()) {
        Ok(a) => a,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::FAILURE;
        }
    };
    let cli = Cli::parse_from(argv);
    let result = match cli.command {
        // The model, provisioning and reading files need no runtime, network or logging.
        Command::Model(args) => cmd_model::run(args).map(|()| ExitCode::SUCCESS),
        Command::Fleet(args) => cmd_fleet::run(args).map(|()| ExitCode::SUCCESS),
        Command::Log(args) => cmd_log::run(args),
        Command::Calibrate(args) => cmd_calibrate::run(args).map(|()| ExitCode::SUCCESS),
        Command::Test(args) => cmd_test::run(args),
        service => run_service(service).map(|()| ExitCode::SUCCESS),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Run a long-lived subcommand on a tokio runtime until Ctrl-C or SIGTERM.
fn run_service(command: Command) -> anyhow::Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .map_err(|e| anyhow::anyhow!("cannot start the async runtime: {e}"))?;
    runtime.block_on(async {
        let shutdown = CancellationToken::new();
        cancel_on_signals(shutdown.clone());
        // A service still starting (waiting for its Zenoh router, say) does not
        // watch the token yet: give it a grace period after Ctrl-C, then go.
        let stopped = shutdown.clone();
        let deadline = async move {
            stopped.cancelled().await;
            tokio::time::sleep(SHUTDOWN_GRACE).await;
        };
        tokio::select! {
            result = run_command(command, shutdown) => result,
            () = deadline => Err(anyhow::anyhow!(
                "did not stop within {} s of the signal; exiting anyway",
                SHUTDOWN_GRACE.as_secs()
            )),
        }
    })
}

/// How long a service may take to stop after Ctrl-C or SIGTERM.
const SHUTDOWN_GRACE: std::time::Duration = std::time::Duration::from_secs(10);

async fn run_command(command: Command, shutdown: CancellationToken) -> anyhow::Result<()> {
    {
        match command {
            Command::Up(args) => cmd_up::run(args, shutdown).await,
            Command::Sim(args) => cmd_sim::run(args, shutdown).await,
            Command::Bridge(args) => cmd_bridge::run(args, shutdown).await,
            Command::Twin(args) => cmd_twin::run(args, shutdown).await,
            Command::Missions(args) => cmd_missions::run(args, shutdown).await,
            Command::Router(args) => cmd_router::run(args, shutdown).await,
            Command::Gateway(args) => cmd_gateway::run(args, shutdown).await,
            Command::Bench(args) => cmd_bench::run(args, shutdown).await,
            Command::Record(args) => cmd_record::run(args, shutdown).await,
            Command::Track(args) => cmd_track::run(args, shutdown).await,
            Command::Replay(args) => cmd_replay::run(args, shutdown).await,
            Command::Model(_)
            | Command::Fleet(_)
            | Command::Log(_)
            | Command::Calibrate(_)
            | Command::Test(_) => {
                unreachable!("run without a runtime")
            }
        }
    }
}
