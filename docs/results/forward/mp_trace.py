"""``python docs/results/forward/mp_trace.py town1 navigation 1 ClearNoon [POLICY]``: one episode
of MP on the forward camera, traced step by step (EXPERIMENTS E35).

``POLICY``: ``mp_oracle`` (the rules on true labels, the default) or a perception policy
(``mp_forward``). Prints whether the episode succeeded, the first step that is off the road
or hits something, the 60 steps before it (every third), and each change of command or
manoeuvre: the rules' state (manoeuvre, its junction distance, the lane estimate's weight)
beside the env's measurements and the car's true pose."""
import itertools
import sys

import torch
from tensordict import TensorDict

from cirl_trl.benchmark.policies import load_policy
from cirl_trl.envs.town_env import POLICY_HZ, TownEnv
from cirl_trl.modular.policy import STATE_KEY
from cirl_trl.modular.rules import STATE_FIELDS


def main() -> None:
    town, task, pose, weather = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    spec = sys.argv[5] if len(sys.argv) > 5 else "mp_oracle"
    camera = {**TownEnv.default_config()["camera"], "kind": "forward"}
    env = TownEnv({"terminate_on_collision": False, "labels": True, "camera": camera,
                   "town": town, "task": task, "weather": weather})
    policy = load_policy(spec, env.config).module
    obs, _ = env.reset(seed=0, options={"pose_index": pose})
    td = TensorDict({}, batch_size=[1])
    rows, steer = [], 0.0
    for t in range(int(env.budget_s * POLICY_HZ) + 1):
        td.update({"labels": torch.from_numpy(obs["labels"][None]).long(),
                   "image": torch.from_numpy(obs["image"][None]),
                   "speed": torch.tensor([[float(obs["speed"][0])]]),
                   "command": torch.tensor([[obs["command"]]]),
                   "steer": torch.tensor([[steer]])})
        action = policy(td).get("action")[0].numpy()
        obs, _, terminated, truncated, info = env.step(action)
        steer = float(action[0])
        state = dict(zip(STATE_FIELDS, td.get(STATE_KEY)[0].tolist(), strict=True))
        rows.append({"t": t, "command": int(obs["command"]), "manoeuvre": int(state["manoeuvre"]),
                     "junction_m": round(state["junction_m"], 1),
                     "lane_weight": int(state["lane_weight"]),
                     "speed_kmh": round(float(info["speed_kmh"]), 1), "steer": round(steer, 2),
                     "offroad": round(float(info["offroad_fraction"]), 2),
                     "static": bool(info["collision_static"]),
                     "x_m": round(float(env.ego.position[0]), 1),
                     "y_m": round(float(env.ego.position[1]), 1),
                     "heading_rad": round(float(env.ego.heading), 2),
                     "to_goal_m": round(float(info["distance_to_goal_m"]), 1)})
        if terminated or truncated:
            break
    print("success", bool(info["success"]), "steps", len(rows))
    first = next((r for r in rows if r["offroad"] > 0.2 or r["static"]), None)
    print("first step off the road or against something:", first)
    if first:
        for r in rows[max(0, first["t"] - 60):first["t"] + 1:3]:
            print(r)
    print("changes of command or manoeuvre:")
    for before, r in itertools.pairwise(rows):
        if (before["manoeuvre"], before["command"]) != (r["manoeuvre"], r["command"]):
            print(r)


if __name__ == "__main__":
    main()
