#!/usr/bin/env python3
"""CPU time per pair, ours against OpenCV, on the same pairs back to back (not run by CI).

  tools/time_pairs.py INSPECSUB_BINARY DATA_DIR [GAP]

For each pair of frames GAP apart (default 1) of every run under DATA_DIR/acfr: ours is one
`inspecsub register A B --threads 1` process (its user + system CPU: decoding both images, preparing
them, matching, RANSAC, direct refinement); OpenCV's is decoding both images plus SIFT 8000 on both,
ratio-test matching and USAC_MAGSAC in this process, single-threaded (no ECC). Prints per pair and the
medians.
"""
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import cv2

sys.path.insert(0, str(Path(__file__).parent))
from opencv_pairs import luminance, register  # noqa: E402


def child_cpu():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main():
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    exe, data = sys.argv[1], Path(sys.argv[2])
    gap = int(sys.argv[3]) if len(sys.argv) > 3 else 1
    cv2.setNumThreads(1)
    sift = cv2.SIFT_create(nfeatures=8000)
    ours_t, ocv_t = [], []
    for run in sorted(p for p in (data / "acfr").iterdir() if p.is_dir()):
        frames = sorted(run.glob("*.tif"), key=lambda p: int(p.stem))
        for i in range(len(frames) - gap):
            a, b = frames[i], frames[i + gap]
            c0 = child_cpu()
            subprocess.run([exe, "register", str(a), str(b), "--threads", "1", "--json"],
                           check=True, stdout=subprocess.DEVNULL)
            ours = child_cpu() - c0
            t0 = time.process_time()
            register(luminance(a), luminance(b), sift, ecc=False)
            ocv = time.process_time() - t0
            ours_t.append(ours)
            ocv_t.append(ocv)
            print(f"{run.name} {a.name}->{b.name}: ours {ours:.2f} s, OpenCV {ocv:.2f} s, ratio {ours / ocv:.2f}")
    print(f"median: ours {statistics.median(ours_t):.2f} s, OpenCV {statistics.median(ocv_t):.2f} s, "
          f"median ratio {statistics.median(o / c for o, c in zip(ours_t, ocv_t)):.2f}, "
          f"total ratio {sum(ours_t) / sum(ocv_t):.2f}")


if __name__ == "__main__":
    main()
