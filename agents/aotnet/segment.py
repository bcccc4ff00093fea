"""Moving-part segmentation: compare the initial and final clouds of the same scene.

A point of the initial cloud with no close neighbour in the final cloud was on the part that moved
(the static rest of the object renders to the same place twice); the reverse test gives the part's
final placement. "Close" is relative to the cloud's own sampling around each point: `radius_factor`
times the local point spacing, so the test needs no metric threshold and works at any object scale
and camera distance.
An isolated point whose neighbours mostly disagree with it is relabelled (a majority vote over its
k nearest neighbours) to remove salt-and-pepper errors from noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class Segmentation:
    initial_mask: Tensor
    """(N,) bool: initial-cloud points on the moving part."""
    final_mask: Tensor
    """(M,) bool: final-cloud points on the moving part."""
    radius: float
    """The median distance threshold used over the initial cloud, in metres (for diagnostics)."""

    @property
    def num_moving(self) -> int:
        """Moving points in the smaller of the two placements."""
        return int(min(self.initial_mask.sum(), self.final_mask.sum()))


def _self_knn(cloud: Tensor, k: int, chunk: int = 4096) -> tuple[Tensor, Tensor]:
    """Distances and indices (N, k') of the k' = min(k, N) nearest points of cloud (N, 3), itself first."""
    k = min(k, cloud.shape[0])
    parts = [torch.cdist(c, cloud).topk(k, dim=-1, largest=False) for c in cloud.split(chunk)]
    return torch.cat([p.values for p in parts]), torch.cat([p.indices for p in parts])


def _cross_nearest(a: Tensor, b: Tensor, chunk: int = 4096) -> tuple[Tensor, Tensor]:
    """Nearest-neighbour distances a -> b (N,) and b -> a (M,), from one pass over the distance matrix."""
    ab, ba = [], torch.full((b.shape[0],), float("inf"))
    for part in a.split(chunk):
        d = torch.cdist(part, b)
        ab.append(d.min(1).values)
        ba = torch.minimum(ba, d.min(0).values)
    return torch.cat(ab), ba


def local_spacing(knn_dist: Tensor, k: int = 4) -> Tensor:
    """(N,) distance of each point to its k-th nearest other point, from its self-kNN distances
    (N, >k): the local sampling resolution (far surfaces and near parts of one render differ a lot)."""
    return knn_dist[:, min(k, knn_dist.shape[1] - 1)]


def _vote(mask: Tensor, knn_idx: Tensor) -> Tensor:
    """Majority vote of each point's nearest neighbours (itself included): (N,) bool."""
    return mask[knn_idx].float().mean(-1) > 0.5


def segment_moving(initial: Tensor, final: Tensor, radius_factor: float = 3.0, vote_k: int = 9) -> Segmentation:
    """initial (N, 3), final (M, 3) world-frame clouds -> moving-part masks of both.

    A point is "moved" when its nearest neighbour in the other cloud is farther than `radius_factor`
    times its own local spacing (`local_spacing`); the masks are then smoothed by a majority vote
    over each point's `vote_k` nearest neighbours.
    """
    if initial.shape[0] < 2 or final.shape[0] < 2:
        raise ValueError("segment_moving needs at least 2 points in each cloud")
    k = max(vote_k, 5)
    (d0, i0), (d1, i1) = _self_knn(initial, k), _self_knn(final, k)
    near01, near10 = _cross_nearest(initial, final)
    moved0 = near01 > radius_factor * local_spacing(d0)
    moved1 = near10 > radius_factor * local_spacing(d1)
    return Segmentation(_vote(moved0, i0[:, :vote_k]), _vote(moved1, i1[:, :vote_k]),
                        float(radius_factor * local_spacing(d0).median()))
