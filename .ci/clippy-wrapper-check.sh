#!/usr/bin/env bash
# Proves that the lint gate of .ci/run holds: a scratch crate with a clippy lint in it must fail to build
# through RUSTC_WORKSPACE_WRAPPER and CLIPPY_ARGS as .ci/run sets them, and the same crate without the
# lint must build. If a clippy release stops reading CLIPPY_ARGS, CI fails here instead of passing
# unlinted code.
set -euo pipefail
: "${RUSTC_WORKSPACE_WRAPPER:?set by .ci/run}" "${CLIPPY_ARGS:?set by .ci/run}"
scratch=$(mktemp -d)
trap 'rm -rf "$scratch"' EXIT
mkdir -p "$scratch/src"
cat >"$scratch/Cargo.toml" <<'TOML'
[package]
name = "clippy-gate"
version = "0.0.0"
edition = "2024"
[workspace]
TOML
build() { CARGO_TARGET_DIR="$scratch/target" cargo build -q --manifest-path "$scratch/Cargo.toml" 2>"$scratch/log"; }
echo 'fn main() { let v = vec![1, 2]; println!("{}", v.len()); }' >"$scratch/src/main.rs"
if build; then
  echo "clippy gate: a crate with clippy::useless_vec built: the lints are not denied" >&2
  exit 1
fi
grep -q 'useless_vec\|useless use of `vec!`' "$scratch/log" || { echo "clippy gate: failed for another reason:" >&2; cat "$scratch/log" >&2; exit 1; }
echo 'fn main() { let v = [1, 2]; println!("{}", v.len()); }' >"$scratch/src/main.rs"
build || { echo "clippy gate: a clean crate did not build:" >&2; cat "$scratch/log" >&2; exit 1; }
echo "clippy gate: lints denied through the workspace wrapper"
