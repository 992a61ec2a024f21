#!/usr/bin/env bash
# The C ABI tests under AddressSanitizer and UndefinedBehaviorSanitizer: the library (cdylib)
# built by the nightly toolchain with -Zsanitizer=address, the C programs of tests/c compiled
# with -fsanitize=address,undefined (LM_C_SANITIZE, read by tests/c_abi.rs) and any ASan or
# UBSan report made fatal. LeakSanitizer (part of ASan) checks for leaks at exit.
#
#   bash scripts/sanitizers.sh          # every C ABI test
#   bash scripts/sanitizers.sh c_metro  # one of them
set -euo pipefail
cd "$(dirname "$0")/.."
if ! cargo +nightly --version >/dev/null 2>&1; then
  echo "sanitizers.sh: the nightly toolchain is required (rustup toolchain install nightly)" >&2
  exit 2
fi
host=$(rustc -vV | sed -n 's/^host: //p')
start=$(date +%s)
export RUSTFLAGS="-Zsanitizer=address -Cforce-frame-pointers=yes"
export LM_C_SANITIZE="-fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer"
export LM_UNDER_ASAN=1
export ASAN_OPTIONS="allocator_may_return_null=1:detect_leaks=1:abort_on_error=0:exitcode=86:strict_string_checks=1:detect_stack_use_after_return=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:exitcode=87"
# A separate target directory: the sanitized build never mixes with the normal one.
nice cargo +nightly test --release --target "$host" --target-dir target/sanitizers --test c_abi -- \
  --test-threads=1 "$@"
echo "sanitizers.sh: C ABI tests passed under ASan + UBSan in $(( $(date +%s) - start )) s"
