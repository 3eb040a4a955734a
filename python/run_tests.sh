#!/usr/bin/env bash
# The Python package's tests: a venv (python/.venv) with maturin, numpy, gymnasium and
# pytest from the package index, the wheel built and installed from python/, and the
# oswm CLI built for the tests that compare against it. Re-running reuses the venv.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(dirname "$here")"
python="${PYTHON:-python3}"
venv="$here/.venv"
if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
export PATH="$venv/bin:$PATH"
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$here/requirements-test.txt"
# --no-build-isolation: build with the venv's pinned maturin instead of fetching another.
"$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-build-isolation --force-reinstall --no-deps "$here"
(cd "$root" && cargo build --release --bin oswm --quiet)
cd "$root"
OSWM_CLI="${CARGO_TARGET_DIR:-$root/target}/release/oswm" "$venv/bin/python" -m pytest -q -p no:cacheprovider "$here/tests"
