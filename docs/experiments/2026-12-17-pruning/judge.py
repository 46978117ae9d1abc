"""The judgement on fresh seeds (50000-50399, never used to choose): the old defaults
(commit 0cb8da5), the chosen configuration B2 = the pruned defaults with the pushing aim
(push_line_gain, push_angle_gain) and the NFP planning (via_paths, prefer_clear_path,
make_room) restored, and B3 = B2 with the final approach (run_in_m, run_in_blocked_m,
arrive_gain) restored too. Decision rule fixed before the run: B2 is adopted unless it
is worse than the old defaults with McNemar p < 0.05; then B3 unless it is; then the old
defaults."""
import json, sys, time
from core.config import Config, with_key
from trials.batch import TrialTask, run_trials
from trials.ablation import compare
import boxfish_native
REMOVED = {"cca.via_paths": False, "cca.prefer_clear_path": False, "cca.formation_m": 0.0, "cca.role_margin_m": 0.0,
  "cca.reach_penalty": 0.0, "control.push_angle_gain": 0.0, "control.push_line_gain": 0.0, "control.run_in_m": 0.0,
  "control.run_in_blocked_m": 0.0, "control.arrive_gain": 0.0, "control.curve_speed_factor": 0.0, "control.give_way_m": 0.0,
  "control.make_room": False}
B2 = ["control.push_line_gain", "control.push_angle_gain", "cca.via_paths", "cca.prefer_clear_path", "control.make_room"]
B3 = B2 + ["control.run_in_m", "control.run_in_blocked_m", "control.arrive_gain"]
seed0, n = int(sys.argv[1]), int(sys.argv[2])
old = Config.default()
def build(keep):
    c = old
    for k, v in REMOVED.items():
        if k not in keep: c = with_key(c, k, v)
    return c
variants = {"old defaults": old, "B2": build(B2), "B3": build(B3)}
seeds = list(range(seed0, seed0 + n))
tasks = [TrialTask(c, s) for c in variants.values() for s in seeds]
def prog(d, t, r):
    if d % 100 == 0: print(f"{d}/{t}", file=sys.stderr, flush=True)
t0 = time.time()
res = run_trials(tasks, workers=2, progress=prog)
by = {name: res[i * n:(i + 1) * n] for i, name in enumerate(variants)}
out = {"command": f"python judge.py {seed0} {n}", "code": "0cb8da5", "build": boxfish_native.state(),
       "seeds": [seed0, seed0 + n - 1], "wall_s": round(time.time() - t0, 1),
       "vs_old": {name: compare(by["old defaults"], rs) for name, rs in by.items()},
       "B3_vs_B2": compare(by["B2"], by["B3"]),
       "per_trial": {name: [[r.success, round(r.time_s, 3)] for r in rs] for name, rs in by.items()}}
print(json.dumps(out, indent=1))
