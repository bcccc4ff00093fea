"""Test-time refinement: it must improve a perturbed estimate against the observed clouds."""

import pytest
import torch

from agents.aotnet import aot_adapter as aot
from agents.aotnet import data
from agents.aotnet.metrics import angle_deg
from agents.aotnet.refine import refine, refine_joint

CLEAN = data.DataConfig(noise_std=0.0, dropout_max=0.0, outlier_max=0.0, static_surface_prob=0.0)


def _perturb(v: torch.Tensor, deg: float, g: torch.Generator) -> torch.Tensor:
    """Unit vector v (3,) rotated by `deg` degrees about a random perpendicular axis."""
    k = torch.linalg.cross(v, torch.randn(3, generator=g))
    k = k / k.norm()
    return data.axis_angle_matrix(k[None], torch.tensor([deg]).deg2rad())[0] @ v


def test_point2mesh_refinement_lowers_the_loss_of_a_perturbed_estimate():
    b = data.geometric_batch(3, 11, CLEAN)
    names = aot.geometric_names()
    for j in range(3):
        name = names[int(b.template_id[j])]
        k = aot.template(name).num_params
        true = b.params[j, :k]
        start = aot.from_unit(name, (aot.to_unit(name, true[None]) * 0.8 + 0.1))[0]  # pulled to mid-range
        pose = b.pose[j].clone()
        pose[:3, 3] += 0.01
        before = float(aot.point2mesh(name, start[None], pose[None], b.cloud[j : j + 1]))
        p, m = refine(name, start, pose, b.cloud[j, ::4], steps=15)
        after = float(aot.point2mesh(name, p[None], m[None], b.cloud[j : j + 1]))
        assert after < before
        aot.template(name).validate(p[None])  # still a valid instance


def test_joint_refinement_corrects_a_perturbed_axis():
    b = data.kinematic_batch(6, 12, data.DataConfig(points=512, noise_std=0.0, dropout_max=0.0, outlier_max=0.0,
                                                    static_surface_prob=0.0))
    g = torch.Generator().manual_seed(0)
    gains = []
    for j in range(6):
        kind = "revolute" if int(b.kind[j]) == data.REVOLUTE else "prismatic"
        start = _perturb(b.axis[j], 15.0, g)
        pivot = b.pivot[j] if kind == "revolute" else None
        axis, _, _ = refine_joint(kind, start, pivot, float(b.amount[j]), b.initial[j], b.final[j], steps=20,
                                  points=128)
        before = float(angle_deg(start[None], b.axis[j][None]))
        after = float(angle_deg(axis[None], b.axis[j][None]))
        gains.append(before - after)
    assert sum(g > 0 for g in gains) >= 4, gains  # it helps on most pairs (partial views bias a few)


def test_joint_refinement_finds_a_prismatic_direction_from_a_useless_start():
    b = data.kinematic_batch(8, 13, data.DataConfig(points=512, noise_std=0.0, dropout_max=0.0, outlier_max=0.0,
                                                    static_surface_prob=0.0))
    g = torch.Generator().manual_seed(1)
    rows = (b.kind == data.PRISMATIC).nonzero().flatten().tolist()
    assert rows
    for j in rows:
        start = torch.randn(3, generator=g)
        axis, pivot, amount = refine_joint("prismatic", start / start.norm(), None, 0.1, b.initial[j], b.final[j],
                                           steps=20, points=256)
        assert pivot is None
        assert float(angle_deg(axis[None], b.axis[j][None])) < 5.0
        assert amount == pytest.approx(float(b.amount[j]), rel=0.1)
