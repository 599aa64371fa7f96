//! `shoal replay`: MCAP logs back onto Zenoh, and the twin re-run from a log.

use std::io::IsTerminal;
use std::path::PathBuf;

use shoal_proto::Keys;
use shoal_recorder::replay::{ReplayConfig, TwinReport};
use tokio_util::sync::CancellationToken;

use crate::zenoh_args::ZenohArgs;

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  shoal replay logs/shoal-*.mcap --listen tcp/127.0.0.1:7447 --no-multicast-scouting\n  shoal replay run.mcap --speed 4 --connect tcp/127.0.0.1:7447\n  shoal replay run.mcap --as-fast-as-possible --connect tcp/127.0.0.1:7447\n  shoal replay run.mcap --twin        (no Zenoh: re-run the twin, compare)"
)]
pub struct ReplayArgs {
    /// MCAP files, replayed in the order given (rotated files sort by name).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// Playback speed: 2 is twice as fast as recorded.
    #[arg(long, default_value_t = 1.0, conflicts_with = "as_fast_as_possible")]
    pub speed: f64,
    /// Ignore the recorded timing.
    #[arg(long)]
    pub as_fast_as_possible: bool,
    /// Instead of republishing: re-run the twin from the logged servo samples and
    /// report, fish by fish, whether it reproduces the logged twin states bit for bit.
    #[arg(long)]
    pub twin: bool,
    /// Root of the Zenoh keys.
    #[arg(long, default_value = "shoal")]
    pub key_root: String,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

pub async fn run(args: ReplayArgs, shutdown: CancellationToken) -> anyhow::Result<()> {
    let keys = Keys::new(&args.key_root)?;
    if args.twin {
        return twin(&args.files, &keys);
    }
    let speed = if args.as_fast_as_possible {
        None
    } else {
        anyhow::ensure!(
            args.speed > 0.0 && args.speed.is_finite(),
            "--speed {} must be a positive number",
            args.speed
        );
        Some(args.speed)
    };
    let bar = if std::io::stdout().is_terminal() {
        let mut total = 0;
        for f in &args.files {
            total += shoal_recorder::read::info(f)?.messages;
        }
        let bar = indicatif::ProgressBar::new(total);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] {pos}/{len} messages ({eta} left)",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        Some(bar)
    } else {
        None
    };
    let session = args.zenoh.open().await?;
    let config = ReplayConfig {
        files: args.files.clone(),
        speed,
    };
    let b = bar.clone();
    let report = shoal_recorder::replay::replay(config, session.clone(), shutdown, move |n| {
        if let Some(b) = &b {
            b.set_position(n);
        }
    })
    .await?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let _ = session.close().await;
    for c in &report.cut {
        eprintln!("cut short: {c}");
    }
    eprintln!(
        "replayed {} messages, {:.1} s of log in {:.1} s",
        report.messages, report.log_s, report.wall_s
    );
    println!("{}", serde_json::to_string(&report)?);
    Ok(())
}

fn twin(files: &[PathBuf], keys: &Keys) -> anyhow::Result<()> {
    let report: TwinReport = shoal_recorder::replay::rerun_twin_service(files, keys)?;
    for f in &report.fish {
        if let Some(e) = &f.error {
            eprintln!("fish {}: {e}", f.fish);
        }
        eprintln!(
            "fish {}: re-run on the parameters of {}",
            f.fish, f.params_from
        );
        match &f.first_mismatch {
            None if f.reproduced => eprintln!(
                "fish {}: reproduced, {} twin states bit for bit",
                f.fish, f.logged_states
            ),
            None => eprintln!("fish {}: no logged twin states to compare", f.fish),
            Some(m) => eprintln!(
                "fish {}: NOT reproduced ({} of {} identical); first difference at tick {}, {}: logged {} recomputed {}",
                f.fish, f.identical, f.logged_states, m.tick, m.field, m.logged, m.recomputed
            ),
        }
    }
    println!("{}", serde_json::to_string(&report)?);
    anyhow::ensure!(
        report.reproduced,
        "the twin did not reproduce the log (see above)"
    );
    Ok(())
}
