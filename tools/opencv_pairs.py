#!/usr/bin/env python3
"""Independent reference registration for the real-photograph study of issue 23 (not run by CI).

For every run folder under DATA/acfr (or the folders given), and every pair of frames 1 and 2 apart,
registers A -> B with OpenCV: SIFT (8000 features) on the luminance, Lowe's ratio test (0.75),
USAC_MAGSAC homography, then an ECC (MOTION_HOMOGRAPHY) refinement at half resolution when it
converges. Writes one JSON document: per pair the homography (A pixels -> B pixels, row-major), the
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
    return res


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
