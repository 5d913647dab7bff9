#!/usr/bin/env bash
# Benchmark figures from the end-to-end scenarios (tests/tests/scenarios.rs: the daemon and the
# MuJoCo sidecar as separate processes): runs them RUNS times (default 3) and writes, per
# scenario, the medians over the runs to out/bench/scenarios.json:
#   partner cue -> robot reaction onset (s, measured by the sidecar; goal <= 0.3), the
#   daemon's command latency p50 / p99 (ms), supervisor interventions per minute, the
#   sidecar's real-time factor, missed control ticks.
# Usage: scripts/bench-scenarios.sh [RUNS]. Wants an idle machine (the daemon runs on the wall
# clock); the figures are measurements, never test assertions.
set -euo pipefail
cd "$(dirname "$0")/.."

case "${1:-}" in
  -h|--help) sed -n '2,9p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
esac
runs="${1:-3}"
if ! [[ "$runs" =~ ^[1-9][0-9]*$ ]]; then
  echo "bench-scenarios: RUNS must be a positive integer, got '$runs'" >&2
  exit 2
fi

if [ -x scripts/setup-python.sh ]; then scripts/setup-python.sh; fi
cargo build --workspace --all-targets
out=out/bench
raw="$out/scenario-runs"
rm -rf "$raw"
mkdir -p "$raw"
failed=0
for i in $(seq 1 "$runs"); do
  echo "== scenarios, run $i of $runs"
  if ! SYMOFLOW_SCENARIO_FIGURES="$PWD/$raw/run$i" \
      cargo nextest run --workspace --no-fail-fast -E 'binary(scenarios)'; then
    failed=1
  fi
done

venv="${SYMOFLOW_VENV:-.venv}"
"$venv/bin/python" - "$raw" "$out/scenarios.json" "$runs" <<'EOF'
import json, pathlib, platform, statistics, sys

raw, dest, runs = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), int(sys.argv[3])
by = {}
for f in sorted(raw.glob("run*/*.json")):
    by.setdefault(f.stem, []).append(json.loads(f.read_text()))

def med(values):
    v = [x for x in values if isinstance(x, (int, float))]
    return statistics.median(v) if v else None

cpu = "unknown"
try:
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            cpu = line.split(":", 1)[1].strip()
            break
except OSError:
    pass
scenarios = {}
for name, rs in by.items():
    scenarios[name] = {
        "runs": len(rs),
        "robot": rs[0]["robot"],
        "reaction_latency_s_median": med(r["reaction_latency_s"] for r in rs),
        "reaction_latency_s_all": [r["reaction_latency_s"] for r in rs],
        "robot_motion_in_second_before_cue_rad_median":
            med(r["robot_motion_in_second_before_cue_rad"] for r in rs),
        "command_latency_ms_p50_median": med(r["command_latency_ms"]["p50"] for r in rs),
        "command_latency_ms_p99_median": med(r["command_latency_ms"]["p99"] for r in rs),
        "interventions_per_minute_median": med(r["interventions_per_minute"] for r in rs),
        "sidecar_real_time_factor_median": med(r["sidecar_real_time_factor"] for r in rs),
        "missed_ticks_median": med(r["missed_ticks"] for r in rs),
        "hop_ms_p50_median": med(r["hop_ms"]["p50"] for r in rs if r.get("hop_ms")),
        "min_separation_m_median": med(r["min_separation_m"] for r in rs),
        "self_collision_steps_all": [r["self_collision_steps"] for r in rs],
    }
reactions = [s["reaction_latency_s_median"] for n, s in scenarios.items()
             if not n.startswith("fault-") and s["reaction_latency_s_median"] is not None]
summary = {
    "machine": {"cpu": cpu, "cores": __import__("os").cpu_count(), "python": platform.python_version()},
    "runs": runs,
    "reaction_onset_goal_s": 0.3,
    "reaction_onset_s_median_over_scenarios": med(reactions),
    "scenarios": scenarios,
}
dest.parent.mkdir(parents=True, exist_ok=True)
dest.write_text(json.dumps(summary, indent=2))
print(f"{dest}: {len(scenarios)} scenarios x {runs} runs")
for n, s in sorted(scenarios.items()):
    lat = s["reaction_latency_s_median"]
    print(f"  {n:<28} onset {'-' if lat is None else f'{lat * 1000:.0f} ms':>7}  "
          f"cmd p50/p99 {s['command_latency_ms_p50_median'] or 0:.2f}/"
          f"{s['command_latency_ms_p99_median'] or 0:.2f} ms  "
          f"interventions {s['interventions_per_minute_median'] or 0:.1f}/min  "
          f"RTF {s['sidecar_real_time_factor_median'] or 0:.2f}")
EOF
exit "$failed"
