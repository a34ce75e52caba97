//! ψ measured open loop along the frames of a finished `homing servo` run: each frame's pose
//! (from its `trajectory.csv`) rendered again and measured in order by one sensor (its plane's
//! memory learning as in the run), against the true ψ. The same images for any version of the
//! front end, so two versions compare frame by frame, which closed-loop runs (each driving its
//! own path) cannot (BENCHMARKS.md, "ψ from the plane and the parallax").
//! `cargo run --release --example psi_along_path -- SCENARIO.toml RUN/trajectory.csv`: a line
//! per frame with ψ (`t_s distance_m error_deg`), then the summary on stderr.

use homing::pose::Pose;
use homing::scenario::Scenario;
use std::path::Path;
use std::process::ExitCode;

/// A frame of the run: time, pose relative to the target, true ψ (degrees) where defined.
type PathFrame = (f64, Pose, Option<f64>);

/// The frames of a `trajectory.csv` (the rows with an image: `inliers` filled).
fn frames(csv: &str) -> Result<Vec<PathFrame>, String> {
    let mut lines = csv.lines();
    let head: Vec<&str> = lines.next().ok_or("empty file")?.split(',').collect();
    let col = |n: &str| {
        head.iter()
            .position(|h| *h == n)
            .ok_or(format!("no column {n}"))
    };
    let cols = [
        col("t_s")?,
        col("x_m")?,
        col("z_m")?,
        col("phi_deg")?,
        col("psi_true_deg")?,
    ];
    let inliers = col("inliers")?;
    let mut out = Vec::new();
    for (i, l) in lines.enumerate() {
        let f: Vec<&str> = l.split(',').collect();
        if f.len() != head.len() {
            return Err(format!(
                "line {}: {} fields, {} expected",
                i + 2,
                f.len(),
                head.len()
            ));
        }
        if f[inliers].is_empty() {
            continue;
        }
        let v: Vec<Option<f64>> = cols.iter().map(|&c| f[c].parse().ok()).collect();
        let (Some(t), Some(x), Some(z), Some(phi)) = (v[0], v[1], v[2], v[3]) else {
            return Err(format!("line {}: time or pose not a number", i + 2));
        };
        out.push((t, Pose::from_degrees(x, z, phi), v[4]));
    }
    Ok(out)
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let [scenario, trajectory] = args.as_slice() else {
        eprintln!("usage: psi_along_path SCENARIO.toml RUN/trajectory.csv");
        return ExitCode::from(2);
    };
    let s = match Scenario::load(Path::new(scenario)) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let path = match std::fs::read_to_string(trajectory)
        .map_err(|e| e.to_string())
        .and_then(|t| frames(&t))
    {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {trajectory}: {e}");
            return ExitCode::from(2);
        }
    };
    let (camera, sensor) = match homing::servo::image_sensor(&s) {
        Ok(v) => v,
        Err(e) => {
            eprintln!("error: {scenario}: {e}");
            return ExitCode::from(2);
        }
    };
    let mut errors = Vec::new();
    for (k, (t, q, truth)) in path.iter().enumerate() {
        let img = camera.image(&q.compose_from(&s.target), *t, k as u64);
        let m = sensor.measure(&img).measurement;
        if let (Ok(Some(psi)), Some(truth)) = (m.map(|m| m.psi), truth) {
            let e = psi.to_degrees() - truth;
            println!("{t:.2} {:.3} {e:.3}", q.x.hypot(q.z));
            errors.push(e.abs());
        }
    }
    if errors.is_empty() {
        eprintln!("no frame gave ψ");
        return ExitCode::from(4);
    }
    errors.sort_by(f64::total_cmp);
    let n = errors.len();
    let rms = (errors.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();
    eprintln!(
        "{} frames, {n} with ψ: |ψ − true| RMS {rms:.3}°, median {:.3}°, 90th percentile {:.3}°, largest {:.3}°",
        path.len(),
        errors[n / 2],
        errors[n * 9 / 10],
        errors[n - 1]
    );
    ExitCode::SUCCESS
}
