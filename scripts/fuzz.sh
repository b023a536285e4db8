#!/usr/bin/env bash
# Fuzz vservo for a bounded time: every cargo-fuzz target in fuzz/, one after another.
#
#   scripts/fuzz.sh            # 60 s per target
#   scripts/fuzz.sh 600        # 10 min per target
#   scripts/fuzz.sh 30 estimators   # one target
#   FUZZ_RUNS=10000000 scripts/fuzz.sh 7200   # stop each target after 10⁷ executions
#                                             # (or 2 h, whichever comes first)
#
# Installs cargo-fuzz if missing. Works on a stable toolchain: libFuzzer's
# instrumentation needs nightly-only flags, which RUSTC_BOOTSTRAP=1 unlocks (a nightly
# toolchain works too). The fuzz crate builds vservo without its `record` feature, so
# Rerun is not compiled. Targets build optimised with debug assertions and overflow
# checks (cargo fuzz -O -a). The scenario parser's corpus is seeded with scenarios/*.json;
# a scenario it accepts runs its whole experiment (within a work budget) with every
# step checked (fuzz/fuzz_targets/common/scenario.rs).
# A crash is saved under fuzz/artifacts/<target>/; copy it to fuzz/regressions/<target>/
# and `cargo test --test fuzz_regressions` replays it for ever after.
set -euo pipefail

seconds="${1:-60}"
shift || true
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root/fuzz"

if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "installing cargo-fuzz"
    cargo install cargo-fuzz --locked
fi
if ! rustc --version | grep -q nightly; then
    export RUSTC_BOOTSTRAP=1
fi

targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(cargo fuzz list)
fi

mkdir -p corpus/scenario_parser
cp "$root"/scenarios/*.json corpus/scenario_parser/

# -O: optimised; -a: with debug assertions and overflow checks, so an overflow or a
# failed debug_assert! is a crash too
cargo fuzz build -O -a
status=0
for t in "${targets[@]}"; do
    mkdir -p "corpus/$t"
    # replay the known crashes first, then fuzz; -max_total_time bounds each run
    if compgen -G "regressions/$t/*" >/dev/null; then
        cargo fuzz run -O -a "$t" regressions/"$t"/* -- -runs=1 >/dev/null 2>&1 ||
            { echo "$t: a regression input fails again"; status=1; }
    fi
    echo "== $t: ${seconds} s${FUZZ_RUNS:+ or $FUZZ_RUNS executions}"
    if cargo fuzz run -O -a "$t" "corpus/$t" -- -max_total_time="$seconds" ${FUZZ_RUNS:+-runs="$FUZZ_RUNS"} \
        -print_final_stats=1 2>"$t.log"; then
        grep -E "stat::number_of_executed_units|stat::peak_rss_mb" "$t.log" || true
        echo "$t: no crash"
    else
        status=1
        grep -E "panicked|ERROR|SUMMARY" "$t.log" | head -5 || true
        echo "$t: CRASH (input under fuzz/artifacts/$t/, log in fuzz/$t.log)"
    fi
done
exit $status
