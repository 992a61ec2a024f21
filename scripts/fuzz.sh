#!/usr/bin/env bash
# Runs every cargo-fuzz target in fuzz/ for SECONDS each (default 30), FUZZ_JOBS at a time
# (default: the number of cores; each libFuzzer process uses one), under
# AddressSanitizer (cargo-fuzz's default), with libFuzzer's malloc limit so that an allocation
# sized by the input beyond 1 GiB counts as a crash (libFuzzer fails an allocation of exactly
# the limit, and a 16384 x 16384 f32 map, the largest a file may claim, is exactly 1 GiB). Installs cargo-fuzz if missing (needs the
# nightly toolchain). The committed seeds (fuzz/corpus/<target>/seed-*) are read; new corpus
# entries go to target/fuzz-corpus/<target>, crashes to target/fuzz-artifacts/<target>/.
#
#   bash scripts/fuzz.sh            # 30 s per target (the test command's run)
#   bash scripts/fuzz.sh 600        # the longer run: 10 minutes per target
#   FUZZ_TARGETS="read_obj read_ply" bash scripts/fuzz.sh 60
#   FUZZ_SEED=0 bash scripts/fuzz.sh 600   # a random seed (the default, 1, repeats the test
#                                          # command's mutation sequence from run to run)
#
# Prints one line per target (executions, corpus size, crashes) and exits non-zero if any
# target crashed; reproduce with
#   cargo +nightly fuzz run TARGET target/fuzz-artifacts/TARGET/crash-...
set -euo pipefail
cd "$(dirname "$0")/.."
seconds="${1:-30}"

if ! cargo +nightly --version >/dev/null 2>&1; then
  echo "fuzz.sh: the nightly toolchain is required (rustup toolchain install nightly)" >&2
  exit 2
fi
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
  echo "fuzz.sh: installing cargo-fuzz"
  cargo install cargo-fuzz --locked
fi

targets="${FUZZ_TARGETS:-$(cargo +nightly fuzz list)}"
start=$(date +%s)
nice cargo +nightly fuzz build --release >/dev/null
echo "fuzz.sh: targets built in $(( $(date +%s) - start )) s"

# One target: its log, its summary line (target/fuzz-TARGET.summary) and exit 1 if it failed.
fuzz_one() {
  local t=$1 corpus="target/fuzz-corpus/$1" artifacts="target/fuzz-artifacts/$1/" log="target/fuzz-$1.log"
  local rc execs crashes entries line
  mkdir -p "$corpus" "$artifacts" "fuzz/corpus/$t"
  set +e
  nice cargo +nightly fuzz run --release "$t" "$corpus" "fuzz/corpus/$t" -- \
    -max_total_time="$seconds" -rss_limit_mb=2048 -malloc_limit_mb=1025 -timeout=20 -seed="${FUZZ_SEED:-1}" \
    -artifact_prefix="$artifacts" -print_final_stats=1 >"$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' | tail -1)
  crashes=$(find "$artifacts" -type f \( -name 'crash-*' -o -name 'oom-*' -o -name 'timeout-*' -o -name 'leak-*' \) | wc -l)
  entries=$(find "$corpus" -type f | wc -l)
  line="$t: ${execs:-?} executions in ${seconds} s, corpus $entries, exit $rc, artifacts $crashes"
  echo "$line" >"target/fuzz-$t.summary"
  echo "fuzz.sh: $line"
  if [ "$rc" -ne 0 ] || [ "$crashes" -ne 0 ]; then
    tail -40 "$log" >&2
    return 1
  fi
}

jobs_at_once="${FUZZ_JOBS:-$(nproc 2>/dev/null || echo 1)}"
pids=()
for t in $targets; do
  while [ "$(jobs -rp | wc -l)" -ge "$jobs_at_once" ]; do sleep 1; done
  rm -f "target/fuzz-$t.summary"
  fuzz_one "$t" &
  pids+=($!)
done
failed=0
for pid in "${pids[@]}"; do
  wait "$pid" || failed=1
done
summary=()
for t in $targets; do
  summary+=("$(cat "target/fuzz-$t.summary" 2>/dev/null || echo "$t: no summary")")
done
printf '\nfuzz.sh summary (%s s per target, %s at a time, %s s in all):\n' "$seconds" "$jobs_at_once" "$(( $(date +%s) - start ))"
printf '  %s\n' "${summary[@]}"
exit $failed
