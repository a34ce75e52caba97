//! `homing compare`: the seed's and the smooth trajectory from the same start, or the control
//! laws.

use std::process::ExitCode;

use homing::scenario::LawChoice;

use super::*;

#[derive(clap::Args)]
pub(crate) struct CompareArgs {
    #[command(flatten)]
    input: ScenarioArgs,
    #[command(flatten)]
    output: OutputArgs,
    /// The longest the smooth run (and the baselines' runs) may take, s (a run ends on arrival).
    #[arg(long, default_value_t = 400.0)]
    smooth_duration: f64,
    /// Compare the laws instead: the homography law on the seed's and on the smooth trajectory,
    /// IBVS and PBVS (method §21), the last three inside the robot's limits.
    #[arg(long)]
    laws: bool,
}

/// The runs compared: (key in compare.json, legend, scenario).
fn variants(
    base: &Scenario,
    laws: bool,
    duration: f64,
) -> Vec<(&'static str, &'static str, Scenario)> {
    let mut seed = base.clone();
    seed.use_seed_trajectory();
    seed.use_law(LawChoice::Homography);
    seed.limits = None;
    let mut smooth = base.clone();
    smooth.use_smooth_trajectory();
    smooth.use_law(LawChoice::Homography);
    smooth.sim.duration = duration;
    let mut out = vec![
        ("seed", "homography, seed", seed),
        ("smooth", "homography, smooth, limited", smooth),
    ];
    if laws {
        for (key, law) in [("ibvs", LawChoice::Ibvs), ("pbvs", LawChoice::Pbvs)] {
            let mut s = base.clone();
            s.use_law(law);
            s.sim.duration = duration;
            out.push((key, key, s));
        }
    }
    out
}

/// `homing compare`.
pub(crate) fn run_compare(args: CompareArgs) -> Result<ExitCode, Failure> {
    let CompareArgs {
        input,
        output,
        smooth_duration,
        laws,
    } = args;
    let OutputArgs { out, json } = output;
    let base = load_scenario(input)?;
    let runs = variants(&base, laws, smooth_duration);
    for (_, _, s) in &runs {
        s.validate().map_err(|e| Failure::BadInput(e.to_string()))?;
    }
    let what = if laws { "laws" } else { "trajectories" };
    let staging = output_dir(
        out,
        &format!("{}-compare{}", base.name, if laws { "-laws" } else { "" }),
    )?;
    let results: Vec<homing::sim::Run> = runs.iter().map(|(_, _, s)| s.run(true)).collect();
    let summaries: serde_json::Map<String, serde_json::Value> = runs
        .iter()
        .zip(&results)
        .map(|((key, _, s), r)| {
            let v = serde_json::to_value(homing::app::report::Summary::new(s, r));
            v.map(|v| (key.to_string(), v))
        })
        .collect::<Result<_, _>>()
        .map_err(|e| Failure::Other(e.into()))?;
    let text = serde_json::to_string_pretty(&summaries).map_err(|e| Failure::Other(e.into()))?;
    homing::app::report::write_file(staging.path(), "compare.json", &format!("{text}\n"))
        .map_err(Failure::Other)?;
    let series: Vec<(&str, &[homing::sim::Sample])> = runs
        .iter()
        .zip(&results)
        .map(|((_, legend, _), r)| (*legend, r.samples.as_slice()))
        .collect();
    homing::app::plot::save(
        &homing::app::figures::comparison_figure(
            &base,
            what,
            &series,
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
        for ((key, _, s), r) in runs.iter().zip(&results) {
            let sm = homing::app::report::Summary::new(s, r);
            let e = &sm.final_error;
            println!(
                "{key:<7} {}: final x = {:+.4} m, z = {:+.4} m, φ = {:+.3}°; |v| ≤ {:.2} m/s, |ω| ≤ {:.2}°/s; path {:.2} m; arrived {}",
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
