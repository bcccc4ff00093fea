"""Draw what AOTNet discovered on one episode, like the paper's Fig. 4.

    python -m agents.aotnet.visualize --task OpenDoor-v0 --seed 0 --out results/discovery/OpenDoor_0.png

Three panels: the object (the env's render camera), the input clouds (initial, final, and the
segmented moving part), and the discovered AOTs over the initial cloud: the geometric AOT's mesh,
the chosen grasp frame and the fitted joint axis (or slide direction).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
import tyro


@dataclass
class VisualizeConfig:
    task: str = "OpenDoor-v0"
    """Task name (`OpenDoor`, `OpenDoor-v0` or `AOT/OpenDoor-v0`)."""
    seed: int = 0
    """Episode seed: picks the instance unless `--object-id` is given."""
    out: Path = Path("results/discovery/discovery.png")
    """Output PNG."""
    asset_source: Literal["procedural", "partnet"] = "procedural"
    dataset_dir: Path | None = None
    """PartNet-Mobility folder for `--asset-source partnet`."""
    split: str = "test"
    object_id: str | None = None
    joint: str | None = None


def _axes_equal(ax, pts: np.ndarray) -> None:
    lo, hi = pts.min(0), pts.max(0)
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r), ax.set_ylim(c[1] - r, c[1] + r), ax.set_zlim(c[2] - r, c[2] + r)


def main(cfg: VisualizeConfig) -> Path:
    import gymnasium as gym
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import aot_core
    import aot_envs  # noqa: F401
    from agents.aotnet.policy import AOTNetAgent, geometric_params
    from aot_envs.tasks import get_task

    kwargs = dict(obs_mode="raw", asset_source=cfg.asset_source, split=cfg.split, render_mode="rgb_array")
    if cfg.dataset_dir:
        kwargs["dataset_dir"] = str(cfg.dataset_dir)
    env = gym.make(get_task(cfg.task).env_id, **kwargs)
    options = {"object_id": cfg.object_id, "joint": cfg.joint} if cfg.object_id else None
    obs, info = env.reset(seed=cfg.seed, options=options)
    agent = AOTNetAgent()
    agent.reset(obs, info)
    image = env.render()
    initial, final = np.asarray(obs["cloud_initial"]), np.asarray(obs["cloud_final"])
    d = agent.diagnostics
    kin, grasp = agent.kinematics, agent.controller.grasp

    fig = plt.figure(figsize=(15, 5))
    ax0 = fig.add_subplot(1, 3, 1)
    ax0.imshow(image), ax0.axis("off")
    ax0.set_title(f"{info['object_id']} : {info['joint']} ({info['category']})", fontsize=9)
    ax1 = fig.add_subplot(1, 3, 2, projection="3d")
    ax1.scatter(*initial.T, s=1, c="tab:blue", label="initial (0%)")
    ax1.scatter(*final.T, s=1, c="tab:orange", alpha=0.5, label="final (100%)")
    ax1.set_title("input point clouds", fontsize=9), ax1.legend(fontsize=7, markerscale=6)
    _axes_equal(ax1, np.concatenate([initial, final]))

    ax2 = fig.add_subplot(1, 3, 3, projection="3d")
    ax2.scatter(*initial.T, s=1, c="lightgrey")
    p = agent.perception
    if p.geometric is not None:
        t = aot_core.get(p.geometric.template)
        v, f = t.mesh(geometric_params(p), pose=p.geometric.pose[None].float())
        ax2.plot_trisurf(*v[0].detach().numpy().T, triangles=f.numpy(), color="tab:green", alpha=0.35)
    part = initial[p.moving_mask.numpy()] if p.moving_mask is not None else initial
    ax2.scatter(*part.T, s=2, c="tab:red", label="moving part")
    o, size = grasp[:3, 3], 0.08
    for k, colour in enumerate(("r", "g", "b")):  # grasp frame: x, y (fingers close), z (approach)
        ax2.quiver(*o, *(size * grasp[:3, k]), color=colour)
    a = kin.axis
    if kin.joint_type == "revolute":
        line = np.stack([kin.pivot - 0.5 * a, kin.pivot + 0.5 * a])
        ax2.plot(*line.T, "k-", lw=2, label="revolute axis")
    else:
        ax2.quiver(*part.mean(0), *(0.3 * a), color="k", lw=2, label="prismatic direction")
    ax2.legend(fontsize=7, markerscale=4)
    ax2.set_title(f"discovered: {p.geometric.template if p.geometric else '-'} + {kin.joint_type} "
                  f"(grasp from {d['grasp_source']})", fontsize=9)
    _axes_equal(ax2, initial)
    fig.tight_layout()
    cfg.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(cfg.out, dpi=110)
    plt.close(fig)
    env.close()
    print(f"wrote {cfg.out}")
    return cfg.out


if __name__ == "__main__":
    main(tyro.cli(VisualizeConfig))
