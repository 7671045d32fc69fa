#!/usr/bin/env python3
"""Compares `inspecsub register --pairs PAIRS.csv --json` with the OpenCV reference of opencv_pairs.py.

  tools/compare_pairs.py csv  REF.json PAIRS.csv          write the pairs of REF.json as a CSV for inspecsub
  tools/compare_pairs.py cmp  REF.json OURS.jsonl [TOL]   per-pair table and per-run summary
  tools/compare_pairs.py freeze REF.json OUT.csv         the reference homographies as the CSV that
                                                         crates/mosaic/tests/mosaic_tests/real_pairs.rs
                                                         reads

The reference is `homography_dense` of dense_pairs.py when REF.json has it (the least-squares homography
of a forward-backward-checked dense optical flow over the whole overlap: no keypoint detector, every
part of the overlap weighed by its area; the most self-consistent of the estimates around triangles of
frames, see dense_pairs.py), else `homography_overlap` of opencv_pairs.py (least squares on OpenCV's
epipolar-verified SIFT matches balanced over the overlap), else its MAGSAC + ECC `homography`. On a
bottom with relief no single homography maps every point of the overlap, and the one that best explains
the overlap is the reference (see opencv_pairs.py for why the one-surface MAGSAC answer is not defined
there).

The metric: the points of a 32 x 24 grid over A that the reference maps inside B (the overlap); the RMS
(`rms_ref`) and the largest (`max_ref`) distance, in B's pixels, between where our homography and the
reference put them. A pair agrees when it registered and that RMS is at most TOL (8 px). The same
metric for OpenCV's own MAGSAC + ECC answer against the reference is `ocv_ref`: how far a careful
one-surface fit lands from it. Also given: the RMS transfer error of ours and of the reference on the
reference's balanced, verified correspondences (`ovl_ours`, `ovl_ref`; the reference minimises it, its
value is the relief's parallax), and the median transfer error of ours and MAGSAC's on MAGSAC's own
inliers (`pt_ours`, `pt_ocv`).
"""
import json
import statistics
import sys

import numpy as np

W, H = 1360, 1024


def grid_error(h, ref, w=W, hh=H, rms=False):
    xs, ys = np.meshgrid(np.linspace(0, w - 1, 32), np.linspace(0, hh - 1, 24))
    p = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)])
    q = ref @ p
    q = q[:2] / q[2]
    inside = (q[0] >= 0) & (q[0] <= w - 1) & (q[1] >= 0) & (q[1] <= hh - 1)
    if not inside.any():
        return float("nan")
    r = h @ p
    r = r[:2] / r[2]
    d = np.hypot(*(r - q)[:, inside])
    return float(np.sqrt((d * d).mean())) if rms else float(d.max())


def point_error(h, pts):
    """Median distance in B between h(a) and b over the reference's verified correspondences."""
    if h is None or not pts:
        return float("nan")
    p = np.array(pts, dtype=float)
    a = np.vstack([p[:, :2].T, np.ones(len(p))])
    q = h @ a
    return float(np.median(np.hypot(*(q[:2] / q[2] - p[:, 2:].T))))


def rms_error(h, pts):
    """RMS distance in B between h(a) and b over correspondences (x_a, y_a, x_b, y_b)."""
    if h is None or not pts:
        return float("nan")
    p = np.array(pts, dtype=float)
    q = h @ np.vstack([p[:, :2].T, np.ones(len(p))])
    d = np.hypot(*(q[:2] / q[2] - p[:, 2:].T))
    return float(np.sqrt((d * d).mean()))


def mat(v):
    return None if v is None else np.array(v, dtype=float).reshape(3, 3)


def main():
    mode = sys.argv[1]
    ref = json.load(open(sys.argv[2]))["pairs"]
    if mode == "csv":
        with open(sys.argv[3], "w") as f:
            f.write("a,b\n")
            for p in ref:
                f.write(f"{p['a']},{p['b']}\n")
        return
    if mode == "freeze":
        with open(sys.argv[3], "w") as f:
            f.write("# The study's reference (tools/dense_pairs.py, homography_dense: least squares on a\n"
                    "# forward-backward-checked dense optical flow over the whole overlap, started from OpenCV's\n"
                    "# SIFT answers of tools/opencv_pairs.py), frozen for the test. Made by\n"
                    "# tools/opencv_pairs.py DATA ref.json && tools/dense_pairs.py ref.json dense.json &&\n"
                    "# tools/compare_pairs.py freeze dense.json THIS.csv\n"
                    f"# (OpenCV {__import__('cv2').__version__}). h00..h22: A pixels -> B pixels, row-major; "
                    "overlap_rms_px: its residual RMS (the relief's parallax).\n")
            f.write("run,a,b,gap," + ",".join(f"h{i}{j}" for i in range(3) for j in range(3)) + ",overlap_rms_px\n")
            for p in ref:
                h = p.get("homography_dense")
                if h is None:
                    continue
                f.write(f"{p['run']},{p['a'].split('/')[-1]},{p['b'].split('/')[-1]},{p['gap']},"
                        + ",".join(repr(v) for v in h) + f",{p['dense_rms_px']:.3f}\n")
        return
    tol = float(sys.argv[4]) if len(sys.argv) > 4 else 8.0
    ours = {}
    for line in open(sys.argv[3]):
        o = json.loads(line)
        ours[(o["a"], o["b"])] = o
    runs = {}
    print(f"{'pair':24} {'gap':>3} {'ours':>5} {'ocv':>5} {'reg':>4} {'rms_ref':>8} {'max_ref':>8} "
          f"{'ocv_ref':>8} {'ovl_ours':>8} {'ovl_ref':>7} {'pt_ours':>8} {'pt_ocv':>7} {'rms_geo':>8}  note")
    for p in ref:
        o = ours.get((p["a"], p["b"]))
        ho, hg = mat(o and o["homography"]), mat(p.get("homography_georef"))
        hc = mat(p["homography"])
        hr = mat(p.get("homography_dense", p.get("homography_overlap", p["homography"])))
        nan = float("nan")
        wh = (p.get("width", W), p.get("height", H))
        e_ocv = grid_error(ho, hr, *wh, rms=True) if ho is not None and hr is not None else nan
        m_ocv = grid_error(ho, hr, *wh) if ho is not None and hr is not None else nan
        e_geo = grid_error(ho, hg, *wh, rms=True) if ho is not None and hg is not None else nan
        r_geo = grid_error(hr, hg, *wh, rms=True) if hr is not None and hg is not None else nan
        c_ref = grid_error(hc, hr, *wh, rms=True) if hc is not None and hr is not None else nan
        pt_o, pt_r = point_error(ho, p.get("inlier_points")), point_error(hc, p.get("inlier_points"))
        ov_o, ov_r = rms_error(ho, p.get("overlap_points")), rms_error(hr, p.get("overlap_points"))
        ok = ho is not None and e_ocv <= tol
        name = f"{p['run']} {p['a'].split('/')[-1]}->{p['b'].split('/')[-1]}"
        note = (o or {}).get("error", "") or ""
        print(f"{name:24} {p['gap']:>3} {(o or {}).get('inliers', 0):>5} {p['inliers']:>5} "
              f"{'yes' if ok else 'NO':>4} {e_ocv:8.2f} {m_ocv:8.2f} {c_ref:8.2f} {ov_o:8.2f} {ov_r:7.2f} "
              f"{pt_o:8.2f} {pt_r:7.2f} {e_geo:8.2f}  {note}")
        runs.setdefault((p["run"], p["gap"]), []).append(
            (ok, (o or {}).get("inliers", 0), p["inliers"], e_ocv, e_geo, r_geo, m_ocv, pt_o, pt_r,
             c_ref <= tol))
    print()
    print(f"{'run':12} {'gap':>3} {'registered':>10} {'inl ours':>8} {'inl ocv':>8} {'ratio':>6} "
          f"{'rms_ref med/max':>16} {'max_ref med':>11} {'pt ours/ocv':>11} {'rms_geo med/max':>16} "
          f"{'ref_geo med/max':>16}")
    tot = {1: [0, 0], 2: [0, 0]}
    ocv_ok = {}
    ratios = []
    for (run, gap), rows in sorted(runs.items()):
        n_ok = sum(r[0] for r in rows)
        tot.setdefault(gap, [0, 0])
        tot[gap][0] += n_ok
        tot[gap][1] += len(rows)
        ocv_ok[gap] = ocv_ok.get(gap, 0) + sum(r[9] for r in rows)
        eo = [r[3] for r in rows if r[3] == r[3]]
        eg = [r[4] for r in rows if r[4] == r[4]]
        rg = [r[5] for r in rows if r[5] == r[5]]
        rat = [r[1] / r[2] for r in rows if r[2] > 0]
        mo = [r[6] for r in rows if r[6] == r[6]]
        po = [r[7] for r in rows if r[7] == r[7]]
        pr = [r[8] for r in rows if r[8] == r[8]]
        ratios += rat
        f = lambda v: f"{statistics.median(v):7.2f}/{max(v):7.2f}" if v else f"{'-':>16}"
        print(f"{run:12} {gap:>3} {n_ok:>4}/{len(rows):<5} {statistics.median([r[1] for r in rows]):8.0f} "
              f"{statistics.median([r[2] for r in rows]):8.0f} {statistics.median(rat):6.2f} "
              f"{f(eo):>16} {statistics.median(mo) if mo else float('nan'):11.2f} "
              f"{statistics.median(po) if po else float('nan'):5.2f}/{statistics.median(pr) if pr else float('nan'):5.2f} "
              f"{f(eg):>16} {f(rg):>16}")
    for gap, (k, n) in sorted(tot.items()):
        if n:
            print(f"gap {gap}: {k}/{n} registered within {tol} px of the reference ({100 * k / n:.0f} %); "
                  f"OpenCV's MAGSAC + ECC within {tol} px of it: {ocv_ok[gap]}/{n}")
    if ratios:
        print(f"median inlier ratio ours/OpenCV: {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()
