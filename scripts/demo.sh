#!/usr/bin/env bash
# The README's main job on a fresh machine: the robot reacting to a person, as a video.
#
#   1. scripts/setup-python.sh (the venv with MuJoCo and the text encoder all-MiniLM-L6-v2, and
#      the Debian GL packages for offscreen rendering), then the same build as scripts/test.sh
#      (cargo build --workspace --all-targets);
#   2. the MuJoCo sidecar (python -m symoflow_sim, sim/) as a separate process: the OP3 on its
#      emulated Dynamixel bus (a pty, out/demo/op3-bus) in lock-step, playing the bundled
#      partner daemon/configs/partners/wave.npy on simulation time and publishing it to the
#      daemon over zenoh (tcp/127.0.0.1:17447), recording a trajectory;
#   3. the daemon, `symoflow run --config daemon/configs/op3-sim.toml`, for --duration seconds;
#   4. stops the sidecar (it writes its report and the trajectory), renders out/demo/demo.mp4
#      (python -m symoflow_sim.render) and prints what happened.
# --mock runs the old demo instead: the daemon alone on the mock OP3 (daemon/configs/op3-mock.toml),
# no simulator, no video.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$PWD"

usage() {
  cat <<'EOF'
Usage: scripts/demo.sh [--duration S] [--mock] [--prompt TEXT] [--quiet] [--log-format text|json]
                       [-- MORE_SYMOFLOW_RUN_OPTIONS...]

The robot reacting to a person: the MuJoCo sidecar (OP3 on an emulated Dynamixel bus, playing
the bundled partner daemon/configs/partners/wave.npy) and the daemon against it for S seconds,
then a video of the run.

  --duration S         how long the daemon runs, s (default 20, or $DURATION)
  --mock               the daemon alone on the mock OP3 (daemon/configs/op3-mock.toml): no
                       simulator, no video
  --prompt TEXT        override the config's prompt (passed to symoflow run)
  --quiet              no live status line (passed to symoflow run)
  --log-format F       text or json (passed to symoflow run)
  -h, --help           this text
  -- ARGS...           anything after -- goes to `symoflow run` as is

Writes out/demo-report.json (the daemon's report) and, without --mock, under out/demo/:
demo.mp4 (the video), demo-sim-report.json (the sidecar's report), demo-trajectory.npz,
sidecar.log, render.log.
Environment: SYMOFLOW_CACHE (default ~/.cache/symoflow), SYMOFLOW_SKIP_GL_PACKAGES=1 (see
scripts/setup-python.sh), DURATION (default of --duration).
EOF
}

die() {
  echo "demo: error: $*" >&2
  exit 1
}

DURATION="${DURATION:-20}"
MOCK=0
PROMPT=""
RUN_ARGS=()
while [ $# -gt 0 ]; do
  case "$1" in
    -h | --help) usage; exit 0 ;;
    --duration) [ $# -ge 2 ] || { echo "demo: --duration needs a value" >&2; exit 2; }
      DURATION="$2"; shift 2 ;;
    --duration=*) DURATION="${1#*=}"; shift ;;
    --mock) MOCK=1; shift ;;
    --prompt) [ $# -ge 2 ] || { echo "demo: --prompt needs a value" >&2; exit 2; }
      PROMPT="$2"; RUN_ARGS+=(--prompt "$2"); shift 2 ;;
    --prompt=*) PROMPT="${1#*=}"; RUN_ARGS+=(--prompt "$PROMPT"); shift ;;
    --quiet) RUN_ARGS+=(--quiet); shift ;;
    --log-format) [ $# -ge 2 ] || { echo "demo: --log-format needs a value" >&2; exit 2; }
      RUN_ARGS+=(--log-format "$2"); shift 2 ;;
    --log-format=*) RUN_ARGS+=("$1"); shift ;;
    --) shift; RUN_ARGS+=("$@"); break ;;
    *) echo "demo: unknown option '$1' (scripts/demo.sh --help lists them)" >&2; exit 2 ;;
  esac
done
[[ "$DURATION" =~ ^[0-9]+([.][0-9]+)?$ ]] && [[ ! "$DURATION" =~ ^0+([.]0+)?$ ]] \
  || { echo "demo: --duration '$DURATION' is not a positive number of seconds" >&2; exit 2; }

export SYMOFLOW_CACHE="${SYMOFLOW_CACHE:-$HOME/.cache/symoflow}"
T0=$SECONDS
NSTEPS=5
[ "$MOCK" = 0 ] || NSTEPS=3

echo "demo: [1/$NSTEPS] Python venv (scripts/setup-python.sh)"
scripts/setup-python.sh || die "scripts/setup-python.sh failed"
PY="$ROOT/.venv/bin/python"
echo "demo: [2/$NSTEPS] build (cargo build --workspace --all-targets)"
cargo build --workspace --all-targets || die "cargo build failed"
BIN="$ROOT/target/debug/symoflow"
[ -x "$BIN" ] || die "no $BIN after the build"

OUT="$ROOT/out/demo"
mkdir -p "$OUT/run"
# The daemon's control socket lives here, not in the user's runtime dir: a daemon already
# running on this machine does not stop the demo.
export SYMOFLOW_RUNTIME_DIR="$OUT/run"
DAEMON_REPORT="$ROOT/out/demo-report.json"
rm -f "$DAEMON_REPORT"

# The daemon runs in the background under timeout (its own process group): the INT/TERM traps
# hand a Ctrl-C to it (timeout relays the signal) and wait for its clean stop (torque off over
# the bus the sidecar still serves) before the EXIT trap stops the sidecar.
DAEMON_PID=""
stop_daemon() { # $1: the signal to relay
  [ -n "$DAEMON_PID" ] || return 0
  kill -"$1" "$DAEMON_PID" 2>/dev/null || true
  for _ in $(seq 150); do # 15 s
    kill -0 "$DAEMON_PID" 2>/dev/null || break
    sleep 0.1
  done
  if kill -0 "$DAEMON_PID" 2>/dev/null; then
    echo "demo: the daemon did not stop within 15 s; killing it" >&2
    kill -KILL "$DAEMON_PID" 2>/dev/null || true
  fi
  wait "$DAEMON_PID" 2>/dev/null || true
  DAEMON_PID=""
}
trap 'echo; echo "demo: interrupted; stopping" >&2; stop_daemon INT; exit 130' INT
trap 'echo "demo: terminated; stopping" >&2; stop_daemon TERM; exit 143' TERM
trap 'stop_daemon TERM' EXIT

# Daemon exit status -> message; the status itself is what the script exits with.
run_daemon() {
  local config="$1" rc=0
  # Bounded: the daemon stops itself after --duration; 60 s of grace, then TERM (KILL 10 s later).
  timeout -k 10 "$(awk -v d="$DURATION" 'BEGIN { printf "%d", d + 60 }')" \
    "$BIN" run --config "$config" --duration "$DURATION" --report "$DAEMON_REPORT" \
    ${RUN_ARGS[@]+"${RUN_ARGS[@]}"} &
  DAEMON_PID=$!
  wait "$DAEMON_PID" || rc=$?
  DAEMON_PID=""
  if [ "$rc" = 124 ] || [ "$rc" = 137 ]; then
    echo "demo: error: the daemon did not stop within 60 s of its --duration $DURATION" >&2
  elif [ "$rc" != 0 ]; then
    echo "demo: error: the daemon exited with status $rc" >&2
  fi
  return "$rc"
}

if [ "$MOCK" = 1 ]; then
  echo "demo: [3/$NSTEPS] the daemon on the mock OP3 for $DURATION s (daemon/configs/op3-mock.toml)"
  rc=0
  run_daemon daemon/configs/op3-mock.toml || rc=$?
  [ "$rc" = 0 ] || exit "$rc"
  echo
  echo "demo: done in $((SECONDS - T0)) s; the daemon's report: out/demo-report.json"
  exit 0
fi

CONFIG="daemon/configs/op3-sim.toml"
PORT=17447 # must match partner.zenoh.connect of $CONFIG
LINK="$OUT/op3-bus" # must match driver.port of $CONFIG (resolved against its folder)
READY="$OUT/sidecar.ready"
TRAJ="$OUT/demo-trajectory.npz"
SIM_REPORT="$OUT/demo-sim-report.json"
VIDEO="$OUT/demo.mp4"
SIDECAR_LOG="$OUT/sidecar.log"
RENDER_LOG="$OUT/render.log"
CAPTION="${PROMPT:-One person waves, and the other waves back.}"
TITLE="symoflow: the OP3 (MuJoCo) reacts to a person waving"

# A previous run's files must not pass for this one's (the link too: the sidecar replaces it,
# but a stale one must not be taken for the new bus).
rm -f "$LINK" "$READY" "$TRAJ" "$SIM_REPORT" "$VIDEO" "$SIDECAR_LOG" "$RENDER_LOG"

"$PY" - "$PORT" <<'EOF' || die "tcp/127.0.0.1:$PORT is taken (another demo or zenoh router running?): the sidecar publishes the partner there; stop it and re-run"
import socket, sys
s = socket.socket()
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # a previous run's TIME_WAIT is no owner
try:
    s.bind(("127.0.0.1", int(sys.argv[1])))
    s.listen()
except OSError:
    sys.exit(1)
EOF

SIDECAR_PID=""
stop_sidecar() { # TERM, wait up to 15 s for its report and trajectory, then KILL
  [ -n "$SIDECAR_PID" ] || return 0
  if kill -0 "$SIDECAR_PID" 2>/dev/null; then
    kill -TERM "$SIDECAR_PID" 2>/dev/null || true
    for _ in $(seq 150); do
      kill -0 "$SIDECAR_PID" 2>/dev/null || break
      sleep 0.1
    done
    if kill -0 "$SIDECAR_PID" 2>/dev/null; then
      echo "demo: the sidecar did not stop within 15 s of SIGTERM; killing it" >&2
      kill -KILL "$SIDECAR_PID" 2>/dev/null || true
    fi
  fi
  local rc=0
  wait "$SIDECAR_PID" 2>/dev/null || rc=$?
  SIDECAR_PID=""
  rm -f "$READY"
  return "$rc"
}
cleanup() {
  stop_daemon TERM
  stop_sidecar >/dev/null 2>&1 || true
}
trap cleanup EXIT

echo "demo: [3/$NSTEPS] the MuJoCo sidecar (python -m symoflow_sim): OP3 on an emulated Dynamixel bus $LINK, lock-step, partner wave.npy published on tcp/127.0.0.1:$PORT (log $SIDECAR_LOG)"
# In its own session (setsid): a Ctrl-C reaches the daemon, which stops the robot over the bus
# the sidecar still serves; the EXIT trap stops the sidecar after it. Bounded even if this
# script is killed: --duration-s.
(
  cd sim
  exec setsid "$PY" -m symoflow_sim --robot op3 --scene fixed --lock-step \
    --dynamixel-pty "$LINK" \
    --partner-file ../daemon/configs/partners/wave.npy --partner-loop \
    --partner-listen "tcp/127.0.0.1:$PORT" \
    --partner-position 1.2,0,0 --partner-yaw 3.141592653589793 --cue-frame 43 \
    --partner-caption "$CAPTION" \
    --record-trajectory "$TRAJ" --report "$SIM_REPORT" --ready-file "$READY" \
    --duration-s "$(awk -v d="$DURATION" 'BEGIN { printf "%d", d + 100 }')"
) >"$SIDECAR_LOG" 2>&1 </dev/null &
SIDECAR_PID=$!

for _ in $(seq 300); do # 30 s
  [ -e "$READY" ] && break
  if ! kill -0 "$SIDECAR_PID" 2>/dev/null; then
    rc=0; wait "$SIDECAR_PID" || rc=$?; SIDECAR_PID=""
    echo "demo: the sidecar exited with status $rc before it was ready; its output:" >&2
    sed 's/^/  | /' "$SIDECAR_LOG" >&2
    die "the MuJoCo sidecar did not start"
  fi
  sleep 0.1
done
if [ ! -e "$READY" ]; then
  echo "demo: the sidecar is not ready after 30 s; its output:" >&2
  sed 's/^/  | /' "$SIDECAR_LOG" >&2
  die "the MuJoCo sidecar did not start"
fi
[ -L "$LINK" ] || die "the sidecar is ready but $LINK is not there"

echo "demo: [4/$NSTEPS] the daemon for $DURATION s against it ($CONFIG)"
rc=0
run_daemon "$CONFIG" || rc=$?
if [ "$rc" != 0 ]; then
  echo "demo: the sidecar's output (last 20 lines of $SIDECAR_LOG):" >&2
  tail -n 20 "$SIDECAR_LOG" | sed 's/^/  | /' >&2
  exit "$rc"
fi

src=0
stop_sidecar || src=$?
if [ "$src" != 0 ] || [ ! -f "$SIM_REPORT" ] || [ ! -f "$TRAJ" ]; then
  echo "demo: the sidecar's output (last 20 lines of $SIDECAR_LOG):" >&2
  tail -n 20 "$SIDECAR_LOG" | sed 's/^/  | /' >&2
  die "the sidecar exited with status $src; report $( [ -f "$SIM_REPORT" ] && echo written || echo missing), trajectory $( [ -f "$TRAJ" ] && echo written || echo missing)"
fi

echo "demo: [5/$NSTEPS] rendering the video $VIDEO (MuJoCo offscreen, log $RENDER_LOG)"
R0=$SECONDS
render() {
  (cd sim && MUJOCO_GL="$1" "$PY" -m symoflow_sim.render --trajectory "$TRAJ" --out "$VIDEO" \
    --title "$TITLE" --close-up) >>"$RENDER_LOG" 2>&1 </dev/null
}
if ! render egl; then
  echo "demo: rendering with MUJOCO_GL=egl failed; trying osmesa" | tee -a "$RENDER_LOG" >&2
  if ! render osmesa; then
    tail -n 20 "$RENDER_LOG" | sed 's/^/  | /' >&2
    die "the render failed (see $RENDER_LOG)"
  fi
fi
[ -s "$VIDEO" ] || die "the render wrote no $VIDEO"
RENDER_S=$((SECONDS - R0))

echo
echo "== What the simulator measured (out/demo/demo-sim-report.json) =="
"$PY" - "$SIM_REPORT" <<'EOF' || die "cannot read $SIM_REPORT"
import json, sys
r = json.load(open(sys.argv[1]))
p = r.get("partner") or {}
sep = p.get("separation") or {}
def num(v, fmt):
    return "n/a" if v is None else format(v, fmt)
lat = p.get("reaction_latency_s")
print(f"  reaction: the robot started moving {num(lat, '.2f')} s after the person's cue"
      if lat is not None else "  reaction: the robot did not move after the person's cue")
pair = sep.get("min_pair")
cs = p.get("contacts") or []
print(f"  closest approach robot-person: {num(sep.get('min_m'), '.3f')} m"
      + (f" ({pair[0]} - the person's {pair[1]})" if pair else ""))
print("  contacts robot-person: " + ("none" if not cs else ", ".join(
    f"{c.get('robot_body')}-{c.get('partner')} at {num(c.get('first_s'), '.2f')} s"
    + (" (allowed)" if c.get("allowed") else "") for c in cs)))
print(f"  joint-limit violations: {r.get('limit_violations')}; "
      f"self-collision contacts: {r.get('self_collision_contacts')}")
print(f"  tracking error (worst joint, RMS): {num(r.get('tracking_rms_error_rad_max'), '.4f')} rad")
EOF
echo
echo "demo: done in $((SECONDS - T0)) s (render $RENDER_S s)"
echo "  video:                 out/demo/demo.mp4"
echo "  the daemon's report:   out/demo-report.json"
echo "  the sidecar's report:  out/demo/demo-sim-report.json (trajectory out/demo/demo-trajectory.npz, log out/demo/sidecar.log)"
