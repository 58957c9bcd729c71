#!/usr/bin/env bash
# Seeds, builds and runs every fuzz target (or the ones named) for a time or execution budget,
# then minimises and keeps each corpus (fuzz/corpus/<target>/, git-ignored) and prints, per
# target: executions, exec/s, coverage (cov = edges, ft = features), corpus size and crashes.
#
#   fuzz/run.sh [-t SECONDS | -n EXECUTIONS] [-j PARALLEL] [target ...]
#
# Defaults: -t 60, -j 1 (targets one after another: the machine may be shared), every target.
# Needs the nightly toolchain (not cargo-fuzz: the script passes cargo-fuzz's build flags itself). Crashes, leaks and
# timeouts go to fuzz/artifacts/<target>/; replay one with
#   fuzz/target/x86_64-unknown-linux-gnu/release/<target> fuzz/artifacts/<target>/crash-...
# and add it to the stable replay tests (tests/formats). Exit status: 1 if any target crashed.
set -euo pipefail
cd "$(dirname "$0")"

budget=(-max_total_time=60)
jobs=1
while getopts "t:n:j:" opt; do
    case $opt in
        t) budget=(-max_total_time="$OPTARG") ;;
        n) budget=(-runs="$OPTARG") ;;
        j) jobs=$OPTARG ;;
        *) sed -n 2,12p "$0"; exit 2 ;;
    esac
done
shift $((OPTIND - 1))
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    mapfile -t targets < <(sed -n 's/^name = "\([a-z_]*\)"$/\1/p' Cargo.toml | grep -v '^dsnet-fuzz$')
fi

export CARGO_INCREMENTAL=0
echo "==> seeds (fuzz/corpus/<target>/, stable Rust)"
cargo run -q --release -p dsnet-fuzz-seeds -- "$PWD/corpus" >/dev/null
# The flags `cargo fuzz build` passes (cargo-fuzz 0.13: coverage counters for libFuzzer,
# AddressSanitizer, debug assertions and overflow checks, `--cfg fuzzing`), given directly so
# that no `cargo install cargo-fuzz` (about 17 minutes on this 2-core machine) is needed; the
# binaries land where cargo-fuzz puts them.
triple=$(rustc +nightly -vV | sed -n 's/^host: //p')
export RUSTFLAGS="-Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares --cfg fuzzing \
-Cllvm-args=-simplifycfg-branch-fold-threshold=0 -Zsanitizer=address -Cdebug-assertions \
-Coverflow-checks -Cforce-frame-pointers"
echo "==> cargo +nightly build --release --target $triple (libFuzzer + ASan) ${targets[*]}"
bins=()
for t in "${targets[@]}"; do bins+=(--bin "$t"); done
cargo +nightly build -q --release --target "$triple" "${bins[@]}"
unset RUSTFLAGS
bin=target/$triple/release

run_one() {
    local t=$1 log=logs/$1.log
    mkdir -p "corpus/$t" "artifacts/$t" logs
    local before
    # Failures only: crash-, leak-, timeout- and oom- files (libFuzzer also writes slow-unit-
    # files for inputs over -report_slow_units seconds, which on a loaded machine are not bugs).
    failures() { find "artifacts/$t" -type f \( -name 'crash-*' -o -name 'leak-*' \
        -o -name 'timeout-*' -o -name 'oom-*' \) | wc -l; }
    before=$(failures)
    local start=$SECONDS
    # -max_len: the dynamics seeds include keras_small (475 KB); call sequences are short.
    local max_len=()
    [ "$t" = capi_sequence ] && max_len=(-max_len=512)
    "$bin/$t" "corpus/$t" "${budget[@]}" "${max_len[@]}" -rss_limit_mb=4096 -timeout=60 \
        -print_final_stats=1 -artifact_prefix="artifacts/$t/" >"$log" 2>&1 || true
    local secs=$((SECONDS - start))
    # Minimise the corpus in place (libFuzzer's merge keeps the inputs that add coverage).
    rm -rf "corpus/$t.min" && mkdir -p "corpus/$t.min"
    "$bin/$t" -merge=1 -rss_limit_mb=4096 -timeout=60 "${max_len[@]}" \
        "corpus/$t.min" "corpus/$t" >"logs/$t.merge.log" 2>&1 \
        && rm -rf "corpus/$t" && mv "corpus/$t.min" "corpus/$t"
    local execs cov ft
    execs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
    cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
    ft=$(grep -o 'ft: [0-9]*' "$log" | tail -1 | cut -d' ' -f2)
    local crashes=$(($(failures) - before))
    printf '%-16s %6ss %12s execs %8s exec/s  cov %6s  ft %6s  corpus %6s  new crashes %s\n' \
        "$t" "$secs" "${execs:-?}" "$(( ${execs:-0} / (secs > 0 ? secs : 1) ))" "${cov:-?}" \
        "${ft:-?}" "$(find "corpus/$t" -type f | wc -l)" "$crashes" | tee -a logs/summary.txt
    [ "$crashes" -eq 0 ]
}

echo "==> $(date -u +%FT%TZ) running ${targets[*]} (${budget[*]}, $jobs at a time; logs in fuzz/logs/)"
status=0
pids=()
for t in "${targets[@]}"; do
    run_one "$t" &
    pids+=($!)
    if [ ${#pids[@]} -ge "$jobs" ]; then
        wait "${pids[0]}" || status=1
        pids=("${pids[@]:1}")
    fi
done
for p in "${pids[@]}"; do wait "$p" || status=1; done
exit $status
