#!/usr/bin/env bash
# Check that `cargo build` and `cargo test` resolve the same features for every crate of
# the normal dependency graph, so that the README's test command reuses the build of
# Rerun that its main command made. A dev-dependency (criterion, proptest, tempfile, …)
# that turns on a feature of a crate Rerun shares would otherwise recompile everything
# above that crate (~100 crates, several minutes on 2 cores). The fix is to turn the same
# feature on from [dependencies] in Cargo.toml (see the comment there).
set -euo pipefail
cd "$(dirname "$0")/.."
tree() { cargo tree --locked -e "$1" --format '{p} [{f}]' --prefix none | sed 's/ (\*)//' | sort -u; }
normal=$(tree normal,build)
with_dev=$(tree normal,build,dev)
# crates present in both graphs whose feature lists differ
differ=$(comm -13 <(printf '%s\n' "$normal") <(printf '%s\n' "$with_dev") |
  while read -r name version rest; do
    if printf '%s\n' "$normal" | grep -q "^$name $version "; then
      printf '  %s %s: build %s, test %s\n' "$name" "$version" \
        "$(printf '%s\n' "$normal" | grep "^$name $version " | head -n 1 | cut -d' ' -f3-)" "$rest"
    fi
  done)
if [ -n "$differ" ]; then
  echo "check_feature_unification: cargo test turns on features that cargo build does not:" >&2
  printf '%s\n' "$differ" >&2
  echo "turn them on from [dependencies] in Cargo.toml so both commands share one build" >&2
  exit 1
fi
echo "check_feature_unification: cargo build and cargo test resolve the same features"
