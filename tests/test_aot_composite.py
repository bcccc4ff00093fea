"""Composite AOTs: constraints declared once, derived parameters dropped, parts and reused grasps."""

from __future__ import annotations

import pytest
import torch

import aot_core
from aot_core.composite import COMPOSITES, Composite, Part

CONTAINER = aot_core.get("round_container")


def test_derived_parameters_are_not_free():
    for c in COMPOSITES:
        assert not set(c.constraints) & set(c.param_names), c.name
    assert "bottom.radius" not in CONTAINER.param_names and "wall.r_outer_bottom" in CONTAINER.param_names


def test_paper_constraint_cylinder_radius_equals_tube_bottom_radius():
    p = CONTAINER.sample_params(8, seed=0)
    parts = CONTAINER.part_params(p)
    tube, cyl = aot_core.get("tube"), aot_core.get("cylinder")
    assert torch.equal(parts["bottom"][:, cyl.param_names.index("radius")],
                       parts["wall"][:, tube.param_names.index("r_outer_bottom")])
    tube.validate(parts["wall"])  # derived inner radii are valid tube parameters
    cyl.validate(parts["bottom"])


def test_union_sdf_is_min_of_posed_parts():
    t = aot_core.get("knob")
    p = t.sample_params(4, seed=1)
    x = torch.randn(4, 50, 3) * 0.03
    full = t.resolve(t.columns(p))
    parts = t.part_params(p)
    d = torch.stack([part.template.sdf(x, parts[part.name], pose=t._part_pose(part, full)) for part in t.parts]).amin(0)
    assert torch.allclose(t.sdf(x, p), d)


def test_basic_parts_and_reused_grasps():
    assert [n for n, _ in CONTAINER.basic_parts()] == ["wall", "bottom"]
    assert [b.name for _, b in aot_core.get("drawer").basic_parts()] == ["cuboid"] * 5
    p = CONTAINER.sample_params(4, seed=2)
    wall = CONTAINER.part_params(p)["wall"]
    assert torch.allclose(CONTAINER.grasps(p), aot_core.get("tube").grasps(wall), atol=1e-6)  # the tube's rim grasps


def test_nested_composite_flattens_parts():
    pair = Composite("knob_pair", "two knobs side by side", parts=[
        Part("a", aot_core.get("knob")),
        Part("b", aot_core.get("knob"), aot_core.placed(None, y=0.1)),
    ], constraints={f"b.{n}": f"a.{n}" for n in aot_core.get("knob").param_names}, grasps=[("a", (0,)), ("b", (0,))])
    assert [n for n, _ in pair.basic_parts()] == ["a.shaft", "a.cap", "b.shaft", "b.cap"]
    p = pair.sample_params(2, seed=0)
    s = pair.sample_surface(p, 256)
    assert (pair.sdf(s, p).abs() < 1e-6).all()
    g = pair.grasps(p)
    assert torch.allclose(g[:, 1, :3, 3] - g[:, 0, :3, 3], torch.tensor([0.0, 0.1, 0.0]).expand(2, 3), atol=1e-6)


@pytest.mark.parametrize("kwargs,match", [
    ({"constraints": {"a.nope": "a.radius"}}, "unknown parameter 'a.nope'"),
    ({"constraints": {"a.radius": "b.radius"}}, "unknown parameter 'b.radius'"),
    ({"ranges": {"a.wrong": (0.0, 1.0)}}, "ranges for unknown"),
    ({"grasps": [("b", (0,))]}, "unknown part 'b'"),
])
def test_bad_declarations_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Composite("bad", "", parts=[Part("a", aot_core.get("cylinder"))], **kwargs)


def test_constraint_on_a_bound_needs_both():
    with pytest.raises(ValueError, match="constrain both or neither"):
        Composite("bad", "", parts=[Part("t", aot_core.get("tube"))], constraints={"t.r_outer_bottom": lambda c: c["t.height"]})
