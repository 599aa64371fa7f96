//! `shoal`: the fleet controller's one binary. Each subcommand runs one service
//! library; this file only parses arguments, sets up logging and shutdown.

mod cmd_bench;
mod cmd_bench_http;
mod cmd_bridge;
mod cmd_gateway;
mod cmd_model;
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
    /// The REST API, WebSocket stream and dashboard (token: SHOAL_OPERATOR_TOKEN).
    Gateway(cmd_gateway::GatewayArgs),
    /// The twin's model on its own: the paper's figures (JSON on the last line).
    Model(cmd_model::ModelArgs),
    /// Measure the running stack (see BENCHMARKS.md).
    Bench(cmd_bench::BenchArgs),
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
            Command::Gateway(args) => cmd_gateway::run(args, shutdown).await,
            Command::Bench(args) => cmd_bench::run(args, shutdown).await,
            Command::Model(_) => unreachable!("handled before the runtime starts"),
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
