//! The figures of one run, in the style of the seed's figures 6.2–6.4: pose and commands, the
//! nine homography entries with the desired h13 and h33, and the pose error.

use nalgebra::Vector3;

use crate::app::plot::{colors, Figure, Mark, Panel, Series};
use crate::control::Stage;
use crate::pose::Pose;
use crate::scenario::Scenario;
use crate::sim::Sample;

/// What the path panels draw of the world, seen from above: the plane patch the controller
/// models and, for rendered runs, the world's quads (corners in the world frame).
#[derive(Debug, Clone, Default)]
pub struct Scene {
    /// The plane patch's corners in the world frame.
    pub patch: Vec<Vector3<f64>>,
    /// Other quads (a rendered world's walls, boards and occluders).
    pub quads: Vec<[Vector3<f64>; 4]>,
}

impl Scene {
    /// The scenario's plane patch (method §3), placed in the world by the target pose.
    pub fn of_plane(scenario: &Scenario) -> Scene {
        let to_world = |p: &Vector3<f64>| {
            let w = Pose {
                x: p.x,
                z: p.z,
                phi: 0.0,
            }
            .compose_from(&scenario.target);
            Vector3::new(w.x, p.y, w.z)
        };
        Scene {
            patch: scenario
                .view_check()
                .patch
                .corners()
                .iter()
                .map(to_world)
                .collect(),
            quads: Vec::new(),
        }
    }

    /// The same scene with the quads of a rendered world.
    pub fn with_quads(mut self, quads: impl IntoIterator<Item = [Vector3<f64>; 4]>) -> Scene {
        self.quads.extend(quads);
        self
    }

    /// The outlines seen from above, as series: the quads in light grey, the patch in black.
    fn series(&self) -> Vec<Series> {
        let mut out: Vec<Series> = self
            .quads
            .iter()
            .enumerate()
            .map(|(i, q)| {
                let label = if i == 0 { "scene" } else { "" };
                Series::line(
                    label,
                    top_outline(q),
                    plotters::style::RGBColor(170, 170, 170),
                )
            })
            .collect();
        if !self.patch.is_empty() {
            out.push(Series::line(
                "plane patch",
                top_outline(&self.patch),
                colors::BLACK,
            ));
        }
        out
    }
}

/// A quad (or any polygon) seen from above: its corners' (x, z), closed.
pub(crate) fn top_outline(corners: &[Vector3<f64>]) -> Vec<(f64, f64)> {
    corners
        .iter()
        .chain(corners.first())
        .map(|p| (p.x, p.z))
        .collect()
}

/// T1 and T2 where the run's desired trajectory changed stage (each time it was laid, on a
/// run that switched laws).
pub(crate) fn stage_marks(samples: &[Sample]) -> Vec<Mark> {
    let mut marks = Vec::new();
    let mut last: Option<Stage> = None;
    for s in samples {
        let label = match (last, s.stage) {
            (Some(Stage::Turn), Some(Stage::Approach)) => Some("T1"),
            (Some(Stage::Turn | Stage::Approach), Some(Stage::Goal)) => Some("T2"),
            _ => None,
        };
        if let Some(l) = label {
            marks.push(Mark {
                x: s.t,
                label: l.into(),
            });
        }
        last = s.stage;
    }
    marks
}

/// Every sample of the log: the chart draws lines decimated by the extremes of each pixel column
/// ([`decimate`](crate::app::plot::decimate)), so peaks stay.
fn logged(samples: &[Sample]) -> Vec<&Sample> {
    samples.iter().collect()
}

fn panel(title: &str, y_label: &str, series: Vec<Series>) -> Panel {
    Panel {
        title: title.into(),
        x_label: "time [s]".into(),
        y_label: y_label.into(),
        series,
        equal_aspect: false,
        tight_x: true,
        ..Default::default()
    }
}

/// `marks` on every panel over time (not on the path panel).
fn with_marks(panels: Vec<Panel>, marks: &[Mark]) -> Vec<Panel> {
    panels
        .into_iter()
        .map(|mut p| {
            if p.x_label.starts_with("time") {
                p.marks = marks.to_vec();
            }
            p
        })
        .collect()
}

fn over_time(s: &[&Sample], f: impl Fn(&Sample) -> f64) -> Vec<(f64, f64)> {
    s.iter().map(|x| (x.t, f(x))).collect()
}

/// Figure 6.2 of the seed: x, z, φ against time, the path in the x–z plane with the start and
/// the target marked, v and ω against time.
pub fn state_figure(scenario: &Scenario, samples: &[Sample], scene: &Scene) -> Figure {
    let s = logged(samples);
    let path: Vec<(f64, f64)> = s.iter().map(|x| (x.pose.x, x.pose.z)).collect();
    let mut path_series = scene.series();
    path_series.extend([
        Series::line("path", path, colors::BLUE),
        Series::marker("start", (scenario.start.x, scenario.start.z), colors::GREY),
        Series::marker(
            "target",
            (scenario.target.x, scenario.target.z),
            colors::RED,
        ),
    ]);
    let panels = vec![
        panel(
            "lateral position x",
            "x [m]",
            vec![Series::line("", over_time(&s, |x| x.pose.x), colors::BLUE)],
        ),
        panel(
            "depth z",
            "z [m]",
            vec![Series::line("", over_time(&s, |x| x.pose.z), colors::BLUE)],
        ),
        panel(
            "orientation φ",
            "φ [deg]",
            vec![Series::line(
                "",
                over_time(&s, |x| x.pose.phi.to_degrees()),
                colors::BLUE,
            )],
        ),
        Panel {
            title: "path in the x–z plane".into(),
            x_label: "x [m]".into(),
            y_label: "z [m]".into(),
            series: path_series,
            equal_aspect: true,
            ..Default::default()
        },
        panel(
            "forward speed v",
            "v [m/s]",
            vec![Series::line("", over_time(&s, |x| x.cmd.v), colors::BLUE)],
        ),
        panel(
            "turn rate ω",
            "ω [deg/s]",
            vec![Series::line(
                "",
                over_time(&s, |x| x.cmd.omega.to_degrees()),
                colors::BLUE,
            )],
        ),
    ];
    Figure {
        title: format!("{}: pose and commands", scenario.name),
        panels: with_marks(panels, &stage_marks(samples)),
        rows: 2,
        cols: 3,
        size: (1500, 900),
    }
}

/// Figure 6.3 of the seed: the nine homography entries against time, with h13ᵈ and h33ᵈ.
pub fn homography_figure(scenario: &Scenario, samples: &[Sample]) -> Figure {
    let s = logged(samples);
    let mut panels = Vec::with_capacity(9);
    for r in 0..3 {
        for c in 0..3 {
            let name = format!("h{}{}", r + 1, c + 1);
            let unit = match (r, c) {
                (0, 2) => " [px]",
                (2, 0) | (2, 1) => " [1/px]",
                _ => "",
            };
            let mut series = vec![Series::line(
                if (r, c) == (0, 2) || (r, c) == (2, 2) {
                    "measured"
                } else {
                    ""
                },
                over_time(&s, |x| x.h[(r, c)]),
                colors::BLUE,
            )];
            if (r, c) == (0, 2) {
                series.push(Series::dashed(
                    "desired",
                    over_time(&s, |x| x.desired.h13),
                    colors::RED,
                ));
            }
            if (r, c) == (2, 2) {
                series.push(Series::dashed(
                    "desired",
                    over_time(&s, |x| x.desired.h33),
                    colors::RED,
                ));
            }
            panels.push(panel(&name, &format!("{name}{unit}"), series));
        }
    }
    Figure {
        title: format!("{}: homography entries (centred, h22 = 1)", scenario.name),
        rows: 3,
        cols: 3,
        panels: with_marks(panels, &stage_marks(samples)),
        size: (1500, 1050),
    }
}

/// Figure 6.4 of the seed: the pose error (pose relative to the target) against time.
pub fn error_figure(scenario: &Scenario, samples: &[Sample]) -> Figure {
    let s = logged(samples);
    let panels = vec![
        panel(
            "error in lateral position x",
            "x [m]",
            vec![Series::line("", over_time(&s, |x| x.error.x), colors::BLUE)],
        ),
        panel(
            "error in depth z",
            "z [m]",
            vec![Series::line("", over_time(&s, |x| x.error.z), colors::BLUE)],
        ),
        panel(
            "error in orientation φ",
            "φ [deg]",
            vec![Series::line(
                "",
                over_time(&s, |x| x.error.phi.to_degrees()),
                colors::BLUE,
            )],
        ),
        panel(
            "distance to the goal, log scale (dashed: the arrival tolerance)",
            "log₁₀ distance [m]",
            vec![
                Series::line(
                    "",
                    over_time(&s, |x| x.error.x.hypot(x.error.z).max(1e-9).log10()),
                    colors::BLUE,
                ),
                Series::dashed(
                    "",
                    s.first()
                        .zip(s.last())
                        .map(|(a, b)| {
                            let tol = scenario.sim.arrival.position_m.log10();
                            vec![(a.t, tol), (b.t, tol)]
                        })
                        .unwrap_or_default(),
                    colors::GREY,
                ),
            ],
        ),
    ];
    Figure {
        title: format!("{}: pose error relative to the target", scenario.name),
        rows: 1,
        cols: 4,
        panels: with_marks(panels, &stage_marks(samples)),
        size: (1900, 450),
    }
}

/// The robustness figure of the seed (figures 6.23–6.27, 6.30): final x, z and φ errors against
/// the swept value; with several runs per value, dashed lines at mean ± one standard deviation.
/// Values whose runs could not start or stopped early are not drawn.
pub fn sweep_figure(
    scenario: &Scenario,
    param: crate::app::sweep::SweepParam,
    points: &[crate::app::sweep::SweepPoint],
) -> Figure {
    use crate::app::sweep::Stat;
    let several = points.iter().any(|p| p.runs.len() > 1);
    let curve =
        |f: fn(&crate::app::sweep::SweepPoint) -> Option<Stat>, k: f64| -> Vec<(f64, f64)> {
            points
                .iter()
                .filter_map(|p| f(p).map(|s| (p.value, s.mean + k * s.std)))
                .collect()
        };
    let mk = |title: &str, unit: &str, f: fn(&crate::app::sweep::SweepPoint) -> Option<Stat>| {
        let mut series = vec![Series {
            label: if several {
                "mean".into()
            } else {
                String::new()
            },
            points: curve(f, 0.0),
            color: colors::BLUE,
            style: crate::app::plot::Style::Line,
        }];
        series.push(Series {
            label: String::new(),
            points: curve(f, 0.0),
            color: colors::BLUE,
            style: crate::app::plot::Style::Points(3),
        });
        if several {
            series.push(Series::dashed("mean ± std", curve(f, 1.0), colors::RED));
            series.push(Series::dashed("", curve(f, -1.0), colors::RED));
        }
        Panel {
            title: title.into(),
            x_label: param.label().into(),
            y_label: unit.into(),
            series,
            equal_aspect: false,
            ..Default::default()
        }
    };
    Figure {
        title: format!(
            "{}: final pose error against {}",
            scenario.name,
            param.label()
        ),
        rows: 1,
        cols: 3,
        panels: vec![
            mk("final error in x", "x [m]", |p| p.x_m),
            mk("final error in z", "z [m]", |p| p.z_m),
            mk("final error in φ", "φ [deg]", |p| p.phi_deg),
        ],
        size: (1500, 480),
    }
}

/// Classes of final distance used to colour the Monte Carlo map.
const MAP_CLASSES: [(f64, &str, plotters::style::RGBColor); 4] = [
    (0.01, "≤ 1 cm", colors::GREEN),
    (0.05, "1–5 cm", colors::BLUE),
    (0.25, "5–25 cm", colors::ORANGE),
    (f64::INFINITY, "> 25 cm", colors::RED),
];

/// The convergence map: each start in the x–z plane (target frame) coloured by its final
/// distance to the target, runs that could not start or stopped early in grey; the target marked.
/// A study on images has a second panel: the analytic runs from the same starts.
pub fn montecarlo_figure(scenario: &str, runs: &[crate::app::montecarlo::McRun]) -> Figure {
    let images = runs.iter().any(|r| r.analytic.is_some());
    let mut panels = vec![map_panel(
        if images {
            "on rendered images: start positions relative to the target"
        } else {
            "start positions relative to the target"
        },
        runs,
        |r| r.final_distance_m,
    )];
    if images {
        panels.push(map_panel(
            "the same starts on the analytic measurement",
            runs,
            |r| r.analytic.and_then(|a| a.final_distance_m),
        ));
    }
    Figure {
        title: format!(
            "{}: final distance to the target by start position ({} runs)",
            scenario,
            runs.len()
        ),
        rows: 1,
        cols: panels.len(),
        size: (1000 * panels.len() as u32, 1000),
        panels,
    }
}

/// One map: the starts classed by `end` (their final distance, `None` for a run that could not
/// start or stopped early).
fn map_panel(
    title: &str,
    runs: &[crate::app::montecarlo::McRun],
    end: impl Fn(&crate::app::montecarlo::McRun) -> Option<f64>,
) -> Panel {
    let mut series = Vec::new();
    let mut lower = f64::NEG_INFINITY;
    for (upper, label, color) in MAP_CLASSES {
        let pts: Vec<(f64, f64)> = runs
            .iter()
            .filter(|r| end(r).is_some_and(|d| d > lower && d <= upper))
            .map(|r| (r.start.x_m, r.start.z_m))
            .collect();
        lower = upper;
        if !pts.is_empty() {
            series.push(Series {
                label: format!("{label} ({})", pts.len()),
                points: pts,
                color,
                style: crate::app::plot::Style::Points(3),
            });
        }
    }
    let failed: Vec<(f64, f64)> = runs
        .iter()
        .filter(|r| end(r).is_none())
        .map(|r| (r.start.x_m, r.start.z_m))
        .collect();
    if !failed.is_empty() {
        series.push(Series {
            label: format!("stopped or cannot start ({})", failed.len()),
            points: failed,
            color: colors::GREY,
            style: crate::app::plot::Style::Points(3),
        });
    }
    series.push(Series::marker("target", (0.0, 0.0), colors::BLACK));
    Panel {
        title: title.into(),
        x_label: "x [m]".into(),
        y_label: "z [m]".into(),
        series,
        equal_aspect: true,
        ..Default::default()
    }
}

/// Measured against true h13, h33 and ψ of an image-based run (the true values from the same
/// poses with the analytic measurement, method §4, §6).
pub fn measured_vs_true_figure(
    scenario: &Scenario,
    samples: &[Sample],
    truth: &[Option<crate::measurement::Measurement>],
) -> Figure {
    let frames: Vec<(&Sample, &crate::measurement::Measurement)> = samples
        .iter()
        .zip(truth)
        .filter(|(s, _)| s.frame.as_ref().is_some_and(|f| f.rejected.is_none()))
        .filter_map(|(s, t)| t.as_ref().map(|t| (s, t)))
        .collect();
    let pts =
        |f: &dyn Fn(&Sample, &crate::measurement::Measurement) -> Option<f64>| -> Vec<(f64, f64)> {
            frames
                .iter()
                .filter_map(|(s, t)| f(s, t).map(|v| (s.t, v)))
                .collect()
        };
    let mk = |title: &str, unit: &str, m: Vec<(f64, f64)>, t: Vec<(f64, f64)>| Panel {
        title: title.into(),
        x_label: "time [s]".into(),
        y_label: unit.into(),
        series: vec![
            Series {
                label: "measured (images)".into(),
                points: m,
                color: colors::BLUE,
                style: crate::app::plot::Style::Points(2),
            },
            Series::line("true (analytic)", t, colors::RED),
        ],
        // ψ is undetermined at the goal: its last measurements there are spikes.
        robust_y: title == "ψ",
        tight_x: true,
        ..Default::default()
    };
    Figure {
        title: format!("{}: measured against true outputs", scenario.name),
        rows: 1,
        cols: 3,
        panels: vec![
            mk(
                "h13",
                "h13 [px]",
                pts(&|s, _| Some(s.h[(0, 2)])),
                pts(&|_, t| Some(t.h13())),
            ),
            mk(
                "h33",
                "h33",
                pts(&|s, _| Some(s.h[(2, 2)])),
                pts(&|_, t| Some(t.h33())),
            ),
            mk(
                "ψ",
                "ψ [deg]",
                pts(&|s, _| s.psi.map(f64::to_degrees)),
                pts(&|_, t| t.psi.map(f64::to_degrees)),
            ),
        ],
        size: (1500, 450),
    }
}

const PALETTE: [plotters::style::RGBColor; 4] =
    [colors::BLUE, colors::ORANGE, colors::GREEN, colors::PURPLE];

/// Several runs' paths in the x–z plane, overlaid, with the start and the target marked.
fn path_panel(scenario: &Scenario, runs: &[(&str, &[Sample])], scene: &Scene) -> Panel {
    let mut series = scene.series();
    series.extend(
        runs.iter()
            .zip(PALETTE.iter().cycle())
            .map(|((name, s), c)| {
                let t = logged(s);
                Series::line(name, t.iter().map(|x| (x.pose.x, x.pose.z)).collect(), *c)
            }),
    );
    series.push(Series::marker(
        "start",
        (scenario.start.x, scenario.start.z),
        colors::GREY,
    ));
    series.push(Series::marker(
        "target",
        (scenario.target.x, scenario.target.z),
        colors::RED,
    ));
    Panel {
        title: "path in the x–z plane".into(),
        x_label: "x [m]".into(),
        y_label: "z [m]".into(),
        series,
        equal_aspect: true,
        ..Default::default()
    }
}

/// Several runs' paths in the x–z plane, overlaid (the image-based against the analytic run).
pub fn paths_figure(scenario: &Scenario, runs: &[(&str, &[Sample])], scene: &Scene) -> Figure {
    Figure {
        title: format!("{}: paths", scenario.name),
        rows: 1,
        cols: 1,
        panels: vec![path_panel(scenario, runs, scene)],
        size: (900, 900),
    }
}

/// Two or more runs of one scenario compared: their paths in the x–z plane, v and ω against
/// time, overlaid (the seed's against the smooth trajectory, or the laws, say); `what` names
/// what is compared in the title.
pub fn comparison_figure(
    scenario: &Scenario,
    what: &str,
    runs: &[(&str, &[Sample])],
    scene: &Scene,
) -> Figure {
    let over = |f: fn(&Sample) -> f64| -> Vec<Series> {
        runs.iter()
            .zip(PALETTE.iter().cycle())
            .map(|((name, s), c)| Series::line(name, over_time(&logged(s), f), *c))
            .collect()
    };
    Figure {
        title: format!("{}: {what} compared", scenario.name),
        rows: 1,
        cols: 3,
        panels: vec![
            path_panel(scenario, runs, scene),
            panel("forward speed v", "v [m/s]", over(|x| x.cmd.v)),
            panel(
                "turn rate ω",
                "ω [deg/s]",
                over(|x| x.cmd.omega.to_degrees()),
            ),
        ],
        size: (1500, 520),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The seed's three-step preset turns until T1 and approaches until T2: the marks are
    /// there (within a control period), in order; the two-step case has no T1.
    #[test]
    fn stage_marks_are_t1_and_t2() {
        let s = Scenario::preset("thesis-iv").unwrap();
        let run = s.run(true);
        let marks = stage_marks(&run.samples);
        let dt = s.sim.control_period;
        assert_eq!(marks.len(), 2, "{marks:?}");
        assert_eq!(
            (marks[0].label.as_str(), marks[1].label.as_str()),
            ("T1", "T2")
        );
        assert!(
            (marks[0].x - s.trajectory.t1).abs() <= dt + 1e-9,
            "{marks:?}"
        );
        assert!(
            (marks[1].x - s.trajectory.t2).abs() <= dt + 1e-9,
            "{marks:?}"
        );
        let two_step = Scenario::preset("thesis-vi").unwrap();
        let marks = stage_marks(&two_step.run(true).samples);
        assert_eq!(
            marks.iter().map(|m| m.label.as_str()).collect::<Vec<_>>(),
            ["T2"]
        );
    }

    /// The scene's patch is the plane's, moved into the world by the target pose.
    #[test]
    fn the_patch_is_drawn_where_the_plane_is() {
        let mut s = Scenario::preset("thesis-i").unwrap();
        let at_origin = Scene::of_plane(&s);
        s.target = Pose::from_degrees(2.0, -1.0, 90.0);
        let moved = Scene::of_plane(&s);
        for (a, b) in at_origin.patch.iter().zip(&moved.patch) {
            // Rotated by 90° about y and shifted: (x, z) → (2 − z, −1 + x) per compose_from.
            assert!((b.x - (2.0 - a.z)).abs() < 1e-12 && (b.z - (-1.0 + a.x)).abs() < 1e-12);
            assert_eq!(a.y, b.y);
        }
    }
}
