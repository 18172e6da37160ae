#!/usr/bin/env bash
# What a viewer across a real network link receives, per encoding.
#
# Makes two network namespaces joined by a veth pair, shapes both ends of
# the pair (default 100 Mbit/s and 10 ms each way), runs `skinwire serve`
# in one and `skinwire loadtest --link` in the other: a poster plays a
# 100k-vertex humanoid's clip at 30 poses/s to a channel and one viewer
# watches it in f32, q16 and mq16; the report gives the frames/s the viewer
# received, bytes per frame, Mbit/s and pose-to-frame latency p50/p99.
#
# Shaping uses `tc netem` (rate and delay) where the kernel has it. A kernel
# without the netem qdisc (some VMs: no sch_netem, no modules) gets the
# rate from `tbf` and no added delay, and the report's first line says so.
#
# Needs root (namespaces), iproute2. Exit 0: the runs completed and every
# frame decoded; 1: a run failed or a frame did not decode; 2: this machine
# cannot make namespaces or shape a link (the reason is printed).
#
# usage: tools/shaped-link.sh [--rate 100mbit] [--delay 10ms]
#          [--duration 10s] [--vertices 100000] [--fps 30]
#          [--encodings f32,q16,mq16] [--normals] [--json]
# The binary is $SKINWIRE, or target/release/skinwire (built if missing).
set -euo pipefail

rate=100mbit delay=10ms duration=10s vertices=100000 fps=30
encodings=f32,q16,mq16 normals=() json=no
while [ $# -gt 0 ]; do
  case "$1" in
    --rate) rate=$2; shift 2 ;;
    --delay) delay=$2; shift 2 ;;
    --duration) duration=$2; shift 2 ;;
    --vertices) vertices=$2; shift 2 ;;
    --fps) fps=$2; shift 2 ;;
    --encodings) encodings=$2; shift 2 ;;
    --normals) normals=(--normals); shift ;;
    --json) json=yes; shift ;;
    -h | --help) sed -n '2,22p' "$0"; exit 0 ;;
    *) echo "shaped-link: unknown argument $1" >&2; exit 2 ;;
  esac
done

cd "$(dirname "$0")/.."
bin=${SKINWIRE:-target/release/skinwire}
if [ ! -x "$bin" ]; then
  cargo build --release --quiet
fi
bin=$(realpath "$bin")

cannot() { echo "shaped-link: cannot run here: $*" >&2; exit 2; }
[ "$(id -u)" = 0 ] || cannot "needs root for network namespaces"
command -v ip >/dev/null && command -v tc >/dev/null || cannot "needs iproute2 (ip, tc)"

tag=$$
srv=skw-srv-$tag cli=skw-cli-$tag
vs=skws$tag vc=skwc$tag
data=$(mktemp -d)
serve_pid=
cleanup() {
  [ -n "$serve_pid" ] && kill "$serve_pid" 2>/dev/null && wait "$serve_pid" 2>/dev/null
  ip netns del "$srv" 2>/dev/null || true
  ip netns del "$cli" 2>/dev/null || true
  rm -rf "$data"
}
trap cleanup EXIT

ip netns add "$srv" 2>/dev/null || cannot "ip netns add failed (no CAP_SYS_ADMIN?)"
ip netns add "$cli"
ip link add "$vs" type veth peer name "$vc" || cannot "no veth pairs"
ip link set "$vs" netns "$srv"
ip link set "$vc" netns "$cli"
ip -n "$srv" addr add 10.77.0.1/24 dev "$vs"
ip -n "$cli" addr add 10.77.0.2/24 dev "$vc"
for ns in "$srv" "$cli"; do ip -n "$ns" link set lo up; done
ip -n "$srv" link set "$vs" up
ip -n "$cli" link set "$vc" up

# Each end shapes what it sends, so each direction gets the rate and delay.
shape() { # namespace device
  if ip netns exec "$1" tc qdisc add dev "$2" root netem rate "$rate" delay "$delay" limit 10000 2>/dev/null; then
    echo "netem"
  else
    # tbf: the rate, a 64 KiB burst, at most 50 ms of queue.
    ip netns exec "$1" tc qdisc add dev "$2" root tbf rate "$rate" burst 64kb latency 50ms \
      || cannot "neither netem nor tbf qdiscs are available"
    echo "tbf"
  fi
}
how=$(shape "$srv" "$vs")
shape "$cli" "$vc" >/dev/null
if [ "$how" = netem ]; then
  echo "link: $rate and $delay each way (tc netem) between two network namespaces"
else
  echo "link: $rate each way (tc tbf, 50 ms queue); NO added delay: this kernel has no netem qdisc"
fi

ip netns exec "$srv" "$bin" serve --data "$data" --addr 10.77.0.1:8080 >"$data/serve.log" 2>&1 &
serve_pid=$!
for _ in $(seq 100); do
  ip netns exec "$cli" "$bin" probe --url http://10.77.0.1:8080/readyz >/dev/null 2>&1 && break
  kill -0 "$serve_pid" 2>/dev/null || { cat "$data/serve.log" >&2; exit 1; }
  sleep 0.1
done

set +e
out=$(ip netns exec "$cli" "$bin" loadtest --link --url http://10.77.0.1:8080 \
  --duration "$duration" --synthetic-vertices "$vertices" --link-fps "$fps" \
  --encodings "$encodings" --json "${normals[@]}")
status=$?
set -e
[ $status = 0 ] || { echo "shaped-link: the load test failed ($status)" >&2; tail -20 "$data/serve.log" >&2; exit 1; }
if [ "$json" = yes ]; then
  printf '%s\n' "$out"
else
  python3 - "$out" <<'EOF'
import json, sys
rows = json.loads(sys.argv[1])
print(f"{'enc':<6} {'vertices':>9} {'posted/s':>9} {'frames/s':>9} {'bytes/frame':>12} {'Mbit/s':>8} {'p50 ms':>8} {'p99 ms':>8} {'skipped':>8} {'errors':>7}")
for r in rows:
    print(f"{r['encoding']:<6} {r['vertices']:>9} {r['posted_per_s']:>9.1f} {r['frames_per_s']:>9.1f} "
          f"{r['bytes_per_frame']:>12.0f} {r['mbit_per_s']:>8.1f} {r['latency_p50_ms']:>8.1f} "
          f"{r['latency_p99_ms']:>8.1f} {r['skipped']:>8} {r['decode_errors'] + r['poster_errors']:>7}")
EOF
fi
python3 -c '
import json, sys
bad = [r["encoding"] for r in json.loads(sys.argv[1]) if r["decode_errors"] or r["poster_errors"] or not r["frames_per_s"]]
sys.exit(f"shaped-link: frames failed to arrive or decode for {bad}" if bad else 0)' "$out" \
  || { echo "shaped-link: the server's last log lines:" >&2; tail -20 "$data/serve.log" >&2; exit 1; }
