#!/usr/bin/env python3
"""Independent reference registration for the real-photograph study of issue 23 (not run by CI).

For every run folder under DATA/acfr (or the folders given), and every pair of frames 1 and 2 apart,
registers A -> B with OpenCV: SIFT (8000 features) on the luminance, Lowe's ratio test (0.75),
USAC_MAGSAC homography, then an ECC (MOTION_HOMOGRAPHY) refinement at half resolution when it
converges (`homography`).

The study's frozen reference is now tools/dense_pairs.py's `homography_dense` (a dense optical flow's fit
over the overlap, started from this tool's answers; more self-consistent around triangles of frames and
free of any keypoint detector). This tool's own `homography_overlap` is built so that it is defined on a
bottom with relief,
where no single homography maps every point of the overlap and "the" homography of the pair is not
defined (OpenCV's own MAGSAC, RANSAC and USAC_ACCURATE answers differ by tens of pixels there, each
fitting another part of the relief). It is the homography that best explains the whole overlap:
  1. the ratio-tested SIFT matches verified by a fundamental matrix (USAC_MAGSAC, 1 px): the epipolar
     constraint holds for every point of a rigid scene whatever its relief, so it removes false matches
     without preferring any surface; and within 4 % of the image diagonal (68 px here) of where the
     MAGSAC homography puts them: no relief in these runs moves a point further off that surface (the
     largest residual kept is printed), while on a thin overlap the epipolar lines run along the strip
     and let false matches through that a least-squares fit would follow; duplicates (SIFT's second
     orientation at one place) counted once;
  2. balanced over the overlap: at most 8 correspondences (evenly chosen) in each cell of a 16 x 12 grid
     over A, so that each part of the overlap counts by its area, not by how much texture it has;
  3. the least-squares homography of those (cv2.findHomography, method 0: DLT, then Levenberg-Marquardt on
     the transfer error), refitted without the correspondences beyond 3 RMS of its residuals until none
     is dropped (removes the false matches the epipolar test lets through along epipolar lines; a
     relief's parallax, spread over the whole residual distribution, stays).
Its residual RMS (`overlap_rms_px`) is the relief's parallax that no homography removes.

Writes one JSON document: per pair both homographies (A pixels -> B pixels, row-major), the
inlier count, the CPU seconds of SIFT+matching+MAGSAC for that pair (each image's SIFT counted in the
pair, as our `inspecsub register A B` also prepares both images), up to 400 of its inlier
correspondences (x_a, y_a, x_b, y_b), and the georeference's prediction
(the frames' GeoTIFF ModelTransformation tags composed into a pixel -> pixel similarity).

Usage: tools/opencv_pairs.py DATA_DIR OUT.json [--gaps 1,2] [--no-ecc]
"""
import json
import struct
import sys
import time
from pathlib import Path

import cv2
import numpy as np


def tiff_tags(path):
    """The first IFD's numeric tags of a TIFF (only what the georeference needs)."""
    b = Path(path).read_bytes()
    e = "<" if b[:2] == b"II" else ">"
    off = struct.unpack(e + "I", b[4:8])[0]
    n = struct.unpack(e + "H", b[off:off + 2])[0]
    size = {3: 2, 4: 4, 11: 4, 12: 8}
    fmt = {3: "H", 4: "I", 11: "f", 12: "d"}
    out = {}
    for k in range(n):
        p = off + 2 + 12 * k
        tag, typ, cnt = struct.unpack(e + "HHI", b[p:p + 8])
        if typ not in fmt:
            continue
        sz = size[typ] * cnt
        dp = p + 8 if sz <= 4 else struct.unpack(e + "I", b[p + 8:p + 12])[0]
        out[tag] = struct.unpack(e + fmt[typ] * cnt, b[dp:dp + sz])
    return out


def georef(path):
    """3x3 pixel -> map affine from ModelTransformationTag (34264) or tiepoint+scale (33922/33550)."""
    if Path(path).suffix.lower() not in (".tif", ".tiff"):
        return None
    t = tiff_tags(path)
    if 34264 in t:
        m = np.array(t[34264]).reshape(4, 4)
        return np.array([[m[0, 0], m[0, 1], m[0, 3]], [m[1, 0], m[1, 1], m[1, 3]], [0, 0, 1.0]])
    if 33922 in t and 33550 in t:
        tp, sc = t[33922], t[33550]
        return np.array([[sc[0], 0, tp[3] - tp[0] * sc[0]], [0, -sc[1], tp[4] + tp[1] * sc[1]], [0, 0, 1.0]])
    return None


def luminance(path):
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise SystemExit(f"{path}: cannot read")
    if img.ndim == 3:
        img = cv2.cvtColor(img[:, :, :3], cv2.COLOR_BGR2GRAY)
    return img


def register(ga, gb, sift, ecc):
    t0 = time.process_time()
    ka, da = sift.detectAndCompute(ga, None)
    kb, db = sift.detectAndCompute(gb, None)
    res = {"features_a": len(ka), "features_b": len(kb), "homography": None, "inliers": 0}
    if da is None or db is None or len(ka) < 4 or len(kb) < 4:
        res["cpu_s"] = time.process_time() - t0
        return res
    knn = cv2.BFMatcher(cv2.NORM_L2).knnMatch(da, db, k=2)
    good = [m for m, n in (p for p in knn if len(p) == 2) if m.distance < 0.75 * n.distance]
    res["matches"] = len(good)
    if len(good) < 4:
        res["cpu_s"] = time.process_time() - t0
        return res
    pa = np.float32([ka[m.queryIdx].pt for m in good])
    pb = np.float32([kb[m.trainIdx].pt for m in good])
    h, mask = cv2.findHomography(pa, pb, cv2.USAC_MAGSAC, 3.0, maxIters=10000, confidence=0.999)
    res["cpu_s"] = time.process_time() - t0
    if h is None:
        return res
    res["inliers"] = int(mask.sum())
    # The verified correspondences themselves, evenly thinned: an independent set of points on which
    # any homography's transfer error can be measured where the pair has evidence.
    keep = np.flatnonzero(mask.ravel())
    keep = keep[:: max(1, len(keep) // 400)]
    res["inlier_points"] = np.hstack([pa[keep], pb[keep]]).round(2).tolist()
    res["homography_magsac"] = (h / h[2, 2]).ravel().tolist()
    if ecc:
        s = np.diag([0.5, 0.5, 1.0])
        w = (s @ h @ np.linalg.inv(s)).astype(np.float32)
        a2 = cv2.resize(ga, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA).astype(np.float32)
        b2 = cv2.resize(gb, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA).astype(np.float32)
        try:
            # ECC warps B's template coordinates into A: findTransformECC(template=A, input=B) finds W
            # with A(x) ~ B(W x), i.e. W is A -> B.
            _, w = cv2.findTransformECC(a2, b2, w, cv2.MOTION_HOMOGRAPHY,
                                        (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-5), None, 5)
            he = np.linalg.inv(s) @ w.astype(np.float64) @ s
            # Accept the refinement only when it stays near MAGSAC's answer (ECC can run off on relief).
            corners = np.array([[0, 0, 1], [ga.shape[1], 0, 1], [0, ga.shape[0], 1], [ga.shape[1], ga.shape[0], 1.0]]).T
            pm, pe = h @ corners, he @ corners
            d = np.abs(pm[:2] / pm[2] - pe[:2] / pe[2]).max()
            if d < 10:
                h = he
                res["ecc"] = True
        except cv2.error:
            res["ecc"] = False
    res["homography"] = (h / h[2, 2]).ravel().tolist()
    res.update(overlap_reference(pa, pb, res_h(res), ga.shape[1], ga.shape[0]))
    return res


def res_h(res):
    return np.array(res["homography_magsac"]).reshape(3, 3)


def transfer(hm, a):
    q = np.hstack([a, np.ones((len(a), 1))]) @ hm.T
    return q[:, :2] / q[:, 2:]


def overlap_reference(pa, pb, h_magsac, w, h, nx=16, ny=12, per_cell=8, parallax_fraction=0.04):
    """The least-squares homography of the epipolar-verified matches balanced over A (module doc)."""
    f, fm = cv2.findFundamentalMat(pa, pb, cv2.USAC_MAGSAC, 1.0, 0.999, 10000)
    if f is None:
        return {}
    pa, pb = pa.astype(np.float64), pb.astype(np.float64)
    near = np.hypot(*(transfer(h_magsac, pa) - pb).T) < parallax_fraction * np.hypot(w, h)
    ok = (fm.ravel() > 0) & near
    _, first = np.unique(np.hstack([pa, pb]).round(1), axis=0, return_index=True)
    ok[np.setdiff1d(np.arange(len(pa)), first)] = False
    va, vb = pa[ok], pb[ok]
    cell = np.minimum(ny - 1, (va[:, 1] / h * ny).astype(int)) * nx + np.minimum(nx - 1, (va[:, 0] / w * nx).astype(int))
    keep = []
    for c in np.unique(cell):
        idx = np.flatnonzero(cell == c)
        keep += idx[np.linspace(0, len(idx) - 1, min(per_cell, len(idx))).round().astype(int)].tolist()
    sel = np.unique(keep)
    hm = None
    for _ in range(20):
        if len(sel) < 8:
            return {}
        hm, _ = cv2.findHomography(va[sel], vb[sel], 0)
        if hm is None:
            return {}
        d = np.hypot(*(transfer(hm, va[sel]) - vb[sel]).T)
        rms = float(np.sqrt((d * d).mean()))
        if (d <= 3 * rms).all():
            break
        sel = sel[d <= 3 * rms]
    return {"homography_overlap": (hm / hm[2, 2]).ravel().tolist(), "overlap_rms_px": rms,
            "overlap_points_n": int(len(sel)), "overlap_max_px": float(d.max()), "epipolar_inliers": int(len(va)),
            "overlap_points": np.hstack([va[sel], vb[sel]]).round(2).tolist()}


def main():
    args = [a for a in sys.argv[1:] if not a.startswith("--")]
    if len(args) < 2:
        raise SystemExit(__doc__)
    gaps = [1, 2]
    for a in sys.argv[1:]:
        if a.startswith("--gaps="):
            gaps = [int(g) for g in a.split("=")[1].split(",")]
    ecc = "--no-ecc" not in sys.argv
    data, out = Path(args[0]), Path(args[1])
    runs = sorted(p for p in (data / "acfr").iterdir() if p.is_dir()) if (data / "acfr").is_dir() else [data]
    cv2.setNumThreads(1)
    sift = cv2.SIFT_create(nfeatures=8000)
    pairs = []
    for run in runs:
        frames = sorted([*run.glob("*.tif"), *run.glob("*.png")], key=lambda p: (len(p.stem), p.stem))
        grey = [luminance(f) for f in frames]
        geo = [georef(f) for f in frames]
        for g in gaps:
            for i in range(len(frames) - g):
                j = i + g
                r = register(grey[i], grey[j], sift, ecc)
                r.update({"run": run.name, "a": str(frames[i]), "b": str(frames[j]), "gap": g,
                          "width": grey[i].shape[1], "height": grey[i].shape[0]})
                if geo[i] is not None and geo[j] is not None:
                    hg = np.linalg.inv(geo[j]) @ geo[i]
                    r["homography_georef"] = (hg / hg[2, 2]).ravel().tolist()
                pairs.append(r)
                print(f"{run.name} {frames[i].name}->{frames[j].name}: {r['inliers']} inliers, "
                      f"{r['cpu_s']:.2f} s", file=sys.stderr)
    out.write_text(json.dumps({"pairs": pairs}, indent=1))


if __name__ == "__main__":
    main()
