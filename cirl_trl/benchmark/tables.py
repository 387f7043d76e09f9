"""``results.json`` as tables in the paper's layouts (markdown, success in percent)."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from cirl_trl.benchmark.paper import (
    ABLATIONS,
    REWARD_SCALE,
    TABLE1,
    TABLE3,
    TABLE4,
    TASK_TITLES,
)
from cirl_trl.envs.conditions import ALL_CONDITIONS, CONDITIONS
from cirl_trl.evaluation.infractions import INFRACTION_KINDS

Results = Mapping[str, Mapping[str, Mapping[str, Mapping[str, Any]]]]
"""``{method: {condition: {task: cell}}}``, the layout of ``results.json``."""

METHOD_TITLES = {"autopilot": "Autopilot", "mp": "MP", "mp_oracle": "MP (true labels)",
                 "il": "IL", "rl_scratch": "RL (scratch)", "rl_a3c": "RL (A3C)", "cirl": "CIRL"}
COMPLETION_NOTE = (
    "Route completion: (initial - final distance to the goal) / initial, CARLA's "
    "episodes_completion. Driving score: the CARLA Leaderboard's, route completion x 0.50 "
    "per pedestrian collision x 0.60 per vehicle collision x 0.65 per static collision, "
    "collisions counted in every task (TownBench has no traffic lights or stop signs). "
    "Means over each cell's episodes.")
INFRACTIONS_NOTE = (
    "Infractions counted as CARLA 0.8.4's benchmark metrics count them: a rise of the "
    "measurement by more than a threshold over frames_skip frames, then frames_recount "
    "frames before the next; collisions only in Nav. dynamic (0 elsewhere).")
TABLE3_CONDITIONS = ("new_town_path2", "new_town_weather2", "new_path", "new_weather2")
TABLE4_CONDITIONS = ("weathers_town1", "weathers_town2")


def method_title(method: str) -> str:
    return METHOD_TITLES.get(method, method)


def _pct(value: float | None) -> str:
    return "" if value is None else f"{100 * value:.0f}"


def _markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def _tasks_in(results: Results, conditions: Sequence[str]) -> list[str]:
    return [t for t in TASK_TITLES
            if any(t in r.get(c, {}) for r in results.values() for c in conditions)]


def _conditions_in(results: Results, names: Sequence[str]) -> list[str]:
    return [c for c in names if any(c in r for r in results.values())]


def _grid(results: Results, conditions: Sequence[str],
          cell: Callable[[str, str, str], str]) -> str:
    """Rows: tasks; columns: each condition x each method, as the paper's Table 1."""
    columns = [(c, m) for c in conditions for m in results if c in results[m]]
    header = ["Task", *(f"{ALL_CONDITIONS[c].title}<br>{method_title(m)}" for c, m in columns)]
    rows = [[TASK_TITLES[t], *(cell(m, c, t) for c, m in columns)]
            for t in _tasks_in(results, conditions)]
    return _markdown(header, rows)


def _rate(results: Results, keys: Sequence[str] = ("success_rate",)
          ) -> Callable[[str, str, str], str]:
    """A cell's figures ``keys`` in percent, joined by " / "; blank where the cell or a
    figure is missing (results written before route completion was scored)."""
    def cell(method: str, condition: str, task: str) -> str:
        found = results[method].get(condition, {}).get(task)
        if found is None or any(k not in found for k in keys):
            return ""
        return " / ".join(_pct(found[k]) for k in keys)
    return cell


def table1(results: Results) -> str:
    """Success % on CoRL2017's four conditions, in the layout of the paper's Table 1."""
    return _grid(results, _conditions_in(results, tuple(CONDITIONS)), _rate(results))


def completion_table(results: Results) -> str:
    """Route completion % / CARLA Leaderboard driving score % on CoRL2017's four conditions,
    in Table 1's layout."""
    return _grid(results, _conditions_in(results, tuple(CONDITIONS)),
                 _rate(results, ("route_completion", "driving_score")))


def table3(results: Results) -> str:
    """Success % on the new paths and New weather2 (the paper's Table 3)."""
    return _grid(results, _conditions_in(results, TABLE3_CONDITIONS), _rate(results))


def table4(results: Results, task: str = "navigation") -> str:
    """Success % of ``task`` per weather, in the training town and the new town (Table 4)."""
    weathers = list(ALL_CONDITIONS[TABLE4_CONDITIONS[0]].weathers)
    rows = []
    for method, by_condition in results.items():
        for condition in TABLE4_CONDITIONS:
            found = by_condition.get(condition, {}).get(task)
            if found is not None:
                rows.append([f"{method_title(method)} ({ALL_CONDITIONS[condition].title})",
                             *(_pct(found["by_weather"][w]["success_rate"])
                               if w in found["by_weather"] else "" for w in weathers)])
    return _markdown([f"{TASK_TITLES[task]} task", *weathers], rows)


def infractions_table(by_condition: Mapping[str, Mapping[str, Any]]) -> str:
    """Km driven per infraction of each kind, per condition and task (blank: none), with
    the km driven and the mean speed."""
    rows = []
    for condition, cells in by_condition.items():
        for task, cell in cells.items():
            speed = cell.get("average_speed_kmh")
            rows.append([ALL_CONDITIONS[condition].title, TASK_TITLES[task],
                         f"{cell['distance_km']:.2f}", "" if speed is None else f"{speed:.1f}",
                         *("" if cell["km_per_infraction"][k] is None
                           else f"{cell['km_per_infraction'][k]:.3g}" for k in INFRACTION_KINDS)])
    return _markdown(["Condition", "Task", "km driven", "km/h", *INFRACTION_KINDS], rows)


def results_markdown(results: Results, nocrash: bool = False) -> str:
    """``results.md``: every table the results hold, and the episodes behind each cell."""
    protocol = "NoCrash (any collision fails)" if nocrash else "CoRL2017 (collisions counted)"
    parts = [f"# Success rate (%) on TownBench, {protocol}"]
    if _conditions_in(results, tuple(CONDITIONS)):
        parts += ["## CoRL2017 conditions (the paper's Table 1)", table1(results),
                  "## Route completion / driving score (%), CoRL2017 conditions",
                  COMPLETION_NOTE, completion_table(results)]
    if _conditions_in(results, TABLE3_CONDITIONS):
        parts += ["## New paths and New weather2 (the paper's Table 3)", table3(results)]
    if _conditions_in(results, TABLE4_CONDITIONS):
        parts += ["## Navigation per weather (the paper's Table 4)", table4(results)]
    for method, by_condition in results.items():
        episodes = sorted({cell["episodes"] for cells in by_condition.values()
                           for cell in cells.values()})
        # results scored before the out-of-reach end have no count: every failure drove on
        cut = sum(cell.get("out_of_reach_episodes", 0) for cells in by_condition.values()
                  for cell in cells.values())
        ended = (f" {cut} failed episode{'s' * (cut != 1)} ended once the goal was out of "
                 "reach: their km and infractions are those driven until then." if cut else "")
        parts += [f"## {method_title(method)}: km driven per infraction",
                  f"Episodes per cell: {', '.join(map(str, episodes))}. {INFRACTIONS_NOTE}"
                  f"{ended}", infractions_table(by_condition)]
    return "\n\n".join(parts) + "\n"


def paper_table1(conditions: Sequence[str] = tuple(CONDITIONS)) -> str:
    """The paper's Table 1, for side-by-side reading."""
    paper = {m: {c: {t: {"success_rate": v / 100} for t, v in cells.items()}
                 for c, cells in by_condition.items()} for m, by_condition in TABLE1.items()}
    return _grid(paper, list(conditions), _rate(paper))


def paper_table3() -> str:
    paper = {"cirl": {c: {t: {"success_rate": v / 100} for t, v in cells.items()}
                      for c, cells in TABLE3.items()}}
    return _grid(paper, list(TABLE3_CONDITIONS), _rate(paper))


def paper_table4() -> str:
    paper = {"cirl": {c: {"navigation": {"by_weather": {w: {"success_rate": v / 100}
                                                         for w, v in cells.items()}}}
                      for c, cells in TABLE4.items()}}
    return table4(paper)


ABLATION_TITLES = {
    "none": "CIRL", "steer_reward_off": "CIRL w/o steer reward",
    "demo_replay": "CIRL w/ demo replay", "more_steps": "CIRL more simulation steps",
    "reward_x10": "rewards x10", "reward_div10": "rewards /10",
    "no_speed_reward": "w/o speed reward",
    "no_offroad_collision_reward": "w/o off-road & collision reward",
}


def _ablation_table(results: Mapping[str, Results], rows: Sequence[str],
                    conditions: Sequence[str], paper: Mapping[str, Mapping[str, int]],
                    task: str) -> str:
    header = ["Method (One turn)", *(f"{ALL_CONDITIONS[c].title}<br>TownBench / paper"
                                      for c in conditions)]
    body = []
    for name in rows:
        if name not in results:
            continue
        cells = next(iter(results[name].values()))  # the one method of that run
        body.append([ABLATION_TITLES.get(name, name), *(
            f"{_pct(cells[c][task]['success_rate']) if task in cells.get(c, {}) else ''}"
            f" / {paper.get(name, {}).get(c, '')}" for c in conditions)])
    return _markdown(header, body)


def ablation_tables(results: Mapping[str, Results], task: str = "one_turn") -> str:
    """The paper's Table 5 (One turn, 4 conditions) and Table 7 (reward scale, One turn in
    the new town, old and new weather) from ``{ablation: results.json}``."""
    return "\n\n".join([
        "## Components (the paper's Table 5)",
        _ablation_table(results, ("steer_reward_off", "demo_replay", "more_steps", "none"),
                        tuple(CONDITIONS), ABLATIONS, task),
        "## Reward scale (the paper's Table 7)",
        _ablation_table(results, ("none", "reward_x10", "reward_div10", "no_speed_reward",
                                  "no_offroad_collision_reward"),
                        ("new_town", "new_town_weather"), REWARD_SCALE, task),
    ])


__all__ = [
    "ablation_tables",
    "completion_table",
    "infractions_table",
    "method_title",
    "paper_table1",
    "paper_table3",
    "paper_table4",
    "perception_table",
    "results_markdown",
    "seeds_table",
    "table1",
    "table3",
    "table4",
]


def perception_table(iou: Mapping[str, Mapping[str, Any]], results: Results,
                     method: str = "mp") -> str:
    """MP's segmentation quality (mean IoU on held-out frames) beside its success per task,
    for each condition both were measured in."""
    scored = results.get(method, {})
    tasks = [t for t in TASK_TITLES if any(t in scored.get(c, {}) for c in iou)]
    header = ["Condition", "mean IoU", "frames", *(f"{TASK_TITLES[t]} (%)" for t in tasks)]
    rows = [[ALL_CONDITIONS[c].title if c in ALL_CONDITIONS else c, f"{iou[c]['mean_iou']:.3f}",
             str(iou[c]["frames"]),
             *(_pct(scored.get(c, {}).get(t, {}).get("success_rate")) for t in tasks)]
            for c in iou]
    return _markdown(header, rows)


def _probe_rate(cells: Mapping[str, Mapping[str, Any]], tasks: Sequence[str]) -> float:
    """Success over the episodes of ``tasks`` in every condition, pooled."""
    scored = [cell for by_task in cells.values() for t, cell in by_task.items() if t in tasks]
    episodes = sum(cell["episodes"] for cell in scored)
    return sum(cell["success_rate"] * cell["episodes"] for cell in scored) / episodes


def seeds_table(probes: Mapping[str, Mapping[str, Mapping[str, Mapping[str, Any]]]]) -> str:
    """The probe per task for IL (``il``), CIRL (``cirl``) and CIRL's other RL seeds
    (``cirl_seed<k>``), then CIRL's mean over its seeds with the lowest and highest."""
    tasks = [t for t in TASK_TITLES if any(t in c for p in probes.values() for c in p.values())]
    columns = [[t] for t in tasks] + [tasks]
    cirl = [name for name in probes if name == "cirl" or name.startswith("cirl_seed")]
    titles = {"il": "IL", "cirl": "CIRL (train_cirl)",
              **{n: f"CIRL, rl.seed={n.removeprefix('cirl_seed')}" for n in cirl[1:]}}
    rows = [[titles.get(name, name), *(f"{100 * _probe_rate(probes[name], c):.1f}"
                                       for c in columns)] for name in probes]
    if len(cirl) > 1:
        spread = [[100 * _probe_rate(probes[n], c) for n in cirl] for c in columns]
        rows.append([f"CIRL, mean of {len(cirl)} seeds (lowest - highest)",
                     *(f"{sum(v) / len(v):.1f} ({min(v):.1f} - {max(v):.1f})" for v in spread)])
    episodes = sum(cell["episodes"] for cells in next(iter(probes.values())).values()
                   for cell in cells.values())
    return _markdown(["Policy", *(TASK_TITLES[t] for t in tasks), f"all ({episodes} episodes)"],
                     rows)
