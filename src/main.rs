//! `homing` command-line interface: a thin layer over the library.
//!
//! Exit codes: 0 success; 1 an I/O or internal failure; 2 bad input (arguments, scenario
//! files); 3 the run stopped early (its outputs are written and `status` says why).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

use homing::report::write_run_outputs;
use homing::scenario::{Scenario, PRESETS};

/// Exit code for bad input.
const EXIT_BAD_INPUT: u8 = 2;
/// Exit code for a run that stopped before its end.
const EXIT_STOPPED: u8 = 3;

#[derive(Parser)]
#[command(
    name = "homing",
    version,
    about = "Homography-based visual homing of a unicycle robot with one camera"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the closed loop with the analytic measurement (SPEC §4–§9) and write summary.json,
    /// trajectory.csv and figures. Without a scenario: the preset thesis-i.
    Simulate {
        /// Scenario file (TOML).
        #[arg(conflicts_with = "preset")]
        scenario: Option<PathBuf>,
        /// A built-in preset (see `homing presets`).
        #[arg(long)]
        preset: Option<String>,
        /// Output folder (default: out/<scenario name>).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print the summary as JSON on stdout instead of the human summary.
        #[arg(long)]
        json: bool,
    },
    /// List the built-in presets, one per line.
    Presets,
}

enum Failure {
    BadInput(String),
    Other(anyhow::Error),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(Failure::BadInput(msg)) => {
            eprintln!("error: {msg}");
            ExitCode::from(EXIT_BAD_INPUT)
        }
        Err(Failure::Other(e)) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn load_scenario(file: Option<PathBuf>, preset: Option<String>) -> Result<Scenario, Failure> {
    let s = match (file, preset) {
        (Some(path), _) => Scenario::load(&path),
        (None, Some(name)) => Scenario::preset(&name),
        (None, None) => Scenario::preset("thesis-i"),
    };
    s.map_err(|e| Failure::BadInput(e.to_string()))
}

fn run(cli: Cli) -> Result<ExitCode, Failure> {
    match cli.command {
        Command::Presets => {
            for (name, _) in PRESETS {
                let s = Scenario::preset(name).map_err(|e| Failure::Other(e.into()))?;
                println!("{name:<12} {}", s.description);
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Simulate {
            scenario,
            preset,
            out,
            json,
        } => {
            let scenario = load_scenario(scenario, preset)?;
            let dir = out.unwrap_or_else(|| PathBuf::from("out").join(&scenario.name));
            if dir.exists() && !dir.is_dir() {
                return Err(Failure::BadInput(format!(
                    "--out '{}' exists and is not a folder",
                    dir.display()
                )));
            }
            let run = scenario.run(true);
            let summary = write_run_outputs(&dir, &scenario, &run).map_err(Failure::Other)?;
            if json {
                let text =
                    serde_json::to_string_pretty(&summary).map_err(|e| Failure::Other(e.into()))?;
                println!("{text}");
            } else {
                println!("{}", summary.human());
                println!("outputs       {}", dir.display());
            }
            Ok(if run.summary.status.is_ok() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(EXIT_STOPPED)
            })
        }
    }
}
