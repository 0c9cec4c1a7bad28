#!/usr/bin/env bash
# Builds the one-folder bundle dist/magcal-studio/ (app + `magcal` CLI), smoke-tests it and
# packs it into dist/magcal-studio-<version>-<os>-<machine>.tar.gz.
# Usage: bash packaging/build.sh   (needs: pip install -e ".[package]"). Not run in CI.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

if ! python -m PyInstaller --version >/dev/null 2>&1; then
  echo "build.sh: PyInstaller is missing: pip install -e \".[package]\"" >&2
  exit 2
fi
version="$(python -c 'import magcal; print(magcal.__version__)')"
bundle=dist/magcal-studio
archive="dist/magcal-studio-${version}-$(uname -s | tr '[:upper:]' '[:lower:]')-$(uname -m).tar.gz"

# The filter kernels compiled ahead of time (the install usually did it; rebuilt when missing or
# stale). Without a C compiler the bundle runs on numba's JIT, compiling at first use.
kernels() { python -c 'from magcal import _jit; import magcal.calibration; print(_jit.backend())'; }
if [ "$(kernels)" != aot ]; then
  python -m magcal.calibration._aot_build || echo "build.sh: no ahead-of-time kernels (numba's JIT instead)" >&2
fi
echo "kernels    $(kernels)"

start=$SECONDS
python -m PyInstaller --noconfirm --clean --log-level WARN \
  --distpath dist --workpath build/pyinstaller packaging/magcal-studio.spec
build_s=$((SECONDS - start))

# Linux desktop integration, beside the executables.
cp packaging/magcal-studio.desktop packaging/install-desktop-entry.sh "$bundle/"
cp build/pyinstaller/magcal-studio/icons/magcal-studio.png "$bundle/"

python packaging/smoke_test.py "$bundle" --expect-version "$version"

tar -C dist -czf "$archive" magcal-studio
echo "build      ${build_s} s (PyInstaller)"
echo "bundle     $(du -sh "$bundle" | cut -f1)  $bundle"
echo "archive    $(du -sh "$archive" | cut -f1)  $archive"
