#!/usr/bin/env bash
# Builds the Blender extension: blender/l0flow_inbetween with the l0flow wheel bundled, as
# one zip to install with Blender's "Install from Disk" (Blender 4.2 or newer).
#
#   scripts/build_blender_extension.sh [OUT_DIR]      # default: dist/
#   L0FLOW_WHEEL=dist/l0flow-….whl scripts/build_blender_extension.sh   # bundle that wheel
#   PYTHON=python3.11 scripts/build_blender_extension.sh   # build with that Python's maturin
#
# Prints the zip's path. The wheel is built here (pip, maturin), so the zip is for this
# machine's platform (linux-x64 on Linux x86-64); its abi3 wheel serves Blender 4.2's
# Python 3.11 and later Blenders' alike.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-dist}"
python=${PYTHON:-python3}
stage="$(mktemp -d)/l0flow_inbetween"
mkdir -p "$stage/wheels"
cp blender/l0flow_inbetween/blender_manifest.toml blender/l0flow_inbetween/*.py "$stage/"
if [ -n "${L0FLOW_WHEEL:-}" ]; then
  cp "$L0FLOW_WHEEL" "$stage/wheels/"    # a wheel already built (CI builds one for all)
else
  # maturin itself, not `pip wheel`: Blender takes manylinux wheels only (it skips a plain
  # linux_x86_64 one), and maturin tags the wheel with this machine's glibc floor.
  "$python" -m maturin --version >/dev/null 2>&1 || "$python" -m pip install -q "maturin>=1.9.4,<2"
  "$python" -m maturin build --release -m crates/python/Cargo.toml -o "$stage/wheels" 1>&2
fi
wheel=$(cd "$stage/wheels" && ls l0flow-*.whl)
case "$wheel" in
  *manylinux*_x86_64.whl | *musllinux*_x86_64.whl) platform=linux-x64 ;;
  *manylinux*_aarch64.whl) platform=linux-arm64 ;;
  *win_amd64.whl) platform=windows-x64 ;;
  *macosx*_arm64.whl) platform=macos-arm64 ;;
  *macosx*_x86_64.whl) platform=macos-x64 ;;
  *) echo "build_blender_extension.sh: no Blender platform for the wheel $wheel (Blender takes manylinux, win_amd64 and macosx wheels)" >&2; exit 1 ;;
esac
sed -i "s|^platforms = .*|platforms = [\"$platform\"]|; s|^wheels = .*|wheels = [\"./wheels/$wheel\"]|" \
  "$stage/blender_manifest.toml"
version=$(sed -n 's/^version = "\(.*\)"/\1/p' "$stage/blender_manifest.toml")
mkdir -p "$out"
zip="$(cd "$out" && pwd)/l0flow_inbetween-$version-$platform.zip"
rm -f "$zip"
(cd "$stage" && "$python" -m zipfile -c "$zip" blender_manifest.toml *.py wheels)
echo "$zip"
