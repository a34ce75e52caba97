//! Bench binary (issue 14): the vision front end on the generalisation set
//! (`homing::app::generalisation`: pairs made from the embedded textures under each condition a
//! robot's camera meets), against OpenCV's estimators on the same pairs.
//!
//! `cargo bench --bench generalisation` prints, per pair, the corner error of this project's
//! homography against the truth, and a table by condition and strength. With
//! `HOMING_GEN_DIR=DIR` it also writes each pair (`NAME-a.png`, `NAME-b.png`, `NAME-H.txt`, the
//! images at 8 bits as the front end sees them) for `benches/opencv_orderings.py`, whose JSON
//! (`HOMING_OPENCV=FILE`) adds OpenCV's medians over 50 orderings of its matches for RANSAC,
//! USAC_MAGSAC and USAC_ACCURATE, and the test: no pair worse than the best of the three
//! by more than max(25 %, 0.1 px) where that best is under 3 px. The front end's parameters take
//! the overrides of `benches/common/params.rs`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use homing::app::generalisation::{corner_error, generalisation_set, quantised, Condition, SIZE};
use homing::vision::pipeline::timed_features;
use homing::vision::{estimate_pair, GrayImage};

#[path = "common/params.rs"]
mod params;
use params::{front_end_params, target_sift};

/// A corner error above this, px, reported as an estimate, is a wrong homography.
const WRONG_PX: f64 = 10.0;

fn textures() -> Vec<(String, GrayImage)> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/world");
    let mut out: Vec<(String, GrayImage)> = [
        "camera.png",
        "chelsea.png",
        "coffee.png",
        "gravel.png",
        "rocket.jpg",
    ]
    .iter()
    .map(|f| {
        let name = f.split('.').next().unwrap_or(f).to_string();
        (
            name,
            GrayImage::load(&dir.join(f)).expect("embedded texture"),
        )
    })
    .collect();
    out.push((
        "blobs".to_string(),
        homing::vision::synthetic::texture(1280, 960, 11),
    ));
    out
}

/// OpenCV's medians per pair: method → corner error, px (∞ where it gave none).
fn opencv(path: &Path) -> BTreeMap<String, BTreeMap<String, f64>> {
    let text = std::fs::read_to_string(path).expect("the OpenCV JSON");
    let v: serde_json::Value = serde_json::from_str(&text).expect("OpenCV JSON");
    let mut out = BTreeMap::new();
    for (name, methods) in v["pairs"].as_object().expect("pairs") {
        let mut m = BTreeMap::new();
        for key in ["ransac", "magsac", "accurate"] {
            m.insert(
                key.to_string(),
                methods[key].as_f64().unwrap_or(f64::INFINITY),
            );
        }
        out.insert(name.clone(), m);
    }
    out
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

fn main() {
    let params = front_end_params();
    let write_dir = std::env::var("HOMING_GEN_DIR").ok().map(PathBuf::from);
    let cv = std::env::var("HOMING_OPENCV")
        .ok()
        .map(|p| opencv(Path::new(&p)));
    let only = std::env::var("HOMING_GEN_ONLY").ok();
    if let Some(d) = &write_dir {
        std::fs::create_dir_all(d).expect("HOMING_GEN_DIR");
    }
    let set = generalisation_set(&textures(), 1);
    let target = target_sift(&params);
    println!(
        "{:<36} {:>6} {:>7} {:>7} {:>9} {:>9} {:>9} {:>9}",
        "pair", "kp B", "inliers", "rms px", "ours px", "cv best", "cv MAGSAC", "cv ACC"
    );
    // (condition, strength index) → (ours, OpenCV's best) per texture.
    let mut table: BTreeMap<(usize, usize), (Vec<f64>, Vec<f64>)> = BTreeMap::new();
    let (mut worse, mut compared, mut wrong, mut refused) = (0, 0, 0, 0);
    let (mut ours_all, mut best_all) = (Vec::new(), Vec::new());
    for p in &set {
        if only.as_deref().is_some_and(|o| !p.name.contains(o)) {
            continue;
        }
        let (a, b) = (quantised(&p.a), quantised(&p.b));
        if let Some(d) = &write_dir {
            a.save_png(&d.join(format!("{}-a.png", p.name)))
                .expect("write");
            b.save_png(&d.join(format!("{}-b.png", p.name)))
                .expect("write");
            let h: Vec<String> = (0..3)
                .map(|r| format!("{} {} {}", p.h[(r, 0)], p.h[(r, 1)], p.h[(r, 2)]))
                .collect();
            std::fs::write(d.join(format!("{}-H.txt", p.name)), h.join("\n") + "\n")
                .expect("write");
        }
        let (fa, _) = timed_features(&a, &target);
        let (fb, _) = timed_features(&b, &params.sift);
        let (err, inliers, rms) = match estimate_pair(&fa, &fb, &params) {
            Ok(e) => (
                corner_error(&e.homography, &p.h, SIZE.0 as f64, SIZE.1 as f64),
                e.n_homography_inliers(),
                e.homography_rms_px,
            ),
            Err(_) => (f64::INFINITY, 0, f64::NAN),
        };
        if err.is_infinite() {
            refused += 1;
        } else if err > WRONG_PX {
            wrong += 1;
        }
        let c = cv.as_ref().and_then(|m| m.get(&p.name));
        let best = c.map_or(f64::NAN, |m| {
            m.values().copied().fold(f64::INFINITY, f64::min)
        });
        let get = |k: &str| c.and_then(|m| m.get(k)).copied().unwrap_or(f64::NAN);
        let flag = if best < 3.0 {
            compared += 1;
            if err > best + (0.25 * best).max(0.1) {
                worse += 1;
                " <-"
            } else {
                ""
            }
        } else {
            ""
        };
        println!(
            "{:<36} {:>6} {:>7} {:>7.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3}{}",
            p.name,
            fb.len(),
            inliers,
            rms,
            err,
            best,
            get("magsac"),
            get("accurate"),
            flag
        );
        let ci = Condition::ALL
            .iter()
            .position(|x| *x == p.condition)
            .unwrap_or(0);
        let si = p
            .condition
            .strengths()
            .iter()
            .position(|s| *s == p.strength)
            .unwrap_or(0);
        let e = table
            .entry((ci, si))
            .or_insert_with(|| (Vec::new(), Vec::new()));
        e.0.push(err);
        e.1.push(best);
        ours_all.push(err);
        best_all.push(best);
    }
    println!();
    println!("| condition | strength | ours, median px | OpenCV best of three, median px | ours refused | ours > {WRONG_PX} px |");
    println!("|---|---|---|---|---|---|");
    for ((ci, si), (ours, best)) in &mut table {
        let refusals = ours.iter().filter(|e| e.is_infinite()).count();
        let wrongs = ours
            .iter()
            .filter(|e| e.is_finite() && **e > WRONG_PX)
            .count();
        println!(
            "| {} | {} | {:.3} | {:.3} | {}/{} | {} |",
            Condition::ALL[*ci].name(),
            Condition::ALL[*ci].strengths()[*si],
            median(ours),
            median(best),
            refusals,
            ours.len(),
            wrongs
        );
    }
    println!();
    println!(
        "{} pairs: median corner error ours {:.3} px, OpenCV's best median {:.3} px; refused (no estimate) {refused}; estimates more than {WRONG_PX} px off {wrong}; where OpenCV's best is under 3 px ({compared} pairs), ours worse by more than max(25 %, 0.1 px): {worse}",
        ours_all.len(),
        median(&mut ours_all),
        median(&mut best_all),
    );
}
