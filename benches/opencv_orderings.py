#!/usr/bin/env python3
"""OpenCV's homography on the generalisation set (issue 14) as a distribution, not one draw.

OpenCV's robust estimators seed their sampler with a fixed seed, so the order of the matches is
the draw: for each pair written by `HOMING_GEN_DIR=DIR cargo bench --bench generalisation`, this
detects SIFT on both images, matches them (brute force, k = 2, Lowe's ratio 0.8), and runs
findHomography with RANSAC, USAC_MAGSAC and USAC_ACCURATE (3 px) on 50 orderings of the same
matches; it reports the median corner error of each against the pair's true H.

Setup (once): python3 -m venv /tmp/cvenv && /tmp/cvenv/bin/pip install opencv-python-headless numpy
Run:          /tmp/cvenv/bin/python benches/opencv_orderings.py DIR [--orderings 50] > opencv.json
Then:         HOMING_OPENCV=opencv.json cargo bench --bench generalisation
"""
import argparse, glob, json, os, statistics, sys
import numpy as np
import cv2

METHODS = {"ransac": cv2.RANSAC, "magsac": cv2.USAC_MAGSAC, "accurate": cv2.USAC_ACCURATE}


def corner_error(h_est, h_true, w, h):
    c = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64).reshape(-1, 1, 2)
    pe = cv2.perspectiveTransform(c, h_est).reshape(-1, 2)
    pt = cv2.perspectiveTransform(c, h_true).reshape(-1, 2)
    return float(np.mean(np.linalg.norm(pe - pt, axis=1)))


def pair(prefix, orderings, sift, matcher):
    a = cv2.imread(prefix + "-a.png", cv2.IMREAD_GRAYSCALE)
    b = cv2.imread(prefix + "-b.png", cv2.IMREAD_GRAYSCALE)
    h_true = np.loadtxt(prefix + "-H.txt")
    ka, da = sift.detectAndCompute(a, None)
    kb, db = sift.detectAndCompute(b, None)
    out = {"matches": 0}
    if da is None or db is None or len(ka) < 4 or len(kb) < 4:
        return {**out, **{m: None for m in METHODS}}
    good = [m for m, n in (p for p in matcher.knnMatch(da, db, k=2) if len(p) == 2)
            if m.distance < 0.8 * n.distance]
    out["matches"] = len(good)
    if len(good) < 4:
        return {**out, **{m: None for m in METHODS}}
    src = np.float32([ka[m.queryIdx].pt for m in good])
    dst = np.float32([kb[m.trainIdx].pt for m in good])
    rng = np.random.default_rng(1)
    perms = [rng.permutation(len(good)) for _ in range(orderings)]
    for name, method in METHODS.items():
        errs = []
        for p in perms:
            h, _ = cv2.findHomography(src[p], dst[p], method, 3.0)
            errs.append(corner_error(h, h_true, a.shape[1], a.shape[0]) if h is not None else float("inf"))
        med = statistics.median(errs)
        out[name] = med if np.isfinite(med) else None
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir")
    ap.add_argument("--orderings", type=int, default=50)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    sift = cv2.SIFT_create()
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    pairs = {}
    files = sorted(glob.glob(os.path.join(args.dir, "*-H.txt")))
    for i, f in enumerate(files):
        prefix = f[: -len("-H.txt")]
        pairs[os.path.basename(prefix)] = pair(prefix, args.orderings, sift, matcher)
        print(f"{i + 1}/{len(files)} {os.path.basename(prefix)}", file=sys.stderr)
    print(json.dumps({"opencv": cv2.__version__, "orderings": args.orderings, "pairs": pairs}, indent=1))


if __name__ == "__main__":
    main()
