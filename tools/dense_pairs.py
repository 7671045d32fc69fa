#!/usr/bin/env python3
"""A third, feature-free estimate of each pair's overlap homography, to judge the other two (not run by CI).

  tools/dense_pairs.py REF.json OUT.json [OURS.jsonl] [--init=KEY,...] [--passes=2]

For every pair of REF.json (the output of opencv_pairs.py), independent of any keypoint detector (ours:
SURF; the reference: SIFT): B is warped into A's frame by the pair's MAGSAC homography (only to bring
the motion within reach of an optical flow; the result does not depend on it beyond the flow's reach),
a dense optical flow (OpenCV DIS, on both images' local contrast at half resolution) is computed both
ways, and every point of a regular grid over the overlap (16 px at full resolution) where the flow is
forward-backward consistent to 1 px and the image has texture to carry it gives one correspondence.
The homography of the overlap is their least-squares fit (cv2.findHomography method 0), refitted
without the points beyond 3 RMS of its residuals until none is dropped: every part of the overlap
counts by its area, not by where a detector found features, which is the definition of "the one
homography that best explains the overlap" on a bottom with relief.

Also prints, per run, the triangle consistency of each estimate: for frames i, i+1, i+2, the RMS over
the overlap between H(i→i+2) and H(i+1→i+2)·H(i→i+1) (metric of compare_pairs.py), with OURS.jsonl
given as a third argument.

The flow starts from each of OpenCV's answers (`homography_magsac`, `homography_overlap`; `--init=KEY,...`)
and runs twice (`--passes=N`), the second time from the first's result; the start that explains the
larger part of the overlap (more points kept) gives the result, and the two results' distance is
`dense_init_spread_px` (on the 65 ACFR pairs: under 0.5 px on 57, under 3.4 px on all but dataset2 5->7,
where the flow from MAGSAC's start locks on to a part of the overlap that the other start's result
explains with more of it: the estimate does not lean on its start).

Writes REF.json's pairs with `homography_dense`, `dense_rms_px`, `dense_points_n` and
`dense_init_spread_px` added.
"""
import json
import sys

import cv2
import numpy as np

sys.path.insert(0, __import__("os").path.dirname(__file__))
from compare_pairs import grid_error, mat  # noqa: E402
from opencv_pairs import luminance  # noqa: E402


def contrast(g):
    """Local contrast: the luminance less its 15 px Gaussian surround, over its local spread."""
    f = g.astype(np.float32)
    m = cv2.GaussianBlur(f, (0, 0), 15)
    d = f - m
    s = np.sqrt(cv2.GaussianBlur(d * d, (0, 0), 15)) + 1.0
    return np.clip(128 + 40 * d / s, 0, 255).astype(np.uint8)


def dense_homography(ga, gb, h0, step=16):
    h, w = ga.shape
    s = np.diag([0.5, 0.5, 1.0])
    hs = s @ h0 @ np.linalg.inv(s)
    a2 = contrast(cv2.resize(ga, (w // 2, h // 2), interpolation=cv2.INTER_AREA))
    b2 = contrast(cv2.resize(gb, (w // 2, h // 2), interpolation=cv2.INTER_AREA))
    size = (a2.shape[1], a2.shape[0])
    bw = cv2.warpPerspective(b2, hs, size, flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
    valid = cv2.warpPerspective(np.full(b2.shape, 255, np.uint8), hs, size,
                                flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP) > 0
    dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM)
    fwd = dis.calc(a2, bw, None)
    bwd = dis.calc(bw, a2, None)
    ys, xs = np.mgrid[step // 4:size[1]:step // 2, step // 4:size[0]:step // 2]
    xs, ys = xs.ravel().astype(np.float32), ys.ravel().astype(np.float32)
    f = fwd[ys.astype(int), xs.astype(int)]
    x2, y2 = xs + f[:, 0], ys + f[:, 1]
    inside = (x2 >= 0) & (y2 >= 0) & (x2 <= size[0] - 1) & (y2 <= size[1] - 1)
    g = cv2.remap(bwd, x2.reshape(1, -1), y2.reshape(1, -1), cv2.INTER_LINEAR).reshape(-1, 2)
    fb = np.hypot(f[:, 0] + g[:, 0], f[:, 1] + g[:, 1])
    # Texture: the structure tensor's smaller eigenvalue above the median of the overlap's (a flow on a
    # flat patch is the densification's interpolation, not a measurement).
    eig = cv2.cornerMinEigenVal(a2, 7)[ys.astype(int), xs.astype(int)]
    ok = inside & valid[ys.astype(int), xs.astype(int)] & (fb < 0.5)
    ok &= eig > np.median(eig[ok]) * 0.5 if ok.any() else ok
    if ok.sum() < 20:
        return None
    pa = np.stack([xs[ok], ys[ok]], 1).astype(np.float64) * 2
    q = np.hstack([np.stack([x2[ok], y2[ok]], 1) * 2, np.ones((ok.sum(), 1))]) @ h0.T
    pb = q[:, :2] / q[:, 2:]
    sel = np.arange(len(pa))
    for _ in range(20):
        hm, _ = cv2.findHomography(pa[sel], pb[sel], 0)
        qq = np.hstack([pa[sel], np.ones((len(sel), 1))]) @ hm.T
        d = np.hypot(*(qq[:, :2] / qq[:, 2:] - pb[sel]).T)
        rms = float(np.sqrt((d * d).mean()))
        if (d <= 3 * rms).all():
            break
        sel = sel[d <= 3 * rms]
    return hm / hm[2, 2], rms, len(sel)


def triangles(pairs, key):
    out = {}
    by = {(p["a"], p["b"]): p for p in pairs}
    for p in pairs:
        if p["gap"] != 2:
            continue
        a, c = p["a"], p["b"]
        mid = next((q["b"] for q in pairs if q["a"] == a and q["gap"] == 1), None)
        if mid is None or (mid, c) not in by:
            continue
        hab, hbc, hac = mat(key(by[(a, mid)])), mat(key(by[(mid, c)])), mat(key(p))
        if hab is None or hbc is None or hac is None:
            continue
        out[(a, c)] = grid_error(hac, hbc @ hab, p.get("width", 1360), p.get("height", 1024), rms=True)
    return out


def main():
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    inits = next((a.split("=")[1].split(",") for a in sys.argv if a.startswith("--init=")),
                 ["homography_magsac", "homography_overlap"])
    passes = int(next((a.split("=")[1] for a in sys.argv if a.startswith("--passes=")), "2"))
    sys.argv = [a for a in sys.argv if not a.startswith("--")]
    cv2.setNumThreads(1)
    pairs = json.load(open(sys.argv[1]))["pairs"]
    cache = {}
    for p in pairs:
        for k in ("a", "b"):
            if p[k] not in cache:
                cache[p[k]] = luminance(p[k])
        # From each of OpenCV's two answers (MAGSAC's one surface, the balanced overlap fit), twice: the
        # second flow starts from the first pass' homography, so that the result no longer leans on the
        # starting surface. Kept: the one that explains the larger part of the overlap (more points within
        # 3 RMS); the two's distance is the reference's own uncertainty on that pair.
        results = []
        for init in inits:
            h0 = mat(p.get(init))
            r = None
            for _ in range(passes if h0 is not None else 0):
                r = dense_homography(cache[p["a"]], cache[p["b"]], h0) or r
                if r is None:
                    break
                h0 = r[0]
            if r is not None:
                results.append(r)
        if not results:
            continue
        r = max(results, key=lambda t: t[2])
        if len(results) > 1:
            p["dense_init_spread_px"] = grid_error(results[0][0], results[1][0], p.get("width", 1360),
                                                   p.get("height", 1024), rms=True)
        p["homography_dense"], p["dense_rms_px"], p["dense_points_n"] = r[0].ravel().tolist(), r[1], r[2]
        print(f"{p['run']} {p['a'].split('/')[-1]}->{p['b'].split('/')[-1]}: dense {r[2]} points, "
              f"{r[1]:.2f} px RMS", file=sys.stderr)
    json.dump({"pairs": pairs}, open(sys.argv[2], "w"), indent=1)
    ours = {}
    if len(sys.argv) > 3:
        for line in open(sys.argv[3]):
            o = json.loads(line)
            ours[(o["a"], o["b"])] = o["homography"]
    keys = {"sift_overlap": lambda p: p.get("homography_overlap"), "magsac_ecc": lambda p: p.get("homography"),
            "dense": lambda p: p.get("homography_dense")}
    if ours:
        keys["ours"] = lambda p: ours.get((p["a"], p["b"]))
    tri = {k: triangles(pairs, f) for k, f in keys.items()}
    print("triangle i->i+1->i+2 against i->i+2, px RMS over the overlap:")
    print(f"{'pair':24} " + " ".join(f"{k:>13}" for k in keys))
    for p in pairs:
        if p["gap"] == 2:
            key = (p["a"], p["b"])
            print(f"{p['run'] + ' ' + p['a'].split('/')[-1] + '->' + p['b'].split('/')[-1]:24} "
                  + " ".join(f"{tri[k].get(key, float('nan')):13.2f}" for k in keys))
    print(f"{'median':24} " + " ".join(f"{np.median(list(tri[k].values())):13.2f}" for k in keys))
    print("pairwise, px RMS over the overlap (32 x 24 grid, compare_pairs.py's metric):")
    names = list(keys)
    for i, ki in enumerate(names):
        for kj in names[i + 1:]:
            for gap in (1, 2):
                e = [grid_error(mat(keys[ki](p)), mat(keys[kj](p)), rms=True) for p in pairs
                     if p["gap"] == gap and keys[ki](p) is not None and keys[kj](p) is not None]
                e = np.array(e)
                print(f"{ki:>13} vs {kj:<13} gap {gap}: median {np.median(e):6.2f}, within 8 px "
                      f"{(e <= 8).sum()}/{len(e)}")


if __name__ == "__main__":
    main()
