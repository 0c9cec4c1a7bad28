#!/usr/bin/env bash
# Adds magcal Studio to the desktop menu of the current user and `magcal` to ~/.local/bin.
# Run it from the unpacked bundle folder, once (again after moving the folder).
set -euo pipefail
bundle="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
data="${XDG_DATA_HOME:-$HOME/.local/share}"

install -D -m 644 "$bundle/magcal-studio.png" "$data/icons/hicolor/256x256/apps/magcal-studio.png"
mkdir -p "$data/applications" "$HOME/.local/bin"
# Desktop entries need an absolute Exec path: point it at this folder.
sed "s|^Exec=magcal-studio|Exec=\"$bundle/magcal-studio\"|" "$bundle/magcal-studio.desktop" \
  > "$data/applications/magcal-studio.desktop"
ln -sf "$bundle/magcal" "$HOME/.local/bin/magcal"
echo "magcal Studio is in the applications menu; 'magcal' is in ~/.local/bin."
