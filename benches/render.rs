//! Bench binary (issue 15): the renderer's time per frame against the vision cycle's on the
//! same frames, in the same run: the servo default's images (scenarios/servo-default.toml, the
//! embedded world) at poses from its start to its goal, each rendered, then measured against
//! the cached target image, with one thread and with all threads. `cargo bench --bench render`
//! (HOMING_RUNS sets the repetitions per pose, default 3; HOMING_THREADS one count of threads
//! instead of one and all; HOMING_SCENARIO another servo scenario).

use std::path::PathBuf;
use std::time::Instant;

use homing::pose::Pose;
use homing::scenario::Scenario;
use homing::servo::{image_sensor, PoseCamera};

// Only the environment's readers are used here, not the front end's overrides.
#[allow(dead_code)]
#[path = "common/params.rs"]
mod params;

/// Poses on the straight line from the start to the goal (the goal itself left out).
const POSES: usize = 12;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let path = PathBuf::from(
        std::env::var("HOMING_SCENARIO").unwrap_or_else(|_| "scenarios/servo-default.toml".into()),
    );
    let runs = params::runs(3);
    let scenario = match Scenario::load(&path) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let (a, b) = (scenario.start, scenario.target);
    let poses: Vec<Pose> = (0..POSES)
        .map(|i| {
            let f = i as f64 / POSES as f64;
            Pose {
                x: a.x + f * (b.x - a.x),
                z: a.z + f * (b.z - a.z),
                phi: a.phi + f * (b.phi - a.phi),
            }
        })
        .collect();
    let all = std::thread::available_parallelism().map_or(1, |n| n.get());
    let counts = match params::parsed::<usize>("HOMING_THREADS") {
        None => vec![1, all],
        Some(0) => {
            eprintln!("error: HOMING_THREADS=0: at least one thread is needed");
            std::process::exit(2);
        }
        Some(n) => vec![n],
    };
    for threads in counts {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let (mut render, mut cycle, mut ratio) = (vec![], vec![], vec![]);
        pool.install(|| {
            let (mut camera, sensor) = image_sensor(&scenario).unwrap_or_else(|e| {
                eprintln!("error: {e}");
                std::process::exit(2);
            });
            for (i, pose) in poses.iter().enumerate() {
                let (mut tr, mut tc) = (vec![], vec![]);
                for _ in 0..runs {
                    let t0 = Instant::now();
                    let (_, img) = camera.capture(i as f64, pose).expect("rendered");
                    let t1 = Instant::now();
                    std::hint::black_box(sensor.measure(&img));
                    let t2 = Instant::now();
                    tr.push((t1 - t0).as_secs_f64() * 1e3);
                    tc.push((t2 - t1).as_secs_f64() * 1e3);
                }
                let (r, c) = (median(tr), median(tc));
                render.push(r);
                cycle.push(c);
                ratio.push(r / c);
            }
        });
        println!(
            "threads {threads}: median over {POSES} poses of {} (each the median of {runs} runs): rendering {:.1} ms, vision cycle {:.1} ms, rendering / cycle {:.2} (worst {:.2})",
            scenario.name,
            median(render),
            median(cycle),
            median(ratio.clone()),
            ratio.iter().cloned().fold(0.0, f64::max)
        );
    }
}
