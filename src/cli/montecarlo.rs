//! `homing montecarlo`: the convergence map over random starts.

use std::process::ExitCode;

use super::*;

#[derive(clap::Args)]
pub(crate) struct MontecarloArgs {
    /// Number of runs.
    #[arg(long)]
    runs: usize,
    /// Seed of the start poses (and of per-run noise seeds).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// xmin,xmax,zmin,zmax,phimin,phimax in m and degrees, relative to the target
    /// (default -10,10,-30,-5,-30,30).
    #[arg(long, allow_hyphen_values = true)]
    region: Option<String>,
    #[command(flatten)]
    input: ScenarioArgs,
    #[command(flatten)]
    output: OutputArgs,
    #[command(flatten)]
    run: RunArgs,
}

/// `homing montecarlo`.
pub(crate) fn run_montecarlo(args: MontecarloArgs) -> Result<ExitCode, Failure> {
    let MontecarloArgs {
        runs,
        seed,
        region,
        input,
        output,
        run,
    } = args;
    let OutputArgs { out, json } = output;
    if runs == 0 {
        return Err(Failure::BadInput("--runs: must be at least 1".into()));
    }
    if runs > 10_000_000 {
        return Err(Failure::BadInput("--runs: at most 10000000".into()));
    }
    let region = match region {
        Some(text) => Region::parse(&text).map_err(|e| Failure::BadInput(e.to_string()))?,
        None => Region::default(),
    };
    let mut scenario = load_scenario(input)?;
    run.apply(&mut scenario)?;
    let staging = output_dir(out, &format!("{}-montecarlo", scenario.name))?;
    let bar = progress_bar(runs, "montecarlo");
    let results = montecarlo(&scenario, runs, seed, &region, &|| bar.inc(1));
    bar.finish_and_clear();
    let summary = summarise(&scenario, seed, region, &results);
    let text = write_montecarlo_outputs(staging.path(), &scenario, &summary, &results)
        .map_err(Failure::Other)?;
    let dir = staging.commit()?;
    if json {
        println!("{text}");
    } else {
        println!(
            "montecarlo on {}: {} runs, seed {}",
            scenario.name, runs, seed
        );
        for c in &summary.convergence {
            println!(
                "converged within {} m and {}°: {} ({:.1} %)",
                c.position_m,
                c.heading_deg,
                c.converged,
                100.0 * c.rate
            );
        }
        println!(
            "arrived {}, not arrived {}, cannot start {}, stopped early {}",
            summary.arrived, summary.not_arrived, summary.cannot_start, summary.stopped_early
        );
        if let Some(q) = summary.median_time_ratio {
            println!("arrival time / lower bound: median {q:.2}");
        }
        println!(
            "plane patch in view at start {}, left view {}",
            summary.visible_at_start, summary.plane_left_view
        );
        println!(
            "peaks over all runs: |v| = {:.3} m/s, |ω| = {:.2}°/s",
            summary.max_abs_v_mps, summary.max_abs_omega_dps
        );
        println!("outputs in {}", dir.display());
    }
    Ok(ExitCode::SUCCESS)
}
