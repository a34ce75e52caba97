//! The outputs of `homing replay`: `replay.csv` (a row a frame), `summary.json` and the
//! figure `replay` (h13, h33, ψ measured and true, the commands, the inliers over time).

use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::app::plot::{colors, save, Figure, Panel, Series};
use crate::app::report::{csv_field, write_file};
use crate::replay::{ReplayRow, ReplaySummary};

/// What `summary.json` holds: the inputs and the figures.
#[derive(Debug, Clone, Serialize)]
pub struct ReplayReport {
    /// The goal image.
    pub target: String,
    /// The frames' folder or bag.
    pub frames_source: String,
    /// The bag's image topic read, if a bag.
    pub topic: Option<String>,
    /// Image topics of the bag not read.
    pub other_image_topics: Vec<String>,
    /// The scenario's name.
    pub scenario: String,
    /// The camera model the keypoints were interpreted with.
    pub camera: crate::camera::Camera,
    /// Why the recording ended before its end (a bag cut short), if it did: the frames up to
    /// there were replayed.
    pub cut_short: Option<String>,
    /// The figures.
    #[serde(flatten)]
    pub summary: ReplaySummary,
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map(|x| format!("{x:.digits$}")).unwrap_or_default()
}

/// The rows as CSV, one a frame.
pub fn replay_csv(rows: &[ReplayRow]) -> String {
    let mut csv = String::from("frame,name,stamp,t,h13,h33,psi_deg,e_target_x,e_current_x,keypoints,matches,inliers,cycle_ms,v,omega,law,outcome,rejected,true_x,true_z,true_phi_deg,true_h13,true_h33,true_psi_deg,err_h13,err_h33,err_psi_deg\n");
    for r in rows {
        let e = r.errors();
        let t = r.truth.as_ref();
        let _ = writeln!(
            csv,
            "{},{},{:.9},{:.6},{},{},{},{},{},{},{},{},{:.2},{:.6},{:.6},{},{},{},{},{},{},{},{},{},{},{},{}",
            r.frame,
            csv_field(&r.name),
            r.stamp,
            r.t,
            opt(r.h13, 6),
            opt(r.h33, 9),
            opt(r.psi_deg, 6),
            opt(r.e_target_x, 3),
            opt(r.e_current_x, 3),
            r.keypoints,
            r.matches,
            r.inliers,
            r.cycle_ms,
            r.v,
            r.omega,
            r.law,
            r.outcome,
            csv_field(r.rejected.as_deref().unwrap_or("")),
            opt(t.map(|t| t.pose.x), 6),
            opt(t.map(|t| t.pose.z), 6),
            opt(t.map(|t| t.pose.phi.to_degrees()), 6),
            opt(t.map(|t| t.h13), 6),
            opt(t.map(|t| t.h33), 9),
            opt(t.and_then(|t| t.psi_deg), 6),
            opt(e[0], 6),
            opt(e[1], 9),
            opt(e[2], 6),
        );
    }
    csv
}

/// The figure of a replay.
pub fn replay_figure(rows: &[ReplayRow]) -> Figure {
    let series = |f: &dyn Fn(&ReplayRow) -> Option<f64>| -> Vec<(f64, f64)> {
        rows.iter().filter_map(|r| f(r).map(|y| (r.t, y))).collect()
    };
    let with_truth = rows.iter().any(|r| r.truth.is_some());
    let measured_and_true = |title: &str,
                             unit: &str,
                             m: &dyn Fn(&ReplayRow) -> Option<f64>,
                             t: &dyn Fn(&ReplayRow) -> Option<f64>| {
        let mut s = vec![Series::line("measured", series(m), colors::BLUE)];
        if with_truth {
            s.push(Series::dashed("true", series(t), colors::RED));
        }
        Panel {
            title: title.into(),
            x_label: "time [s]".into(),
            y_label: unit.into(),
            series: s,
            // ψ is undetermined near the goal: its measurements there are spikes.
            robust_y: title == "ψ",
            tight_x: true,
            ..Default::default()
        }
    };
    let plain = |title: &str, unit: &str, f: &dyn Fn(&ReplayRow) -> Option<f64>| Panel {
        title: title.into(),
        x_label: "time [s]".into(),
        y_label: unit.into(),
        series: vec![Series::line("", series(f), colors::BLUE)],
        equal_aspect: false,
        tight_x: true,
        ..Default::default()
    };
    Figure {
        title: "replay: measured (and true) values and the commands".into(),
        rows: 2,
        cols: 3,
        panels: vec![
            measured_and_true("h13", "h13 [px]", &|r| r.h13, &|r| r.truth.map(|t| t.h13)),
            measured_and_true("h33", "h33", &|r| r.h33, &|r| r.truth.map(|t| t.h33)),
            measured_and_true("ψ", "ψ [deg]", &|r| r.psi_deg, &|r| {
                r.truth.and_then(|t| t.psi_deg)
            }),
            plain("forward speed v", "v [m/s]", &|r| Some(r.v)),
            plain("turn rate ω", "ω [deg/s]", &|r| {
                Some(r.omega.to_degrees())
            }),
            plain("homography inliers", "inliers", &|r| Some(r.inliers as f64)),
        ],
        size: (1500, 800),
    }
}

/// Writes `replay.csv`, `summary.json` and the figure into `dir`.
pub fn write_replay_outputs(
    dir: &Path,
    rows: &[ReplayRow],
    report: &ReplayReport,
) -> anyhow::Result<()> {
    write_file(dir, "replay.csv", &replay_csv(rows))?;
    write_file(
        dir,
        "summary.json",
        &(serde_json::to_string_pretty(report)? + "\n"),
    )?;
    save(&replay_figure(rows), dir, "replay")
}
