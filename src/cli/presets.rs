//! `homing presets`: the built-in scenarios.

use std::process::ExitCode;

use super::*;

#[derive(clap::Args)]
pub(crate) struct PresetsArgs {}

/// `homing presets`.
pub(crate) fn run_presets(args: PresetsArgs) -> Result<ExitCode, Failure> {
    let PresetsArgs {} = args;
    for (name, _) in PRESETS {
        let s = Scenario::preset(name).map_err(|e| Failure::Other(e.into()))?;
        println!("{name:<12} {}", s.description);
    }
    Ok(ExitCode::SUCCESS)
}
