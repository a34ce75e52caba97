//! `homing simulate`: the closed loop on the analytic measurement.

use std::process::ExitCode;

use super::*;

#[derive(clap::Args)]
pub(crate) struct SimulateArgs {
    #[command(flatten)]
    input: ScenarioArgs,
    #[command(flatten)]
    output: OutputArgs,
    #[command(flatten)]
    run: RunArgs,
}

/// `homing simulate`.
pub(crate) fn run_simulate(args: SimulateArgs) -> Result<ExitCode, Failure> {
    let SimulateArgs { input, output, run } = args;
    let OutputArgs { out, json } = output;
    let mut scenario = load_scenario(input)?;
    run.apply(&mut scenario)?;
    let staging = output_dir(out, &scenario.name)?;
    let run = scenario.run(true);
    let summary = write_run_outputs(staging.path(), &scenario, &run).map_err(Failure::Other)?;
    let dir = staging.commit()?;
    if json {
        let text = serde_json::to_string_pretty(&summary).map_err(|e| Failure::Other(e.into()))?;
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
