#!/usr/bin/env bash
# Regenerate bags/: the synthetic test and demo bags, their ground truth and model files.
#
# Deterministic (every bag has a fixed seed): running it twice gives the same
# images and ground truth.  Uses the CLI from the venv at ${IR_VENV:-.venv}
# (relative to the repository root).  Only the files listed here are
# replaced; anything else in bags/ is left alone.
set -euo pipefail

cd "$(dirname "$0")/.."
VENV="${IR_VENV:-.venv}"
PY="$VENV/bin/python"
OUT=bags
# Rendering talks no DDS, but keep any ROS traffic private and local anyway.
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-87}"

BAGS=(labels_still labels_orbit labels_distorted gasket object3d)
for name in "${BAGS[@]}"; do
    rm -f "$OUT/$name.mcap" "$OUT/$name.ground_truth.json"
done
rm -f "$OUT"/models/*.yaml

render() { "$PY" -m invariant_recognition render "$@" --out "$OUT"; }

# The 15 labels of the model-base benchmark, 1-3 per frame, over clutter.
MODEL_BASE_15=pair_01,pair_02,pair_03,pair_04,pair_05,pair_06,pair_07,pair_08,pair_09,pair_10,pair_11,pair_12,pair_13,concentric_01,ring_01

render still --name labels_still --labels "$MODEL_BASE_15" --per-frame 1-3 --frames 18 --seed 1 \
    --slant-max 50 --distance 0.3,0.6 --background clutter --blur 0.8 --noise 2

# A smooth orbit around one label: slant 40 degrees, azimuth -70..70, distance 0.30 -> 0.42 m.
render trajectory --name labels_orbit --label pair_03 --path orbit --frames 24 --seed 2 \
    --slant 40 --azimuth-start -70 --azimuth-span 140 --distance 0.30 --distance-end 0.42 \
    --background light-clutter --blur 0.6 --noise 1

# A lens with barrel distortion (plumb_bob): edges must be undistorted before fitting.
render still --name labels_distorted --labels pair_06,pair_10,ring_01,concentric_01 --per-frame 1-2 --frames 8 --seed 3 --distance 0.3,0.55 \
    --distortion plumb_bob:-0.25,0.08,0.0005,-0.0005,0 --background light-clutter --blur 0.7 --noise 1

# Gaskets (non-conic outlines with circular holes), 1-2 per frame.
render still --name gasket --labels gasket_flange,gasket_hex,gasket_tri,gasket_oval --per-frame 1-2 --frames 12 --seed 4 \
    --slant-max 45 --distance 0.3,0.5 --background clutter --blur 0.7 --noise 1.5

# 3-D objects: two planes at 60 degrees with labels, two planes at 90 degrees with rings.
render still --name object3d --labels wedge_60,circles_90 --per-frame 1-2 --frames 12 --seed 5 \
    --slant-max 25 --distance 0.35,0.55 --background light-clutter --blur 0.7 --noise 1.5

du -ch "$OUT"/*.mcap "$OUT"/*.json "$OUT"/models | tail -n 1
