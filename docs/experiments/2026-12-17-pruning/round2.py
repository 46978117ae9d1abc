"""Round 2 of the add-back (forward selection by groups), on the code of commit 0cb8da5:
variants built from the pruned defaults plus sets of the removed keys at their old
defaults, paired with the pruned defaults and with the old defaults on the same seeds."""
import json, sys, time
from types import SimpleNamespace
from core.config import Config, with_key
from trials.batch import TrialTask, run_trials
from trials.ablation import compare
import boxfish_native

REMOVED = {"cca.via_paths": False, "cca.prefer_clear_path": False, "cca.formation_m": 0.0, "cca.role_margin_m": 0.0,
  "cca.reach_penalty": 0.0, "control.push_angle_gain": 0.0, "control.push_line_gain": 0.0, "control.run_in_m": 0.0,
  "control.run_in_blocked_m": 0.0, "control.arrive_gain": 0.0, "control.curve_speed_factor": 0.0, "control.give_way_m": 0.0,
  "control.make_room": False}
G = {
  "final": ["control.run_in_m", "control.run_in_blocked_m", "control.arrive_gain"],
  "nfp": ["cca.via_paths", "cca.prefer_clear_path", "control.make_room"],
  "line": ["control.push_line_gain"], "angle": ["control.push_angle_gain"],
  "two": ["control.give_way_m", "cca.formation_m"],
  "roles": ["cca.role_margin_m", "cca.reach_penalty"],
  "arcs": ["control.curve_speed_factor"],
}
spec = json.loads(sys.argv[1])          # {"name": ["group", ...], ...}
n = int(sys.argv[2])
pr = json.load(open("/tmp/heldout/new.json")); od = json.load(open("/tmp/heldout/old.json"))
seed0 = pr["seed"]
pruned_rs = [SimpleNamespace(**r) for r in pr["per_trial"][:n]]
old_rs = [SimpleNamespace(**r) for r in od["per_trial"][:n]]
old = Config.default()
pruned = old
for k, v in REMOVED.items():
    pruned = with_key(pruned, k, v)
variants = {}
for name, groups in spec.items():
    c = pruned
    for g in groups:
        for k in G[g]:
            sec, f = k.split(".")
            c = with_key(c, k, getattr(getattr(old, sec), f))
    variants[name] = c
seeds = list(range(seed0, seed0 + n))
tasks = [TrialTask(c, s) for c in variants.values() for s in seeds]
def prog(d, t, r):
    if d % 100 == 0: print(f"{d}/{t}", file=sys.stderr, flush=True)
t0 = time.time()
res = run_trials(tasks, workers=2, progress=prog)
by = {name: res[i * n:(i + 1) * n] for i, name in enumerate(variants)}
out = {"command": f"python addback3.py '{sys.argv[1]}' {n}", "code": "0cb8da5", "build": boxfish_native.state(),
       "seeds": [seed0, seed0 + n - 1], "wall_s": round(time.time() - t0, 1), "groups": G, "spec": spec,
       "vs_pruned": {name: compare(pruned_rs, rs) for name, rs in by.items()},
       "vs_old": {name: compare(old_rs, rs) for name, rs in by.items()},
       "per_trial": {name: [[r.success, round(r.time_s, 3)] for r in rs] for name, rs in by.items()}}
print(json.dumps(out, indent=1))
