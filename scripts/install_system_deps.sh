#!/usr/bin/env bash
# The two system packages handoff uses besides a Rust toolchain (Debian/Ubuntu names):
#   ffmpeg       its programs decode and encode video for `handoff import video|lerobot` and
#                `handoff export lerobot` (run as programs: nothing links against them);
#   libhdf5-dev  the HDF5 C library behind `handoff import robomimic` (cargo feature
#                `robomimic`, on by default; `--no-default-features` builds without it).
# and, with `--wgpu-test`, Mesa's software Vulkan for the test of the `wgpu` feature on a
# machine without a GPU (nothing else needs it):
#   mesa-vulkan-drivers, libvulkan1   lavapipe and the Vulkan loader.
# Installs what is missing; does nothing when all are there.
set -euo pipefail
missing=()
command -v ffmpeg >/dev/null && command -v ffprobe >/dev/null || missing+=(ffmpeg)
pkg-config --exists hdf5 2>/dev/null || [ -e /usr/include/hdf5/serial/hdf5.h ] || missing+=(libhdf5-dev pkg-config)
if [ "${1:-}" = "--wgpu-test" ]; then
  ls /usr/share/vulkan/icd.d/lvp_icd.*.json >/dev/null 2>&1 || missing+=(mesa-vulkan-drivers)
  ldconfig -p 2>/dev/null | grep -q libvulkan.so.1 || missing+=(libvulkan1)
fi
[ ${#missing[@]} -eq 0 ] && exit 0
sudo=""
[ "$(id -u)" -ne 0 ] && sudo="sudo"
echo "installing ${missing[*]}"
$sudo apt-get update -qq
DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq "${missing[@]}" >/dev/null
