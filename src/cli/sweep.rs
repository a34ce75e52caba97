//! `homing sweep`: the seed's robustness study over one parameter.

use std::process::ExitCode;

use super::*;

#[derive(clap::Args)]
pub(crate) struct SweepArgs {
    /// Parameter: d, nz, focal, x0, y0, noise, or alpha-x (αx known exactly: no effect in theory).
    #[arg(long)]
    param: String,
    /// First value (default: the seed's range for the parameter).
    #[arg(long, allow_hyphen_values = true)]
    from: Option<f64>,
    /// Last value.
    #[arg(long, allow_hyphen_values = true)]
    to: Option<f64>,
    /// Number of values from --from to --to.
    #[arg(long)]
    steps: Option<usize>,
    /// Runs per value with different noise seeds (default 10 for noise, else 1).
    #[arg(long)]
    runs: Option<usize>,
    #[command(flatten)]
    input: ScenarioArgs,
    #[command(flatten)]
    output: OutputArgs,
    #[command(flatten)]
    law: LawArg,
}

/// `homing sweep`.
pub(crate) fn run_sweep(args: SweepArgs) -> Result<ExitCode, Failure> {
    let SweepArgs {
        param,
        from,
        to,
        steps,
        runs,
        input,
        output,
        law,
    } = args;
    let OutputArgs { out, json } = output;
    let param = SweepParam::from_name(&param).ok_or_else(|| {
        let names: Vec<&str> = SweepParam::ALL.iter().map(|p| p.name()).collect();
        Failure::BadInput(format!(
            "--param '{param}': unknown parameter (one of: {})",
            names.join(", ")
        ))
    })?;
    let (f0, t0, n0) = param.default_range();
    let spec = SweepSpec {
        param,
        from: from.unwrap_or(f0),
        to: to.unwrap_or(t0),
        steps: steps.unwrap_or(n0),
        runs: runs.unwrap_or(param.default_runs()),
    };
    spec.validate()
        .map_err(|e| Failure::BadInput(e.to_string()))?;
    let mut scenario = load_scenario(input)?;
    law.apply(&mut scenario)?;
    scenario
        .validate()
        .map_err(|e| Failure::BadInput(e.to_string()))?;
    let staging = output_dir(out, &format!("{}-sweep-{}", scenario.name, param.name()))?;
    let bar = progress_bar(spec.steps * spec.runs, &format!("sweep {}", param.name()));
    let points = sweep(&scenario, &spec, &|| bar.inc(1));
    bar.finish_and_clear();
    let text =
        write_sweep_outputs(staging.path(), &scenario, &spec, &points).map_err(Failure::Other)?;
    let dir = staging.commit()?;
    if json {
        println!("{text}");
    } else {
        println!(
            "sweep of {} on {}: {} values × {} runs",
            param.name(),
            scenario.name,
            spec.steps,
            spec.runs
        );
        println!(
            "{:>10}  {:>7}  {:>12}  {:>12}  {:>12}",
            "value", "arrived", "x [m]", "z [m]", "φ [deg]"
        );
        for p in &points {
            let f = |s: Option<homing::app::sweep::Stat>| {
                s.map(|s| format!("{:+.5}", s.mean))
                    .unwrap_or_else(|| "-".into())
            };
            println!(
                "{:>10.4}  {:>4}/{:<2}  {:>12}  {:>12}  {:>12}",
                p.value,
                p.arrived_runs,
                p.runs.len(),
                f(p.x_m),
                f(p.z_m),
                f(p.phi_deg)
            );
        }
        for p in points.iter().filter(|p| p.arrived_runs < p.runs.len()) {
            if let Some(r) = p.runs.iter().find(|r| !r.arrived) {
                println!("value {}: {}", p.value, r.status);
            }
        }
        println!("outputs in {}", dir.display());
    }
    Ok(ExitCode::SUCCESS)
}
