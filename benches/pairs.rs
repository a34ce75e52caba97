//! Bench binary (issue 3): accuracy on the Oxford pairs of `../shared/data/pairs/` against
//! OpenCV's baseline, and the time of the front end's stages. `cargo bench --bench pairs`.
//! Skipped, with a message, when `../shared/data/pairs/` is absent.

use std::path::{Path, PathBuf};

use homing::app::generalisation::corner_error;
use homing::vision::pipeline::timed_features;
use homing::vision::{estimate_pair, FundamentalState, GrayImage};

#[path = "common/params.rs"]
mod params;
use nalgebra::Matrix3;
use params::{front_end_params, target_sift};

fn read_h(path: &Path) -> Matrix3<f64> {
    let t = std::fs::read_to_string(path).expect("ground truth");
    let v: Vec<f64> = t.split_whitespace().map(|s| s.parse().unwrap()).collect();
    Matrix3::from_row_slice(&v[..9])
}

fn main() {
    let root = PathBuf::from(
        std::env::var("HOMING_PAIRS").unwrap_or_else(|_| "../shared/data/pairs".into()),
    );
    let baseline = root.join("opencv-baseline.json");
    let Ok(text) = std::fs::read_to_string(&baseline) else {
        println!("skipped: {} not found", baseline.display());
        return;
    };
    let base: serde_json::Value = serde_json::from_str(&text).expect("baseline JSON");
    let params = front_end_params();
    let target = target_sift(&params);
    println!(
        "{:<8} {:<6} {:>7} {:>7} {:>7} {:>8} {:>7} {:>9} {:>9} {:>9} {:>9}  F",
        "seq",
        "pair",
        "kp A",
        "matches",
        "guided",
        "inliers",
        "rms px",
        "ours px",
        "cv RANSAC",
        "cv MAGSAC",
        "feat ms"
    );
    let (mut ours_all, mut magsac_all) = (Vec::new(), Vec::new());
    let mut violations = 0;
    for p in base["pairs"].as_array().expect("pairs") {
        let seq = p["seq"].as_str().unwrap();
        let a = GrayImage::load(&root.join(seq).join(p["a"].as_str().unwrap())).unwrap();
        let b = GrayImage::load(&root.join(seq).join(p["b"].as_str().unwrap())).unwrap();
        let gt = read_h(&root.join(seq).join(p["ground_truth"].as_str().unwrap()));
        let (fa, _) = timed_features(&a, &target);
        let (fb, t_b) = timed_features(&b, &params.sift);
        let ransac = p["corner_err_px"]["opencv_ransac_3px"]
            .as_f64()
            .unwrap_or(f64::NAN);
        let magsac = p["corner_err_px"]["opencv_magsac_3px"]
            .as_f64()
            .unwrap_or(f64::NAN);
        let (err, nm, ng, ni, rms, fstate) = match estimate_pair(&fa, &fb, &params) {
            Ok(e) => (
                corner_error(&e.homography, &gt, a.width as f64, a.height as f64),
                e.matches.len(),
                e.guided.len(),
                e.n_homography_inliers(),
                e.homography_rms_px,
                match e.fundamental_state {
                    FundamentalState::Determined { .. } => "DETERMINED".to_string(),
                    FundamentalState::Planar { off_plane, inliers } => {
                        format!("planar ({off_plane}/{inliers} off plane)")
                    }
                    FundamentalState::Failed { reason } => reason,
                },
            ),
            Err(e) => (f64::INFINITY, 0, 0, 0, f64::NAN, e.to_string()),
        };
        let name = format!(
            "{}-{}",
            p["a"]
                .as_str()
                .unwrap()
                .trim_start_matches("img")
                .trim_end_matches(".png"),
            p["b"]
                .as_str()
                .unwrap()
                .trim_start_matches("img")
                .trim_end_matches(".png")
        );
        let flag = if ransac < 3.0 && (err >= 3.0 || err > ransac) {
            violations += 1;
            " <-"
        } else {
            ""
        };
        println!(
            "{:<8} {:<6} {:>7} {:>7} {:>7} {:>8} {:>7.3} {:>9.3} {:>9.3} {:>9.3} {:>9.1}  {}{}",
            seq,
            name,
            fa.len(),
            nm,
            ng,
            ni,
            rms,
            err,
            ransac,
            magsac,
            t_b,
            fstate,
            flag
        );
        ours_all.push(err);
        magsac_all.push(magsac);
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    println!(
        "median corner error: ours {:.3} px, OpenCV MAGSAC++ {:.3} px; pairs where OpenCV RANSAC < 3 px and ours is worse or ≥ 3 px: {}",
        median(&mut ours_all),
        median(&mut magsac_all),
        violations
    );
}
