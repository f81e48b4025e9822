#!/usr/bin/env bash
# The installed client package works for an app: `cmake --install
# --component client` into a fresh prefix, build client/examples against it
# with find_package(handlift), run both examples against a spawned server.
# Also checks that the package is the client alone (no core, no Eigen) and
# that the shared C library exports nothing but hl_*.
# Usage: install_test.sh BUILD_DIR SOURCE_DIR SERVER_BINARY
# Exit 77 (CTest: skipped) when the server binary is not built.
set -euo pipefail
build=$1 src=$2 server=${3:-}
work=$(mktemp -d "${TMPDIR:-/tmp}/handlift_install_test.XXXXXX")
server_pid=""
cleanup() {
  [ -n "$server_pid" ] && kill "$server_pid" 2>/dev/null && wait "$server_pid" 2>/dev/null
  rm -rf "$work"
}
trap cleanup EXIT
fail() { echo "install_test: FAIL: $*" >&2; exit 1; }

cmake --install "$build" --prefix "$work/prefix" --component client >/dev/null
prefix=$work/prefix
for f in include/handlift/client/client.h include/handlift/client/handlift_client_c.h \
         include/handlift/v1/handlift.pb.h lib/libhandlift_client.a lib/libhandlift_proto.a \
         lib/cmake/handlift/handliftConfig.cmake bin/handlift-client; do
  [ -e "$prefix/$f" ] || fail "missing $f"
done
ls "$prefix"/lib/libhandlift_client_c.so* >/dev/null || fail "missing libhandlift_client_c.so"
# The client component holds no core headers or libraries.
if find "$prefix" -path '*handlift/core*' -o -name 'libhandlift_core*' | grep -q .; then
  fail "core files in the client package"
fi
extra=$(nm -D --defined-only "$prefix/lib/libhandlift_client_c.so" | awk '{print $3}' |
        grep -v -e '^hl_' -e '^HANDLIFT_CLIENT_C_1$' || true)
[ -z "$extra" ] || fail "libhandlift_client_c.so exports more than hl_*: $(echo "$extra" | head -5)"

# Static libraries from a sanitizer build need the sanitizer runtime in the
# app that links them, as any app would.
sanitize=()
if grep -q '^HANDLIFT_SANITIZE:BOOL=ON' "$build/CMakeCache.txt" 2>/dev/null; then
  sanitize=(-DCMAKE_CXX_FLAGS="-fsanitize=address,undefined"
            -DCMAKE_EXE_LINKER_FLAGS="-fsanitize=address,undefined")
fi
cmake -S "$src/client/examples" -B "$work/build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_PREFIX_PATH="$prefix" "${sanitize[@]}" > "$work/configure.log" 2>&1 ||
  { cat "$work/configure.log" >&2; fail "the example does not configure against the package"; }
cmake --build "$work/build" > "$work/build.log" 2>&1 ||
  { tail -40 "$work/build.log" >&2; fail "the example does not build against the package"; }
if grep -qi eigen "$work/build/build.ninja"; then fail "the example's build pulls in Eigen"; fi

if [ ! -x "$server" ]; then
  echo "install_test: handlift-server not built ($server): package built, examples not run"
  exit 77
fi
"$server" --listen=127.0.0.1:0 --metrics-listen= --store=memory --log-level=warn \
  >"$work/server.out" 2>"$work/server.err" &
server_pid=$!
port=""
for _ in $(seq 1 300); do
  port=$(sed -n 's/^listening on 127\.0\.0\.1:\([0-9]*\).*/\1/p' "$work/server.out")
  [ -n "$port" ] && break
  sleep 0.1
done
[ -n "$port" ] || fail "server did not start: $(cat "$work/server.err")"
"$work/build/stream_example" "127.0.0.1:$port" || fail "stream_example"
"$work/build/stream_example_c" "127.0.0.1:$port" || fail "stream_example_c"
echo "install_test: OK"
