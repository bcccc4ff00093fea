"""Differentiable surface meshes with exact lifting, so samples lie on the analytic surface.

A `SurfaceMesh` stores per-vertex *surface coordinates* instead of raw positions. Flat faces use
Cartesian coordinates (x, y, z); faces of revolved surfaces use cylindrical ones (rho, phi, z).
Interpolating coordinates inside a triangle and then lifting (`(rho cos phi, rho sin phi, z)`) puts
every sample exactly on the curved analytic surface, not on the flat facet: the tessellation only
affects area weights. Each vertex belongs to a part whose pose (part frame -> template frame) is
applied after lifting; basic templates have one part with the identity pose.

Faces are fixed (F, 3) int64 tensors wound counter-clockwise seen from outside (normals point out).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .transforms import make_pose

Tensor = torch.Tensor

# Segments of a full turn for revolved surfaces; partial arcs use a proportional count (at least 4).
REVOLVE_SEGMENTS = 48


@dataclass
class SurfaceMesh:
    """coords: (B, V, 3); cylindrical: (V,) bool; faces: (F, 3) int64; part: (V,) int64; poses: (B, n_parts, 4, 4).

    All three vertices of a face share their part and their coordinate kind.
    """

    coords: Tensor
    cylindrical: Tensor
    faces: Tensor
    part: Tensor
    poses: Tensor

    posed: bool = True
    """False when every part pose is the identity (a basic template), to skip applying them."""

    def lift(self, coords: Tensor, cylindrical: Tensor, part: Tensor) -> Tensor:
        """Surface coords -> template-frame points. coords: (B, N, 3); cylindrical, part: (N,) or (B, N)."""
        if bool(cylindrical.any()):
            rho, phi, z = coords.unbind(-1)
            cyl_pts = torch.stack([rho * torch.cos(phi), rho * torch.sin(phi), z], -1)
            local = torch.where(cylindrical[..., None], cyl_pts, coords) if not bool(cylindrical.all()) else cyl_pts
        else:
            local = coords
        if not self.posed:
            return local
        if self.poses.shape[1] == 1:
            m = self.poses[:, 0]
            return local @ m[:, :3, :3].transpose(-1, -2) + m[:, None, :3, 3]
        part_b = part.expand(coords.shape[:2]) if part.dim() == 1 else part
        m = torch.gather(self.poses[..., :3, :].flatten(-2), 1, part_b[..., None].expand(*part_b.shape, 12))
        m = m.unflatten(-1, (3, 4))
        return (m[..., :3] * local[..., None, :]).sum(-1) + m[..., 3]

    def vertices(self) -> Tensor:
        """Template-frame vertex positions (B, V, 3)."""
        return self.lift(self.coords, self.cylindrical, self.part)


def single_part(coords: Tensor, cylindrical: Tensor, faces: Tensor) -> SurfaceMesh:
    """A one-part mesh with the identity pose. coords: (B, V, 3)."""
    b, v = coords.shape[:2]
    eye = torch.eye(4, dtype=coords.dtype, device=coords.device).expand(b, 1, 4, 4)
    return SurfaceMesh(coords, cylindrical, faces, torch.zeros(v, dtype=torch.long), eye, posed=False)


def concat(meshes: list[SurfaceMesh], part_poses: list[Tensor]) -> SurfaceMesh:
    """Join part meshes; part_poses[i]: (B, 4, 4) places mesh i (and its own parts) in the new frame."""
    coords, cyl, faces, parts, poses = [], [], [], [], []
    v_off, p_off = 0, 0
    for mesh, pose in zip(meshes, part_poses):
        coords.append(mesh.coords)
        cyl.append(mesh.cylindrical)
        faces.append(mesh.faces + v_off)
        parts.append(mesh.part + p_off)
        poses.append(pose[:, None] @ mesh.poses)
        v_off += mesh.coords.shape[1]
        p_off += mesh.poses.shape[1]
    return SurfaceMesh(torch.cat(coords, 1), torch.cat(cyl), torch.cat(faces), torch.cat(parts), torch.cat(poses, 1))


def _grid_faces(rings: int, loop: int, skip_edges: tuple[int, ...] = ()) -> Tensor:
    """Faces joining `rings` consecutive copies of a closed `loop`-vertex profile, outward for a CCW
    profile; profile edges in `skip_edges` (edge i joins vertex i and i + 1) make no faces."""
    j = torch.arange(rings - 1)[:, None]
    i = torch.tensor([k for k in range(loop) if k not in skip_edges], dtype=torch.long)[None, :]
    i1 = (i + 1) % loop
    a, b, c, d = j * loop + i, (j + 1) * loop + i, j * loop + i1, (j + 1) * loop + i1
    tri = torch.stack([torch.stack([a, b, c], -1), torch.stack([b, d, c], -1)], -2)
    return tri.reshape(-1, 3)


def revolve(profile: Tensor, phi0: Tensor, phi1: Tensor, segments: int, caps: bool,
            axis_edges: tuple[int, ...] = ()) -> SurfaceMesh:
    """Revolve a closed CCW (rho, z) polygon about z from phi0 to phi1.

    profile: (B, L, 2); phi0, phi1: (B,). `caps` closes both angular ends with the profile polygon
    (fan triangulation, so the profile must be convex). `axis_edges`: profile edges that always lie
    on the axis (rho = 0); they sweep no surface, so they get no faces. -> SurfaceMesh with
    (segments + 1) * L (+ 2 L cap) vertices, all in cylindrical coordinates.
    """
    b, loop = profile.shape[:2]
    t = torch.linspace(0, 1, segments + 1, dtype=profile.dtype, device=profile.device)
    phi = phi0[:, None] + (phi1 - phi0)[:, None] * t  # (B, S+1)
    rho = profile[:, None, :, 0].expand(b, segments + 1, loop)
    z = profile[:, None, :, 1].expand(b, segments + 1, loop)
    ph = phi[:, :, None].expand(b, segments + 1, loop)
    coords = [torch.stack([rho, ph, z], -1).reshape(b, -1, 3)]
    faces = [_grid_faces(segments + 1, loop, axis_edges)]
    cyl = [torch.ones(coords[0].shape[1], dtype=torch.bool)]
    if caps:
        n = coords[0].shape[1]
        fan = torch.stack([torch.zeros(loop - 2, dtype=torch.long), torch.arange(1, loop - 1), torch.arange(2, loop)], -1)
        for k, ang in enumerate((phi0, phi1)):
            cap = torch.stack([profile[..., 0], ang[:, None].expand(b, loop), profile[..., 1]], -1)
            coords.append(cap)
            cyl.append(torch.ones(loop, dtype=torch.bool))
            f = fan if k == 0 else fan[:, [0, 2, 1]]  # outward: -dphi at phi0, +dphi at phi1
            faces.append(f + n)
            n += loop
    return single_part(torch.cat(coords, 1), torch.cat(cyl), torch.cat(faces))


_BOX_CORNERS = torch.tensor([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=torch.float32)
# Corner index = 4 (x>0) + 2 (y>0) + (z>0); two CCW-from-outside triangles per face.
_BOX_FACES = torch.tensor([
    [0, 1, 3], [0, 3, 2],  # -x
    [4, 6, 7], [4, 7, 5],  # +x
    [0, 4, 5], [0, 5, 1],  # -y
    [2, 3, 7], [2, 7, 6],  # +y
    [0, 2, 6], [0, 6, 4],  # -z
    [1, 5, 7], [1, 7, 3],  # +z
], dtype=torch.long)


def box(half_extents: Tensor) -> SurfaceMesh:
    """Axis-aligned box centred at the origin. half_extents: (B, 3) -> 8 vertices, 12 faces."""
    coords = _BOX_CORNERS.to(half_extents)[None] * half_extents[:, None, :]
    return single_part(coords, torch.zeros(8, dtype=torch.bool), _BOX_FACES.clone())


def identity_poses(batch: int, dtype: torch.dtype) -> Tensor:
    """(B, 4, 4) identity poses."""
    return make_pose(torch.eye(3, dtype=dtype).expand(batch, 3, 3))
