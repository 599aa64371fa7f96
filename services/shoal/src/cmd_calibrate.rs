//! `shoal calibrate`: fit one fish's twin parameters to a recorded session
//! (shoal_recorder::calibrate) and print them as the TOML `shoal twin
//! --params` takes.

use std::io::{IsTerminal, Write};
use std::path::PathBuf;

use anyhow::Context;
use shoal_proto::{FishId, Keys};
use shoal_recorder::calibrate::{self, Calibration, Factor, FitOptions};

#[derive(Debug, clap::Args)]
#[command(
    after_help = "Examples:\n  shoal calibrate logs/shoal-*.mcap --fish 1 > fish1.toml\n  shoal twin --params fish1.toml\n  shoal calibrate run.mcap --fish 2 --factors surge_drag,yaw_damping --report fit.json\n\nThe fitted parameters go to standard output (or --out), the report and the progress bar to standard error."
)]
pub struct CalibrateArgs {
    /// MCAP files of one session, in order (rotated files sort by name).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// The fish to calibrate.
    #[arg(long)]
    pub fish: u8,
    /// Which parameters to fit (comma separated): surge_drag, crossflow_drag, yaw_damping,
    /// servo_rate_limit, tail_stiffness, added_mass.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "surge_drag,crossflow_drag,yaw_damping,servo_rate_limit,tail_stiffness,added_mass"
    )]
    pub factors: Vec<String>,
    /// Seconds of open-loop flight between two re-seats of the twin's pose.
    #[arg(long, default_value_t = 4.0)]
    pub segment_s: f64,
    /// Score evaluations allowed per search.
    #[arg(long, default_value_t = 600)]
    pub max_evaluations: u64,
    /// Tank length along x, m (default: the tank the log's missions service
    /// published, else 2 m).
    #[arg(long)]
    pub tank_length_m: Option<f64>,
    /// Tank width along y, m (default: the log's, else 1 m).
    #[arg(long)]
    pub tank_width_m: Option<f64>,
    /// The session was in open water: no walls.
    #[arg(long)]
    pub no_walls: bool,
    /// Write the parameters here instead of standard output (refused if it
    /// exists).
    #[arg(long, value_name = "FILE.toml")]
    pub out: Option<PathBuf>,
    /// Also write the whole report as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Root of the Zenoh keys in the log.
    #[arg(long, default_value = "shoal")]
    pub key_root: String,
}

fn factor(name: &str) -> anyhow::Result<Factor> {
    Factor::ALL
        .into_iter()
        .find(|f| {
            serde_json::to_value(f)
                .ok()
                .and_then(|v| v.as_str().map(|s| s == name.trim()))
                .unwrap_or(false)
        })
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--factors: no parameter {name:?}; choose from surge_drag, crossflow_drag, yaw_damping, servo_rate_limit, tail_stiffness, added_mass"
            )
        })
}

pub fn run(args: CalibrateArgs) -> anyhow::Result<()> {
    let keys = Keys::new(&args.key_root)?;
    let fish = FishId::new(args.fish).map_err(|e| anyhow::anyhow!("--fish {}: {e}", args.fish))?;
    let factors = args
        .factors
        .iter()
        .map(|f| factor(f))
        .collect::<anyhow::Result<Vec<_>>>()?;
    if let Some(out) = &args.out {
        anyhow::ensure!(
            !out.exists(),
            "--out {} exists; give another file or remove it",
            out.display()
        );
    }
    let rec = calibrate::load(&args.files, &keys, fish)?;
    let logged = rec.tank.unwrap_or_default();
    let walls = if args.no_walls {
        None
    } else {
        Some(crate::cmd_twin::walls_of_flags(
            args.tank_length_m.unwrap_or(logged.length_m),
            args.tank_width_m.unwrap_or(logged.width_m),
        )?)
    };
    let options = FitOptions {
        factors,
        segment_s: args.segment_s,
        walls,
        max_evaluations: args.max_evaluations,
        ..FitOptions::default()
    };
    eprintln!(
        "fish {fish}: {:.1} s of samples ({} lost and held), {} observed poses; starting from {}",
        rec.duration_s(),
        rec.held_ticks,
        rec.observations.len(),
        rec.params_from
    );
    let bar = std::io::stderr().is_terminal().then(|| {
        let bar = indicatif::ProgressBar::new(options.max_evaluations);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{elapsed_precise} [{bar:40}] search {msg} ({pos}/{len} evaluations)",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
        );
        bar
    });
    let c = calibrate::calibrate(&rec, &options, &mut |p| {
        if let Some(b) = &bar {
            b.set_length(p.max_evaluations);
            b.set_position(p.evaluations);
            b.set_message(format!(
                "{}/{} at most, best {:.2} mm rms",
                p.search + 1,
                p.searches_at_most,
                p.best_rms_mm
            ));
        }
    })?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    eprint!("{}", summary(&c, options.segment_s));
    let toml = format!(
        "# shoal calibrate: fish {fish} from {} file(s), {:.0} s; open-loop error {:.1} -> {:.1} mm rms\n{}",
        args.files.len(),
        c.duration_s,
        c.before.rms_position_mm,
        c.after.rms_position_mm,
        toml::to_string(&c.params).context("writing the parameters as TOML")?
    );
    match &args.out {
        Some(path) => {
            std::fs::write(path, toml).with_context(|| format!("writing {}", path.display()))?
        }
        None => std::io::stdout().write_all(toml.as_bytes())?,
    }
    if let Some(path) = &args.report {
        let json = serde_json::to_vec_pretty(&c)?;
        std::fs::write(path, json).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}

/// The report a person reads: error before and after, each factor.
fn summary(c: &Calibration, segment_s: f64) -> String {
    let mut s = format!(
        "open-loop twin vs tracker over {} poses ({:.0} s segments): {:.2} mm, {:.2} deg rms before; {:.2} mm, {:.2} deg after; clock offset {:+.0} ms; {} evaluations\n",
        c.after.observations,
        segment_s,
        c.before.rms_position_mm,
        c.before.rms_heading_deg,
        c.after.rms_position_mm,
        c.after.rms_heading_deg,
        c.time_offset_s * 1e3,
        c.evaluations
    );
    for f in &c.factors {
        if f.fitted && !f.identifiable {
            s += &format!(
                "  {:<17} {:>10.4} -> {:>10.4} (x{:.3}, +-{:.1}%)  {}: weakly identified ({})\n",
                f.factor.name(),
                f.prior,
                f.value,
                f.scale,
                f.sd * 100.0,
                f.field,
                f.why_not.as_deref().unwrap_or("")
            );
        } else if f.identifiable {
            s += &format!(
                "  {:<17} {:>10.4} -> {:>10.4} (x{:.3}, +-{:.1}%)  {}\n",
                f.factor.name(),
                f.prior,
                f.value,
                f.scale,
                f.sd * 100.0,
                f.field
            );
        } else {
            s += &format!(
                "  {:<17} {:>10.4}    kept: not identifiable from this recording ({})\n",
                f.factor.name(),
                f.prior,
                f.why_not.as_deref().unwrap_or("")
            );
        }
    }
    s
}
