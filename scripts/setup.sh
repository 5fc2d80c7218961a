#!/usr/bin/env bash
# One-time (and idempotent) setup for anf on Debian bookworm:
#   1. Debian's MuJoCo 2.2.2 (libmujoco-dev) when it is missing,
#   2. Gym's MJCF model files from the gymnasium==1.4.0 wheel on PyPI, checked
#      against assets.sha256, into the assets folder,
#   3. a release build of every binary, and the Python package: a virtual environment in .venv
#      (git-ignored) with maturin, numpy, gymnasium and pytest (python/requirements-dev.txt), the
#      `anf` wheel built from python/ (with the model files inside) and installed into it,
#   4. with --slurm (the test setup), a single-node Slurm on localhost (scripts/slurm-local.sh),
#      which the tests of `anf experiment run --slurm` submit to, and iproute2 (ip, tc), with
#      which the multi-host tests make their network namespaces, and numpy (python3-numpy),
#      which the test of scripts/npy-to-histograms.py writes .npy files with.
# Usage: scripts/setup.sh [--assets DIR] [--no-build] [--slurm]
# The assets folder defaults to $ANF_ASSETS, else <repo>/assets.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
assets="${ANF_ASSETS:-$repo/assets}"
build=1
slurm=0
while [ $# -gt 0 ]; do
  case "$1" in
    --assets) assets="${2:?--assets needs a directory}"; shift 2 ;;
    --no-build) build=0; shift ;;
    --slurm) slurm=1; shift ;;
    -h|--help) sed -n '2,11p' "$0"; exit 0 ;;
    *) echo "setup.sh: unknown option '$1' (try --help)" >&2; exit 2 ;;
  esac
done

say() { printf '[setup] %s\n' "$*"; }
as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

apt_updated=0
apt_install() {
  if [ "$apt_updated" -eq 0 ]; then as_root apt-get update -qq; apt_updated=1; fi
  DEBIAN_FRONTEND=noninteractive as_root apt-get install -y -qq "$@"
}

# 1. MuJoCo 2.2.2
if [ -f /usr/include/mujoco/mujoco.h ] && ls /usr/lib/*/libmujoco.so >/dev/null 2>&1; then
  say "MuJoCo headers and library present"
else
  say "installing Debian's libmujoco-dev (MuJoCo 2.2.2)"
  apt_install libmujoco-dev
fi
if ! grep -q 'mjVERSION_HEADER 222' /usr/include/mujoco/mujoco.h; then
  echo "setup.sh: /usr/include/mujoco/mujoco.h is not MuJoCo 2.2.2; anf needs exactly 2.2.2 (Debian bookworm's libmujoco-dev)" >&2
  exit 1
fi
command -v cc >/dev/null || { say "installing a C compiler"; apt_install gcc; }

# 2. Gym's model files
assets_ok() {
  [ -d "$assets" ] && (cd "$assets" && sha256sum --quiet --strict -c "$repo/assets.sha256") >/dev/null 2>&1
}
if assets_ok; then
  say "model files present and verified in $assets"
else
  say "fetching Gym's model files from the gymnasium==1.4.0 wheel into $assets"
  python3 -m pip --version >/dev/null 2>&1 || apt_install python3-pip
  tmp="$(mktemp -d)"
  trap 'rm -rf "$tmp"' EXIT
  python3 -m pip download --quiet --no-deps --only-binary=:all: gymnasium==1.4.0 -d "$tmp"
  mkdir -p "$assets"
  python3 - "$tmp" "$assets" <<'PY'
import glob, sys, zipfile
wheel = glob.glob(sys.argv[1] + "/gymnasium-1.4.0-*.whl")[0]
with zipfile.ZipFile(wheel) as z:
    for name in ["half_cheetah", "hopper", "walker2d", "humanoid"]:
        data = z.read(f"gymnasium/envs/mujoco/assets/{name}.xml")
        with open(f"{sys.argv[2]}/{name}.xml", "wb") as f:
            f.write(data)
PY
  if ! (cd "$assets" && sha256sum --strict -c "$repo/assets.sha256"); then
    echo "setup.sh: a model file does not match its pinned SHA-256 in assets.sha256" >&2
    exit 1
  fi
fi

# 3. Build
if [ "$build" -eq 1 ]; then
  command -v cargo >/dev/null || { echo "setup.sh: cargo not found; install Rust 1.95 (rustup) first" >&2; exit 1; }
  say "building release binaries"
  (cd "$repo" && cargo build --release --workspace --bins --quiet)
fi

# 3b. The Python package, into the checkout's virtual environment
if [ "$build" -eq 1 ]; then
  venv="$repo/.venv"
  if [ ! -x "$venv/bin/python" ]; then
    say "making the virtual environment $venv"
    python3 -m venv "$venv" 2>/dev/null || { apt_install python3-venv; python3 -m venv "$venv"; }
  fi
  if ! "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$repo/python/requirements-dev.txt"; then
    echo "setup.sh: pip could not install python/requirements-dev.txt into $venv (is PyPI reachable?)" >&2
    exit 1
  fi
  # The wheel carries the model files, so that it works outside this checkout.
  mkdir -p "$repo/python/anf/assets"
  cp "$assets"/half_cheetah.xml "$assets"/hopper.xml "$assets"/walker2d.xml "$assets"/humanoid.xml "$repo/python/anf/assets/"
  say "building and installing the Python package (anf) into $venv"
  rm -f "$repo"/target/wheels/anf-*.whl
  (cd "$repo/python" && "$venv/bin/maturin" build --release --quiet --interpreter "$venv/bin/python" \
    --out "$repo/target/wheels")
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps \
    "$repo"/target/wheels/anf-*.whl
fi

# 4. Slurm, and the network namespaces of the multi-host tests
if [ "$slurm" -eq 1 ]; then
  bash "$repo/scripts/slurm-local.sh"
  if command -v ip >/dev/null 2>&1 && command -v tc >/dev/null 2>&1; then
    say "iproute2 present"
  else
    say "installing iproute2 (ip netns, tc) for the multi-host tests"
    apt_install iproute2
  fi
  # numpy only for the test of scripts/npy-to-histograms.py (the authors' .npy files).
  if python3 -c "import numpy" >/dev/null 2>&1; then
    say "numpy present"
  else
    say "installing numpy for the test of scripts/npy-to-histograms.py"
    apt_install python3-numpy
    # A python3 ahead of Debian's on PATH (pyenv, a venv) does not see Debian's numpy.
    python3 -c "import numpy" >/dev/null 2>&1 || python3 -m pip install --quiet numpy
  fi
fi
say "done"
