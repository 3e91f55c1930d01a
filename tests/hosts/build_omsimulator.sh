#!/bin/sh
# Build OMSimulator 3.0.0's command line from its public sources, beside the project (never inside
# the repository), as done for tests/test_omsimulator.py (docs/fmu_outside_python.md, "OMSimulator").
#
#   tests/hosts/build_omsimulator.sh [PREFIX]        # default PREFIX: ../ext/omsimulator
#   ROTORBEARING_OMSIMULATOR=PREFIX/install/bin/OMSimulator python -m pytest tests/test_omsimulator.py
#
# Needs: git, cmake >= 3.14, a C++17 compiler, make, libicu-dev (xerces' transcoder)
# (Debian 12: apt-get install git cmake g++ make libicu-dev). Network: github.com, once.
# OMS_SRC=<dir> uses an existing source tree instead (3rdParty/ filled, e.g. from `git archive`
# of OpenModelica/OMSimulator v3.0.0 and of OpenModelica/OMSimulator-3rdParty at the commit that
# v3.0.0 records for its submodule, f807ac3664cf21a86304e56e1b8ebf7b192f26b8).
# Builds only the OMSimulator executable (no Lua/Python/server/docs): ~17 min on 2 busy cores.
set -eu

REPO_ROOT=$(cd "$(dirname "$0")/../.." && pwd)
PREFIX=${1:-$REPO_ROOT/../ext/omsimulator}
TAG=v3.0.0
JOBS=${JOBS:-2}

mkdir -p "$PREFIX"
PREFIX=$(cd "$PREFIX" && pwd)
case "$PREFIX/" in
  "$REPO_ROOT"/*) echo "refusing to build inside the repository: $PREFIX" >&2; exit 2 ;;
esac
SRC=${OMS_SRC:-$PREFIX/src}
if [ ! -f "$SRC/CMakeLists.txt" ]; then
  git clone --depth 1 --branch "$TAG" --recurse-submodules --shallow-submodules \
    https://github.com/OpenModelica/OMSimulator.git "$SRC"
fi
[ -f "$SRC/3rdParty/CMakeLists.txt" ] || { echo "$SRC/3rdParty is empty (submodule OMSimulator-3rdParty)" >&2; exit 2; }
# without a git checkout its CMake reports the version "unknown"
[ -d "$SRC/.git" ] || [ -f "$SRC/version.txt" ] || echo "$TAG" > "$SRC/version.txt"

cmake -S "$SRC" -B "$PREFIX/build" -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$PREFIX/install"
nice -n 15 make -C "$PREFIX/build" -j"$JOBS" OMSimulator

# the executable and the SSP/FMI schemas it validates against (looked up at ../share/OMSimulator/schema)
mkdir -p "$PREFIX/install/bin" "$PREFIX/install/share/OMSimulator/schema"
cp "$PREFIX/build/src/OMSimulator/OMSimulator" "$PREFIX/install/bin/"
cp -r "$SRC/schema/fmi2" "$SRC/schema/fmi3" "$SRC/schema/ssp" "$PREFIX/install/share/OMSimulator/schema/"
"$PREFIX/install/bin/OMSimulator" --version
echo "ROTORBEARING_OMSIMULATOR=$PREFIX/install/bin/OMSimulator"
