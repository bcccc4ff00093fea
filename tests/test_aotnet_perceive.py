"""AOTNet's perception pipeline: segmentation of the moving part, bad input, the Perception record."""

import math

import pytest
import torch

from agents.aotnet import aot_adapter as aot
from agents.aotnet import data
from agents.aotnet.encoder import EncoderConfig
from agents.aotnet.metrics import mask_iou
from agents.aotnet.model import GeometricNet, KinematicNet
from agents.aotnet.perceive import AOTNetModels, perceive
from agents.aotnet.segment import distinct_points, segment_moving

TINY = EncoderConfig.preset("tiny")


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    return AOTNetModels(KinematicNet(TINY).eval(), GeometricNet(TINY).eval())


def _scene(seed: int, move: bool = True):
    """A floor (resampled independently in each state, like two renders) under one AOT instance that
    slides by 1.5 of its size: initial (N, 3), final (M, 3) and the number of part points in each."""
    g = torch.Generator().manual_seed(seed)
    tid, params, _, names = data.sample_instances(1, g)
    name = names[int(tid)]
    p = params[:, : aot.template(name).num_params]
    pose = torch.eye(4)[None]
    size = float(aot.size(name, p))
    moved = pose.clone()
    moved[0, :3, 3] = torch.tensor([0.0, 1.5 * size, 0.0]) if move else 0.0
    cam = aot.cameras(name, p, pose, seed)
    part0 = aot.render_partial(name, p, pose, cam, 1024, seed)[0]
    part1 = aot.render_partial(name, p, moved, cam, 1024, seed + 1)[0]

    def floor():
        u = torch.rand(3000, 3, generator=g) * 4 * size - 1.5 * size
        u[:, 2] = min(part0[:, 2].min(), part1[:, 2].min()) - 0.01
        return u
    return torch.cat([floor(), part0]), torch.cat([floor(), part1]), part0.shape[0]


def test_segmentation_recovers_the_moving_part():
    initial, final, n_part = _scene(3)
    seg = segment_moving(initial, final)
    truth = torch.zeros(initial.shape[0], dtype=torch.bool)
    truth[-n_part:] = True
    for mask in (seg.initial_mask, seg.final_mask):
        iou = mask_iou(truth, mask)
        assert iou > 0.8, iou


def test_nothing_moves_when_the_clouds_are_the_same_scene():
    initial, _, _ = _scene(4)
    seg = segment_moving(initial, initial + 1e-4 * torch.randn(initial.shape, generator=torch.Generator().manual_seed(0)))
    assert seg.num_moving < 10


def test_a_cloud_resampled_with_repeats_segments_like_its_distinct_points():
    # A render with fewer pixels than the cloud's size repeats points; a repeat is its own nearest
    # neighbour, and before the fix every point of such a cloud read as moving.
    initial, final, n_part = _scene(3)
    g = torch.Generator().manual_seed(1)
    i0 = torch.cat([torch.arange(len(initial)), torch.randint(len(initial), (len(initial),), generator=g)])
    i1 = torch.cat([torch.arange(len(final)), torch.randint(len(final), (len(final),), generator=g)])
    distinct = segment_moving(initial, final)
    repeated = segment_moving(initial[i0], final[i1])
    assert torch.equal(repeated.initial_mask, distinct.initial_mask[i0])
    assert torch.equal(repeated.final_mask, distinct.final_mask[i1])
    assert 0 < repeated.num_moving < len(i0) / 2


def test_distinct_points_keeps_first_occurrences_in_order_and_maps_every_row_back():
    cloud = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [-0.0, 0.0, -0.0], [5.0, 5.0, 5.0]])
    distinct, inverse = distinct_points(cloud)
    assert torch.equal(distinct, cloud[[0, 1, 4]])  # -0.0 equals 0.0
    assert torch.equal(inverse, torch.tensor([0, 1, 0, 1, 2])) and torch.equal(distinct[inverse], cloud)
    fresh = torch.randn(50, 3)
    same, identity = distinct_points(fresh)
    assert torch.equal(same, fresh) and torch.equal(identity, torch.arange(50))


def test_perceive_returns_world_frame_aot_instances(models):
    initial, final, _ = _scene(5)
    p = perceive(initial, final, models)
    assert p.kinematic.template in ("revolute", "prismatic")
    assert 0.0 <= p.kinematic.confidence <= 1.0 and p.kinematic.axis.shape == (3,)
    assert torch.isclose(p.kinematic.axis.norm(), torch.tensor(1.0), atol=1e-5)
    assert p.geometric is not None and p.geometric.pose.shape == (4, 4) and p.geometric.params.ndim == 1
    assert p.num_moving_points >= 50 and p.latency_s > 0


@pytest.mark.parametrize("refine_steps", [0, 2])
def test_perceive_inside_torch_inference_mode_gives_the_same_perception(models, refine_steps):
    # An evaluation loop may run its policies under torch.inference_mode, which forbids the autograd
    # that the joint fit and refinement descend with.
    initial, final, _ = _scene(5)
    plain = perceive(initial, final, models, refine_steps=refine_steps, memo=False)
    with torch.inference_mode():
        inside = perceive(initial.clone(), final.clone(), models, refine_steps=refine_steps, memo=False)
    assert inside.kinematic.template == plain.kinematic.template
    assert torch.equal(inside.kinematic.axis, plain.kinematic.axis) and torch.equal(inside.moving_mask, plain.moving_mask)
    assert torch.equal(inside.geometric.params, plain.geometric.params)


@pytest.mark.parametrize("bad, message", [
    (torch.zeros(0, 3), "empty"),
    (torch.tensor([[0.0, float("nan"), 0.0]] * 100), "NaN"),
    (torch.zeros(100, 2), "shape"),
])
def test_perceive_rejects_bad_clouds(models, bad, message):
    good = torch.rand(100, 3)
    with pytest.raises(ValueError, match=message):
        perceive(bad, good, models)
    with pytest.raises(ValueError, match=message):
        perceive(good, bad, models)


def test_too_few_moving_points_gives_a_flagged_result_not_a_crash(models):
    g = torch.Generator().manual_seed(0)
    static = torch.rand(2000, 3, generator=g)
    moved = torch.rand(20, 3, generator=g) * 0.05 + 2.0
    p = perceive(torch.cat([static, moved]), torch.cat([static, moved + torch.tensor([0.0, 0.0, 0.5])]), models)
    assert p.low_confidence and any("moving points" in r for r in p.reasons)
    assert p.num_moving_points < 50
    p = perceive(static, static, models)  # nothing moved at all
    assert p.low_confidence and p.num_moving_points == 0


def test_perception_encodes_as_the_suites_aot_vector(models):
    observations = pytest.importorskip("aot_envs.observations", reason="the suite's observation module is absent")
    from agents.aotnet.perception import perception_to_vector

    initial, final, _ = _scene(6)
    p = perceive(initial, final, models)
    layout = observations.aot_vector_layout()
    vec = perception_to_vector(p, initial[p.moving_mask].mean(0).numpy())
    assert vec.shape == (layout.dim,)
    back = observations.decode_aot(layout, vec)
    assert back["template"] == p.geometric.template and back["joint_type"] == p.kinematic.template
    assert back["limits"][1] == pytest.approx(p.kinematic.range_estimate, rel=1e-5)


def test_a_repeated_perception_is_answered_from_the_memo_and_equals_a_fresh_one(models):
    initial, final, _ = _scene(6)
    first = perceive(initial, final, models)
    assert perceive(initial.clone(), final.clone(), models) is first  # same content: no recomputation
    fresh = perceive(initial, final, models, memo=False)
    assert fresh is not first and fresh.kinematic.template == first.kinematic.template
    assert torch.equal(fresh.kinematic.axis, first.kinematic.axis) and torch.equal(fresh.moving_mask, first.moving_mask)
    shifted = perceive(initial, final + 1e-3, models)  # other input, or other settings: computed anew
    assert shifted is not first and perceive(initial, final, models, fit_steps=5) is not first


def test_a_door_that_hides_its_own_initial_placement_is_found_turning_not_sliding():
    """A double door's leaf (`proc_Door_100002` joint_1, episode seed 4 of the table) swung 1.73 rad
    towards the camera covers where it was: segmentation keeps 175 of its 920 initial points, so the
    joint fit runs backwards, where the turn and the slide hide the part equally well in the initial
    view. The forward fit on the kept strip turns it at 0.13 of the slide's cost
    (`joint_fit.FORWARD_EVIDENCE`); until session 29 it came out a slide, 82 degrees off."""
    import gymnasium as gym

    import aot_envs  # noqa: F401  (registers the AOT/ ids)
    from agents.aotnet.perceive import load_default_model

    env = gym.make("AOT/OpenDoor-v0", obs_mode="raw")
    try:
        obs, _ = env.reset(seed=4, options={"object_id": "proc_Door_100002", "joint": "joint_1", "reconfigure": True})
    finally:
        env.close()
    cloud = lambda key: torch.as_tensor(obs[key], dtype=torch.float32)
    p = perceive(cloud("cloud_initial"), cloud("cloud_final"), load_default_model(), eye=cloud("camera_eye"))
    k = p.kinematic
    assert k.template == "revolute", p.fit_cost_m
    assert abs(float(k.axis[2])) > math.cos(math.radians(15))  # the hinge is vertical
    assert k.range_estimate == pytest.approx(1.73, abs=0.25)
