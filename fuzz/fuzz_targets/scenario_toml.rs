//! Scenario text → parsing, resolution and the checks of every section → the controller's
//! configuration and a short run. Any text must give a scenario or an error naming the key.
#![no_main]

use homing::Scenario;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(mut s) = Scenario::from_toml_str(text, "fuzz.toml") else {
        return;
    };
    let _ = s.controller_config();
    // A short run of the scenario as given (at most 500 steps).
    s.sim.duration = s.sim.duration.min(500.0 * s.sim.dt);
    if s.validate().is_ok() {
        let run = s.run(false);
        let e = run.summary.final_error;
        assert!(e.x.is_finite() && e.z.is_finite() && e.phi.is_finite());
    }
});
