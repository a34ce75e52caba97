//! Bench binary (issue 3): time of the homing vision cycle at 640×480 — features of the current
//! image, then `estimate_pair` as the runtime calls it: matching against the cached target
//! features, robust homography with the guided rounds (and the photometric refinement with
//! `HOMING_PHOTOMETRIC=1`, each run then also timing the estimate without it, for the
//! refinement's share of the cycle side by side), and
//! fundamental matrix — on the pairs of `../shared/data/pairs/`, with one thread and with all
//! threads. Matching, homography and fundamental are medians over the pairs with an estimate.
//! Run beside `../shared/bench/opencv_cycle.py --pairs ../shared/data/pairs` for OpenCV's
//! figures. `cargo bench --bench cycle` (HOMING_RUNS sets the repetitions, default 5; the front
//! end's options from `benches/common/params.rs`).

use std::path::PathBuf;
use std::time::Instant;

use homing::vision::{estimate_pair, Detector, FrontEndParams, GrayImage};

#[path = "common/params.rs"]
mod params;
use params::{front_end_params, target_sift};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() {
    let root = PathBuf::from(
        std::env::var("HOMING_PAIRS").unwrap_or_else(|_| "../shared/data/pairs".into()),
    );
    let runs = params::runs(5);
    let mut pairs = Vec::new();
    let Ok(seqs) = std::fs::read_dir(&root) else {
        println!("skipped: {} not found", root.display());
        return;
    };
    let mut seqs: Vec<PathBuf> = seqs
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    seqs.sort();
    for d in seqs {
        let mut gts: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
            .filter(|n| n.starts_with('H') && n.ends_with('p'))
            .collect();
        gts.sort();
        for g in gts {
            let (a, b) = g[1..g.len() - 1].split_once("to").unwrap();
            pairs.push((d.join(format!("img{a}.png")), d.join(format!("img{b}.png"))));
        }
    }
    let params = front_end_params();
    // With the refinement asked for, each run also times the estimate without it, on the same
    // features and in the same process, so that its share of the cycle is measured side by side.
    let plain = FrontEndParams {
        photometric: None,
        ..params
    };
    let compare = params.photometric.is_some();
    for threads in [
        1,
        std::thread::available_parallelism().map_or(1, |n| n.get()),
    ] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let (mut feat, mut mat, mut hom, mut fun, mut cyc) =
            (vec![], vec![], vec![], vec![], vec![]);
        let (mut hom_plain, mut share) = (vec![], vec![]);
        pool.install(|| {
            let det = Detector::new(params.sift);
            let target_det = Detector::new(target_sift(&params));
            for (pa, pb) in &pairs {
                let a = GrayImage::load(pa).unwrap();
                let b = GrayImage::load(pb).unwrap();
                let fa = target_det.detect(&a); // the cached target
                det.detect(&b); // warm the buffer pool
                let (mut tf, mut tm, mut th, mut tff, mut tc) =
                    (vec![], vec![], vec![], vec![], vec![]);
                let (mut thp, mut tcp) = (vec![], vec![]);
                for _ in 0..runs {
                    let t0 = Instant::now();
                    let fb = det.detect(&b);
                    let t1 = Instant::now();
                    let e = estimate_pair(&fa, &fb, &params);
                    let t3 = Instant::now();
                    let ms = |x: Instant, y: Instant| (y - x).as_secs_f64() * 1e3;
                    tf.push(ms(t0, t1));
                    if let Ok(e) = &e {
                        tm.push(e.timing.matching);
                        th.push(e.timing.homography);
                        tff.push(e.timing.fundamental);
                    }
                    tc.push(ms(t0, t3));
                    if compare {
                        let t4 = Instant::now();
                        let e = estimate_pair(&fa, &fb, &plain);
                        tcp.push(ms(t0, t1) + ms(t4, Instant::now()));
                        if let Ok(e) = &e {
                            thp.push(e.timing.homography);
                        }
                    }
                }
                if compare {
                    if !thp.is_empty() {
                        hom_plain.push(median(thp));
                    }
                    share.push(median(tc.clone()) / median(tcp));
                }
                feat.push(median(tf));
                if !th.is_empty() {
                    mat.push(median(tm));
                    hom.push(median(th));
                    fun.push(median(tff));
                }
                cyc.push(median(tc));
            }
        });
        println!(
            "threads {threads}: median over {} pairs (each the median of {runs} runs): features of one image {:.1} ms, matching {:.1} ms, homography {:.2} ms, fundamental {:.2} ms, whole cycle {:.1} ms (max {:.1} ms)",
            pairs.len(),
            median(feat),
            median(mat),
            median(hom),
            median(fun),
            median(cyc.clone()),
            cyc.iter().cloned().fold(0.0, f64::max)
        );
        if compare {
            println!(
                "threads {threads}: without the refinement, in the same runs: homography {:.2} ms; the cycle with it over the cycle without, median over the pairs {:.3} (range {:.3}–{:.3})",
                median(hom_plain),
                median(share.clone()),
                share.iter().cloned().fold(f64::INFINITY, f64::min),
                share.iter().cloned().fold(0.0, f64::max)
            );
        }
    }
}
