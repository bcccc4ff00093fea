"""Moving-part segmentation: compare the initial and final clouds of the same scene.

A point of the initial cloud with no close neighbour in the final cloud was on the part that moved
(the static rest of the object renders to the same place twice); the reverse test gives the part's
final placement. "Close" is relative to the cloud's own sampling around each point: `radius_factor`
times the local point spacing, so the test needs no metric threshold and works at any object scale
and camera distance.
An isolated point whose neighbours mostly disagree with it is relabelled (a majority vote over its
k nearest neighbours) to remove salt-and-pepper errors from noise.

With the camera position (`eye`), each point is placed against the surface the other view shows
along the same camera ray (`surface_gap`). Two kinds of "changed" points that are not the part are
dropped: an initial point that the final view cannot see because something now stands in front of
it (a static surface the opened door hides), and a final point that lay behind the initial view's
surface (the cabinet interior the door revealed). And a point in the other view's free space (in
front of its surface by more than the local spacing, or on a ray along which it saw nothing) moved,
even where the changed test missed it because another surface lies within its radius: a static
point would be seen again where it was.
One exception remains ambiguous and stays excluded: a part that moves towards the camera hides its
own initial placement (a drawer's front), so the joint fit matches the part's final points against
the whole initial cloud (`joint_fit`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor

from agents.aotnet.parallel import both


@dataclass
class Segmentation:
    initial_mask: Tensor
    """(N,) bool: initial-cloud points on the moving part."""
    final_mask: Tensor
    """(M,) bool: final-cloud points on the moving part."""
    radius: float
    """The median distance threshold used over the initial cloud, in metres (the changed test's
    radius; `perceive.recover_initial_part` lands changed points within it)."""
    changed_initial: Tensor
    """(N,) bool: initial points with no close final neighbour (the part, plus static surfaces the
    final view hides); equals `initial_mask` without a camera position."""
    changed_final: Tensor
    """(M,) bool: the same for the final points (the part, plus revealed surfaces)."""
    spacing_initial: Tensor
    """(N,) m: each initial point's local spacing (`local_spacing`), the scale of "the same place"."""

    @property
    def num_moving(self) -> int:
        """Moving points in the smaller of the two placements."""
        return int(min(self.initial_mask.sum(), self.final_mask.sum()))


def self_knn(cloud: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """Distances and indices (N, k') of the k' = min(k, N) nearest points of cloud (N, 3), itself first
    (a k-d tree: exact, and several times faster than the (N, N) distance matrix at N = 2048)."""
    k = min(k, cloud.shape[0])
    points = cloud.double().numpy()
    dist, index = cKDTree(points).query(points, k=k)
    dist, index = dist.reshape(len(cloud), k), index.reshape(len(cloud), k)
    return torch.as_tensor(dist, dtype=cloud.dtype), torch.as_tensor(index, dtype=torch.long)


def median_kth_distance(points: Tensor, k: int, tree: cKDTree | None = None) -> float:
    """The median over points (P, D) of the distance to their k-th nearest point, themselves first
    (k capped at P): the cloud's sampling resolution (a k-d tree: exact, and several times faster
    than the (P, P) distances). `tree`: the points' k-d tree, where the caller has one."""
    x = points.double().numpy()
    k = min(k, len(x))
    tree = cKDTree(x) if tree is None else tree
    return float(torch.as_tensor(tree.query(x, k=k)[0].reshape(len(x), -1)[:, -1]).median())


def distinct_points(points: Tensor) -> tuple[Tensor, Tensor]:
    """(distinct (D, 3), inverse (N,)): the distinct rows of points (N, 3) in the order they first
    occur (so a cloud without repeats comes back as it is), and each row's index among them.
    Rows compare by their bytes (numpy's unique on a void view: ~10x faster than
    `torch.unique(dim=0)` at N = 2048), with -0.0 made 0.0 first so equal values are equal bytes."""
    rows = np.ascontiguousarray((points.detach() + 0.0).numpy())
    key = rows.view(np.dtype((np.void, rows.dtype.itemsize * rows.shape[1]))).ravel()
    _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
    order = np.argsort(first)  # np.unique sorts by bytes; back to first occurrence
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return points[torch.as_tensor(first[order])], torch.as_tensor(rank[inverse.ravel()], dtype=torch.long)


def nearest_distance(a: Tensor, b: Tensor) -> Tensor:
    """(N,) distance from each point of a (N, 3) to its nearest point of b (M, 3), by a k-d tree: exact,
    where float32 `torch.cdist`'s matrix-product form is up to 0.7 mm off at a few mm of spacing."""
    return torch.as_tensor(cKDTree(b.double().numpy()).query(a.double().numpy())[0], dtype=a.dtype)


def local_spacing(knn_dist: Tensor, k: int = 4) -> Tensor:
    """(N,) distance of each point to its k-th nearest other point, from its self-kNN distances
    (N, >k): the local sampling resolution (far surfaces and near parts of one render differ a lot)."""
    return knn_dist[:, min(k, knn_dist.shape[1] - 1)]


def _vote(mask: Tensor, knn_idx: Tensor) -> Tensor:
    """Majority vote of each point's nearest neighbours (itself included): (N,) bool."""
    return mask[knn_idx].float().mean(-1) > 0.5


def view_coordinates(points: Tensor, eye: Tensor, forward: Tensor) -> tuple[Tensor, Tensor]:
    """Perspective coordinates of points (N, 3) seen from eye (3,) looking along unit forward (3,):
    (rays (N, 2) on the image plane at unit depth, depth (N,) along forward)."""
    helper = torch.tensor([0.0, 0.0, 1.0]) if abs(float(forward[2])) < 0.9 else torch.tensor([1.0, 0.0, 0.0])
    right = torch.linalg.cross(forward, helper)
    right = right / right.norm()
    up = torch.linalg.cross(right, forward)
    rel = points - eye
    depth = rel @ forward
    return torch.stack([rel @ right, rel @ up], -1) / depth[:, None].clamp_min(1e-6), depth


def surface_gap(points: Tensor, other: Tensor, eye: Tensor, k: int = 4, ray_factor: float = 2.0) -> Tensor:
    """How far each of points (N, 3) lies in front of the surface that cloud other (M, 3) shows along
    the same camera ray from eye (3,): (N,) m, negative behind it, +inf where other sees nothing there.

    The surface along a ray is the nearest depth of other's points within `ray_factor` times the
    median angular spacing of other's points (their k-th nearest ray), so the test adapts to the
    cloud's resolution, and near a depth edge the nearer surface counts.
    """
    forward = torch.cat([points, other]).mean(0) - eye
    forward = forward / forward.norm().clamp_min(1e-9)
    ray_p, depth_p = view_coordinates(points, eye, forward)
    ray_o, depth_o = view_coordinates(other, eye, forward)
    tree_o = cKDTree(ray_o.double().numpy())  # k-d trees: exact, and ~7x faster than (N, M) distance matrices
    spacing = median_kth_distance(ray_o, k + 1, tree_o)  # (k + 1: the point itself comes first)
    pairs = cKDTree(ray_p.double().numpy()).sparse_distance_matrix(tree_o, ray_factor * spacing, output_type="ndarray")
    i, j = (torch.as_tensor(pairs[c].astype("int64")) for c in ("i", "j"))
    surface = torch.full((len(points),), float("inf"), dtype=depth_o.dtype)
    surface.scatter_reduce_(0, i, depth_o[j], reduce="amin")
    return surface - depth_p


def _moved(changed: Tensor, gap: Tensor, tolerance: Tensor, spacing: Tensor) -> Tensor:
    """(N,) bool: the points of one cloud that moved, from the changed test's raw result (N,), each
    point's `surface_gap` against the other view (N,) m, its changed-test radius (N,) m and its local
    spacing (N,) m. Moved: changed and not hidden by the other view; or seen in what the other view
    saw as free space (in front of its surface by more than the local spacing, or on a ray along which
    it saw nothing: gap +inf), however near another surface: a static point would be seen again where
    it was. (The changed test alone misses a handle 3 cm proud of a door: once the door swings away,
    the body behind lies within its radius; and the handle of one leaf of a double door lies within it
    of the other leaf's, while the final view sees through where it was into the empty doorway.)"""
    return (changed & (gap >= -tolerance)) | (gap > spacing)


def segment_moving(initial: Tensor, final: Tensor, eye: Tensor | None = None, radius_factor: float = 3.0,
                   vote_k: int = 9) -> Segmentation:
    """initial (N, 3), final (M, 3) world-frame clouds -> moving-part masks of both.

    A point is "changed" when its nearest neighbour in the other cloud is farther than `radius_factor`
    times its own local spacing (`local_spacing`). Without eye, changed points are the part; with the
    camera position eye (3,), the part is the changed points not hidden behind the other view's surface
    (by more than the same distance), plus every point in front of it by more than the local spacing
    (`surface_gap`). The masks are smoothed by a majority vote over
    each point's `vote_k` nearest neighbours. A cloud with repeated points is segmented on its
    distinct points (a repeat would be its own neighbour, at spacing 0).
    """
    if initial.shape[0] < 2 or final.shape[0] < 2:
        raise ValueError("segment_moving needs at least 2 points in each cloud")
    distinct0, inverse0 = distinct_points(initial)
    distinct1, inverse1 = distinct_points(final)
    if len(distinct0) == len(initial) and len(distinct1) == len(final):
        return _segment_distinct(initial, final, eye, radius_factor, vote_k)
    # A render with fewer pixels than the cloud's size is resampled with repeats; a repeated point
    # is its own nearest neighbours, so its spacing (and threshold) would be 0.
    if len(distinct0) < 2 or len(distinct1) < 2:
        raise ValueError("segment_moving needs at least 2 distinct points in each cloud")
    seg = _segment_distinct(distinct0, distinct1, eye, radius_factor, vote_k)
    return Segmentation(seg.initial_mask[inverse0], seg.final_mask[inverse1], seg.radius,
                        seg.changed_initial[inverse0], seg.changed_final[inverse1], seg.spacing_initial[inverse0])


def _segment_distinct(initial: Tensor, final: Tensor, eye: Tensor | None, radius_factor: float,
                      vote_k: int) -> Segmentation:
    """`segment_moving` on clouds without repeated points."""
    k = max(vote_k, 5)
    eye = None if eye is None else torch.as_tensor(eye, dtype=initial.dtype)

    def side(cloud: Tensor, other: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor | None]:
        """One cloud's self-kNN (distances, indices), nearest distances to the other and surface gap."""
        d, i = self_knn(cloud, k)
        return d, i, nearest_distance(cloud, other), None if eye is None else surface_gap(cloud, other, eye)

    (d0, i0, near01, gap0), (d1, i1, near10, gap1) = both(lambda: side(initial, final), lambda: side(final, initial))
    spacing0, spacing1 = local_spacing(d0), local_spacing(d1)
    tol0, tol1 = radius_factor * spacing0, radius_factor * spacing1
    raw0, raw1 = near01 > tol0, near10 > tol1
    changed0, changed1 = _vote(raw0, i0[:, :vote_k]), _vote(raw1, i1[:, :vote_k])
    if eye is None:
        return Segmentation(changed0, changed1, float(tol0.median()), changed0, changed1, spacing0)
    moved0, moved1 = _moved(raw0, gap0, tol0, spacing0), _moved(raw1, gap1, tol1, spacing1)
    return Segmentation(_vote(moved0, i0[:, :vote_k]), _vote(moved1, i1[:, :vote_k]), float(tol0.median()),
                        changed0, changed1, spacing0)
