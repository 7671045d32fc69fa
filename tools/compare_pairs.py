#!/usr/bin/env python3
"""Compares `inspecsub register --pairs PAIRS.csv --json` with the OpenCV reference of opencv_pairs.py.

  tools/compare_pairs.py csv  REF.json PAIRS.csv          write the pairs of REF.json as a CSV for inspecsub
  tools/compare_pairs.py cmp  REF.json OURS.jsonl [TOL]   per-pair table and per-run summary

The error of a homography against a reference is measured on the points of a 32 x 24 grid over A that
the reference maps inside B (the overlap): the RMS and the largest distance, in B's pixels, between
where the two put them. A pair agrees when that RMS is at most TOL (8 px). On real relief the
reference is itself uncertain at the overlap's rim (OpenCV's own MAGSAC, RANSAC and USAC_ACCURATE
answers differ there by tens of pixels on some pairs), so the table also gives the median transfer
error of each homography on the reference's own verified SIFT correspondences (`pt_ours`, `pt_ref`):
evidence independent of our features.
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
    tol = float(sys.argv[4]) if len(sys.argv) > 4 else 8.0
    ours = {}
    for line in open(sys.argv[3]):
        o = json.loads(line)
        ours[(o["a"], o["b"])] = o
    runs = {}
    print(f"{'pair':24} {'gap':>3} {'ours':>5} {'ocv':>5} {'reg':>4} {'rms_ocv':>8} {'max_ocv':>8} "
          f"{'pt_ours':>8} {'pt_ref':>7} {'rms_geo':>8} {'ocv_geo':>8}  note")
    for p in ref:
        o = ours.get((p["a"], p["b"]))
        ho, hr, hg = mat(o and o["homography"]), mat(p["homography"]), mat(p.get("homography_georef"))
        nan = float("nan")
        wh = (p.get("width", W), p.get("height", H))
        e_ocv = grid_error(ho, hr, *wh, rms=True) if ho is not None and hr is not None else nan
        m_ocv = grid_error(ho, hr, *wh) if ho is not None and hr is not None else nan
        e_geo = grid_error(ho, hg, *wh, rms=True) if ho is not None and hg is not None else nan
        r_geo = grid_error(hr, hg, *wh, rms=True) if hr is not None and hg is not None else nan
        pt_o, pt_r = point_error(ho, p.get("inlier_points")), point_error(hr, p.get("inlier_points"))
        ok = ho is not None and e_ocv <= tol
        name = f"{p['run']} {p['a'].split('/')[-1]}->{p['b'].split('/')[-1]}"
        note = (o or {}).get("error", "") or ""
        print(f"{name:24} {p['gap']:>3} {(o or {}).get('inliers', 0):>5} {p['inliers']:>5} "
              f"{'yes' if ok else 'NO':>4} {e_ocv:8.2f} {m_ocv:8.2f} {pt_o:8.2f} {pt_r:7.2f} {e_geo:8.2f} "
              f"{r_geo:8.2f}  {note}")
        runs.setdefault((p["run"], p["gap"]), []).append(
            (ok, (o or {}).get("inliers", 0), p["inliers"], e_ocv, e_geo, r_geo, m_ocv, pt_o, pt_r))
    print()
    print(f"{'run':12} {'gap':>3} {'registered':>10} {'inl ours':>8} {'inl ocv':>8} {'ratio':>6} "
          f"{'rms_ocv med/max':>16} {'max_ocv med':>11} {'pt ours/ref':>11} {'rms_geo med/max':>16} "
          f"{'ocv_geo med/max':>16}")
    tot = {1: [0, 0], 2: [0, 0]}
    ratios = []
    for (run, gap), rows in sorted(runs.items()):
        n_ok = sum(r[0] for r in rows)
        tot.setdefault(gap, [0, 0])
        tot[gap][0] += n_ok
        tot[gap][1] += len(rows)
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
            print(f"gap {gap}: {k}/{n} registered within {tol} px of OpenCV ({100 * k / n:.0f} %)")
    if ratios:
        print(f"median inlier ratio ours/OpenCV: {statistics.median(ratios):.2f}")


if __name__ == "__main__":
    main()
