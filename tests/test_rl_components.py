"""Encoders, the per-episode cloud bank and the uniform multi-task env of the RL baselines."""

from __future__ import annotations

from collections import Counter

import gymnasium as gym
import pytest
import torch
from tensordict import TensorDict

from agents.rl.cloud_bank import CLOUD_ID, CloudBank
from agents.rl.config import TrainConfig
from agents.rl.encoders import CloudPairEncoder, ObservationEncoder, fingerprint_weights, is_cloud_shape, row_keys, unique_rows
from agents.rl.multitask import UniformMultiTaskEnv


def episode_clouds(n_episodes: int, steps: int, points: int = 64, seed: int = 0):
    """(n_episodes * steps, P, 3) x 2: each episode's clouds repeated over its steps."""
    g = torch.Generator().manual_seed(seed)
    init = torch.randn(n_episodes, points, 3, generator=g)
    final = init + 0.1
    return init.repeat_interleave(steps, 0), final.repeat_interleave(steps, 0)


def test_cloud_shape_detection():
    assert is_cloud_shape((2048, 3)) and not is_cloud_shape((7,)) and not is_cloud_shape((4, 3))


def test_unique_rows_groups_exactly():
    x = torch.tensor([[1.0, 2.0], [3.0, 4.0], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]])
    unique, inverse = unique_rows(x, fingerprint_weights(2, torch.Generator().manual_seed(0)))
    assert unique.shape == (3, 2)
    torch.testing.assert_close(unique[inverse], x)


def test_equal_rows_get_equal_keys_wherever_they_sit_in_the_batch():
    # The same cloud row at every position of a batch whose rows are not all equal (a float matmul
    # may sum rows in different orders by their position; integer keys are exact).
    g = torch.Generator().manual_seed(0)
    row = torch.randn(1, 6144, generator=g)
    x = torch.cat([row, torch.randn(5, 6144, generator=g), row, row, torch.randn(3, 6144, generator=g), row])
    keys = row_keys(x, fingerprint_weights(6144, g))
    assert len({int(keys[i]) for i in (0, 6, 7, 11)}) == 1
    assert len(set(keys.tolist())) == 9  # 8 other distinct rows and the repeated one


def test_cloud_encoder_dedup_matches_per_row_encoding_and_gradients():
    torch.manual_seed(0)
    enc = CloudPairEncoder(num_points=64, cloud_points=32, point_hidden=(16, 8))
    init, final = episode_clouds(3, 4)
    out = enc(init, final)  # deduplicated: 3 distinct pairs
    ref = torch.stack([enc._encode(torch.stack([i[enc.subset], f[enc.subset]])[None])[0]
                       for i, f in zip(init, final)])
    torch.testing.assert_close(out, ref)
    out.sum().backward()
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in enc.parameters())


def test_cloud_encoder_encodes_each_episode_once(monkeypatch):
    enc = CloudPairEncoder(num_points=64, cloud_points=32, point_hidden=(8,))
    rows = []
    real = enc._encode
    monkeypatch.setattr(enc, "_encode", lambda pairs: rows.append(pairs.shape[0]) or real(pairs))
    init, final = episode_clouds(2, 5)
    enc(init, final)
    assert rows == [2]  # a batch of 10 steps from 2 episodes: 2 PointNet rows
    rows.clear()
    with torch.no_grad():  # acting: step after step of one episode hits the cache
        first = enc(init[:1], final[:1])
        again = enc(init[1:2], final[1:2])
    assert rows == [1] and torch.equal(first, again)
    with torch.no_grad():
        for p in enc.parameters():
            p.add_(0.1)  # an optimizer step changes the weights: the cache must not be reused
        changed = enc(init[:1], final[:1])
    assert rows == [1, 1] and not torch.equal(first, changed)


def test_observation_encoder_shapes_with_leading_batch_dims():
    enc = ObservationEncoder({"a": (3,), "b": (2, 2)}, ["c0", "c1"], 64, (16,), 16, (8,))
    init, final = episode_clouds(2, 3)
    out = enc(torch.randn(6, 3), torch.randn(6, 2, 2), init, final)
    assert out.shape == (6, enc.out_features) == (6, 16 + 16)
    vec_only = ObservationEncoder({"a": (3,)}, [], 0, (), 16, (8,))
    assert vec_only(torch.randn(2, 5, 3)).shape == (2, 5, 3)


def transitions(init, final):
    n = init.shape[0]
    return TensorDict({"cloud_i": init, "cloud_f": final, "x": torch.arange(n, dtype=torch.float32),
                       "next": {"cloud_i": init, "cloud_f": final}}, [n])


def test_cloud_bank_roundtrip_stores_each_episode_once():
    bank = CloudBank(["cloud_f", "cloud_i"], capacity=2)
    init, final = episode_clouds(3, 4)
    packed = bank.compress(transitions(init, final), lambda: torch.zeros(0, dtype=torch.int64))
    assert "cloud_i" not in packed.keys() and ("next", "cloud_i") not in packed.keys(True)
    assert len(bank) == 3 and bank.capacity >= 3  # grew from 2
    # A later batch continuing the last episode reuses its slot.
    more = bank.compress(transitions(init[-2:], final[-2:]), lambda: packed[CLOUD_ID])
    assert len(bank) == 3 and torch.equal(more[CLOUD_ID], packed[CLOUD_ID][-2:])
    restored = bank.decompress(packed.clone())
    torch.testing.assert_close(restored["cloud_i"], init)
    torch.testing.assert_close(restored["next", "cloud_f"], final)


def test_cloud_bank_reuses_unreferenced_slots_and_survives_state_dict():
    bank = CloudBank(["cloud_f", "cloud_i"], capacity=4)
    a = bank.compress(transitions(*episode_clouds(2, 3, seed=1)), lambda: torch.zeros(0, dtype=torch.int64))
    # The buffer now only refers to the second episode: the first one's slot is free again.
    live = a[CLOUD_ID][3:]
    b = bank.compress(transitions(*episode_clouds(2, 3, seed=2)), lambda: live)
    assert len(bank) == 3 and bank.capacity == 4
    assert set(b[CLOUD_ID].tolist()).isdisjoint(live.tolist())
    copy = CloudBank(["cloud_f", "cloud_i"])
    copy.load_state_dict(bank.state_dict())
    torch.testing.assert_close(copy.decompress(b.clone())["cloud_i"], bank.decompress(b.clone())["cloud_i"])


class Tagged(gym.Env):
    observation_space = gym.spaces.Box(-1, 1, (2,))
    action_space = gym.spaces.Box(-1, 1, (1,))

    def __init__(self, tag):
        self.tag = tag

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action):
        return self.observation_space.sample(), 0.0, False, False, {}


def test_multitask_env_samples_tasks_uniformly_and_lazily():
    made = []
    env = UniformMultiTaskEnv(["A", "B", "C"], lambda i: made.append(i) or Tagged(i))
    assert made == ["A"]  # only the first env exists before any reset
    env.reset(seed=0)
    counts = Counter(env.reset()[1]["task"] for _ in range(600))
    assert set(counts) == {"A", "B", "C"}
    assert all(abs(c - 200) < 60 for c in counts.values()), counts  # ~4.5 sigma of a binomial(600, 1/3)
    assert sorted(made) == ["A", "B", "C"]
    assert env.step(env.action_space.sample())[4]["task"] == env.current_task


def test_multitask_env_rejects_mismatched_spaces():
    class Other(Tagged):
        observation_space = gym.spaces.Box(-1, 1, (3,))

    env = UniformMultiTaskEnv(["A", "B"], lambda i: Tagged(i) if i == "A" else Other(i))
    with pytest.raises(ValueError, match="different observation"):
        for _ in range(50):
            env.reset()


def test_config_validate_names_the_fix():
    with pytest.raises(ValueError, match="use one of sac, tqc"):
        TrainConfig(algo="ppo").validate()  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="use one of raw, raw_jp, aot"):
        TrainConfig(obs="pixels").validate()  # type: ignore[arg-type]
    cfg = TrainConfig(algo="tqc", obs="raw")
    assert TrainConfig.from_dict(cfg.to_dict()) == cfg


def test_replay_contents_saves_filled_rows_and_keeps_eviction_order():
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from agents.rl.checkpoint import replay_contents, restore_replay

    def buffer():
        return TensorDictReplayBuffer(storage=LazyTensorStorage(10), batch_size=4)

    rb = buffer()
    rb.extend(TensorDict({"a": torch.arange(13.0)}, [13]))  # wrapped: rows 3..12 remain
    contents = replay_contents(rb)
    assert contents["data"]["a"].tolist() == list(range(3, 13))  # oldest first, only filled rows
    copy = buffer()
    restore_replay(copy, contents)
    for b in (rb, copy):
        b.extend(TensorDict({"a": torch.tensor([100.0])}, [1]))  # evicts the oldest (3) in both
    assert sorted(copy.storage.get(slice(0, 10))["a"].tolist()) == sorted(rb.storage.get(slice(0, 10))["a"].tolist())
    assert 3.0 not in copy.storage.get(slice(0, 10))["a"].tolist()


def test_tensor_module_writes_what_tensordictmodule_writes():
    from tensordict.nn import TensorDictModule

    from agents.rl.tensor_module import TensorModule

    net = torch.nn.Linear(3, 4)
    split = lambda x: tuple(net(x).chunk(2, dim=-1))  # noqa: E731  (two outputs)
    data = TensorDict({"obs": torch.randn(5, 3)}, [5])
    outs = [cls(split, in_keys=["obs"], out_keys=["a", ("nested", "b")])(data.clone())
            for cls in (TensorDictModule, TensorModule)]
    assert set(outs[0].keys(True, True)) == set(outs[1].keys(True, True)) == {"obs", "a", ("nested", "b")}
    for key in outs[0].keys(True, True):
        torch.testing.assert_close(outs[0][key], outs[1][key])
    with pytest.raises(RuntimeError, match="more out_keys"):  # tensordict's own errors are kept
        TensorModule(lambda x: x, in_keys=["obs"], out_keys=["a", "b"])(data.clone())
