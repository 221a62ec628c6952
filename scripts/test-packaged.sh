#!/usr/bin/env bash
# The crates as they would be published: package every crate of the workspace, unpack each
# .crate, and run its tests from the unpacked package alone, its gbac dependencies taken
# from their own unpacked packages (not from the workspace). A test that reads a file outside
# its package, or a file the package leaves out, fails here.
#
#   scripts/test-packaged.sh                      # every crate
#   scripts/test-packaged.sh gbac-spaces gbac-glimpse
#
# Builds share CARGO_TARGET_DIR (default ~/.cache/gbac/target-packaged): the first run
# builds burn once more, later runs reuse it.
set -euo pipefail
cd "$(dirname "$0")/.."

crates=("$@")
if [ ${#crates[@]} -eq 0 ]; then
  crates=(gbac-spaces gbac-glimpse gbac-envs gbac-networks gbac-ppo gbac-gym gbac)
fi
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/gbac/target-packaged}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

cargo package --workspace --no-verify --allow-dirty --quiet
all=(gbac-spaces gbac-glimpse gbac-envs gbac-networks gbac-ppo gbac-gym gbac)
for c in "${all[@]}"; do
  tar -xzf "$CARGO_TARGET_DIR/package/$c-0.1.0.crate" -C "$work"
done
# Each unpacked crate takes its gbac dependencies from the unpacked siblings.
patch="[patch.crates-io]"
for c in "${all[@]}"; do
  patch+=$'\n'"$c = { path = \"$work/$c-0.1.0\" }"
done
for c in "${all[@]}"; do
  printf '\n%s\n' "$patch" >> "$work/$c-0.1.0/Cargo.toml"
  # Each package is a workspace of its own here, not a member of this repository's.
  printf '\n[workspace]\n' >> "$work/$c-0.1.0/Cargo.toml"
done
for c in "${crates[@]}"; do
  printf '\n== %s, from its package\n' "$c"
  (cd "$work/$c-0.1.0" && cargo test --release --quiet)
done
printf '\n== every packaged crate tested: %s\n' "${crates[*]}"
