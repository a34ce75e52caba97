//! World text → parsing and the checks of every quad → a small rendering. Any text must give a
//! world or an error naming the quad and the cause.
#![no_main]

use homing::render::{render, RenderOptions, World};
use homing::{Camera, Pose};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let dir = std::env::temp_dir();
    let Ok(world) = World::from_toml_str(text, "fuzz.toml", &dir) else {
        return;
    };
    let camera = Camera {
        width: 32,
        height: 24,
        alpha_x: 40.0,
        alpha_y: 40.0,
        x0: 16.0,
        y0: 12.0,
        distortion: Default::default(),
    };
    let opts = RenderOptions {
        supersampling: 1,
        ..RenderOptions::default()
    };
    let img = render(
        &world,
        &Pose::from_degrees(0.0, -1.0, 0.0),
        &camera,
        &opts,
        &[],
    );
    assert!(img.data.iter().all(|v| v.is_finite()));
});
