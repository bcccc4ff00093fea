"""aot_core: Analytic Ontology Templates (AOTs) for articulated objects. Pure torch; no simulator.

Public API (all tensors float32, batched first; every method takes an optional world `pose` (B, 4, 4)):

    import aot_core
    aot_core.names(kind="geometric")          # or "kinematic", or None for all; sorted names
    t = aot_core.get("ring")                  # Template; unknown name -> KeyError listing valid names
    aot_core.template_id("ring"); aot_core.template_name(2)   # stable integer ids and back
    t.kind                                    # "geometric" or "kinematic"
    t.param_names, t.num_params, t.specs      # ParamSpec(name, low, high, unit, doc, at_most)
    t.param_low, t.param_high                 # (num_params,) float32
    p = t.sample_params(8, seed=0)            # (8, num_params), uniform in the ranges
    t.validate(p)                             # ValueError naming the bad parameter
    d = t.sdf(x, p, pose=None)                # x (8, P, 3) -> (8, P), negative inside
    v, f = t.mesh(p)                          # (8, V, 3) differentiable; (F, 3) int64 fixed
    s = t.sample_surface(p, 2048, seed=0)     # (8, 2048, 3) on the exact surface
    g = t.grasps(p)                           # (8, K, 4, 4) in SE(3): z approaches, y closes fingers
    t.size(p)                                 # (8,) largest bounding-box side
    t.canonical_pose(M)                       # unique pose under the shape's symmetries
    c = aot_core.render_partial(t, p, 2048, camera_pos, pose=None, seed=0)   # (8, 2048, 3) one view
    c = aot_core.augment(c, noise_std=0.002, dropout=0.1, outlier_ratio=0.01, seed=0)
    cams = aot_core.random_cameras(t, p, pose=None, seed=0)                 # (8, 3)
    aot_core.point2mesh_loss(t, p, points, pose=None)                        # mean |sdf|
    aot_core.point_mesh_distance(points, v, f)                               # exact, (8, P)
    t.part_params(p), t.basic_parts()         # composites: per-part params; (name, basic template)

    k = aot_core.get("revolute"); kp = k.sample_params(8, seed=0)
    T = k.transform(kp, q)                    # q (8,) -> (8, 4, 4) rigid motion from q = 0
    u = k.force_direction(kp, pts, q)         # pts (8, P, 3) at q = 0 -> (8, P, 3) unit vectors
    k.axis(kp), k.encode(axis, pivot, lower, upper)   # unit axis; canonical params from a joint
    before, after = k.render_pair(t, p, kp, q, 2048)  # the geometric instance before/after moving

Conventions: metres, radians, z-up; a pose M maps template -> world and the SDF is `F(M^-1 x)`;
`R(a, b, c) = Z(c) Y(b) X(a)` (`transforms.euler_zyx`); grasps are `M · local(params) · M_g*` with
`M_g* = GRIPPER_CANONICAL` (identity in the grasp convention above). See docs/aot.md.
"""

from .composite import Composite, Part, placed
from .geometric import GRASP_DEPTH
from .losses import point2mesh_loss, point_mesh_distance, point_triangle_distance
from .params import ParamSpec
from .registry import get, names, register, template_id, template_name, unregister
from .render import augment, default_camera, random_cameras, render_partial
from .template import GRIPPER_CANONICAL, GeometricTemplate, KinematicTemplate, Template

__all__ = [
    "Composite", "Part", "placed", "GRASP_DEPTH", "point2mesh_loss", "point_mesh_distance",
    "point_triangle_distance", "ParamSpec", "get", "names", "register", "template_id", "template_name",
    "unregister", "augment", "default_camera", "random_cameras", "render_partial", "GRIPPER_CANONICAL",
    "GeometricTemplate", "KinematicTemplate", "Template",
]
