#!/usr/bin/env bash
# Browser test of the dive report: a small simulated dive goes through the whole chain, then headless
# Chromium opens report.html; the test fails on a console error, a script error or an image that did not
# decode. A screenshot is kept in ci-artifacts/ (not committed).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=${INSPECSUB_BIN:-${CARGO_TARGET_DIR:-target}/debug/inspecsub}
art=ci-artifacts
dive=$art/browser-dive
rm -rf "$dive" && mkdir -p "$art"
"$bin" simulate --preset test --out "$dive" --quiet
"$bin" navigate "$dive" --smooth
"$bin" mosaic "$dive" --resolution 0.002  # fine enough for the 1–3 cm shells
"$bin" targets "$dive"
"$bin" report "$dive"
chrome=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$chrome" ]; then
  if [ "${CI:-}" = "true" ]; then echo "browser test: chromium missing" >&2; exit 1; fi
  echo "browser test: chromium not installed, skipped (CI installs it)"; exit 0
fi
url="file://$PWD/$dive/report.html"
flags=(--headless --no-sandbox --disable-gpu --disable-quic --no-first-run --disable-background-networking
       --disable-component-update --disable-sync --user-data-dir="$(mktemp -d)" --virtual-time-budget=10000)
"$chrome" "${flags[@]}" --enable-logging=stderr --v=0 --dump-dom "$url" >"$art/report-dom.html" 2>"$art/chromium.log" || true
"$chrome" "${flags[@]}" --window-size=1100,2400 --screenshot="$PWD/$art/report.png" "$url" >/dev/null 2>&1 || true
fail=0
grep -q 'data-images="ok"' "$art/report-dom.html" || { echo "browser test: an image did not load (or the page script did not run)"; fail=1; }
grep -q 'data-errors="0"' "$art/report-dom.html" || { echo "browser test: the page reported a console/script error"; fail=1; }
if grep -E 'CONSOLE.*(Uncaught|Error)' "$art/chromium.log"; then echo "browser test: console error"; fail=1; fi
plots=$(grep -o 'data-plots="[0-9]*"' "$art/report-dom.html" | grep -o '[0-9]*' || echo 0)
[ "${plots:-0}" -ge 5 ] || { echo "browser test: expected at least 5 plots, found ${plots:-0}"; fail=1; }
[ -s "$art/report.png" ] || { echo "browser test: no screenshot"; fail=1; }
# The report's quality table shows the mosaic's own figures: the tie points' RMS of mosaic.json, as rendered.
python3 - "$dive/mosaic.json" "$art/report-dom.html" <<'PY' || fail=1
import json, sys
bundle = json.load(open(sys.argv[1]))["registration"]["stats"]["bundle"]
dom = open(sys.argv[2]).read()
want = f"{bundle['rms_px']:.2f} px RMS"
if "Mosaic quality" not in dom or want not in dom:
    sys.exit(f"browser test: the quality table does not show the tie points' {want} of mosaic.json")
PY
[ $fail -eq 0 ] && echo "browser test: report.html opened with no console error, every image decoded, $plots plots; screenshot $art/report.png"
exit $fail
