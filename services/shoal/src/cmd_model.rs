//! `shoal model`: the twin's model on its own, reproducing the paper's figures.
//! Contract: the last line of stdout is one JSON object (CSV for `sweep`).

use std::path::PathBuf;

use anyhow::{bail, Context};
use shoal_twin::design::{design, DesignInput};
use shoal_twin::experiments::{self, BeamLoad};
use shoal_twin::gait::{Gait, MAX_FREQUENCY_HZ, MAX_PHI_DEG};
use shoal_twin::params::{FishParams, Mode, StiffnessModel};
use shoal_twin::TurnDirection;

#[derive(Debug, clap::Args)]
pub struct ModelArgs {
    /// Fish parameters (TOML or JSON, any subset of FishParams) instead of the
    /// calibrated default.
    #[arg(long, global = true, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Start from the paper's configuration (eq. 12 springs, quasi-static,
    /// undeformed lever arms) instead of the calibrated one.
    #[arg(long, global = true)]
    pub paper: bool,
    #[command(subcommand)]
    pub command: ModelCommand,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum LoadArg {
    TipForce,
    TipMoment,
    Uniform,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum StiffnessArg {
    Su2009,
    Paper,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum ModeArg {
    Dynamic,
    QuasiStatic,
}

#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum DirectionArg {
    Left,
    Right,
}

#[derive(Debug, clap::Subcommand)]
pub enum ModelCommand {
    /// A straight uniform cantilever under a non-dimensional load, by the 3R PRBM.
    Beam {
        #[arg(long, value_enum)]
        load: LoadArg,
        /// PL^2/EI, ML/EI or qL^3/EI.
        #[arg(long, allow_negative_numbers = true)]
        value: f64,
        #[arg(long, value_enum, default_value = "su2009")]
        stiffness: StiffnessArg,
    },
    /// Steady swimming at one frequency and amplitude (Phi).
    Swim {
        #[arg(long)]
        frequency_hz: f64,
        #[arg(long)]
        amplitude_deg: f64,
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        #[arg(long, value_enum, default_value = "dynamic")]
        mode: ModeArg,
    },
    /// Beat-and-restore turning cycles (Fig. 15).
    Turn {
        #[arg(long, value_enum)]
        direction: DirectionArg,
        #[arg(long, default_value_t = 1)]
        cycles: u32,
    },
    /// Fig. 14: speed over 0.5-3.5 Hz x 10-80 deg, as CSV.
    Sweep,
    /// Fig. 9: midlines at equal phases of a cycle, head held still.
    Midline {
        #[arg(long, default_value_t = 1.0)]
        frequency_hz: f64,
        #[arg(long, default_value_t = 30.0)]
        amplitude_deg: f64,
        #[arg(long, default_value_t = 8)]
        phases: u32,
    },
    /// Section II Steps 1-3: a tail designed from a Lighthill body curve.
    Design {
        /// Design input (TOML or JSON, any subset of DesignInput) [default: built-in].
        #[arg(long, value_name = "FILE")]
        input: Option<PathBuf>,
    },
}

fn read_toml_or_json<T: serde::de::DeserializeOwned>(path: &PathBuf) -> anyhow::Result<T> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let is_json =
        path.extension().is_some_and(|e| e == "json") || text.trim_start().starts_with('{');
    if is_json {
        serde_json::from_str(&text)
            .with_context(|| format!("{} is not valid JSON for this", path.display()))
    } else {
        toml::from_str(&text)
            .with_context(|| format!("{} is not valid TOML for this", path.display()))
    }
}

fn print_json<T: serde::Serialize>(value: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string(value)?);
    Ok(())
}

fn check_gait(frequency_hz: f64, amplitude_deg: f64) -> anyhow::Result<()> {
    let gait = Gait::Swim {
        frequency_hz,
        amplitude_deg,
        bias_deg: 0.0,
    };
    if let Err(e) = gait.validate(shoal_twin::gait::max_servo_deg(
        &shoal_twin::ActiveBodyParams::default(),
    )) {
        bail!(
            "--{} (hardware limits: 0..={MAX_FREQUENCY_HZ} Hz, 0..={MAX_PHI_DEG} deg)",
            e.to_string().replace('_', "-")
        );
    }
    Ok(())
}

pub fn run(args: ModelArgs) -> anyhow::Result<()> {
    let mut params = if args.paper {
        FishParams::paper()
    } else {
        FishParams::calibrated()
    };
    if let Some(path) = &args.params {
        params = read_toml_or_json(path)?;
    }
    params
        .validate()
        .map_err(|e| anyhow::anyhow!("fish parameters: {e}"))?;
    match args.command {
        ModelCommand::Beam {
            load,
            value,
            stiffness,
        } => {
            if !value.is_finite() || value.abs() > 1000.0 {
                bail!("--value {value} is out of range: the non-dimensional load must be within -1000..=1000");
            }
            let load = match load {
                LoadArg::TipForce => BeamLoad::TipForce,
                LoadArg::TipMoment => BeamLoad::TipMoment,
                LoadArg::Uniform => BeamLoad::Uniform,
            };
            let stiffness = match stiffness {
                StiffnessArg::Su2009 => StiffnessModel::Su2009,
                StiffnessArg::Paper => StiffnessModel::Paper,
            };
            print_json(&experiments::beam(load, value, stiffness))
        }
        ModelCommand::Swim {
            frequency_hz,
            amplitude_deg,
            seconds,
            mode,
        } => {
            check_gait(frequency_hz, amplitude_deg)?;
            if !(1.0..=600.0).contains(&seconds) {
                bail!("--seconds {seconds} is out of range: it must be within 1..=600");
            }
            let mode = match mode {
                ModeArg::Dynamic => Mode::Dynamic,
                ModeArg::QuasiStatic => Mode::QuasiStatic,
            };
            print_json(&experiments::swim(
                &params,
                frequency_hz,
                amplitude_deg,
                seconds,
                mode,
            ))
        }
        ModelCommand::Turn { direction, cycles } => {
            if !(1..=100).contains(&cycles) {
                bail!("--cycles {cycles} is out of range: it must be within 1..=100");
            }
            let direction = match direction {
                DirectionArg::Left => TurnDirection::Left,
                DirectionArg::Right => TurnDirection::Right,
            };
            print_json(&experiments::turn(&params, direction, cycles))
        }
        ModelCommand::Sweep => {
            println!("frequency_hz,amplitude_deg,speed_bl_s,speed_m_s");
            for r in experiments::sweep(&params) {
                println!(
                    "{},{},{:.4},{:.4}",
                    r.frequency_hz, r.amplitude_deg, r.speed_bl_s, r.speed_m_s
                );
            }
            Ok(())
        }
        ModelCommand::Midline {
            frequency_hz,
            amplitude_deg,
            phases,
        } => {
            check_gait(frequency_hz, amplitude_deg)?;
            if !(1..=64).contains(&phases) {
                bail!("--phases {phases} is out of range: it must be within 1..=64");
            }
            let m = experiments::midline(&params, frequency_hz, amplitude_deg, phases);
            print_json(
                &serde_json::json!({ "frequency_hz": frequency_hz, "amplitude_deg": amplitude_deg, "phases": m }),
            )
        }
        ModelCommand::Design { input } => {
            let input: DesignInput = match &input {
                Some(path) => read_toml_or_json(path)?,
                None => DesignInput::default(),
            };
            print_json(&design(&input))
        }
    }
}
