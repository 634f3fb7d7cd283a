#!/usr/bin/env bash
# The test suite, set up from nothing: a Python virtual environment under
# target/venv with the pinned packages of tests/python/requirements.txt, the
# system tools the tests call (installed with apt-get when missing and this
# is root on Debian, else named with the line that installs them), then every
# test with --no-fail-fast. Arguments go to `cargo test` (e.g. `-- NAME`).
set -euo pipefail
cd "$(dirname "$0")"

say() { printf '== %s\n' "$*"; }
die() { printf 'test.sh: %s\n' "$*" >&2; exit 1; }

command -v cargo >/dev/null || die "cargo is missing (install Rust with rustup: https://rustup.rs)"
command -v python3 >/dev/null || die "python3 is missing (the Python driver's tests need 3.11 or newer)"
python3 -c 'import sys; sys.exit(sys.version_info < (3, 11))' \
    || die "python3 is $(python3 -V 2>&1); the Python driver's tests need 3.11 or newer"

# System tools: the zenoh tests put the two processes in network namespaces
# (`ip`, as root) and make TLS certificates (`openssl`); the C header's tests
# compile it as C and C++.
missing=()
for tool in ip:iproute2 openssl:openssl cc:gcc c++:g++; do
    command -v "${tool%%:*}" >/dev/null || missing+=("${tool##*:}")
done
if [ ${#missing[@]} -gt 0 ]; then
    line="apt-get install -y ${missing[*]}"
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        say "$line"
        { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"; } >/dev/null \
            || die "\`$line\` failed"
    else
        die "missing ${missing[*]}: install with \`sudo $line\`"
    fi
fi
[ "$(id -u)" = 0 ] || die "the two-host zenoh tests need root (ip netns): run as root"
test -w /dev/shm || die "/dev/shm is not writable (iceoryx2 needs it)"

# The virtual environment, made again when the requirements change.
venv=target/venv
requirements=tests/python/requirements.txt
stamp="$venv/.requirements"
if ! cmp -s "$requirements" "$stamp" 2>/dev/null; then
    say "python3 -m venv $venv && pip install -r $requirements"
    rm -rf "$venv"
    python3 -m venv "$venv" || die "python3 -m venv failed (on Debian: apt-get install python3-venv)"
    "$venv/bin/python3" -m pip install --quiet --disable-pip-version-check -r "$requirements" \
        || die "pip could not install $requirements"
    cp "$requirements" "$stamp"
fi
# The loop's protocol package (python/ctc_plant), installed editable: the
# tests run the tree's code, and `pip install ./python` is shown to work.
if ! "$venv/bin/python3" -c "import ctc_plant" 2>/dev/null; then
    say "pip install -e ./python"
    "$venv/bin/python3" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e ./python \
        || die "pip could not install ./python"
fi
# The tests run Python as $CTC_PYTHON (tests/src/lib.rs, `python()`).
export CTC_PYTHON="$PWD/$venv/bin/python3"

say "cargo test --workspace --profile quick --features zenoh --no-fail-fast $*"
cargo test --workspace --profile quick --features zenoh --no-fail-fast "$@"
