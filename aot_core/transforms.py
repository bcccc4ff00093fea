"""Rigid transforms: rotations, translations, poses, and the world <-> template mapping.

Conventions (see DESIGN.md): a pose is a 4x4 homogeneous matrix `M`; points go from the world to a
template's frame by `M^-1`; `R(a, b, c) = Z(c) @ Y(b) @ X(a)`; `T(x, y, z)` is a translation.
All functions are batched first and differentiable.
"""

from __future__ import annotations

import torch

from .safe import safe_norm

Tensor = torch.Tensor


def rot_x(a: Tensor) -> Tensor:
    """Rotation about x. a: (B,) -> (B, 3, 3)."""
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(*a.shape, 3, 3)


def rot_y(b: Tensor) -> Tensor:
    """Rotation about y. b: (B,) -> (B, 3, 3)."""
    c, s = torch.cos(b), torch.sin(b)
    o, z = torch.ones_like(b), torch.zeros_like(b)
    return torch.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(*b.shape, 3, 3)


def rot_z(c_: Tensor) -> Tensor:
    """Rotation about z. c: (B,) -> (B, 3, 3)."""
    c, s = torch.cos(c_), torch.sin(c_)
    o, z = torch.ones_like(c_), torch.zeros_like(c_)
    return torch.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(*c_.shape, 3, 3)


def euler_zyx(a: Tensor, b: Tensor, c: Tensor) -> Tensor:
    """The paper's `R(a, b, c) = Z(c) Y(b) X(a)`. a, b, c: (B,) -> (B, 3, 3)."""
    return rot_z(c) @ rot_y(b) @ rot_x(a)


def make_pose(rot: Tensor | None = None, trans: Tensor | None = None) -> Tensor:
    """A pose from a rotation (..., 3, 3) and/or a translation (..., 3) -> (..., 4, 4)."""
    ref = rot if rot is not None else trans
    if ref is None:
        raise ValueError("make_pose needs a rotation or a translation")
    batch = ref.shape[:-2] if rot is not None else ref.shape[:-1]
    out = torch.zeros(*batch, 4, 4, dtype=ref.dtype, device=ref.device)
    out[..., :3, :3] = rot if rot is not None else torch.eye(3, dtype=ref.dtype, device=ref.device)
    if trans is not None:
        out[..., :3, 3] = trans
    out[..., 3, 3] = 1.0
    return out


def translation(x: Tensor, y: Tensor, z: Tensor) -> Tensor:
    """`T(x, y, z)`. x, y, z: (B,) -> (B, 4, 4)."""
    return make_pose(trans=torch.stack([x, y, z], -1))


def invert_rigid(m: Tensor) -> Tensor:
    """Inverse of a rigid transform without a general matrix inverse. m: (..., 4, 4) -> (..., 4, 4)."""
    rt = m[..., :3, :3].transpose(-1, -2)
    return make_pose(rt, -(rt @ m[..., :3, 3:4]).squeeze(-1))


def apply(m: Tensor, x: Tensor) -> Tensor:
    """Apply a pose to points. m: (B, 4, 4), x: (B, P, 3) -> (B, P, 3)."""
    return x @ m[:, :3, :3].transpose(-1, -2) + m[:, None, :3, 3]


def rotate(m: Tensor, v: Tensor) -> Tensor:
    """Rotate directions by a pose's rotation. m: (B, 4, 4), v: (B, P, 3) -> (B, P, 3)."""
    return v @ m[:, :3, :3].transpose(-1, -2)


def to_local(pose: Tensor | None, x: Tensor) -> Tensor:
    """World points to a template frame, `M^-1 x`. pose: (B, 4, 4) or None, x: (B, P, 3)."""
    return x if pose is None else apply(invert_rigid(pose), x)


def rodrigues(axis: Tensor, angle: Tensor) -> Tensor:
    """Rotation about a unit axis by Rodrigues' formula. axis: (B, 3), angle: (B,) -> (B, 3, 3).

    `R = I + sin(q) K + (1 - cos(q)) K^2`, K the cross-product matrix of the axis.
    """
    x, y, z = axis.unbind(-1)
    o = torch.zeros_like(x)
    k = torch.stack([o, -z, y, z, o, -x, -y, x, o], -1).reshape(*axis.shape[:-1], 3, 3)
    eye = torch.eye(3, dtype=axis.dtype, device=axis.device).expand_as(k)
    s, c = torch.sin(angle)[..., None, None], torch.cos(angle)[..., None, None]
    return eye + s * k + (1 - c) * (k @ k)


def frame_from_axes(z_axis: Tensor, y_axis: Tensor, origin: Tensor) -> Tensor:
    """A right-handed frame from its z and y axes (orthonormalised, z kept) and its origin.

    z_axis, y_axis, origin: (..., 3) -> (..., 4, 4) with columns x = y × z, y, z.
    """
    z = z_axis / safe_norm(z_axis, keepdim=True).clamp_min(1e-12)
    y = y_axis - (y_axis * z).sum(-1, keepdim=True) * z
    y = y / safe_norm(y, keepdim=True).clamp_min(1e-12)
    x = torch.cross(y, z, dim=-1)
    return make_pose(torch.stack([x, y, z], -1), origin)


def is_rigid(m: Tensor, atol: float = 1e-4) -> Tensor:
    """Whether each pose is in SE(3): RᵀR = I, det R = +1, last row (0, 0, 0, 1). m: (..., 4, 4) -> (...) bool."""
    r = m[..., :3, :3]
    eye = torch.eye(3, dtype=m.dtype, device=m.device)
    ortho = ((r.transpose(-1, -2) @ r - eye).abs() <= atol).flatten(-2).all(-1)
    det = (torch.linalg.det(r) - 1).abs() <= atol
    last = torch.tensor([0, 0, 0, 1], dtype=m.dtype, device=m.device)
    bottom = ((m[..., 3, :] - last).abs() <= atol).all(-1)
    return ortho & det & bottom
