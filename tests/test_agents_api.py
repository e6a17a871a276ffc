"""The agent API the robustness study relies on, the presets, the evaluation helper."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from trustnav_core.agents import RandomAgent, TrainConfig, get_preset, load_agent, make_agent, train
from trustnav_core.agents.networks import OBS_DIM, build_actor, signal_spread, split_obs
from trustnav_core.experiments.evaluate import evaluate_agent, summarise
from trustnav_core.moments import Gaussian


@pytest.fixture(scope="module")
def agents(tmp_path_factory):
    """Both agents after one smoke episode, loaded back from their checkpoints."""
    out = {}
    for name in ("trust-nav", "det-nav"):
        d = tmp_path_factory.mktemp(name)
        train(name, "smoke", 0, d, progress=False, overrides={"episodes": 1})
        out[name] = load_agent(d / "checkpoint.pt")
    return out


@pytest.fixture
def obs(rng):
    return rng.uniform(0, 1, OBS_DIM).astype(np.float32)


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
def test_act_and_action_distribution_shapes(agents, obs, name):
    agent = agents[name]
    assert agent.name == name
    a = agent.act(obs)
    assert isinstance(a, int) and a in (0, 1, 2)
    g = agent.action_distribution(obs)
    assert isinstance(g, Gaussian) and g.mean.shape == (3,) and g.cov.shape == (3, 3)
    assert torch.isclose(g.mean.sum(), torch.tensor(1.0), atol=1e-5) and a == int(g.mean.argmax())
    batch = agent.action_distribution(np.stack([obs, obs]))
    assert batch.mean.shape == (2, 3) and batch.cov.shape == (2, 3, 3)
    v = agent.action_variance(obs)
    assert isinstance(v, float) and v == pytest.approx(float(torch.diagonal(g.cov).sum()))
    if name == "det-nav":
        assert torch.count_nonzero(g.cov) == 0 and v == 0.0
    else:
        evals = torch.linalg.eigvalsh(g.cov.double())
        assert v > 0 and evals.min() > -1e-9 and g.cov.sum(-1).abs().max() < 1e-6  # PSD, rows sum to 0
    for method in ("act", "action_variance"):  # one observation each; a batch is refused by name
        with pytest.raises(ValueError, match=f"^{method} takes one observation"):
            getattr(agent, method)(np.stack([obs, obs]))
    with pytest.raises(ValueError, match="shape"):
        agent.action_distribution(obs[:100])


@pytest.mark.parametrize("name", ["trust-nav", "det-nav"])
def test_attack_objective_is_differentiable_wrt_obs_with_frozen_parameters(agents, rng, name):
    agent = agents[name]
    x = torch.tensor(rng.uniform(0, 1, (4, OBS_DIM)), dtype=torch.float32, requires_grad=True)
    action = torch.tensor([0, 1, 2, 0])
    ell = agent.attack_objective(x, action)
    assert ell.shape == (4,) and torch.isfinite(ell).all()
    (grad,) = torch.autograd.grad(ell.sum(), x)
    assert grad.shape == x.shape and torch.isfinite(grad).all() and grad.abs().sum() > 0
    assert all(p.grad is None for p in agent.actor.parameters())
    # the objective of the clean action: Trust-Nav's ℓ_t is log N(e_a; μ_a, Σ_a + r²I), Det-Nav's log π(a|s)
    with torch.no_grad():
        g = agent.policy(x)
        if name == "det-nav":
            expected = torch.log(g.mean.gather(1, action[:, None]))[:, 0]
        else:
            cov = g.cov.double() + agent.noise_std**2 * torch.eye(3, dtype=torch.float64)
            d = torch.nn.functional.one_hot(action, 3).double() - g.mean.double()
            expected = -0.5 * (3 * np.log(2 * np.pi) + torch.logdet(cov)
                               + torch.einsum("bi,bij,bj->b", d, torch.linalg.inv(cov), d))
    assert torch.allclose(ell.detach().double(), expected.double(), rtol=1e-4, atol=1e-4)
    with pytest.raises(TypeError, match="LongTensor"):
        agent.attack_objective(x, action.float())
    with pytest.raises(ValueError, match="0..2"):
        agent.attack_objective(x, torch.tensor([0, 1, 3, 0]))


def test_trust_nav_moment_mean_is_the_det_forward_of_the_same_weights(agents, obs):
    """Eq. 8's first-order mean is f(μ): Trust-Nav's μ_a equals the point-weight forward of its means."""
    trust = agents["trust-nav"]
    x = trust.obs_tensor(obs)
    ranges, pose = split_obs(x, trust.config.scan_shift)
    det_forward = trust.actor.mean_forward(ranges, pose)
    assert torch.allclose(trust.policy(x).mean, det_forward, atol=1e-6)


def test_paper_preset_is_table_1_exactly():
    t, d = get_preset("paper", "trust-nav"), get_preset("paper", "det-nav")
    assert (t.lr_actor, t.lr_critic, d.lr_actor, d.lr_critic) == (2e-4, 2e-4, 1e-3, 1e-3)
    for c in (t, d):
        assert (c.batch_size, c.gamma, c.replay_capacity, c.max_steps, c.episodes, c.epsilon_decay) == \
            (16, 0.95, 100_000, 1500, 200, 0.999)
        assert c.total_steps == 0 and c.gae_lambda == 0.0 and c.advantage_norm == "none" and c.uses_replay


def test_teaching_agents_share_everything_but_what_only_one_has():
    t, d = get_preset("teaching", "trust-nav"), get_preset("teaching", "det-nav")
    diff = {f.name for f in dataclasses.fields(TrainConfig) if getattr(t, f.name) != getattr(d, f.name)}
    assert diff <= {"agent", "lr_actor", "entropy_coef", "notes"}


@pytest.mark.parametrize("change,message", [
    ({"gamma": 1.0}, "gamma"), ({"episodes": 0}, "episodes"), ({"lr_actor": -1.0}, "lr_actor"),
    ({"epsilon_schedule": "hourly"}, "epsilon_schedule"), ({"replay_capacity": 4, "batch_size": 16}, "replay_capacity"),
    ({"replay_capacity": 100, "gae_lambda": 0.9}, "on-policy"), ({"likelihood_target": "both"}, "likelihood_target"),
])
def test_config_validation(change, message):
    with pytest.raises(ValueError, match=message):
        get_preset("smoke", "trust-nav").replace(**change)
    with pytest.raises(ValueError, match="unknown config keys"):
        get_preset("smoke", "trust-nav").replace(learning_rate=1.0)
    with pytest.raises(ValueError, match="unknown preset"):
        get_preset("huge", "trust-nav")


def test_config_round_trips_through_a_dict():
    c = get_preset("teaching", "trust-nav")
    assert TrainConfig.from_dict(c.to_dict()) == c


def test_orthogonal_init_keeps_the_signal_through_nine_layers(rng):
    """The torch default init shrinks the input-dependence of each layer's output ~2x per layer;
    the orthogonal √2 init keeps it (chapter 7, "Initialisation")."""
    obs = torch.tensor(rng.uniform(0, 1, (64, OBS_DIM)), dtype=torch.float32)
    torch.manual_seed(0)
    default = signal_spread(build_actor("det-nav", init="default"), obs)
    torch.manual_seed(0)
    ortho = signal_spread(build_actor("det-nav", init="orthogonal", head_gain=1.0), obs)
    assert default[8] < 0.1 * default[0]  # the ninth conv layer has lost > 90 % of the first one's spread
    assert ortho[8] > 0.5 * ortho[0]


def test_evaluate_agent_replays_episodes_and_applies_the_hook(agents):
    agent = agents["det-nav"]
    res = evaluate_agent(agent, episodes=2, seed=4, max_steps=30)
    assert len(res) == 2 and {"reward", "max_step_reward", "steps", "collisions", "mean_action_variance"} <= set(res[0])
    again = evaluate_agent(agent, episodes=1, seed=4, max_steps=30, first_episode=1)
    assert again[0] == res[1]
    seen = []

    def hook(o, ag, rng):
        seen.append(rng.random())
        return np.clip(o + rng.normal(0, 0.01, o.shape).astype(np.float32), 0, 1)

    noisy = evaluate_agent(agent, episodes=1, seed=4, max_steps=30, obs_transform=hook)
    assert len(seen) == noisy[0]["steps"]
    s = summarise(res)
    assert s["episodes"] == 2 and 0 <= s["collision_free_fraction"] <= 1
    with pytest.raises(TypeError, match="callable"):
        evaluate_agent(agent, episodes=1, obs_transform=3)


def test_random_agent_baseline_collides_quickly():
    res = evaluate_agent(RandomAgent(), episodes=3, seed=0, env_kwargs={"zeta": 1e-6})
    assert np.mean([r["steps"] for r in res]) < 300 and all(r["collisions"] == 1 for r in res)
    assert evaluate_agent(RandomAgent(), episodes=1, seed=0, max_steps=40) == evaluate_agent(RandomAgent(5), episodes=1, seed=0, max_steps=40)


def test_scan_is_rotated_so_the_heading_sits_in_the_middle():
    obs = torch.zeros(2, OBS_DIM)
    obs[:, 0] = 1.0  # the beam straight ahead
    obs[:, 360:] = torch.tensor([0.1, 0.2, 0.3])
    ranges, pose = split_obs(obs)
    assert ranges.shape == (2, 1, 360) and int(ranges[0, 0].argmax()) == 180
    assert torch.equal(pose, obs[:, 360:])
    with pytest.raises(ValueError, match="shape"):
        split_obs(torch.zeros(2, 360))


def test_make_agent_rejects_unknown_names():
    with pytest.raises(ValueError, match="unknown agent"):
        make_agent("ppo", get_preset("smoke", "det-nav"))


def test_trust_nav_greedy_shortcut_equals_the_moment_mean():
    """Under Eq. 8 the propagated mean is the point-weight forward: greedy_actions (cheap path) must
    pick argmax μ_a of the moment forward, and a non-Taylor rule must take the moment path."""
    import torch

    from trustnav_core.agents import get_preset, make_agent
    from trustnav_core.moments.activations import ELU

    torch.manual_seed(0)
    agent = make_agent("trust-nav", get_preset("smoke", "trust-nav"))
    x = torch.rand(64, 363)
    assert agent._mean_is_point_forward()
    assert torch.equal(agent.greedy_actions(x), agent.policy(x).mean.argmax(-1))
    from trustnav_core.moments.rules import resolve_rule
    for m in agent.actor.modules():
        if isinstance(m, ELU):
            m.rule = resolve_rule("mc")
    assert not agent._mean_is_point_forward()  # a rule whose mean depends on the variance: moment path


def test_sampled_baselines_do_not_take_the_point_forward_shortcut():
    """BBB inherits from Trust-Nav; its greedy action must be argmax of its own k-sample mean."""
    import torch

    from trustnav_core.agents import get_preset, make_agent

    torch.manual_seed(0)
    agent = make_agent("bbb", get_preset("smoke", "bbb"))
    x = torch.rand(16, 363)
    agent.reseed(5)
    a = agent.greedy_actions(x)
    agent.reseed(5)
    assert torch.equal(a, agent.policy(x).mean.argmax(-1))
