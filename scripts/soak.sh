#!/usr/bin/env bash
# Soak (not in CI): the daemon drives the OP3 in the MuJoCo sidecar over its Dynamixel bus at
# 500 Hz for 10 minutes, the partner looping the bundled wave at 120 Hz over zenoh, and writes
# out/soak/soak.json: control ticks and missed ticks (goal < 0.1 %), the sidecar's joint-limit
# violations, self-contacts and contacts with the person (goal 0), the daemon's resident memory
# sampled every 5 s (bounded: the last minute's peak against the first minute's), partner
# frames and drops, engine hops and overruns, command latency, the sidecar's real-time factor.
# --bus zenoh: the same OP3 through JointState over zenoh (the daemon does not wait for the
# sidecar's answer there, as it does on the Dynamixel bus).
# The daemon is the release binary (target/release/symoflow, built first); --dev: the dev one.
# Usage: scripts/soak.sh [--minutes M] [--control-hz HZ] [--input-hz HZ] [--bus dynamixel|zenoh] [--dev]
set -euo pipefail
cd "$(dirname "$0")/.."

minutes=10
control_hz=500
input_hz=120
bus=dynamixel
profile=release
while [ $# -gt 0 ]; do
  case "$1" in
    --minutes) minutes="${2:?--minutes needs a value}"; shift 2 ;;
    --control-hz) control_hz="${2:?--control-hz needs a value}"; shift 2 ;;
    --input-hz) input_hz="${2:?--input-hz needs a value}"; shift 2 ;;
    --bus) bus="${2:?--bus needs a value}"; shift 2 ;;
    --dev) profile=debug; shift ;;
    -h|--help) sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "soak: unknown option '$1' (--help for usage)" >&2; exit 2 ;;
  esac
done
for v in "$minutes" "$control_hz" "$input_hz"; do
  if ! [[ "$v" =~ ^[0-9]+([.][0-9]+)?$ ]]; then
    echo "soak: '$v' is not a positive number" >&2
    exit 2
  fi
done
case "$bus" in
  dynamixel|zenoh) ;;
  *) echo "soak: --bus $bus: dynamixel or zenoh" >&2; exit 2 ;;
esac
# One physics step (2 ms) per control tick at 500 Hz; 5 at 100 Hz.
steps=$(python3 -c "import sys; r=float(sys.argv[1]); s=round(1.0/r/0.002); print(s if s>=1 and abs(s*0.002-1.0/r)<1e-9 else 0)" "$control_hz")
if [ "$steps" = 0 ]; then
  echo "soak: --control-hz $control_hz is not a whole number of 2 ms physics steps (50, 100, 125, 250, 500 ...)" >&2
  exit 2
fi

scripts/setup-python.sh
if [ "$profile" = release ]; then
  cargo build --release -p symoflow-daemon --bin symoflow
else
  cargo build --workspace --all-targets
fi
venv="${SYMOFLOW_VENV:-.venv}"; case "$venv" in /*) ;; *) venv="$PWD/$venv" ;; esac
out="$PWD/out/soak"
rm -rf "$out"
mkdir -p "$out/run"
port=$("$venv/bin/python" -c "import socket; s=socket.socket(); s.bind(('127.0.0.1', 0)); print(s.getsockname()[1])")
duration_s=$(python3 -c "import sys; print(float(sys.argv[1]) * 60)" "$minutes")

cat > "$out/op3-soak.toml" <<EOF
[robot]
name = "op3"
mode = "upper_body"

[partner]
source = "zenoh"
position_m = [1.2, 0.0, 0.0]
yaw_rad = 3.141592653589793
face_robot = true

[partner.zenoh]
connect = ["tcp/127.0.0.1:$port"]

[model]
prompt = "One person waves, and the other waves back."

[control]
rate_hz = $control_hz
# The control thread under SCHED_FIFO (root here; else an rtprio limit): the sidecar and the
# model share these cores with it.
realtime_priority = 80

EOF
if [ "$bus" = dynamixel ]; then
  cat >> "$out/op3-soak.toml" <<EOF
[driver]
kind = "dynamixel"
port = "$out/op3-bus"
stop_action = "disable_torque"
EOF
  sidecar_bus=(--dynamixel-pty "$out/op3-bus" --partner-listen "tcp/127.0.0.1:$port")
else
  cat >> "$out/op3-soak.toml" <<EOF
[driver]
kind = "zenoh"
namespace = "/op3"
encoding = "cdr"
session = { connect = ["tcp/127.0.0.1:$port"] }
stop_action = "damp"
EOF
  sidecar_bus=(--zenoh --zenoh-listen "tcp/127.0.0.1:$port" --zenoh-namespace /op3
               --zenoh-feedback-encoding cdr)
fi

pids=()
cleanup() { for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done; }
trap cleanup EXIT

(cd sim && exec "$venv/bin/python" -m symoflow_sim --robot op3 --scene fixed --lock-step \
  --steps-per-sync "$steps" "${sidecar_bus[@]}" \
  --partner-file ../daemon/configs/partners/wave.npy --partner-loop \
  --partner-rate-hz "$input_hz" \
  --partner-position 1.2,0,0 --partner-yaw 3.141592653589793 --cue-frame 43 \
  --allowed-contact r_el_link:right_wrist --trajectory-hz 10 \
  --report "$out/sidecar-report.json" --ready-file "$out/sidecar.ready" \
  --duration-s "$(python3 -c "print($duration_s + 120)")") > "$out/sidecar.log" 2>&1 &
sidecar=$!
pids+=("$sidecar")
for _ in $(seq 1 300); do [ -e "$out/sidecar.ready" ] && break; sleep 0.1; done
if [ ! -e "$out/sidecar.ready" ]; then
  echo "soak: the sidecar was not ready within 30 s:" >&2
  cat "$out/sidecar.log" >&2
  exit 1
fi

echo "soak: $minutes min, $bus bus, control $control_hz Hz, partner $input_hz Hz; figures in $out/soak.json"
SYMOFLOW_RUNTIME_DIR="$out/run" "target/$profile/symoflow" run --config "$out/op3-soak.toml" \
  --duration "$duration_s" --report "$out/daemon-report.json" --quiet \
  > "$out/daemon.log" 2>&1 &
daemon=$!
pids+=("$daemon")
: > "$out/rss.tsv"
start=$(date +%s)
while kill -0 "$daemon" 2>/dev/null; do
  rss=$(ps -o rss= -p "$daemon" 2>/dev/null | tr -d ' ' || true)
  [ -n "$rss" ] && printf '%s\t%s\n' "$(( $(date +%s) - start ))" "$rss" >> "$out/rss.tsv"
  sleep 5
done
status=0
wait "$daemon" || status=$?
kill -TERM "$sidecar" 2>/dev/null || true
for _ in $(seq 1 150); do kill -0 "$sidecar" 2>/dev/null || break; sleep 0.1; done

"$venv/bin/python" - "$out" "$status" "$minutes" "$control_hz" "$input_hz" "$bus" "$profile" <<'EOF'
import json, pathlib, sys

out, status = pathlib.Path(sys.argv[1]), int(sys.argv[2])
minutes, control_hz, input_hz = float(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
bus, profile = sys.argv[6], sys.argv[7]
d = json.loads((out / "daemon-report.json").read_text())
s = json.loads((out / "sidecar-report.json").read_text())
rss = [tuple(map(float, l.split("\t"))) for l in (out / "rss.tsv").read_text().split("\n") if l]
first = [kb for t, kb in rss if t <= 60]
last = [kb for t, kb in rss if t >= rss[-1][0] - 60] if rss else []
c, i, e = d["control"], d["input"], d["engine"]
ticks, missed = c["ticks"], c["missed_ticks"]
fig = {
    "minutes": minutes, "bus": bus, "control_hz": control_hz, "input_hz": input_hz,
    "daemon_profile": profile,
    "daemon_exit_status": status, "daemon_exit": d.get("exit"),
    "control_ticks": ticks, "missed_ticks": missed,
    "missed_ticks_percent": 100.0 * missed / ticks if ticks else None,
    "missed_ticks_goal_percent": 0.1,
    "command_latency_ms": c["command_latency_ms"], "tick_jitter_ms": c["tick_jitter_ms"],
    "interventions": c["safety"]["interventions"],
    "partner_received": i["received"], "partner_ingested": i["ingested"], "partner_drops": i["drops"],
    "engine_hops": e["hops"], "engine_overruns": e["overruns"], "hop_ms": e["hop_ms"],
    "engine_resyncs": e.get("resyncs"),
    "control_realtime_priority": c.get("realtime_priority"),
    "control_realtime_error": c.get("realtime_error"),
    "control_states": c.get("state"),
    "rss_mb_first_minute_max": max(first) / 1024 if first else None,
    "rss_mb_last_minute_max": max(last) / 1024 if last else None,
    "rss_mb_samples": [[t, kb / 1024] for t, kb in rss],
    "daemon_peak_rss_mb": d.get("peak_rss_mb"),
    "sidecar_limit_violations": s["limit_violations"],
    "sidecar_self_collision_steps": s["self_collision_steps"],
    "sidecar_disallowed_contacts": s["partner"]["disallowed_contacts"],
    "sidecar_min_separation_m": s["partner"]["separation"]["min_m"],
    "sidecar_tracking_rms_error_rad_max": s["tracking_rms_error_rad_max"],
    "sidecar_real_time_factor": s["real_time_factor"],
    "sidecar_sim_time_s": s["sim_time_s"],
}
(out / "soak.json").write_text(json.dumps(fig, indent=2))
print(json.dumps({k: v for k, v in fig.items() if k != "rss_mb_samples"}, indent=2))
ok = (status == 0 and fig["missed_ticks_percent"] is not None and fig["missed_ticks_percent"] < 0.1
      and s["limit_violations"] == 0 and s["partner"]["disallowed_contacts"] == 0)
print(f"soak: {'within' if ok else 'OUTSIDE'} its goals; {out / 'soak.json'}")
sys.exit(0 if ok else 1)
EOF
