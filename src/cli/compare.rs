//! `homing compare`: the seed's and the smooth trajectory from the same start.

use std::process::ExitCode;

use super::*;

#[derive(clap::Args)]
pub(crate) struct CompareArgs {
    #[command(flatten)]
    input: ScenarioArgs,
    #[command(flatten)]
    output: OutputArgs,
    /// The longest the smooth run may take, s (it ends on arrival).
    #[arg(long, default_value_t = 400.0)]
    smooth_duration: f64,
}

/// `homing compare`.
pub(crate) fn run_compare(args: CompareArgs) -> Result<ExitCode, Failure> {
    let CompareArgs {
        input,
        output,
        smooth_duration,
    } = args;
    let OutputArgs { out, json } = output;
    let base = load_scenario(input)?;
    let mut seed = base.clone();
    seed.use_seed_trajectory();
    seed.limits = None;
    let mut smooth = base.clone();
    smooth.use_smooth_trajectory();
    smooth.sim.duration = smooth_duration;
    for s in [&seed, &smooth] {
        s.validate().map_err(|e| Failure::BadInput(e.to_string()))?;
    }
    let staging = output_dir(out, &format!("{}-compare", base.name))?;
    let (rs, rm) = (seed.run(true), smooth.run(true));
    let summaries = serde_json::json!({
        "seed": homing::app::report::Summary::new(&seed, &rs),
        "smooth": homing::app::report::Summary::new(&smooth, &rm),
    });
    let text = serde_json::to_string_pretty(&summaries).map_err(|e| Failure::Other(e.into()))?;
    homing::app::report::write_file(staging.path(), "compare.json", &format!("{text}\n"))
        .map_err(Failure::Other)?;
    homing::app::plot::save(
        &homing::app::figures::comparison_figure(
            &base,
            &[("seed", &rs.samples), ("smooth, limited", &rm.samples)],
            &homing::app::figures::Scene::of_plane(&base),
        ),
        staging.path(),
        "compare",
    )
    .map_err(Failure::Other)?;
    let dir = staging.commit()?;
    if json {
        println!("{text}");
    } else {
        for (name, s, r) in [("seed", &seed, &rs), ("smooth", &smooth, &rm)] {
            let sm = homing::app::report::Summary::new(s, r);
            let e = &sm.final_error;
            println!(
                "{name:<7} {}: final x = {:+.4} m, z = {:+.4} m, φ = {:+.3}°; |v| ≤ {:.2} m/s, |ω| ≤ {:.2}°/s; path {:.2} m; arrived {}",
                sm.status,
                e.x_m,
                e.z_m,
                e.phi_deg,
                sm.max_abs_v_mps,
                sm.max_abs_omega_dps,
                sm.path_length_m,
                sm.arrival_time_s.map(|t| format!("at {t:.1} s")).unwrap_or_else(|| "never".into())
            );
        }
        println!("outputs in {}", dir.display());
    }
    Ok(ExitCode::SUCCESS)
}
