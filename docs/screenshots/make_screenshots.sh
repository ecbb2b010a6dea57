#!/bin/sh
# How the screenshots in docs/screenshots/ were made (2026-12-16, this 2-core VM, no GPU).
# rerun_replay_50_drones_tick120*.png:
# a 50-drone mission, its MCAP replayed into Rerun up to tick 120, and Rerun's native viewer under Xvfb on
# Mesa's software Vulkan (apt-get install xvfb mesa-vulkan-drivers; the GL backend lacks R32Float targets).
set -eu
OUT=${1:-/tmp/emberswarm-shot}
mkdir -p "$OUT"
.venv/bin/emberswarm run --algo hg --drones 50 --ticks 200 --grid 300 --seed 0 --drones-per-process 25 \
    --out "$OUT/run" --quiet
.venv/bin/python - "$OUT" <<'PY'
import sys
from recording.replay import wire_samples
from recording.rerun_sink import RerunSink, blueprint, new_recording
out = sys.argv[1]
rec = new_recording(None)
rec.save(f"{out}/tick120.rrd", default_blueprint=blueprint())
sink = RerunSink(rec)
for key, payload, ns in wire_samples(f"{out}/run/mission.mcap"):
    sink.handle(key, payload, ns)
    if sink.tick is not None and sink.tick >= 120:
        break
sink.close()
rec.flush()
PY
xvfb-run -a -s "-screen 0 1600x900x24" .venv/bin/rerun --renderer vulkan --window-size 1600x900 \
    --screenshot-to "$OUT/shot.png" "$OUT/tick120.rrd"

# rerun_plain_mcap_50_drones_tick120.png and docs/results/view/plain_mcap_transform_graph.json: the same
# mission.mcap opened by Rerun's own MCAP loader (default views), paused at tick 120, in the headless viewer.
.venv/bin/python docs/screenshots/headless_viewer_shots.py plain "$OUT/run/mission.mcap" "$OUT/plain.png" \
    --tick 120 --graph "$OUT/plain_transform_graph.json"

# rerun_live_view_50_drones.png: `run --view` (10 ticks/s), the headless viewer on its gRPC stream after ~20 s.
.venv/bin/emberswarm run --algo heuristic --drones 50 --ticks 300 --grid 300 --sync realtime --hz 10 \
    --drones-per-process 25 --view --out "$OUT/live" > "$OUT/live.log" 2>&1 &
sleep 8
.venv/bin/python docs/screenshots/headless_viewer_shots.py live rerun+http://127.0.0.1:9876/proxy "$OUT/live.png" \
    --after 12
wait
