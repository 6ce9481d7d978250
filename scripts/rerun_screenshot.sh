#!/usr/bin/env bash
# A screenshot of a recording in the native Rerun viewer, without a display:
#   scripts/rerun_screenshot.sh RUN.rrd OUT.png
# Needs the viewer (`rerun`, from rerun-sdk: source scripts/env.sh) and, on
# Debian/Ubuntu, `apt-get install xvfb mesa-vulkan-drivers` (Vulkan on llvmpipe).
set -euo pipefail

if [[ $# -ne 2 ]]; then
    echo "usage: $0 RUN.rrd OUT.png" >&2
    exit 2
fi
rrd=$1
out=$2
[[ -f "$rrd" ]] || { echo "$0: $rrd: no such file" >&2; exit 2; }
command -v rerun >/dev/null || { echo "$0: no rerun viewer on PATH: source scripts/env.sh" >&2; exit 2; }
command -v xvfb-run >/dev/null || { echo "$0: no xvfb-run: apt-get install xvfb mesa-vulkan-drivers" >&2; exit 2; }
mkdir -p "$(dirname "$out")"
# Xvfb puts the pointer at the screen's centre: on a screen much larger than the
# window (placed at the top left) it hovers over nothing, so no tooltip covers the shot.
xvfb-run -a -s "-screen 0 3200x2400x24" rerun --screenshot-to "$out" --window-size 1200x800 "$rrd"
[[ -s "$out" ]] || { echo "$0: the viewer wrote no screenshot to $out" >&2; exit 1; }
echo "$out"
