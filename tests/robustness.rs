//! Hostile input and interruptions: every case gives a clear error (exit 2 naming the input)
//! or a trustworthy status, with no panic, abort or hang, and nothing the user had is lost.

mod common;
use common::{homing, temp_dir};

use std::path::Path;
use std::process::{Command, Output};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Exit 2, a message naming each of `needles`, and no panic.
fn bad_input(o: &Output, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "the error should name {n:?}: {e}");
    }
}

fn scenario(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

const START: &str = "[start]\nx = -5.0\nz = -15.0\nphi_deg = 5.0\n";

#[test]
fn a_threshold_below_half_a_pixel_is_no_panic() {
    let dir = temp_dir("thr");
    let img = dir.join("a.png");
    let tex = homing::vision::synthetic::texture(160, 120, 3);
    tex.save_png(&img).unwrap();
    let p = img.to_str().unwrap();
    let o = homing(&["match", p, p, "--threshold", "0.4"]);
    assert!(
        matches!(o.status.code(), Some(0) | Some(4)),
        "{}",
        stderr(&o)
    );
    assert!(!stderr(&o).contains("panicked"));
}

#[test]
fn huge_images_and_cameras_are_refused_before_any_work() {
    let dir = temp_dir("huge");
    // A wide PNG, small on disk: refused from its header.
    let wide = dir.join("wide.png");
    image::GrayImage::new(9000, 20).save(&wide).unwrap();
    let o = homing(&["features", wide.to_str().unwrap()]);
    bad_input(&o, &["wide.png", "too large"]);
    // 20000 × 20000 pixels in a file of 57 bytes: refused from the header, nothing decoded.
    let huge = dir.join("huge.png");
    std::fs::write(&huge, png_header(20_000, 20_000)).unwrap();
    let o = homing(&["features", huge.to_str().unwrap()]);
    bad_input(&o, &["huge.png", "too large"]);
    // 16 MP: over the pixel budget.
    let big = dir.join("big.png");
    image::GrayImage::new(4000, 4000).save(&big).unwrap();
    let o = homing(&["features", big.to_str().unwrap()]);
    bad_input(&o, &["big.png", "too large"]);
    for w in ["100000", "4294967295"] {
        let f = scenario(&dir, "cam.toml", &format!("{START}[camera]\nwidth = {w}\n"));
        let o = homing(&["simulate", &f, "--out", dir.join("o").to_str().unwrap()]);
        bad_input(&o, &["camera.width", "larger"]);
    }
    // A device is no image file.
    let o = homing(&["features", "/dev/zero"]);
    bad_input(&o, &["/dev/zero", "regular file"]);
}

#[test]
fn study_sizes_are_bounded_by_their_product() {
    let o = homing(&[
        "sweep", "--param", "d", "--steps", "100000", "--runs", "100000",
    ]);
    bad_input(&o, &["--steps/--runs", "1000000"]);
}

#[test]
fn worlds_are_bounded_and_share_their_textures() {
    let dir = temp_dir("world");
    std::fs::copy(
        concat!(env!("CARGO_MANIFEST_DIR"), "/assets/world/gravel.png"),
        dir.join("t.png"),
    )
    .unwrap();
    let quad = "[[quad]]\ncorners = [[0.0, 0.0, 5.0], [1.0, 0.0, 5.0], [1.0, 1.0, 5.0], [0.0, 1.0, 5.0]]\ntexture = \"t.png\"\n";
    let many = quad.repeat(10_000);
    std::fs::write(dir.join("many.toml"), &many).unwrap();
    let t0 = std::time::Instant::now();
    let o = homing(&[
        "render",
        "--pose",
        "0,-1,0",
        "--world",
        dir.join("many.toml").to_str().unwrap(),
        "--out",
        dir.join("r.png").to_str().unwrap(),
    ]);
    bad_input(&o, &["many.toml", "quads"]);
    assert!(t0.elapsed().as_secs_f64() < 5.0);
    // Within the bound, one texture file is decoded once for all its quads.
    let w = homing::render::World::from_toml_str(&quad.repeat(200), "w.toml", &dir).unwrap();
    assert_eq!(w.quads.len(), 200);
    assert!(w
        .quads
        .iter()
        .all(|q| std::sync::Arc::ptr_eq(&q.texture, &w.quads[0].texture)));
}

#[test]
fn a_wrong_plane_sign_is_refused_and_a_diverging_run_is_not_ok() {
    let dir = temp_dir("nz");
    let f = scenario(&dir, "nz.toml", &format!("{START}[controller]\nnz = 1.0\n"));
    let o = homing(&["simulate", &f, "--out", dir.join("o").to_str().unwrap()]);
    bad_input(&o, &["controller.nz", "< 0"]);
    // The loop itself stops a run whose robot leaves any plausible workspace.
    let s = homing::Scenario::preset("thesis-i").unwrap();
    struct Runaway(homing::runtime::ControlLoop);
    impl homing::sim::Pilot for Runaway {
        type Frame = ();
        fn decide(
            &mut self,
            _t: f64,
            _stamp: f64,
            _rel: &homing::Pose,
            _h: Option<(f64, f64)>,
        ) -> homing::sim::Decided<()> {
            let cmd = homing::robot::Command {
                v: 7e41,
                omega: 0.0,
            };
            homing::sim::Decided {
                cmd,
                frame: (),
                measurement: None,
            }
        }
        fn control(&self) -> &homing::runtime::ControlLoop {
            &self.0
        }
    }
    let pilot = Runaway(homing::runtime::ControlLoop::new(
        s.controller_config(),
        1.0,
    ));
    let (run, _) = homing::sim::simulate(&s.course(), pilot, s.recorder(true));
    let status = run.summary.status.describe();
    assert!(
        !run.summary.status.is_ok() && status.contains("diverged"),
        "{status}"
    );
    assert!(run.summary.simulated < 0.1);
}

#[test]
fn outputs_are_one_runs_and_nothing_of_the_users_is_touched() {
    let dir = temp_dir("out");
    let mine = dir.join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "keep me").unwrap();
    let o = homing(&["simulate", "--out", mine.to_str().unwrap()]);
    bad_input(&o, &["mine", "did not write"]);
    assert_eq!(
        std::fs::read_to_string(mine.join("notes.txt")).unwrap(),
        "keep me"
    );
    // A second run into the same folder replaces the first whole.
    let run = dir.join("run");
    let o = homing(&[
        "simulate",
        "--preset",
        "thesis-ii",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::write(run.join("stale.txt"), "from before").unwrap();
    let o = homing(&[
        "simulate",
        "--preset",
        "thesis-vi",
        "--out",
        run.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!run.join("stale.txt").exists());
    assert!(std::fs::read_to_string(run.join("summary.json"))
        .unwrap()
        .contains("thesis-vi"));
    // No staging folder is left beside it.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".partial-") || n.contains(".old-"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_scenario_name_is_a_folder_name_under_out() {
    let dir = temp_dir("name");
    let f = scenario(
        &dir,
        "n.toml",
        &format!("name = \"../../escape\"\n{START}[simulation]\nduration = 1.0\n"),
    );
    let o = Command::new(env!("CARGO_BIN_EXE_homing"))
        .args(["simulate", &f])
        .current_dir(&dir)
        .output()
        .unwrap();
    // A 1 s run does not arrive (exit 3), and writes its outputs all the same.
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    assert!(dir
        .join("out")
        .join("_.._.._escape")
        .join("summary.json")
        .exists());
    assert!(!dir.parent().unwrap().join("escape").exists());
}

#[test]
fn a_closed_pipe_ends_the_program_quietly() {
    // About 200 kB of keypoints, more than a pipe holds: the write after `head` has gone fails.
    let image = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/world/gravel.png");
    let o = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "'{}' features '{image}' --json | head -c 1 > /dev/null",
            env!("CARGO_BIN_EXE_homing")
        ))
        .output()
        .unwrap();
    assert!(!stderr(&o).contains("panicked"), "{}", stderr(&o));
    assert!(stderr(&o).is_empty(), "{}", stderr(&o));
}

#[test]
fn sigint_during_servo_keeps_the_run_so_far() {
    let dir = temp_dir("sigint");
    let out = dir.join("servo");
    let child = Command::new(env!("CARGO_BIN_EXE_homing"))
        .args(["servo", "--out", out.to_str().unwrap(), "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Well inside the default run (about 4.5 s on a quiet machine, which 4 s here sometimes
    // outlasted), and well past its start, when the loop has written rows.
    std::thread::sleep(std::time::Duration::from_secs(2));
    // SAFETY: a signal to our own child.
    unsafe {
        libc::kill(child.id() as libc::pid_t, libc::SIGINT);
    }
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("interrupted at t = "), "{summary}");
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    assert!(csv.lines().count() > 2);
}

/// A PNG file that says it has `w` × `h` gray pixels: signature, header, an empty data chunk.
fn png_header(w: u32, h: u32) -> Vec<u8> {
    fn crc32(bytes: &[u8]) -> u32 {
        let mut c = 0xFFFF_FFFFu32;
        for &b in bytes {
            c ^= u32::from(b);
            for _ in 0..8 {
                c = if c & 1 != 0 {
                    0xEDB8_8320 ^ (c >> 1)
                } else {
                    c >> 1
                };
            }
        }
        !c
    }
    let mut ihdr = b"IHDR".to_vec();
    ihdr.extend_from_slice(&w.to_be_bytes());
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 0, 0, 0, 0]);
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    out.extend_from_slice(&13u32.to_be_bytes());
    out.extend_from_slice(&ihdr);
    out.extend_from_slice(&crc32(&ihdr).to_be_bytes());
    for chunk in [&b"IDAT"[..], &b"IEND"[..]] {
        out.extend_from_slice(&0u32.to_be_bytes());
        out.extend_from_slice(chunk);
        out.extend_from_slice(&crc32(chunk).to_be_bytes());
    }
    out
}

mod properties {
    //! The small parsers of the command line, which the fuzz targets do not reach: any text
    //! gives a value or an error (no panic), and what is written out reads back the same.
    use homing::app::montecarlo::Region;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn any_region_text_is_a_region_or_an_error(text in ".{0,80}") {
            let _ = Region::parse(&text);
        }

        #[test]
        fn a_valid_region_reads_back(
            x in -50.0f64..50.0, dx in 0.0f64..20.0,
            z in -60.0f64..-1.0, dz in 0.0f64..0.5,
            p in -80.0f64..0.0, dp in 0.0f64..80.0,
        ) {
            let text = format!("{x},{},{},{z},{p},{}", x + dx, z - dz, p + dp);
            let r = Region::parse(&text).unwrap();
            prop_assert_eq!(r.x, (x, x + dx));
            prop_assert_eq!(r.z, (z - dz, z));
            prop_assert_eq!(r.phi_deg, (p, p + dp));
        }

        #[test]
        fn any_scenario_or_world_text_is_a_value_or_an_error(text in "[\\[\\]a-z_=.0-9 \"\n-]{0,200}") {
            let _ = homing::Scenario::from_toml_str(&text, "p.toml");
            let _ = homing::render::World::from_toml_str(&text, "p.toml", std::path::Path::new("."));
        }
    }
}
