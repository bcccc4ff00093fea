"""The worked composite example in docs/aot.md runs and has the properties it claims."""

from __future__ import annotations

import re
from pathlib import Path

import torch

from aot_core.transforms import is_rigid

DOC = Path(__file__).resolve().parents[1] / "docs" / "aot.md"


def run_example() -> dict:
    blocks = re.findall(r"```python\n(.*?)```", DOC.read_text(), flags=re.S)
    assert len(blocks) == 1, "docs/aot.md must hold exactly one python example"
    assert len(blocks[0].splitlines()) <= 60, "the worked example should stay short"
    scope: dict = {}
    exec(compile(blocks[0], str(DOC), "exec"), scope)
    return scope


def test_docs_example_composite():
    lid = run_example()["POT_LID"]
    assert "knob.cap.radius" not in lid.param_names and "knob.shaft.radius" not in lid.param_names
    assert [n for n, _ in lid.basic_parts()] == ["lid", "knob.shaft", "knob.cap"]
    p = lid.sample_params(8, seed=1)
    c = lid.resolve(lid.columns(p))
    assert torch.allclose(c["knob.cap.radius"], 0.2 * c["lid.radius"])
    size = lid.size(p)[:, None]
    assert (lid.sdf(lid.sample_surface(p, 512, seed=0), p).abs() < 1e-4 * size).all()
    # The knob stands on the lid: the lid's top centre is on the surface, the knob rises above it.
    top = torch.stack([torch.zeros(8), torch.zeros(8), c["lid.height"] / 2], -1)[:, None]
    assert (lid.sdf(top, p).abs() < 1e-6).all()
    assert (lid.mesh(p)[0][..., 2].amax(1) > c["lid.height"] / 2 + 0.01).all()
    g = lid.grasps(p)
    assert g.shape == (8, 4, 4, 4) and is_rigid(g).all()
    assert torch.allclose(g[..., :3, 2], torch.tensor([0.0, 0.0, -1.0]).expand(8, 4, 3), atol=1e-6)  # from above
    assert (lid.sdf(g[..., :3, 3], p).abs() <= 0.01).all()
