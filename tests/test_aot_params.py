"""Parameters (ranges, seeded sampling, validation errors) and the registry (names, stable ids)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import torch

import aot_core

ALL = aot_core.names()


def test_names_sorted_and_kinds_partition():
    assert ALL == sorted(ALL)
    assert sorted(aot_core.names("geometric") + aot_core.names("kinematic")) == ALL
    with pytest.raises(ValueError, match="geometric"):
        aot_core.names("shape")


def test_unknown_name_lists_valid_names():
    with pytest.raises(KeyError, match="ring_handle"):
        aot_core.get("rign")


def test_ids_are_stable_and_round_trip():
    assert aot_core.template_id("cuboid") == 0 and aot_core.template_id("revolute") == 4
    ids = [aot_core.template_id(n) for n in ALL]
    assert len(set(ids)) == len(ids)
    assert all(aot_core.template_name(aot_core.template_id(n)) == n for n in ALL)
    with pytest.raises(KeyError, match="valid ids"):
        aot_core.template_name(999)


@pytest.mark.parametrize("name", ALL)
def test_sampling_uniform_seeded_in_range(name):
    t = aot_core.get(name)
    p = t.sample_params(2000, seed=0)
    assert torch.equal(p, t.sample_params(2000, seed=0))
    assert not torch.equal(p, t.sample_params(2000, seed=1))
    assert (p >= t.param_low).all() and (p <= t.param_high).all()
    t.validate(p)
    names = t.param_names
    for i, s in enumerate(t.specs):
        assert s.unit in ("m", "rad", "1") and s.doc
        if s.at_most is None and s.high > s.low:  # unconstrained columns are uniform on [low, high]
            u = (p[:, i] - s.low) / (s.high - s.low)
            assert abs(float(u.mean()) - 0.5) < 0.03 and abs(float(u.var()) - 1 / 12) < 0.01
        if s.at_most is not None:
            assert (p[:, i] <= p[:, names.index(s.at_most)]).all()


@pytest.mark.parametrize("name", ALL)
def test_bad_parameters_raise_naming_the_parameter(name):
    t = aot_core.get(name)
    p = t.sample_params(3, seed=0)
    spec = t.specs[-1]
    bad = p.clone()
    bad[1, -1] = spec.high + 1.0
    with pytest.raises(ValueError, match=rf"'{spec.name}'"):
        t.validate(bad)
    nan = p.clone()
    nan[0, 0] = float("nan")
    with pytest.raises(ValueError, match=rf"'{t.specs[0].name}'"):
        t.validate(nan)
    with pytest.raises(ValueError, match=r"shape \(B, "):
        t.validate(p[:, :-1])
    with pytest.raises(ValueError, match=r"shape \(B, "):
        t.validate(p[0])


def test_at_most_is_checked():
    t = aot_core.get("ring")
    p = t.sample_params(2, seed=0)
    p[0, t.param_names.index("r_inner")] = p[0, t.param_names.index("r_outer")] + 0.01
    with pytest.raises(ValueError, match="'r_inner' must be <= 'r_outer'"):
        t.sdf(torch.zeros(2, 1, 3), p)


def test_register_and_unregister_user_template():
    ring = aot_core.get("ring")
    mine = aot_core.Composite("my_ring", "a test ring", parts=[aot_core.Part("r", ring)], grasps=[("r", (0,))])
    aot_core.register(mine, 1000)
    try:
        assert aot_core.get("my_ring") is mine and aot_core.template_name(1000) == "my_ring"
        with pytest.raises(ValueError, match="already"):
            aot_core.register(mine, 1001)
    finally:
        aot_core.unregister("my_ring")
    assert "my_ring" not in aot_core.names()
    with pytest.raises(ValueError, match="built in"):
        aot_core.unregister("ring")


def test_import_is_light():
    """aot_core imports no simulator and adds little to torch's import time."""
    code = ("import time, sys, torch; t = time.perf_counter(); import aot_core; dt = time.perf_counter() - t; "
            "bad = [m for m in ('sapien', 'mani_skill', 'trimesh') if m in sys.modules]; print(dt, bad)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=Path(__file__).resolve().parents[1]).stdout.split()
    assert out[1] == "[]"
    assert float(out[0]) < 1.0
