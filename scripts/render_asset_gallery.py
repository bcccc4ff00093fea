"""Render `docs/assets/<Category>.png`: a few procedural objects per category, closed and opened.

    python scripts/render_asset_gallery.py [--n-objects 4] [--out-dir docs/assets]

Uses SAPIEN's camera (it renders on the CPU through Mesa lavapipe). Each object is shown from the
front-left, once closed and once with every movable joint at `--open-fraction` of its range.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import sapien
import tyro

from aot_envs.assets.procedural import TEST_SEED0, generate_object
from aot_envs.tasks import CATEGORIES


@dataclass
class Args:
    n_objects: int = 4
    """Objects per category (test seeds TEST_SEED0, TEST_SEED0 + 1, ...)."""
    open_fraction: float = 0.6
    """Joint position of the 'opened' view, as a fraction of each joint's range."""
    out_dir: Path = Path("docs/assets")
    """Where the pictures go."""
    categories: tuple[str, ...] = CATEGORIES
    """Categories to render."""
    resolution: int = 320
    """Side of each view in pixels."""


def look_at(eye: np.ndarray, target: np.ndarray) -> sapien.Pose:
    """Pose of a SAPIEN camera (x forward, y left, z up) at `eye` looking at `target`."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    left = np.cross([0.0, 0.0, 1.0], forward)
    left /= np.linalg.norm(left)
    up = np.cross(forward, left)
    mat = np.eye(4)
    mat[:3, :3] = np.stack([forward, left, up], axis=1)
    mat[:3, 3] = eye
    return sapien.Pose(mat)


class Studio:
    """One SAPIEN scene and camera reused for every picture (the first render compiles shaders)."""

    def __init__(self, resolution: int):
        self.scene = sapien.Scene()
        self.scene.set_ambient_light([0.35, 0.35, 0.35])
        self.scene.add_directional_light([0.6, 0.4, -1.0], [0.8, 0.8, 0.8])
        self.scene.add_directional_light([-0.3, -0.6, -0.4], [0.35, 0.35, 0.35])
        ground = self.scene.create_actor_builder()
        ground.add_box_visual(sapien.Pose([0, 0, -0.005]), [5, 5, 0.005], material=[0.85, 0.85, 0.82])
        ground.build_static(name="ground")
        self.camera = self.scene.add_camera("gallery", resolution, resolution, np.radians(45), 0.01, 50.0)

    def render(self, urdf: Path, fractions: tuple[float, ...]) -> list[np.ndarray]:
        """RGB images `(H, W, 3)` of the object with all movable joints at each fraction of their range."""
        loader = self.scene.create_urdf_loader()
        loader.fix_root_link = True
        art = loader.load(str(urdf))
        # Frame the object from its closed-state bounding box (read from the OBJ files).
        verts = _object_vertices(urdf)
        lo, hi = verts.min(0), verts.max(0)
        center = 0.5 * (lo + hi)
        direction = np.array([-1.0, 0.75, 0.6])
        eye = center + direction / np.linalg.norm(direction) * np.linalg.norm(hi - lo) * 1.3
        self.camera.set_local_pose(look_at(eye, center))
        limits = art.get_qlimits()
        images = []
        for fraction in fractions:
            art.set_qpos(limits[:, 0] + fraction * (limits[:, 1] - limits[:, 0]))
            self.scene.update_render()
            self.camera.take_picture()
            images.append(np.clip(self.camera.get_picture("Color")[..., :3], 0, 1))
        self.scene.remove_articulation(art)
        return images


def _object_vertices(urdf: Path) -> np.ndarray:
    """All visual vertices `(N, 3)` of a procedural object at its closed state, object frame."""
    import xml.etree.ElementTree as ET

    root = ET.parse(urdf).getroot()
    parent = {j.find("child").get("link"): (j.find("parent").get("link"), np.array(j.find("origin").get("xyz").split(), float))
              for j in root.findall("joint")}

    def origin(link: str) -> np.ndarray:
        return np.zeros(3) if link not in parent else parent[link][1] + origin(parent[link][0])

    out = []
    for link in root.findall("link"):
        for vis in link.findall("visual"):
            text = (urdf.parent / vis.find("geometry/mesh").get("filename")).read_text()
            v = np.array([l.split()[1:4] for l in text.splitlines() if l.startswith("v ")], float)
            out.append(v + origin(link.get("name")))
    return np.concatenate(out)


def main(args: Args) -> None:
    args.out_dir.mkdir(parents=True, exist_ok=True)
    studio = Studio(args.resolution)
    with tempfile.TemporaryDirectory() as tmp:
        for category in args.categories:
            fig, axes = plt.subplots(2, args.n_objects, figsize=(2.6 * args.n_objects, 5.6))
            axes = np.asarray(axes).reshape(2, args.n_objects)
            for k in range(args.n_objects):
                folder = generate_object(category, TEST_SEED0 + k, Path(tmp))
                styles = json.loads((folder / "meta.json").read_text())["styles"]
                images = studio.render(folder / "mobility.urdf", (0.0, args.open_fraction))
                for row, image in enumerate(images):
                    ax = axes[row, k]
                    ax.imshow(image)
                    ax.set_axis_off()
                label = ", ".join(f"{v}" for v in styles.values())
                axes[0, k].set_title(f"{folder.name}\n{label}", fontsize=6)
            axes[0, 0].text(-0.08, 0.5, "closed", transform=axes[0, 0].transAxes, rotation=90, va="center", fontsize=8)
            axes[1, 0].text(-0.08, 0.5, f"{int(100 * args.open_fraction)}% open", transform=axes[1, 0].transAxes,
                            rotation=90, va="center", fontsize=8)
            fig.suptitle(f"Procedural {category} (test seeds)", fontsize=10)
            fig.tight_layout()
            path = args.out_dir / f"{category}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            print(f"wrote {path}")


if __name__ == "__main__":
    main(tyro.cli(Args))
