//! `homing montecarlo`: the convergence map over random starts, whole or in shards; `homing
//! merge`: the shards joined.

use std::process::ExitCode;

use homing::app::montecarlo::{montecarlo_runs, McSummary, SensorKind};
use homing::app::shard::{Shard, ShardFile, Study, SHARD_FILE};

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
    /// (default -10,10,-30,-5,-30,30; with --sensor images -2,2,-8,-3,-15,15).
    #[arg(long, allow_hyphen_values = true)]
    region: Option<String>,
    /// What measures the runs: analytic (method §4–§6), or images (rendered images of the
    /// scenario's world through the vision front end, method §11, each start also run
    /// analytically; default scenario then the embedded servo-smooth).
    #[arg(long, default_value = "analytic")]
    sensor: String,
    /// Run only the K-th of N slices of the draw (K/N, 1 ≤ K ≤ N): its outputs and a shard.json
    /// that `homing merge` joins with the other shards' into what one run writes.
    #[arg(long)]
    shard: Option<String>,
    #[command(flatten)]
    input: ScenarioArgs,
    #[command(flatten)]
    output: OutputArgs,
    #[command(flatten)]
    run: RunArgs,
}

/// `homing merge`: Monte Carlo shards into one study.
#[derive(clap::Args)]
pub(crate) struct MergeArgs {
    /// The output folders of `homing montecarlo --shard K/N`, all N of them, in any order.
    #[arg(required = true)]
    shards: Vec<std::path::PathBuf>,
    #[command(flatten)]
    output: OutputArgs,
}

/// `homing montecarlo`.
pub(crate) fn run_montecarlo(args: MontecarloArgs) -> Result<ExitCode, Failure> {
    let MontecarloArgs {
        runs,
        seed,
        region,
        sensor,
        shard,
        input,
        output,
        run,
    } = args;
    let sensor = SensorKind::parse(&sensor).ok_or_else(|| {
        Failure::BadInput(format!(
            "--sensor '{sensor}': unknown (one of {})",
            SensorKind::NAMES.join(", ")
        ))
    })?;
    let OutputArgs { out, json } = output;
    if runs == 0 {
        return Err(Failure::BadInput("--runs: must be at least 1".into()));
    }
    if runs > 10_000_000 {
        return Err(Failure::BadInput("--runs: at most 10000000".into()));
    }
    let region = match region {
        Some(text) => Region::parse(&text).map_err(|e| Failure::BadInput(e.to_string()))?,
        None if sensor == SensorKind::Images => Region::images_default(),
        None => Region::default(),
    };
    let shard = shard
        .map(|text| Shard::parse(&text, runs).map_err(|e| Failure::BadInput(e.to_string())))
        .transpose()?;
    let mut scenario = if sensor == SensorKind::Images && input.is_default() {
        Scenario::from_toml_str(homing::scenario::SERVO_SMOOTH, "servo-smooth")
            .map_err(|e| Failure::BadInput(e.to_string()))?
    } else {
        load_scenario(input)?
    };
    run.apply(&mut scenario)?;
    if sensor == SensorKind::Images {
        // A world that cannot be built is the input's fault, said once, not 500 times.
        homing::servo::scene_quads(&scenario).map_err(|e| Failure::BadInput(e.to_string()))?;
    }
    let name = match shard {
        None => format!("{}-montecarlo", scenario.name),
        Some(s) => format!("{}-montecarlo-shard-{}-of-{}", scenario.name, s.k, s.n),
    };
    let staging = output_dir(out, &name)?;
    let indices = shard.map_or(0..runs, |s| s.indices(runs));
    let bar = progress_bar(indices.len(), "montecarlo");
    let results = montecarlo_runs(&scenario, indices, seed, &region, sensor, &|| bar.inc(1));
    bar.finish_and_clear();
    let summary = summarise(&scenario.name, seed, region, sensor, &results);
    let text =
        write_montecarlo_outputs(staging.path(), &summary, &results).map_err(Failure::Other)?;
    if let Some(shard) = shard {
        let file = ShardFile {
            study: Study::new(&scenario, runs, seed, region, sensor),
            shard,
            results,
        };
        let text = serde_json::to_string(&file).map_err(|e| Failure::Other(e.into()))?;
        homing::app::report::write_file(staging.path(), SHARD_FILE, &format!("{text}\n"))
            .map_err(Failure::Other)?;
    }
    let dir = staging.commit()?;
    report(&summary, &text, &dir, json, shard);
    Ok(ExitCode::SUCCESS)
}

/// The study's summary on stdout: JSON, or a few lines for a person.
fn report(
    summary: &McSummary,
    text: &str,
    dir: &std::path::Path,
    json: bool,
    shard: Option<Shard>,
) {
    if json {
        println!("{text}");
        return;
    }
    let part = shard.map_or(String::new(), |s| format!(" (shard {}/{})", s.k, s.n));
    println!(
        "montecarlo on {}: {} runs, seed {}{part}",
        summary.scenario, summary.runs, summary.seed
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
    if let (Some(conv), Some(arrived)) = (&summary.analytic_convergence, summary.analytic_arrived) {
        let c: Vec<String> = conv
            .iter()
            .map(|c| {
                format!(
                    "{} within {} m and {}°",
                    c.converged, c.position_m, c.heading_deg
                )
            })
            .collect();
        println!(
            "the same starts, analytic: arrived {arrived}; {}",
            c.join(", ")
        );
    }
    println!(
        "peaks over all runs: |v| = {:.3} m/s, |ω| = {:.2}°/s",
        summary.max_abs_v_mps, summary.max_abs_omega_dps
    );
    println!("outputs in {}", dir.display());
}

/// `homing merge`.
pub(crate) fn run_merge(args: MergeArgs) -> Result<ExitCode, Failure> {
    let MergeArgs { shards, output } = args;
    let OutputArgs { out, json } = output;
    let (study, results) =
        homing::app::shard::merge(&shards).map_err(|e| Failure::BadInput(e.to_string()))?;
    let staging = output_dir(out, &format!("{}-montecarlo", study.scenario))?;
    let summary = summarise(
        &study.scenario,
        study.seed,
        study.region,
        study.sensor,
        &results,
    );
    let text =
        write_montecarlo_outputs(staging.path(), &summary, &results).map_err(Failure::Other)?;
    let dir = staging.commit()?;
    report(&summary, &text, &dir, json, None);
    Ok(ExitCode::SUCCESS)
}
