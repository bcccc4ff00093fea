"""AOTNet's two networks and their checkpoint format.

- `GeometricNet`: one cloud -> which geometric AOT, its parameters and its pose (world frame).
- `KinematicNet`: (initial, final) clouds, encoded separately by one shared encoder, features
  concatenated -> revolute or prismatic, axis + pivot or direction, and the motion amount; with
  its correspondence head (`correspondence.py`) also where each initial group went, and the joint
  solved from those matches (`matched_*`).

Each network normalizes its input itself (so training and perception cannot disagree):
the geometric net centres the cloud on its centroid (parameters stay metric); the kinematic net
centres both clouds on the initial cloud's centroid and divides by its RMS radius.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import torch
from torch import Tensor, nn

from agents.aotnet import aot_adapter as aot
from agents.aotnet.correspondence import CorrespondenceHead, joint_from_motion, rigid_motion
from agents.aotnet.encoder import EncoderConfig, PointEncoder
from agents.aotnet.heads import GeometricHeads, KinematicHeads, rotation_6d
from agents.aotnet.parallel import both


def rms_radius(cloud: Tensor, centre: Tensor) -> Tensor:
    """cloud (B, P, 3), centre (B, 3) -> (B,) root-mean-square distance to the centre."""
    return (cloud - centre[:, None]).pow(2).sum(-1).mean(-1).sqrt().clamp(min=1e-4)


class GeometricNet(nn.Module):
    kind = "geometric"

    def __init__(self, encoder: EncoderConfig = EncoderConfig(), names: list[str] | None = None):
        super().__init__()
        self.encoder_cfg = encoder
        self.names = list(names) if names is not None else aot.geometric_names()
        self.encoder = PointEncoder(encoder)
        self.heads = GeometricHeads(self.encoder.out_dim, self.names)

    def forward(self, cloud: Tensor) -> dict[str, Tensor]:
        """cloud (B, P, 3) world -> logits (B, T), unit/params (B, T, K), pose (B, T, 4, 4) world."""
        centre = cloud.mean(1)
        out = self.heads(self.encoder(cloud - centre[:, None]))
        b, t = out["pose9"].shape[:2]
        pose = torch.zeros(b, t, 4, 4, device=cloud.device)
        pose[..., :3, :3] = rotation_6d(out["pose9"][..., :6])
        pose[..., :3, 3] = centre[:, None] + out["pose9"][..., 6:]
        pose[..., 3, 3] = 1.0
        out["pose"] = pose
        return out


class KinematicNet(nn.Module):
    kind = "kinematic"

    def __init__(self, encoder: EncoderConfig = EncoderConfig(), names: list[str] | None = None,
                 correspondence: bool = True):
        super().__init__()
        self.encoder_cfg = encoder
        self.names = ["revolute", "prismatic"]
        self.encoder = PointEncoder(encoder)
        self.heads = KinematicHeads(self.encoder.out_dim)
        # Weights trained before session 36 have no correspondence head; they still load without one.
        self.correspondence = CorrespondenceHead(encoder.dim, encoder.heads) if correspondence else None

    def forward(self, initial: Tensor, final: Tensor, side_by_side: bool = False) -> dict[str, Tensor]:
        """initial, final (B, P, 3) world -> logits (B, 2), axis/direction (B, 3) unit,
        pivot (B, 3) world, amount (B, 2) [revolute rad, prismatic m], centre (B, 3), scale (B,).
        With the correspondence head also: centres0 (B, G, 3), centres1 (B, G1, 3) and matched
        (B, G, 3) in the normalized frame, match_logits (B, G, G1), moving_logit and visible_logit
        (B, G), and the joint solved from each centre's likeliest match (`matched_joint`).
        side_by_side: encode the two clouds in two threads (`parallel.both`; for one-thread inference:
        in training each thread would take torch's whole intra-op pool)."""
        centre = initial.mean(1)
        scale = rms_radius(initial, centre)
        norm = lambda c: (c - centre[:, None]) / scale[:, None, None]  # noqa: E731
        encode0, encode1 = (lambda: self.encoder.tokens(norm(initial))), (lambda: self.encoder.tokens(norm(final)))
        (centres0, tokens0), (centres1, tokens1) = both(encode0, encode1) if side_by_side else (encode0(), encode1())
        out = self.heads(self.encoder.pool(tokens0), self.encoder.pool(tokens1))
        out["pivot_normalized"] = out["pivot"]
        out["pivot"] = centre + scale[:, None] * out["pivot"]
        out["amount"] = out["amount"] * torch.stack([torch.ones_like(scale), scale], -1)
        out["centre"], out["scale"] = centre, scale
        if self.correspondence is not None:
            out |= self.correspondence(tokens0[:, 1:], centres1, tokens1[:, 1:])
            out["centres0"], out["centres1"] = centres0, centres1
            weight = out["moving_logit"].sigmoid() * out["visible_logit"].sigmoid()
            # Solved from each centre's likeliest match, not the soft `matched` (trained by L2): a
            # softmax average is pulled towards the final centres' mean, which on the env's dev parts
            # put the pivot 21 cm off the axis, against 8 cm (axis 19 -> 12 degrees).
            likeliest = torch.gather(centres1, 1, out["match_logits"].argmax(-1)[..., None].expand(-1, -1, 3))
            out |= matched_joint(centres0, likeliest, weight, centre, scale)
        return out


def matched_joint(source: Tensor, matched: Tensor, weight: Tensor, centre: Tensor, scale: Tensor
                  ) -> dict[str, Tensor]:
    """The joint of the matches: source, matched (B, G, 3) normalized, weight (B, G) (the
    probability that a centre moved and stayed in view) -> matched_axis (B, 3) unit, matched_pivot
    (B, 3) world, matched_direction (B, 3) unit, matched_amount (B, 2) [revolute rad, prismatic m]."""
    rot, shift = rigid_motion(source, matched, weight)
    axis, angle, pivot = joint_from_motion(rot, shift)
    w = weight / weight.sum(-1, keepdim=True).clamp(min=1e-9)
    move = (w[..., None] * (matched - source)).sum(1)  # mean displacement of the moving groups
    length = move.norm(dim=-1)
    return {"matched_axis": axis, "matched_pivot": centre + scale[:, None] * pivot,
            "matched_direction": move / length[:, None].clamp(min=1e-9),
            "matched_amount": torch.stack([angle, length * scale], -1)}


NETS = {"geometric": GeometricNet, "kinematic": KinematicNet}


def build(kind: str, encoder: EncoderConfig, correspondence: bool = True, names: list[str] | None = None
          ) -> nn.Module:
    """A fresh network; `correspondence`: whether a kinematic net has its correspondence head;
    `names`: its templates (default: the net's own)."""
    if kind not in NETS:
        raise KeyError(f"unknown AOTNet network {kind!r}; valid: {', '.join(NETS)}")
    if kind == "kinematic":
        return KinematicNet(encoder, names, correspondence)
    return NETS[kind](encoder, names)


def checkpoint_payload(model: nn.Module) -> dict:
    """What a shipped weights file holds: enough to rebuild the network without its config."""
    payload = {"kind": model.kind, "encoder": asdict(model.encoder_cfg), "names": model.names,
               "state_dict": model.state_dict()}
    if model.kind == "kinematic":
        payload["correspondence"] = model.correspondence is not None
    return payload


def half_precision(payload: dict) -> dict:
    """The payload with float tensors stored as float16 (shipped weights: half the bytes; `load_network`
    loads them back into float32 parameters)."""
    sd = {k: v.half() if v.is_floating_point() else v for k, v in payload["state_dict"].items()}
    return payload | {"state_dict": sd, "stored_dtype": "float16"}


def load_network(path: str | Path) -> nn.Module:
    """Rebuild a `GeometricNet` or `KinematicNet` from a weights file or a training checkpoint."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no AOTNet weights at {path}; train them with "
                                f"`python -m agents.aotnet.train` (see docs/aotnet.md)")
    blob = torch.load(path, map_location="cpu", weights_only=False)
    blob = blob.get("network", blob)  # a training checkpoint nests the payload
    # Kinematic weights from before session 36 say nothing of a correspondence head: they have none.
    model = build(blob["kind"], EncoderConfig(**blob["encoder"]), blob.get("correspondence", False), blob["names"])
    if blob["kind"] == "geometric" and list(blob["names"]) != aot.geometric_names():
        raise ValueError(f"{path} was trained on templates {blob['names']}, but the AOT library now "
                         f"has {aot.geometric_names()}; retrain with `python -m agents.aotnet.train`")
    model.load_state_dict(blob["state_dict"])
    return model.eval()
