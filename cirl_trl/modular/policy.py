"""The modular pipeline as a torchrl policy: segmentation, then the rules.

``ModularPolicy`` reads what the other policies read (the camera ``image``, ``speed`` and
``command``) plus ``steer``, the steering it applied last step (the car's own odometry),
and carries the rules' state in ``mp_state`` from step to step, anew where ``is_init``
marks an episode's first step. With a segmentation net the labels are predicted from the
image (the MP baseline, ``method=mp``); without one it reads the renderer's ``labels`` (an
env with ``labels: true``): the rules on perfect perception, which tells the rules' failures
from perception's. On the forward camera the labels are mapped onto the ground first
(``birds_eye``), so the same rules drive.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from cirl_trl.envs.forward_camera import ForwardCamera
from cirl_trl.envs.town_env import POLICY_HZ
from cirl_trl.evaluation.episodes import INIT_KEY
from cirl_trl.modular.birds_eye import BirdsEyeView, birds_eye_geometry
from cirl_trl.modular.rules import (
    FORWARD_SETTINGS,
    CameraGeometry,
    RuleDriver,
    RuleSettings,
    initial_state,
)
from cirl_trl.modular.segmentation import SegmentationNet, fold_batch_norms, predict_labels

STATE_KEY = "mp_state"


class ModularPolicy(TensorDictModuleBase):
    """Perception (``net``, its batch norms folded and its convolutions in ``precision``, or
    the renderer's labels if None) followed by ``RuleDriver``."""

    def __init__(self, camera: Mapping[str, Any], net: SegmentationNet | None = None,
                 settings: RuleSettings | None = None, dt_s: float = 1 / POLICY_HZ,
                 precision: str = "float32") -> None:
        super().__init__()
        # the rules read the top-down camera's map; a forward camera's is mapped onto the
        # same ground, in finer cells
        geometry = CameraGeometry(int(camera["height_px"]), int(camera["width_px"]),
                                  float(camera["m_per_px"]), float(camera["ego_row_fraction"]))
        forward = camera["kind"] == "forward"
        if forward:
            geometry = birds_eye_geometry(geometry)
        self.birds_eye = (BirdsEyeView(ForwardCamera(**camera["forward"]), geometry)
                          if forward else None)
        if settings is None and forward:
            settings = FORWARD_SETTINGS
        self.driver = RuleDriver(geometry, settings, dt_s)
        self.net = None if net is None else fold_batch_norms(net)
        self.precision = precision
        self.in_keys = ["image" if net is not None else "labels", "speed", "command", "steer"]
        self.out_keys = ["action", STATE_KEY]

    def labels(self, td: TensorDictBase) -> np.ndarray:
        """The top-down label map of every env: (n, H, W) ints."""
        if self.net is None:
            labels = td.get("labels").cpu().numpy()
        else:
            labels = predict_labels(self.net, td.get("image").cpu(),
                                    precision=self.precision).numpy()
        return labels if self.birds_eye is None else self.birds_eye(labels)

    @torch.no_grad()
    def forward(self, td: TensorDictBase) -> TensorDictBase:
        n = td.batch_size[0] if td.batch_dims else 1
        flat = td.reshape(n)
        labels = self.labels(flat)
        state = (flat.get(STATE_KEY).cpu().numpy().copy() if STATE_KEY in flat
                 else initial_state(n))
        if INIT_KEY in flat:  # a town whose episode begins drives from the rules' first state
            begins = flat.get(INIT_KEY).reshape(n).cpu().numpy()
            state[begins] = initial_state(int(begins.sum()))
        speed = flat.get("speed").reshape(n).cpu().numpy()
        command = flat.get("command").reshape(n).cpu().numpy()
        steer = flat.get("steer").reshape(n).cpu().numpy()
        actions = self.driver.act(labels, speed, command, steer, state)
        td.set("action", torch.from_numpy(actions).reshape(*td.batch_size, 3))
        td.set(STATE_KEY, torch.from_numpy(state).reshape(*td.batch_size, -1))
        return td
