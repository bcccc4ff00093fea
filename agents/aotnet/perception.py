"""The suite's `obs_mode="aot"` provider: an env in, the AOT vector out (same encoding as `aot_gt`).

`aot_envs.env.AOT_PROVIDERS["aot"]` names `agents.aotnet.perception:perceive`; the env calls it once
per reset, after rendering the goal clouds. It runs `agents.aotnet.perceive.perceive` on the env's
`cloud_initial` / `cloud_final` and `camera_eye` with the shipped weights and encodes the result with
`aot_envs.observations.encode_aot`. The full `Perception` record (confidences, `low_confidence`,
latency) is left on the env as `env.aot_perception` for agents that want it. Where a goal cloud is
empty (`cloud_valid` 0: the camera saw nothing of the object) the vector is zeros and
`env.aot_perception` is None.

Limits are encoded as (0, estimated range): the joint's motion from the initial to the final
state, radians or metres. For a prismatic joint the pivot slot holds the moving part's centroid.
"""

from __future__ import annotations

import numpy as np
import torch

from agents.aotnet.perceive import Perception, load_default_model
from agents.aotnet.perceive import perceive as perceive_clouds


def perception_to_vector(p: Perception, part_centroid: np.ndarray) -> np.ndarray:
    """Encode a Perception as the suite's (D,) AOT vector."""
    from aot_envs.observations import aot_vector_layout, encode_aot

    if p.geometric is None:
        raise RuntimeError("obs_mode='aot' needs the geometric network: ship agents/aotnet/weights/geometric.pt "
                           "(python -m agents.aotnet.train --net geometric --export-to agents/aotnet/weights)")
    k = p.kinematic
    pivot = k.pivot.numpy() if k.pivot is not None else part_centroid
    return encode_aot(aot_vector_layout(), p.geometric.template, p.geometric.params.numpy(), p.geometric.pose.numpy(),
                      k.template, k.axis.numpy(), pivot, np.array([0.0, k.range_estimate], np.float32))


def perceive(env) -> np.ndarray:
    """AOT vector (D,) of the env's target part, from its goal clouds (see the module docstring)."""
    base = getattr(env, "unwrapped", env)
    base = getattr(base, "sim_env", base)  # the gymnasium wrapper's ManiSkill task
    valid = np.asarray(getattr(base, "cloud_valid", [1.0, 1.0]))
    if (valid < 0.5).any():
        # The camera saw nothing of the object: nothing to perceive. As for the clouds themselves
        # (zeros), the observation's `cloud_valid` says so, and the vector is zeros, never NaN.
        from aot_envs.observations import aot_vector_layout

        base.aot_perception = None
        return np.zeros(aot_vector_layout().dim, np.float32)
    initial = torch.as_tensor(np.asarray(base.cloud_initial), dtype=torch.float32)
    final = torch.as_tensor(np.asarray(base.cloud_final), dtype=torch.float32)
    eye = torch.as_tensor(np.asarray(base.camera_eye), dtype=torch.float32)
    p = perceive_clouds(initial, final, load_default_model(), eye=eye)
    base.aot_perception = p
    moving = initial[p.moving_mask] if p.moving_mask is not None and p.moving_mask.any() else initial
    return perception_to_vector(p, moving.mean(0).numpy())
