#!/usr/bin/env bash
# CMake packaging check: build through CMake, run the C tests with ctest, install, then build a
# downstream consumer against the INSTALLED tree with find_package and with pkg-config.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
build=$root/build/cmake
prefix=$root/build/install
rm -rf "$prefix" "$root/build/consumer"

cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$build" -j2
(cd "$build" && ctest --output-on-failure)
cmake --install "$build" --prefix "$prefix" >/dev/null

# find_package(layermesh) consumer.
cmake -S tests/cmake_consumer -B "$root/build/consumer" -DCMAKE_PREFIX_PATH="$prefix" >/dev/null
cmake --build "$root/build/consumer"
"$root/build/consumer/consumer"

# pkg-config consumer.
libdir=$(ls -d "$prefix"/lib*/pkgconfig | head -n1)
flags=$(PKG_CONFIG_PATH=$libdir pkg-config --cflags --libs layermesh)
cc -std=c99 -Wall -Wextra -pedantic -Werror tests/cmake_consumer/main.c $flags -lm \
   -Wl,-rpath,"$(dirname "$libdir")" -o "$root/build/consumer/consumer_pc"
"$root/build/consumer/consumer_pc"
echo "cmake_check: build, ctest, install, find_package and pkg-config consumers OK"
