"""Which of the removed extensions does the pruned configuration lack?  Each group of
removed keys is added back to the pruned defaults and paired, seed by seed, with the
pruned defaults on the same seeds (run on the code of commit 0cb8da5, where every key
still exists; the pruned configuration there is bit-identical to the pruned code)."""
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
GROUPS = {
  "final approach (run_in_m, run_in_blocked_m, arrive_gain)": ["control.run_in_m", "control.run_in_blocked_m", "control.arrive_gain"],
  "NFP planning (via_paths, prefer_clear_path, make_room)": ["cca.via_paths", "cca.prefer_clear_path", "control.make_room"],
  "pushing aim (push_line_gain, push_angle_gain)": ["control.push_line_gain", "control.push_angle_gain"],
  "two fish (give_way_m, formation_m)": ["control.give_way_m", "cca.formation_m"],
  "roles and face (role_margin_m, reach_penalty)": ["cca.role_margin_m", "cca.reach_penalty"],
  "arcs (curve_speed_factor)": ["control.curve_speed_factor"],
}
base_json, n = sys.argv[1], int(sys.argv[2])
pruned_runs = json.load(open(base_json))
seed0 = pruned_runs["seed"]
pruned_rs = [SimpleNamespace(**r) for r in pruned_runs["per_trial"][:n]]
old = Config.default()
pruned = old
for k, v in REMOVED.items():
    pruned = with_key(pruned, k, v)
variants = {}
for name, keys in GROUPS.items():
    c = pruned
    for k in keys:
        sec, f = k.split(".")
        c = with_key(c, k, getattr(getattr(old, sec), f))
    variants["pruned + " + name] = c
seeds = list(range(seed0, seed0 + n))
assert [r.seed for r in pruned_rs] == seeds
tasks = [TrialTask(c, s) for c in variants.values() for s in seeds]
def prog(d, t, r):
    if d % 50 == 0: print(f"{d}/{t}", file=sys.stderr, flush=True)
t0 = time.time()
res = run_trials(tasks, workers=2, progress=prog)
by = {name: res[i * n:(i + 1) * n] for i, name in enumerate(variants)}
out = {"command": f"python addback2.py {base_json} {n}", "code": "0cb8da5", "build": boxfish_native.state(),
       "seeds": [seed0, seed0 + n - 1], "wall_s": round(time.time() - t0, 1),
       "pruned": compare(pruned_rs, pruned_rs),
       "variants": {name: compare(pruned_rs, rs) for name, rs in by.items()},
       "per_trial": {name: [[r.success, round(r.time_s, 3)] for r in rs] for name, rs in by.items()}}
print(json.dumps(out, indent=1))
