#!/usr/bin/env bash
# A long live session: the fixture clip looped to an hour (or MINUTES) with `uip` sensor noise,
# replayed at 60 Hz over loopback with 10 % datagram loss into `ultrapose live --record`. Prints
# a Markdown report: peak memory, latency (arrival to pose ready) per minute, and every frame
# of the stream accounted for in the file (posed, or marked as a gap):
#   benches/live-soak.sh [MINUTES] > soak.md
# Needs a release build, GNU time and the Python `mcap` and `protobuf` packages (as CI installs).
set -euo pipefail
cd "$(dirname "$0")/.."
bin=./target/release/ultrapose
minutes=${1:-60}
clip=tests/data/motion/cmu/bvh_iclone/06/06_01.bvh.gz
[ -x "$bin" ] || { echo "live-soak: $bin missing: run cargo build --release" >&2; exit 1; }
[ -x /usr/bin/time ] || { echo "live-soak: /usr/bin/time missing: apt install time" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$bin" synth "$clip" --noise uip --loop-to-seconds $((minutes * 60)) -o "$work/source.mcap" > /dev/null
port=$(python3 -c 'import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
/usr/bin/time -f "%M %e %U %S" -o "$work/time" \
  "$bin" live --listen "127.0.0.1:$port" --record "$work/live.mcap" --idle-timeout 5 > "$work/live.log" 2>&1 &
live=$!
sleep 3
"$bin" replay "$work/source.mcap" --to "127.0.0.1:$port" --loss 0.1 --seed 1 > "$work/replay.log"
wait "$live"
python3 benches/live_soak_report.py "$work/live.mcap" "$work/live.log" "$work/replay.log" "$work/time" \
  "benches/live-soak.sh $minutes" "$(git rev-parse --short HEAD)" "$(nproc)" $((minutes * 3600))
