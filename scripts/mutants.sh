#!/usr/bin/env bash
# Mutation testing of the simulation core with cargo-mutants: every mutant (a replaced
# operator, a function body returning a default, a negated condition, …) of camera,
# geometry, estimate, robot, control and sim is built and the core's tests are run
# against it; a mutant the tests do not catch is a place where the code could be wrong
# unnoticed.
#
#   scripts/mutants.sh            # all mutants (~6 600: about 9 h on 2 cores)
#   scripts/mutants.sh 0/20       # every 20th mutant (round-robin), ~330: about 40 min
#   JOBS=1 scripts/mutants.sh 3/20
#   SHUFFLE=1 scripts/mutants.sh 0/20   # in random order: stopped early, what was tested is
#                                       # still a uniform sample of the shard
#
# The core builds without Rerun (--no-default-features), so the tests are the library's
# unit tests and the integration tests that need no recorder (degenerate, properties,
# sweep, verdict, fuzz_regressions). The `mutants` profile (Cargo.toml) is optimised
# enough for the numerical tests and incremental: a mutant rebuilds in ~7 s.
# Results: target/mutants-out/mutants.out/{caught,missed,timeout,unviable}.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
shard="${1:-}"
if ! cargo mutants --version >/dev/null 2>&1; then
  echo "installing cargo-mutants"
  cargo install cargo-mutants --locked
fi
args=(--no-default-features --profile mutants
  -f src/camera.rs -f src/geometry.rs -f 'src/estimate/**' -f 'src/robot/**'
  -f 'src/control/**' -f 'src/sim/**'
  --sharding round-robin ${SHUFFLE:+--shuffle} -j "${JOBS:-2}" -o "${OUT:-target/mutants-out}")
if [ -n "$shard" ]; then
  args+=(--shard "$shard")
fi
# exit status: 0 all caught, 2 some missed, 3 some timed out (cargo-mutants' convention)
cargo mutants "${args[@]}" -- --lib --tests
