"""The lockstep runtime (book chapter 7): one seeding scheme, disjoint start splits, episodes that do
not depend on their slot or neighbours, resume by replay, and the registry."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from trustnav_core.runtime import Decision, LockstepEnvs, episode_seed, episode_specs, run_episodes
from trustnav_core.runtime.vector import make_env
from trustnav_core.world.env import START_SPLIT_CYCLE, start_split_mask


def random_decider(obs, specs):
    return Decision(np.array([s.rng.integers(3) for s in specs]), {"mean_action_variance": np.zeros(len(specs))})


def envs(n, steps=60):
    return LockstepEnvs(lambda: make_env(max_episode_steps=steps), n)


def test_seeding_depends_on_seed_stream_and_episode_only():
    a, b = episode_seed(3, "test", 5), episode_seed(3, "test", 5)
    assert a[0] == b[0] and a[1].integers(1 << 30) == b[1].integers(1 << 30)
    others = {episode_seed(3, "test", 6)[0], episode_seed(4, "test", 5)[0], episode_seed(3, "validation", 5)[0],
              episode_seed(3, "train", 5)[0]}
    assert a[0] not in others and len(others) == 4
    with pytest.raises(ValueError, match="stream"):
        episode_seed(0, "holdout", 0)
    with pytest.raises(ValueError, match="non-negative"):
        episode_seed(-1, "test", 0)


def test_start_splits_are_disjoint_and_cover_the_candidates():
    from trustnav_core.world.maps import make_map

    n = len(make_map("circuit", None).starts)
    masks = {s: start_split_mask(n, s) for s in ("train", "validation", "test")}
    assert sum(m.astype(int) for m in masks.values()).tolist() == [1] * n  # each candidate in exactly one split
    assert masks["train"].sum() == sum(START_SPLIT_CYCLE[i % 5] == "train" for i in range(n))
    with pytest.raises(ValueError, match="start_split"):
        start_split_mask(n, "holdout")


def test_episodes_start_from_their_split():
    from trustnav_core.world.maps import make_map

    starts = make_map("circuit", None).starts
    for stream in ("train", "validation", "test"):
        allowed = starts[start_split_mask(len(starts), stream)]
        with envs(4, steps=2) as e:
            rows = []
            poses = []
            run_episodes(e, random_decider, episode_specs(0, stream, 8), on_start=lambda s, i: poses.append(i["pose"][:2]))
            d = np.min(np.linalg.norm(np.array(poses)[:, None, :] - allowed[None], axis=-1), axis=1)
            assert np.all(d < 1e-9), f"{stream}: a start pose outside its split"


def test_an_episode_does_not_depend_on_its_slot_or_neighbours():
    specs = episode_specs(7, "test", 6)
    with envs(3) as e:
        together = run_episodes(e, random_decider, specs, columns=("mean_action_variance",))
    with envs(1) as e:
        alone = run_episodes(e, random_decider, episode_specs(7, "test", [4]), columns=("mean_action_variance",))
    assert [r["episode"] for r in together] == list(range(6))  # results in the order given
    assert alone[0] == together[4]
    assert len({r["seed"] for r in together}) == 6


def test_replay_rebuilds_the_env_state():
    spec = episode_specs(2, "train", 1)[0]
    actions = [0, 0, 1, 0, 2, 0, 0]
    with envs(2) as e:
        e.start(0, spec)
        for a in actions:
            e.step([0], np.array([a]))
        direct = e.obs[0].copy()
        e.replay(1, episode_specs(2, "train", 1)[0], actions)
        assert np.array_equal(e.obs[1], direct)
        # and they go on identically
        out0 = e.step([0, 1], np.array([0, 0]))
        assert np.array_equal(out0[0][0], out0[0][1]) and out0[1][0] == out0[1][1]


def test_should_stop_leaves_episodes_unfinished_and_bad_slots_are_refused():
    with envs(2, steps=500) as e:
        rows = run_episodes(e, random_decider, episode_specs(0, "test", 4), should_stop=lambda: True)
    assert len(rows) <= 2
    with pytest.raises(ValueError, match="positive int"):
        LockstepEnvs(lambda: make_env(), 0)


def test_registry_is_the_one_list_and_imports_without_torch():
    code = ("import sys; from trustnav_core.registry import REGISTRY, AGENT_NAMES, BASELINE_OF; "
            "import trustnav_core.agents.presets as p; assert p.AGENTS == AGENT_NAMES; "
            "assert BASELINE_OF == {'bbb': 'trust-nav', 'mc-dropout': 'det-nav'}; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
    from trustnav_core.registry import REGISTRY, agent_class

    for name, spec in REGISTRY.items():
        cls = agent_class(name)
        assert cls.name == name and cls.sampled_policy == spec.sampled and cls.variational == spec.variational
    with pytest.raises(ValueError, match="unknown agent"):
        agent_class("ppo")
