"""Observation encoders of the RL baselines: a PointNet over the two goal clouds, MLPs over vectors.

An observation is a flat set of named tensors (the env's Dict observation). A key whose trailing
shape is `(P, 3)` with `P >= MIN_CLOUD_POINTS` is a point cloud; every other key is a vector and is
flattened. The goal clouds are static within an episode, so `CloudPairEncoder` encodes each
distinct cloud pair of a batch once (`unique_rows`) and, without gradients (acting), caches the
embedding of the last episodes until the weights change: a policy step re-encodes nothing.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

import torch
from torch import nn

MIN_CLOUD_POINTS = 16
"""A `(P, 3)` observation with at least this many points is treated as a point cloud."""


def is_cloud_shape(shape: Sequence[int]) -> bool:
    """Whether an observation's (unbatched) shape is a point cloud `(P, 3)`."""
    return len(shape) == 2 and shape[-1] == 3 and shape[0] >= MIN_CLOUD_POINTS


def mlp(sizes: Sequence[int], activate_last: bool = False) -> nn.Sequential:
    """Linear layers `sizes[0] -> ... -> sizes[-1]` with ReLU between (and after, if asked)."""
    layers: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(sizes) - 2 or activate_last:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


def _is_vmapped(x: torch.Tensor) -> bool:
    return torch._C._functorch.is_batchedtensor(x)


FINGERPRINT_MAX, FINGERPRINT_MAX_VALUES = 2 ** 16, 2 ** 15
"""Fingerprint weights lie in [0, FINGERPRINT_MAX): a float32 row's bit patterns (|b| < 2^31) times
them, summed over up to FINGERPRINT_MAX_VALUES values, stay below 2^63: the key never overflows."""


def fingerprint_weights(size: int, generator: torch.Generator) -> torch.Tensor:
    """(size,) int64 random weights for `row_keys` (rows of at most FINGERPRINT_MAX_VALUES values)."""
    if size > FINGERPRINT_MAX_VALUES:
        raise ValueError(f"rows of {size} values could overflow the int64 key; at most {FINGERPRINT_MAX_VALUES}")
    return torch.randint(0, FINGERPRINT_MAX, (size,), generator=generator, dtype=torch.int64)


def row_keys(x: torch.Tensor, fingerprint: torch.Tensor) -> torch.Tensor:
    """(B,) int64 keys of the rows of x (B, D) float32: the rows' bit patterns projected on the integer
    weights `fingerprint` (D,). Integer sums are exact in any order, so equal rows always get equal
    keys. (A float64 projection did not: on an AVX-512 machine the matmul summed identical rows in
    different orders by their place in the batch, and one episode's clouds fell into two groups.)"""
    bits = x.detach().to(torch.float32).contiguous().view(torch.int32).to(torch.int64)
    return (bits * fingerprint).sum(-1)


def unique_rows(x: torch.Tensor, fingerprint: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Distinct rows of `x` and the index of each row's representative.

    x: (B, D) float; fingerprint: (D,) int64 weights (`fingerprint_weights`). Rows are grouped by an
    exact integer projection of their bits (`row_keys`: one pass and a 1-D `unique`, much cheaper than
    sorting rows), then the grouping is verified exactly. Returns (unique (U, D), inverse (B,)) with
    `unique[inverse] == x`, or None in the (astronomically unlikely) case of a fingerprint collision:
    then the caller encodes every row.
    """
    _, inverse = torch.unique(row_keys(x, fingerprint), return_inverse=True)
    # First row of every group: scatter_reduce keeps the smallest row index per group.
    rows = torch.arange(x.shape[0], device=x.device)
    first = torch.full((int(inverse.max()) + 1,), x.shape[0], device=x.device, dtype=rows.dtype)
    first = first.scatter_reduce(0, inverse, rows, reduce="amin")
    unique = x[first]
    if not torch.equal(unique[inverse], x):
        return None
    return unique, inverse


class PointNet(nn.Module):
    """Per-point MLP and max-pool: (N, P, 3) -> (N, point_hidden[-1])."""

    def __init__(self, point_hidden: Sequence[int]):
        super().__init__()
        self.net = mlp([3, *point_hidden], activate_last=True)
        self.out_features = point_hidden[-1]

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        return self.net(points).amax(dim=-2)


class CloudPairEncoder(nn.Module):
    """Embeds the initial and final goal clouds: (B, P, 3) x 2 -> (B, 2 * E).

    One PointNet is shared by both clouds. Only a fixed random subset of `cloud_points` points is
    used (drawn once at construction, so the same cloud always gives the same embedding).
    """

    cache_size = 64
    """Episodes whose embedding is kept while acting (no gradient)."""

    def __init__(self, num_points: int, cloud_points: int, point_hidden: Sequence[int], seed: int = 0):
        super().__init__()
        gen = torch.Generator().manual_seed(seed)
        keep = min(cloud_points, num_points)
        self.register_buffer("subset", torch.randperm(num_points, generator=gen)[:keep], persistent=True)
        self.register_buffer("fingerprint", fingerprint_weights(2 * keep * 3, gen), persistent=False)
        self.pointnet = PointNet(point_hidden)
        self.out_features = 2 * self.pointnet.out_features
        self._cache: OrderedDict[int, torch.Tensor] = OrderedDict()
        self._cache_stamp: tuple = ()

    def _encode(self, pairs: torch.Tensor) -> torch.Tensor:
        """pairs: (N, 2, K, 3) -> (N, 2E)."""
        return self.pointnet(pairs).flatten(-2)

    def _weights_stamp(self) -> tuple:
        # In-place optimizer steps bump `_version`; swapped-in parameters change `id`.
        return tuple((id(p), p._version) for p in self.parameters())

    def forward(self, initial: torch.Tensor, final: torch.Tensor) -> torch.Tensor:
        batch = initial.shape[:-2]
        pairs = torch.stack([initial[..., self.subset, :], final[..., self.subset, :]], dim=-3)
        pairs = pairs.reshape(-1, *pairs.shape[-3:])  # (B, 2, K, 3)
        flat = pairs.flatten(1)
        # Inside vmap (a critic ensemble) data-dependent shapes are impossible: encode every row.
        dedup = (flat.shape[0] > 1 or not torch.is_grad_enabled()) and not _is_vmapped(flat)
        grouped = unique_rows(flat, self.fingerprint) if dedup else None
        if grouped is None:
            return self._encode(pairs).reshape(*batch, self.out_features)
        unique, inverse = grouped
        unique_pairs = unique.view(-1, *pairs.shape[1:])
        if torch.is_grad_enabled() or flat.shape[0] > self.cache_size:
            return self._encode(unique_pairs)[inverse].reshape(*batch, self.out_features)
        return self._cached_encode(unique, unique_pairs)[inverse].reshape(*batch, self.out_features)

    def _cached_encode(self, unique: torch.Tensor, unique_pairs: torch.Tensor) -> torch.Tensor:
        """Embeddings of `unique_pairs` (U, 2, K, 3), reusing those of earlier calls with the same weights."""
        stamp = self._weights_stamp()
        if stamp != self._cache_stamp:
            self._cache.clear()
            self._cache_stamp = stamp
        keys = row_keys(unique, self.fingerprint).tolist()
        missing = [i for i, k in enumerate(keys) if k not in self._cache]
        if missing:
            fresh = self._encode(unique_pairs[missing])
            for i, emb in zip(missing, fresh):
                self._cache[keys[i]] = emb
        for k in keys:
            self._cache.move_to_end(k)
        while len(self._cache) > self.cache_size:
            self._cache.popitem(last=False)
        return torch.stack([self._cache[k] for k in keys])


class ObservationEncoder(nn.Module):
    """Concatenates an MLP embedding of the vector observations with the goal-cloud embedding.

    Inputs are passed positionally in the order of `vector_keys` then `cloud_keys` (the two clouds,
    initial first). vector i: (*B, *shape_i) ; clouds: (*B, P, 3) -> (*B, out_features).
    """

    def __init__(self, vector_shapes: dict[str, tuple[int, ...]], cloud_keys: Sequence[str],
                 num_points: int, vector_hidden: Sequence[int], cloud_points: int,
                 point_hidden: Sequence[int]):
        super().__init__()
        if len(cloud_keys) not in (0, 2):
            raise ValueError(f"expected the two goal clouds (initial, final), got cloud keys {list(cloud_keys)}")
        self.vector_keys = list(vector_shapes)
        self.vector_ndims = [len(s) for s in vector_shapes.values()]
        in_vec = sum(int(torch.Size(s).numel()) for s in vector_shapes.values())
        if in_vec == 0 and not cloud_keys:
            raise ValueError("the observation has neither vectors nor clouds to encode")
        # vector_hidden=() passes the concatenated vectors through unchanged.
        self.vector_mlp = mlp([in_vec, *vector_hidden], activate_last=True) if in_vec else None
        self.clouds = CloudPairEncoder(num_points, cloud_points, point_hidden) if cloud_keys else None
        vec_out = (vector_hidden[-1] if vector_hidden else in_vec) if in_vec else 0
        self.out_features = vec_out + (self.clouds.out_features if self.clouds is not None else 0)

    def forward(self, *obs: torch.Tensor) -> torch.Tensor:
        vectors, clouds = obs[:len(self.vector_keys)], obs[len(self.vector_keys):]
        parts = []
        if self.vector_mlp is not None:
            flat = [v.flatten(v.ndim - n) if n != 1 else v for v, n in zip(vectors, self.vector_ndims)]
            parts.append(self.vector_mlp(torch.cat([f.to(torch.float32) for f in flat], dim=-1)))
        if self.clouds is not None:
            parts.append(self.clouds(*clouds))
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=-1)


class ActorNet(nn.Module):
    """Observation -> (loc, scale) of a TanhNormal: (*B, A) each."""

    def __init__(self, encoder: ObservationEncoder, hidden: Sequence[int], action_dim: int, scale_lb: float):
        super().__init__()
        from tensordict.nn import NormalParamExtractor

        self.encoder = encoder
        self.head = mlp([encoder.out_features, *hidden, 2 * action_dim])
        self.extract = NormalParamExtractor(scale_lb=scale_lb)

    def forward(self, *obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.extract(self.head(self.encoder(*obs)))


class CriticNet(nn.Module):
    """(observation, action) -> Q value (*B, 1) for SAC, or return quantiles (*B, Q) for TQC."""

    def __init__(self, encoder: ObservationEncoder, hidden: Sequence[int], action_dim: int, out_features: int):
        super().__init__()
        self.encoder = encoder
        self.head = mlp([encoder.out_features + action_dim, *hidden, out_features])

    def forward(self, *obs_and_action: torch.Tensor) -> torch.Tensor:
        *obs, action = obs_and_action
        return self.head(torch.cat([self.encoder(*obs), action], dim=-1))
