//! `shoal`: the fleet controller's one binary. Each subcommand runs one service
//! library; this file only parses arguments, sets up logging and shutdown.

mod cmd_bench;
mod cmd_bridge;
mod cmd_log;
mod cmd_model;
mod cmd_record;
mod cmd_replay;
mod cmd_sim;
mod zenoh_args;

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use tokio_util::sync::CancellationToken;

#[derive(Debug, Parser)]
#[command(
    name = "shoal",
    version,
    about = "Fleet controller and digital twin for wire-driven robot fish"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Simulated fish behind pseudo-terminals; writes a fleet file.
    Sim(cmd_sim::SimArgs),
    /// Link each fish's radio serial port to Zenoh.
    Bridge(cmd_bridge::BridgeArgs),
    /// The twin's model on its own: the paper's figures (JSON on the last line).
    Model(cmd_model::ModelArgs),
    /// Measure the running stack (see BENCHMARKS.md).
    Bench(cmd_bench::BenchArgs),
    /// Record everything under the key root into MCAP files.
    Record(cmd_record::RecordArgs),
    /// Inspect or repair MCAP logs (JSON on the last line of `info`).
    Log(cmd_log::LogArgs),
    /// Republish MCAP logs on Zenoh with their original timing; re-run the twin.
    Replay(cmd_replay::ReplayArgs),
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
    let cli = Cli::parse();
    // The model needs no runtime, network or logging setup.
    if let Command::Model(args) = cli.command {
        return match cmd_model::run(args) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        };
    }
    // Reading files needs no runtime either.
    if let Command::Log(args) = cli.command {
        return match cmd_log::run(args) {
            Ok(code) => code,
            Err(e) => {
                eprintln!("error: {e:#}");
                ExitCode::FAILURE
            }
        };
    }
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the async runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = runtime.block_on(async {
        let shutdown = CancellationToken::new();
        cancel_on_signals(shutdown.clone());
        match cli.command {
            Command::Sim(args) => cmd_sim::run(args, shutdown).await,
            Command::Bridge(args) => cmd_bridge::run(args, shutdown).await,
            Command::Bench(args) => cmd_bench::run(args, shutdown).await,
            Command::Record(args) => cmd_record::run(args, shutdown).await,
            Command::Replay(args) => cmd_replay::run(args, shutdown).await,
            Command::Model(_) | Command::Log(_) => {
                unreachable!("handled before the runtime starts")
            }
        }
    });
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
