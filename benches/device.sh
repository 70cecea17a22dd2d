#!/usr/bin/env bash
# The device benchmark: one markdown table of the wgpu backend on the GPU at
# hand (adapter and driver, copy bandwidth, uniform D3Q19 f32 MLUPS at 128^3,
# 256^3 and the largest cube that fits, the Fig. 5 scene with and without
# smoke and vorticity, a 512x512 frame, CPU vs GPU, the paper's Table 1 row),
# printed and written to target/device-bench.md. See docs/performance.md.
#
#   benches/device.sh                 # on a machine with a GPU (a few minutes)
#   benches/device.sh --tiny          # tiny sizes, seconds on lavapipe (CI)
#   LBM_BIN=path/to/lbm benches/device.sh   # a prebuilt binary, no cargo
#
# Pick the adapter with WGPU_ADAPTER_NAME (a substring of its name) or
# WGPU_BACKEND (vulkan, ...); extra arguments go to `lbm bench-device`.
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${LBM_BIN:-}"
if [ -z "$bin" ]; then
    cargo build --release -p lbm-cli --features gpu
    bin=target/release/lbm
fi
mkdir -p target
out=target/device-bench.md
for a in "$@"; do
    if [ "$a" = "--out" ]; then out=""; fi
done
if [ -n "$out" ]; then
    exec "$bin" bench-device --out "$out" "$@"
fi
exec "$bin" bench-device "$@"
