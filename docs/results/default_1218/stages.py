"""``python docs/results/default_1218/stages.py STAGE...``: chosen stages of the default pipeline
(and the partial rescorings) run into runs/pipeline/default through the pipeline's own
run_stage, so that each gets its stage.json record."""
import sys
from pathlib import Path

from cirl_trl.config import PresetSchema
from cirl_trl.pipeline import Stage, pipeline_stages, run_stage
from cirl_trl.schema import defaults

RUN = Path("runs/pipeline/default")
preset = defaults(PresetSchema)
stages = {s.name: s for s in pipeline_stages(preset, RUN)}
town1_nd = ["conditions=[training,new_weather]", "tasks=[navigation_dynamic]",
            "videos.per_condition=0"]
town2 = ["conditions=[new_town,new_town_weather]"]
extra = {
    "score_il_town1_nd": Stage("score_il_town1_nd", "evaluate", "rescore/il_town1_nd",
                               ["policy=il", *town1_nd]),
    "score_cirl_town1_nd": Stage("score_cirl_town1_nd", "evaluate", "rescore/cirl_town1_nd",
                                 ["policy=cirl", *town1_nd]),
    "score_mp_town1_nd": Stage("score_mp_town1_nd", "evaluate", "rescore/mp_town1_nd",
                               ["policy=mp", *town1_nd]),
    "score_mp_town2": Stage("score_mp_town2", "evaluate", "rescore/mp_town2",
                            ["policy=mp", *town2]),
    "score_autopilot_town2_videos": Stage("score_autopilot_town2_videos", "evaluate",
                                          "rescore/autopilot_town2",
                                          ["policy=autopilot", *town2]),
    "score_il_town2": Stage("score_il_town2", "evaluate", "rescore/il_town2",
                            ["policy=il", *town2]),
    "score_cirl_town2": Stage("score_cirl_town2", "evaluate", "rescore/cirl_town2",
                              ["policy=cirl", *town2]),
}
for name in sys.argv[1:]:
    stage = extra.get(name) or stages[name]
    # for time: a failed episode drives its whole budget
    if name in ("score_rl_scratch", "score_rl_a3c"):
        stage = Stage(stage.name, stage.recipe, stage.directory, [*stage.overrides, "poses=5"])
    print(run_stage(stage, RUN, "recipes", echo=False), flush=True)
