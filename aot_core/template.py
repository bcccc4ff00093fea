"""The `Template` base classes: parameters, structure, affordances, renderer.

Every template has the four parts of an AOT. The optional world `pose` M (B, 4, 4) is handled here,
once: points go to the template frame as `M^-1 x`, outputs come back as `M @ ...`.

Gripper convention (`GRIPPER_CANONICAL`, the paper's `M_g*`): a grasp frame has its origin at the
tool centre point (midway between the fingertips), its **+z axis is the approach direction** (from
the gripper into the object) and its **+y axis is the finger closing direction** (x = y × z).
`M_g*` is the identity in this convention, so `grasps()` returns `M · local(params) · M_g*` directly.
A robot maps it to its own TCP once (for ManiSkill's Panda `panda_hand_tcp`, z approaches and the
fingers move along y, so the mapping is the identity too).
"""

from __future__ import annotations

import torch

from .meshing import SurfaceMesh
from .params import ParamSpec, ParamTable
from .transforms import apply, invert_rigid, make_pose, rotate, to_local
from .safe import safe_norm

Tensor = torch.Tensor

GRIPPER_CANONICAL = torch.eye(4)
"""`M_g*`: the canonical gripper frame, expressed in a grasp frame (identity; see module docstring)."""


def _check_pose(pose: Tensor | None, batch: int, owner: str) -> None:
    if pose is None:
        return
    if not isinstance(pose, torch.Tensor) or pose.shape != (batch, 4, 4):
        shape = tuple(pose.shape) if isinstance(pose, torch.Tensor) else type(pose).__name__
        raise ValueError(f"{owner}: pose must be a (B={batch}, 4, 4) tensor, got {shape}")


def _check_points(x: Tensor, batch: int, owner: str, what: str = "x") -> None:
    if not isinstance(x, torch.Tensor) or x.dim() != 3 or x.shape[0] != batch or x.shape[2] != 3:
        shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
        raise ValueError(f"{owner}: {what} must have shape (B={batch}, P, 3), got {shape}")


class Template:
    """Common part of every AOT: named, ranged parameters."""

    kind: str = ""

    def __init__(self, name: str, specs: tuple[ParamSpec, ...], doc: str):
        self.name = name
        self.doc = doc
        self.table = ParamTable(tuple(specs))

    # --- parameters -------------------------------------------------------------------------
    @property
    def specs(self) -> tuple[ParamSpec, ...]:
        return self.table.specs

    @property
    def param_names(self) -> tuple[str, ...]:
        return self.table.names

    @property
    def num_params(self) -> int:
        return len(self.table.specs)

    @property
    def param_low(self) -> Tensor:
        """(num_params,) float32 lower bounds."""
        return self.table.low.clone()

    @property
    def param_high(self) -> Tensor:
        """(num_params,) float32 upper bounds."""
        return self.table.high.clone()

    def sample_params(self, batch: int, seed: int | None = 0) -> Tensor:
        """Uniform, seeded parameters inside the ranges. -> (batch, num_params) float32."""
        return self.table.sample(batch, seed)

    def validate(self, params: Tensor) -> Tensor:
        """Raise ValueError naming the parameter if params (B, num_params) are misshaped or out of range."""
        return self.table.validate(params, self.name)

    def columns(self, params: Tensor) -> dict[str, Tensor]:
        """params (B, num_params) -> {name: (B,)}."""
        return self.table.columns(params)

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.name!r}, params={list(self.param_names)})"


class GeometricTemplate(Template):
    """A shape: SDF, mesh, surface samples, partial views and grasps, all in closed form.

    Subclasses implement `_sdf(x, c)`, `_surface(c)` and `_grasps(c)` in the template frame, where
    `c` is the dict of parameter columns; everything else (validation, poses, sampling) is shared.
    Symmetries: `axial_axis` (0, 1 or 2: any spin about that template axis maps the shape to
    itself; None if no such axis) and `flips` (extra proper rotations (3, 3) that do);
    `canonical_pose` uses them to make a pose unique.
    """

    kind = "geometric"
    axial_axis: int | None = None
    flips: tuple[tuple[tuple[float, ...], ...], ...] = ()

    # --- to implement -----------------------------------------------------------------------
    def _sdf(self, x: Tensor, c: dict[str, Tensor]) -> Tensor:
        """x: (B, P, 3) template frame -> (B, P)."""
        raise NotImplementedError

    def _surface(self, c: dict[str, Tensor]) -> SurfaceMesh:
        raise NotImplementedError

    def _grasps(self, c: dict[str, Tensor]) -> Tensor:
        """-> (B, K, 4, 4) grasp frames in the template frame (gripper convention of this module)."""
        raise NotImplementedError

    # --- structure --------------------------------------------------------------------------
    def sdf(self, x: Tensor, params: Tensor, pose: Tensor | None = None) -> Tensor:
        """Signed distance, negative inside. x: (B, P, 3) (world if `pose` (B, 4, 4) is given) -> (B, P)."""
        self.validate(params)
        _check_points(x, params.shape[0], self.name)
        _check_pose(pose, params.shape[0], self.name)
        return self._sdf(to_local(pose, x.to(params.dtype)), self.columns(params))

    def surface(self, params: Tensor) -> SurfaceMesh:
        """The exact-lift surface mesh in the template frame (see `meshing`)."""
        self.validate(params)
        return self._surface(self.columns(params))

    def mesh(self, params: Tensor, pose: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Differentiable mesh. params: (B, n) -> vertices (B, V, 3), faces (F, 3) int64 (fixed)."""
        surf = self.surface(params)
        _check_pose(pose, params.shape[0], self.name)
        v = surf.vertices()
        return (v if pose is None else apply(pose, v)), surf.faces

    def size(self, params: Tensor) -> Tensor:
        """Characteristic size: the largest side of the mesh's bounding box. -> (B,)."""
        v, _ = self.mesh(params)
        return (v.amax(1) - v.amin(1)).amax(-1)

    def sample_surface(self, params: Tensor, n_points: int, seed: int | None = 0,
                       pose: Tensor | None = None, return_normals: bool = False):
        """Area-weighted uniform samples on the exact surface, differentiable in params.

        -> (B, n_points, 3), plus facet normals (B, n_points, 3) if `return_normals`.
        """
        from .render import sample_surface

        _check_pose(pose, params.shape[0], self.name)
        pts, nrm = sample_surface(self.surface(params), n_points, seed)
        if pose is not None:
            pts, nrm = apply(pose, pts), rotate(pose, nrm)
        return (pts, nrm) if return_normals else pts

    def render_partial(self, params: Tensor, n_points: int, camera_pos: Tensor | None = None,
                       pose: Tensor | None = None, seed: int | None = 0, **kwargs):
        """Single-view partial cloud, see `aot_core.render.render_partial`. -> (B, n_points, 3)."""
        from .render import render_partial

        return render_partial(self, params, n_points, camera_pos=camera_pos, pose=pose, seed=seed, **kwargs)

    # --- affordances ------------------------------------------------------------------------
    def grasps(self, params: Tensor, pose: Tensor | None = None) -> Tensor:
        """Grasp poses `M · local(params) · M_g*`. params: (B, n) -> (B, K, 4, 4) in SE(3)."""
        self.validate(params)
        _check_pose(pose, params.shape[0], self.name)
        g = self._grasps(self.columns(params)) @ GRIPPER_CANONICAL.to(params)
        return g if pose is None else pose[:, None] @ g

    # --- symmetry ---------------------------------------------------------------------------
    def canonical_pose(self, pose: Tensor) -> Tensor:
        """The unique representative of a pose under the shape's symmetries. pose: (B, 4, 4) -> (B, 4, 4).

        `flips` must form a group with the identity. Among them, keeps the rotation whose template
        z points most up, then whose x is most along world x (for axial shapes: whose axis points
        most up, then most along world x). For shapes with an `axial_axis` k, the spin about it is then fixed: the next
        axis j = (k + 1) % 3 becomes world axis j projected onto the plane normal to axis k (world
        axis (j + 1) % 3 where those two are parallel).
        """
        rot = pose[:, :3, :3]
        if self.flips:
            cands = [rot] + [rot @ torch.tensor(f, dtype=rot.dtype) for f in self.flips]
            stack = torch.stack(cands, 1)  # (B, C, 3, 3)
            if self.axial_axis is None:
                score = 4 * stack[..., 2, 2] + 2 * stack[..., 0, 0] + stack[..., 1, 1]
            else:  # only the axis' direction matters: the spin is fixed below
                a = stack[..., self.axial_axis]
                score = 4 * a[..., 2] + 2 * a[..., 0] + a[..., 1]
            rot = stack[torch.arange(rot.shape[0]), score.argmax(1)]
        if self.axial_axis is not None:
            k = self.axial_axis
            j, l = (k + 1) % 3, (k + 2) % 3
            a = rot[..., k]
            eye = torch.eye(3, dtype=rot.dtype).expand(rot.shape[0], 3, 3)
            ref = torch.where(a[:, j:j + 1].abs() > 1 - 1e-6, eye[..., l], eye[..., j])
            x = ref - (ref * a).sum(-1, keepdim=True) * a
            x = x / safe_norm(x, keepdim=True)
            cols = [None, None, None]
            cols[k], cols[j], cols[l] = a, x, torch.cross(a, x, dim=-1)
            rot = torch.stack(cols, -1)
        return make_pose(rot, pose[:, :3, 3])


class KinematicTemplate(Template):
    """A joint: the rigid motion for a joint value q and the force direction at a contact point.

    Parameters are expressed in the frame given by the optional `pose` (world if None); the world
    motion is then `M T(q) M^-1`. Subclasses implement `_transform(c, q)` and `_force(c, x, q)`.
    """

    kind = "kinematic"

    def _transform(self, c: dict[str, Tensor], q: Tensor) -> Tensor:
        raise NotImplementedError

    def _force(self, c: dict[str, Tensor], x: Tensor) -> Tensor:
        """Unit force directions at points x: (B, P, 3) (already moved to joint value q) -> (B, P, 3)."""
        raise NotImplementedError

    def _check_q(self, q: Tensor, batch: int) -> Tensor:
        if not isinstance(q, torch.Tensor) or q.shape != (batch,):
            shape = tuple(q.shape) if isinstance(q, torch.Tensor) else type(q).__name__
            raise ValueError(f"{self.name}: joint value q must have shape (B={batch},), got {shape}")
        if not torch.isfinite(q).all():
            raise ValueError(f"{self.name}: joint value q has NaN/inf values")
        return q

    def transform(self, params: Tensor, q: Tensor, pose: Tensor | None = None) -> Tensor:
        """Rigid motion of the moving part from q = 0 to q. params: (B, n), q: (B,) -> (B, 4, 4)."""
        self.validate(params)
        b = params.shape[0]
        _check_pose(pose, b, self.name)
        t = self._transform(self.columns(params), self._check_q(q, b).to(params.dtype))
        return t if pose is None else pose @ t @ invert_rigid(pose)

    def force_direction(self, params: Tensor, points: Tensor, q: Tensor | None = None,
                        pose: Tensor | None = None) -> Tensor:
        """Unit force directions that drive the joint forward (increasing q).

        points: (B, P, 3) contact points with the part at q = 0 (world, or `pose` frame);
        q: (B,) or None (= 0). The direction is taken where each point is after the motion to q.
        -> (B, P, 3) unit vectors (finite everywhere, including on a revolute axis).
        """
        self.validate(params)
        b = params.shape[0]
        _check_points(points, b, self.name, "points")
        _check_pose(pose, b, self.name)
        c = self.columns(params)
        x = to_local(pose, points.to(params.dtype))
        if q is not None:
            x = apply(self._transform(c, self._check_q(q, b).to(params.dtype)), x)
        u = self._force(c, x)
        return u if pose is None else rotate(pose, u)

    def render_pair(self, geometric: GeometricTemplate, gparams: Tensor, params: Tensor, q: Tensor,
                    n_points: int, camera_pos: Tensor | None = None, gpose: Tensor | None = None,
                    pose: Tensor | None = None, seed: int | None = 0, **kwargs) -> tuple[Tensor, Tensor]:
        """Partial clouds of a geometric instance before (q = 0) and after the motion to q.

        gparams: (B, n_g); gpose: (B, 4, 4) the part's world pose at q = 0 (identity if None);
        params: (B, n) joint parameters, q: (B,). Both clouds use the same camera.
        -> (cloud_before, cloud_after), each (B, n_points, 3).
        """
        from .render import default_camera

        b = gparams.shape[0]
        m0 = gpose if gpose is not None else make_pose(torch.eye(3, dtype=gparams.dtype).expand(b, 3, 3))
        if camera_pos is None:
            camera_pos = default_camera(geometric, gparams, m0)
        m1 = self.transform(params, q, pose) @ m0
        before = geometric.render_partial(gparams, n_points, camera_pos, pose=m0, seed=seed, **kwargs)
        after = geometric.render_partial(gparams, n_points, camera_pos, pose=m1,
                                         seed=None if seed is None else seed + 1, **kwargs)
        return before, after

