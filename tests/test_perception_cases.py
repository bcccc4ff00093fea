"""`scripts/perception_cases.py` on a hand-made dump: a flap hinged on a plate, turned 1 rad."""

import json
import math
from pathlib import Path

import pytest
import torch

from script_module import load_script


def _load_script():
    return load_script("perception_cases")


def _grid(u0: float, u1: float, v0: float, v1: float, step: float) -> torch.Tensor:
    """(K, 2) a regular grid of the rectangle [u0, u1] x [v0, v1]."""
    u = torch.arange(u0, u1 + 1e-9, step)
    v = torch.arange(v0, v1 + 1e-9, step)
    return torch.cartesian_prod(u, v)


def _flap_dump(path: Path) -> None:
    """A static plate in the plane x = 0 and a flap 4 cm in front of it, hinged about the vertical
    line through (-0.04, -0.1): the door-like case segmentation and the joint fit get right."""
    yz = _grid(-0.2, 0.2, 0.0, 0.4, 0.005)
    plate = torch.cat([torch.zeros(len(yz), 1), yz], 1)
    flap_yz = _grid(-0.1, 0.1, 0.1, 0.3, 0.005)
    flap = torch.cat([torch.full((len(flap_yz), 1), -0.04), flap_yz], 1)
    pivot = torch.tensor([-0.04, -0.1, 0.0])
    angle = 1.0  # the flap's free edge swings towards the camera (-x)
    c, s = math.cos(angle), math.sin(angle)
    turn = torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # about +z
    turned = (flap - pivot) @ turn.T + pivot
    behind_flap = (plate[:, 1].abs() <= 0.1) & (plate[:, 2] >= 0.1) & (plate[:, 2] <= 0.3)
    initial = torch.cat([plate[~behind_flap], flap])
    final = torch.cat([plate, turned])
    mask = torch.cat([torch.zeros(int((~behind_flap).sum()), dtype=torch.bool), torch.ones(len(flap), dtype=torch.bool)])
    spec = {"joint_type": torch.tensor([1.0, 0.0]), "joint_axis": torch.tensor([0.0, 0.0, 1.0]),
            "joint_pivot": pivot, "joint_limits": torch.tensor([0.0, angle])}
    torch.save([{"key": "OpenDoor:flap:joint_0:0", "initial": initial, "final": final,
                 "eye": torch.tensor([-1.0, 0.0, 0.3]), "mask": mask, "spec": spec, "success": True}], path)


@pytest.fixture(scope="module")
def dump(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cases") / "flap.pt"
    _flap_dump(path)
    return path


def test_report_types_the_flap_and_writes_its_row(dump, tmp_path, capsys):
    cases = _load_script()
    out = tmp_path / "rows.jsonl"
    cases.report(cases.Report(clouds=dump, json_out=out))
    assert "joint type 1/1" in capsys.readouterr().out
    (row,) = [json.loads(line) for line in out.read_text().splitlines()]
    assert row["key"] == "OpenDoor:flap:joint_0:0"
    assert row["estimated_joint_type"] == "revolute" and row["joint_type_correct"]
    assert row["axis_error_deg"] < 10.0
    assert row["iou"] > 0.5


def test_view_draws_the_instance(dump, tmp_path):
    cases = _load_script()
    out = tmp_path / "flap.png"
    cases.view(cases.View(clouds=dump, key="flap", out=out))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(SystemExit, match="no instance"):
        cases.view(cases.View(clouds=dump, key="no such key", out=out))


def test_threads_finds_the_same_perception_both_ways_and_tells_a_different_one(dump, capsys):
    from dataclasses import replace

    from agents.aotnet import parallel
    from agents.aotnet.perceive import load_default_model, perceive

    cases = _load_script()
    cases.threads(cases.Threads(clouds=dump, rounds=1))
    assert "identical 1/1" in capsys.readouterr().out
    assert parallel.PARALLEL  # restored
    (r,) = torch.load(dump)
    p = perceive(r["initial"], r["final"], load_default_model(), eye=r["eye"], memo=False)
    assert cases._same_perception(p, p)
    assert not cases._same_perception(p, replace(p, kinematic=replace(p.kinematic, axis=-p.kinematic.axis)))
    assert not cases._same_perception(p, replace(p, moving_mask=~p.moving_mask))
