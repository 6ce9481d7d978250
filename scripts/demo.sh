#!/usr/bin/env bash
# The hybrid-fleet demo (PRIMAL paper, Sec. V-B) in lifelong mode: a factory floor, 2 emulated physical robots
# (emulated_agv + agv_bridge) beside 2 simulated AGVs, a third simulated AGV added through fleet/add_robot
# half-way, all shuttling between the shelving aisles and the work cell (maps/factory-errands.tasks.json) for
# a fixed number of steps, planning online with the shipped PRIMAL model, the rescue planner (LaCAM) taking
# robots that stall.  Prints throughput, goals reached per robot and the event log check.
# Expects scripts/env.sh sourced (make demo does it).  DEMO_OUT=DIR picks the output folder.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${DEMO_OUT:-/tmp/primal-fleet-demo}
mkdir -p "$out"
rm -f "$out/summary.json" "$out/events.jsonl" "$out/fleet.rrd"
# Its own domain, so that nothing else on the machine joins the scene.
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-42}
start=$(date +%s.%N)
ros_ws/install/primal_bringup/lib/primal_bringup/fleet_bringup \
    --map maps/factory-40x30.map --tasks maps/factory-errands.tasks.json --physical 2 \
    --join robot_4:4,10:13,18:34,8:13,21:34,8:13,18:34,8@50 --rescue --stall-steps 16 \
    --decision-mode sample --seed 0 --step-timeout 5 \
    --summary "$out/summary.json" --event-log "$out/events.jsonl" --rrd "$out/fleet.rrd" \
    > "$out/bringup.log" 2>&1 || { tail -40 "$out/bringup.log"; exit 1; }
end=$(date +%s.%N)
grep '^fleet_bringup:' "$out/bringup.log"
python - "$out" "$start" "$end" <<'PY'
import json, sys
out, start, end = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
s = json.load(open(f"{out}/summary.json"))
print(f"\nfactory demo: {s['goals_reached']} goals in {s['steps']} steps, throughput {s['throughput']:.3f} "
      f"goals/step; {end - start:.1f} s wall time (start-up included); {len(s['rescues'])} rescues, "
      f"policy step share {s['policy_step_share']:.2f}")
print(f"{'robot':10} {'kind':10} {'start':>8} {'goals':>6} {'final':>8} {'moves':>6} {'failed':>6}")
starts = {}
for line in open(f"{out}/events.jsonl"):
    e = json.loads(line)
    if e["event"] == "add_robot":
        starts.setdefault(e["robot_id"], e["cell"])
for r in s["robots"]:
    c = lambda d: f"({d['x']},{d['y']})"
    print(f"{r['robot_id']:10} {r['kind']:10} {c(starts[r['robot_id']]):>8} {r['goals_reached']:>6} {c(r['cell']):>8} "
          f"{r['moves']:>6} {r['failed_moves']:>6}")
lat = s["step_latency"]
print(f"planner latency per step: median {lat.get('median_ms', 0):.1f} ms, max {lat.get('max_ms', 0):.1f} ms")
PY
python scripts/check_event_log.py "$out/events.jsonl" --summary "$out/summary.json" || echo "demo: the event log check above failed"
echo "Rerun recording: $out/fleet.rrd (replay: rerun $out/fleet.rrd); logs and summary in $out"
