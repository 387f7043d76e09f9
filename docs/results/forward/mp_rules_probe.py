"""``python docs/results/forward/mp_rules_probe.py '{"exit_m": 11.5}'``: MP's rules on true
labels, forward camera, with ``RuleSettings`` overrides (JSON): One turn and Navigation of
the probe (training town and new town, pose pairs 0-5, ClearNoon and WetNoon)."""
import json
import sys

from cirl_trl.envs.town_env import TownEnv
from cirl_trl.evaluation.episodes import run_episodes
from cirl_trl.modular.policy import ModularPolicy
from cirl_trl.modular.rules import RuleSettings


def main() -> None:
    overrides = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
    camera = {**TownEnv.default_config()["camera"], "kind": "forward"}
    config = {"terminate_on_collision": False, "labels": True, "camera": camera}
    episodes = [{"town": town, "task": task, "pose_index": p, "weather": w}
                for town in ("town1", "town2") for task in ("one_turn", "navigation")
                for w in ("ClearNoon", "WetNoon") for p in range(6)]
    out = run_episodes(ModularPolicy(camera, settings=RuleSettings(**overrides)), config, episodes,
                       envs_per_worker=12, workers=2, progress=False)
    cells = {}
    for e, o in zip(episodes, out, strict=True):
        cells.setdefault((e["town"], e["task"]), []).append(o["success"])
    print(overrides, {f"{t}/{k}": f"{100 * sum(v) / len(v):.0f}" for (t, k), v in cells.items()},
          "mean", f"{100 * sum(o['success'] for o in out) / len(out):.1f}", flush=True)


if __name__ == "__main__":
    main()
