//! Bench binary (issue 4): 10 000 Monte Carlo runs of 100 s at a 10 ms step on all cores.
//! Goal: under 10 s on this machine's 2 cores. `cargo bench --bench montecarlo`.

use std::time::Instant;

use homing::app::montecarlo::{montecarlo, summarise, Region, SensorKind};
use homing::scenario::Scenario;

fn main() {
    let runs: usize = std::env::var("HOMING_MC_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(10_000);
    let s = Scenario::preset("thesis-i").expect("preset");
    let region = Region::default();
    for threads in [1, rayon::current_num_threads()] {
        if threads == 1 && runs > 2_000 {
            // One thread on a tenth of the runs, to give the per-core figure.
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()
                .unwrap();
            let n = runs / 10;
            let t = Instant::now();
            let r = pool.install(|| montecarlo(&s, n, 1, &region, &|| ()));
            let el = t.elapsed().as_secs_f64();
            println!(
                "montecarlo {n} runs, 1 thread: {el:.3} s ({:.3} ms per run), converged(5 cm, 1°) {:.1} %",
                1e3 * el / n as f64,
                100.0 * summarise(&s.name, 1, region, SensorKind::Analytic, &r).convergence[1].rate
            );
            continue;
        }
        let t = Instant::now();
        let r = montecarlo(&s, runs, 1, &region, &|| ());
        let el = t.elapsed().as_secs_f64();
        println!(
            "montecarlo {runs} runs, {threads} threads: {el:.3} s ({:.3} ms per run), converged(5 cm, 1°) {:.1} %",
            1e3 * el / runs as f64,
            100.0 * summarise(&s.name, 1, region, SensorKind::Analytic, &r).convergence[1].rate
        );
    }
}
