#!/usr/bin/env bash
# A live session with a session key, fed the demo recording twice (20 s), once quietly and once
# while datagrams signed with the wrong key arrive from 65 536 loopback source addresses
# (127.1.0.0/16) for the whole session: the session's peak resident memory, its longest status
# line, its end-to-end latency and the CPU it used, side by side. The flood's sender runs on the
# same machine and takes CPU from the session: the session's own CPU says what the flood costs it.
#   benches/hostile-flood.sh
# Needs a release build (cargo build --release) and python3.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=./target/release/ultrapose
[ -x "$bin" ] || { echo "hostile-flood: $bin missing: run cargo build --release" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"; kill $(jobs -p) 2>/dev/null || true' EXIT
printf 'a lab shared secret, 32 bytes!!!' > "$work/key"
port=19871

flood() {
  python3 - "$port" <<'EOF'
import hashlib, hmac, socket, struct, sys, time
port = int(sys.argv[1])
head = b"UPOS" + bytes([2, 2]) + struct.pack("<HIQBBHQ", 1, 0, time.time_ns(), 0, 0, 1, 1)
datagram = head + hmac.new(b"someone else's key, 32 bytes!!!!", head, hashlib.sha256).digest()
end, sent, i = time.time() + 20, 0, 0
# about 4 000 a second: every address at least once in the 20 s, at a rate a remote flood reaches
# without the sender taking this machine's cores from the session
while time.time() < end:
    for _ in range(40):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((f"127.1.{(i >> 8) & 255}.{i & 255}", 0))
        s.sendto(datagram, ("127.0.0.1", port))
        s.close()
        i, sent = (i + 1) % 65536, sent + 1
    time.sleep(0.01)
print(f"{sent} wrong-key datagrams from {min(sent, 65536)} addresses", file=sys.stderr)
EOF
}

# one session: its summary lines, peak RSS (MB) and longest status line (bytes)
session() {
  local with_flood=$1
  "$bin" live --listen "127.0.0.1:$port" --key "$work/key" --duration 24 > "$work/out" 2>&1 &
  local live=$!
  sleep 1
  [ "$with_flood" = 1 ] && { flood & }
  local peak=0
  ( for _ in 1 2; do "$bin" replay recordings/demo.mcap --to "127.0.0.1:$port" --key "$work/key" > /dev/null; done ) &
  local sender=$!
  while kill -0 "$live" 2>/dev/null; do
    rss=$(awk '/VmRSS/ { print int($2 / 1024) }' "/proc/$live/status" 2>/dev/null || echo 0)
    [ "${rss:-0}" -gt "$peak" ] && peak=$rss
    sleep 0.5
  done
  wait "$sender" || true
  wait || true
  local longest
  longest=$(grep '^live:' "$work/out" | awk '{ print length($0) }' | sort -n | tail -1)
  local latency
  latency=$(grep -o 'latency (capture → pose) median [0-9.]* ms' "$work/out" | grep -o '[0-9.]* ms')
  local cpu
  cpu=$(grep -o 'CPU [0-9]* % of one core' "$work/out" | grep -o '[0-9]* %')
  echo "| $([ "$with_flood" = 1 ] && echo flood || echo quiet) | ${peak} MB | ${longest:-0} bytes | ${latency:-?} | ${cpu:-?} | $(grep -o '^[0-9]* datagrams taken' "$work/out" || true) |"
}

echo "| session | peak RSS | longest status line | latency median | session CPU (of one core) | taken |"
echo "|---|---|---|---|---|---|"
session 0
session 1
