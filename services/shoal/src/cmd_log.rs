//! `shoal log`: inspect and repair MCAP logs.

use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Subcommand)]
pub enum LogCommand {
    /// Channels, message counts, time range and schemas (JSON on the last line).
    Info { file: PathBuf },
    /// Rewrite every intact message of a file cut by a crash into a valid file.
    Recover {
        file: PathBuf,
        /// Output file (default: FILE with `.recovered.mcap`); never overwritten.
        #[arg(short, long, value_name = "OUT")]
        output: Option<PathBuf>,
    },
}

#[derive(Debug, clap::Args)]
pub struct LogArgs {
    #[command(subcommand)]
    pub command: LogCommand,
}

fn ns_to_s(ns: Option<u64>) -> String {
    ns.map_or("-".into(), |n| format!("{:.3}", n as f64 * 1e-9))
}

pub fn run(args: LogArgs) -> anyhow::Result<ExitCode> {
    match args.command {
        LogCommand::Info { file } => {
            let i = shoal_recorder::read::info(&file)?;
            println!("{}", i.file);
            println!(
                "  {} messages, {:.3} s, log time {} .. {} s (UNIX)",
                i.messages,
                i.duration_s,
                ns_to_s(i.start_ns),
                ns_to_s(i.end_ns)
            );
            match &i.error {
                None => println!("  complete"),
                Some(e) => println!("  cut short (shoal log recover rewrites it): {e}"),
            }
            println!(
                "  {:>9}  {:<24} {:<26} topic",
                "messages", "schema", "encoding"
            );
            for c in &i.channels {
                println!(
                    "  {:>9}  {:<24} {:<26} {}",
                    c.messages,
                    c.schema.as_deref().unwrap_or("-"),
                    c.message_encoding,
                    c.topic
                );
            }
            println!("{}", serde_json::to_string(&i)?);
            Ok(ExitCode::SUCCESS)
        }
        LogCommand::Recover { file, output } => {
            let out = output.unwrap_or_else(|| shoal_recorder::read::recovered_name(&file));
            let r = shoal_recorder::read::recover(&file, &out)?;
            match &r.input_error {
                Some(e) => eprintln!("{} was cut: {e}", r.input),
                None => eprintln!("{} was complete", r.input),
            }
            eprintln!(
                "wrote {} messages on {} channels to {}",
                r.messages, r.channels, r.output
            );
            println!("{}", serde_json::to_string(&r)?);
            Ok(ExitCode::SUCCESS)
        }
    }
}
