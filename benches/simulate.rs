//! One 100 s closed-loop run at a 10 ms step (10 001 control updates), analytic measurement:
//! preset thesis-i, which never arrives, with its cap set to 100 s. Goal: under 1 ms per run.
//! `cargo bench --bench simulate`.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use homing::runtime::ControlLoop;
use homing::scenario::Scenario;
use homing::sim::{simulate, RunRecorder, SensorPilot, ViewCheck};

/// One run through `simulate` itself, with or without the visibility check.
fn direct(s: &Scenario, view: Option<ViewCheck>) -> homing::Pose {
    let pilot = SensorPilot::new(
        s.analytic_sensor(),
        ControlLoop::new(s.controller_config(), s.sim.hold_time),
    );
    let recorder = RunRecorder::new(&s.course(), s.trajectory.t2, view, false);
    let (r, _) = simulate(&s.course(), pilot, recorder);
    black_box(r).summary.final_error
}

fn bench(c: &mut Criterion) {
    let mut s = Scenario::preset("thesis-i").expect("preset");
    s.sim.duration = 100.0;
    c.bench_function("simulate thesis-i 100 s @ 10 ms, summary only", |b| {
        b.iter(|| black_box(s.run(false)).summary.final_error)
    });
    c.bench_function("simulate thesis-i 100 s @ 10 ms, full log", |b| {
        b.iter(|| black_box(s.run(true)).samples.len())
    });
    let view = s.view_check();
    c.bench_function(
        "simulate thesis-i 100 s @ 10 ms, direct, with visibility",
        |b| b.iter(|| direct(&s, Some(view))),
    );
    c.bench_function(
        "simulate thesis-i 100 s @ 10 ms, no visibility check",
        |b| b.iter(|| direct(&s, None)),
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
