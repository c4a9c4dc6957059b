#!/usr/bin/env bash
# Import speed: an hour of 1080p 30 fps H.264 through `handoff import video` (bar: ≤ 10 min on
# 2 cores). The hour is a phone-like clip (testsrc2 plus sensor noise, x264 High profile with
# B-frames at ~16 Mbit/s) of MINUTES minutes, looped to an hour by stream copy, so making it
# costs one short encode. Also times plain `ffmpeg` decoding of the same file, the floor.
#
# usage: scripts/bench_import.sh [CLIP_MINUTES (default 2)] [TOTAL_MINUTES (default 60)]
# Measured on the 2-core development machine (16 Mbit/s noisy 1080p30, 2026-12-17): the hour
# imports in 971 s (16.2 min, 1735 s user, max RSS 1.6 GB); FFmpeg decoding the same file alone,
# with no filter and no output, takes 969 s (1744 s user): handoff adds 0.2 %. The decoder sets the
# pace, and on this machine it alone needs more than the 10-minute bar.
set -euo pipefail
cd "$(dirname "$0")/.."
minutes=${1:-2}
total=${2:-60}
work=${WORK:-/tmp/handoff_bench_import}
mkdir -p "$work"
clip="$work/clip_${minutes}min.mp4"
long="$work/long_${total}min.mp4"
if [ ! -f "$clip" ]; then
  echo "encoding a ${minutes}-minute 1080p30 clip ..."
  ffmpeg -v error -y -f lavfi -i "testsrc2=size=1920x1080:rate=30,noise=alls=12:allf=t" \
    -t $((minutes * 60)) -c:v libx264 -preset veryfast -profile:v high -b:v 16M -maxrate 20M -bufsize 32M \
    -pix_fmt yuv420p "$clip"
fi
if [ ! -f "$long" ]; then
  loops=$(( (total + minutes - 1) / minutes - 1 ))
  ffmpeg -v error -y -stream_loop "$loops" -i "$clip" -c copy -t $((total * 60)) "$long"
fi
ffprobe -v error -select_streams v:0 -show_entries stream=codec_name,profile,width,height,r_frame_rate,nb_frames,bit_rate \
  -of default=nw=1 "$long" | tr '\n' ' '; echo
cargo build --quiet --bin handoff
rm -rf "$work/out"
echo "handoff import video (5 Hz, 100x100):"
/usr/bin/time -f "  %e s wall, %U s user, %S s sys, max RSS %M KB" \
  target/debug/handoff import video "$long" --task bench --out "$work/out"
echo "ffmpeg decode alone (every frame, no output), the floor:"
/usr/bin/time -f "  %e s wall, %U s user" ffmpeg -v error -i "$long" -map 0:v:0 -f null -
