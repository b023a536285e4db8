#!/usr/bin/env bash
# Fuzz vservo for a bounded time: every cargo-fuzz target in fuzz/, one after another.
#
#   scripts/fuzz.sh            # 60 s per target
#   scripts/fuzz.sh 600        # 10 min per target
#   scripts/fuzz.sh 30 estimators   # one target
#   FUZZ_RUNS=10000000 scripts/fuzz.sh 7200   # stop each target after 10⁷ executions
#                                             # (or 2 h, whichever comes first)
#   FUZZ_PROCS=2 FUZZ_RUNS=10000000 scripts/fuzz.sh 7200 scenario_parser
#       # two fuzzing processes at once (one per core), 5·10⁶ executions each, on copies of
#       # the corpus with their own seeds; the count printed is their sum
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
procs="${FUZZ_PROCS:-1}"
status=0
for t in "${targets[@]}"; do
    mkdir -p "corpus/$t"
    # replay the known crashes first, then fuzz; -max_total_time bounds each run
    if compgen -G "regressions/$t/*" >/dev/null; then
        cargo fuzz run -O -a "$t" regressions/"$t"/* -- -runs=1 >/dev/null 2>&1 ||
            { echo "$t: a regression input fails again"; status=1; }
    fi
    runs=""
    if [ -n "${FUZZ_RUNS:-}" ]; then
        runs="-runs=$(( (FUZZ_RUNS + procs - 1) / procs ))"
    fi
    echo "== $t: ${seconds} s${FUZZ_RUNS:+ or $FUZZ_RUNS executions}, $procs process(es)"
    pids=()
    for p in $(seq 1 "$procs"); do
        corpus="corpus/$t"
        if [ "$p" -gt 1 ]; then
            corpus="corpus/${t}_$p"
            mkdir -p "$corpus"
            cp -n "corpus/$t"/* "$corpus"/ 2>/dev/null || true
        fi
        cargo fuzz run -O -a "$t" "$corpus" -- -max_total_time="$seconds" $runs -seed="$p" \
            -print_final_stats=1 2>"$t.$p.log" &
        pids+=("$!")
    done
    crashed=0
    for pid in "${pids[@]}"; do
        wait "$pid" || crashed=1
    done
    total=0
    for p in $(seq 1 "$procs"); do
        n=$(grep -o "stat::number_of_executed_units: *[0-9]*" "$t.$p.log" | grep -o "[0-9]*$" || echo 0)
        total=$(( total + ${n:-0} ))
    done
    echo "$t: $total executions"
    if [ "$crashed" -eq 0 ]; then
        echo "$t: no crash"
    else
        status=1
        grep -hE "panicked|ERROR|SUMMARY" "$t".*.log | head -5 || true
        echo "$t: CRASH (input under fuzz/artifacts/$t/, logs in fuzz/$t.*.log)"
    fi
done
exit $status
