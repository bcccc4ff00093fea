"""Named, ranged parameters: validation with errors that name the parameter, and seeded sampling.

A template's parameter vector is a flat (B, n) float tensor whose columns follow `ParamSpec` order.
A spec may be bounded above by another parameter of the same vector (`at_most`, e.g. an inner
radius by the outer one); sampling then draws it uniformly in `[low, min(high, other)]`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

Tensor = torch.Tensor


@dataclass(frozen=True)
class ParamSpec:
    """One scalar parameter of a template."""

    name: str
    """Column name, unique within the template (composites prefix it with the part: `wall.height`)."""
    low: float
    """Smallest valid value (inclusive)."""
    high: float
    """Largest valid value (inclusive)."""
    unit: str
    """`m`, `rad` or `1`."""
    doc: str
    """One-line meaning."""
    at_most: str | None = None
    """Name of another parameter this one may not exceed (a cross-parameter constraint), or None."""

    def __post_init__(self) -> None:
        if not self.low <= self.high:
            raise ValueError(f"parameter {self.name!r}: low {self.low} > high {self.high}")

    def renamed(self, name: str, at_most: str | None = None, low: float | None = None,
                high: float | None = None) -> "ParamSpec":
        """A copy under another name and, optionally, another range."""
        return ParamSpec(name, self.low if low is None else low, self.high if high is None else high,
                         self.unit, self.doc, at_most)


class ParamTable:
    """The ordered specs of one template, with validation and sampling."""

    def __init__(self, specs: tuple[ParamSpec, ...]):
        names = [s.name for s in specs]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate parameter names in {names}")
        for s in specs:
            if s.at_most is not None and s.at_most not in names[: names.index(s.name)]:
                raise ValueError(f"parameter {s.name!r}: at_most={s.at_most!r} must name an earlier parameter")
        self.specs = specs
        self.names = tuple(names)
        self.index = {n: i for i, n in enumerate(names)}
        self.low = torch.tensor([s.low for s in specs], dtype=torch.float32)
        self.high = torch.tensor([s.high for s in specs], dtype=torch.float32)

    def validate(self, params: Tensor, owner: str) -> Tensor:
        """Check shape (B, n), finiteness, ranges and `at_most`; returns params unchanged. Raises ValueError."""
        n = len(self.specs)
        if not isinstance(params, torch.Tensor):
            raise ValueError(f"{owner}: params must be a torch tensor of shape (B, {n}), got {type(params).__name__}")
        if params.dim() != 2 or params.shape[1] != n:
            raise ValueError(f"{owner}: params must have shape (B, {n}) with columns {list(self.names)}; "
                             f"got {tuple(params.shape)}")
        p = params.detach()
        for i, s in enumerate(self.specs):
            col = p[:, i]
            tol = 1e-5 * max(1.0, abs(s.high) , abs(s.low))
            if not torch.isfinite(col).all():
                raise ValueError(f"{owner}: parameter {s.name!r} has NaN/inf values")
            bad = (col < s.low - tol) | (col > s.high + tol)
            if bad.any():
                v = col[bad][0].item()
                raise ValueError(f"{owner}: parameter {s.name!r} = {v:.6g} {s.unit} is outside "
                                 f"[{s.low}, {s.high}] ({s.doc})")
            if s.at_most is not None:
                other = p[:, self.index[s.at_most]]
                if (col > other + tol).any():
                    raise ValueError(f"{owner}: parameter {s.name!r} must be <= {s.at_most!r}")
        return params

    def sample(self, batch: int, seed: int | None = 0, generator: torch.Generator | None = None) -> Tensor:
        """Uniform samples inside the ranges (respecting `at_most`). -> (batch, n) float32."""
        g = generator if generator is not None else torch.Generator().manual_seed(0 if seed is None else seed)
        u = torch.rand(batch, len(self.specs), generator=g)
        cols: list[Tensor] = []
        for i, s in enumerate(self.specs):
            hi = torch.full((batch,), s.high)
            if s.at_most is not None:
                hi = torch.minimum(hi, cols[self.index[s.at_most]])
            lo = torch.minimum(torch.full((batch,), s.low), hi)
            cols.append(lo + u[:, i] * (hi - lo))
        return torch.stack(cols, -1)

    def columns(self, params: Tensor) -> dict[str, Tensor]:
        """Params (B, n) -> {name: (B,)}."""
        return {n: params[:, i] for i, n in enumerate(self.names)}
