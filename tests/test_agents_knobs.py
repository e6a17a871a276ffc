"""Every training knob of TrainConfig does what its comment says (the learner's schedule knobs)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from trustnav_core.agents import get_preset, make_agent
from trustnav_core.agents.learner import Batch, Learner


def batch(n=12, seed=0):
    rng = np.random.default_rng(seed)
    end = np.zeros(n, np.float32)
    end[-1] = 1
    return Batch.from_arrays({"obs": rng.random((n, 363), dtype=np.float32), "action": rng.integers(0, 3, n),
                              "target": np.eye(3, dtype=np.float32)[rng.integers(0, 3, n)],
                              "reward": rng.standard_normal(n).astype(np.float32),
                              "next_obs": rng.random((n, 363), dtype=np.float32), "terminated": np.zeros(n, np.float32),
                              "from_policy": np.ones(n, np.float32), "episode_end": end}, consecutive=True)


def learner(**changes):
    cfg = get_preset("smoke", "det-nav").replace(**changes)
    torch.manual_seed(0)
    return Learner(make_agent("det-nav", cfg), cfg)


def test_lr_and_entropy_anneal_linearly_to_zero_at_the_budget():
    L = learner(total_steps=1000, lr_anneal=True, entropy_anneal=True, lr_actor=3e-4, lr_critic=1e-3, entropy_coef=0.2)
    for n, frac in ((0, 1.0), (250, 0.75), (1000, 0.0), (1500, 0.0)):
        L.set_progress(n)
        assert L.opt_actor.param_groups[0]["lr"] == pytest.approx(3e-4 * frac)
        assert L.opt_critic.param_groups[0]["lr"] == pytest.approx(1e-3 * frac)
        assert L.entropy_coef == pytest.approx(0.2 * frac)
    still = learner(total_steps=1000, lr_actor=3e-4, entropy_coef=0.2)  # annealing off: constant
    still.set_progress(900)
    assert still.opt_actor.param_groups[0]["lr"] == 3e-4 and still.entropy_coef == 0.2


def test_an_annealed_run_ends_with_its_learning_rates_at_zero(tmp_path):
    from trustnav_core.agents import train

    cfg = {"total_steps": 96, "lr_anneal": True, "num_envs": 2, "rollout_steps": 16, "episodes": 100, "max_steps": 30}
    train("det-nav", "smoke", 0, tmp_path / "r", progress=False, overrides=cfg)
    ckpt = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)
    lr = ckpt["actor_optimizer"]["param_groups"][0]["lr"]
    # the run stops after the update at which the budget is reached: η was set from that step count
    assert ckpt["env_steps"] == 96 and ckpt["updates"] == 3
    assert lr == pytest.approx(3e-4 * max(0.0, 1 - ckpt["env_steps"] / 96), abs=1e-15) and lr == 0.0


def test_actor_starts_holds_the_actor_until_its_step_and_trains_the_critic_meanwhile():
    L = learner(actor_starts=100)
    actor0 = [p.detach().clone() for p in L.agent.actor.parameters()]
    critic0 = [p.detach().clone() for p in L.agent.critic.parameters()]
    L.set_progress(50)
    L.update(batch())
    assert all(torch.equal(a, p) for a, p in zip(actor0, L.agent.actor.parameters()))
    assert any(not torch.equal(c, p) for c, p in zip(critic0, L.agent.critic.parameters()))
    L.set_progress(100)
    L.update(batch())
    assert any(not torch.equal(a, p) for a, p in zip(actor0, L.agent.actor.parameters()))


def test_adam_eps_reaches_both_optimisers():
    L = learner(adam_eps=1e-5)
    assert L.opt_actor.param_groups[0]["eps"] == 1e-5 and L.opt_critic.param_groups[0]["eps"] == 1e-5


def test_minibatches_use_every_transition_once_per_update():
    """minibatch_size = 4 on 12 transitions: three actor and three critic steps, each on a disjoint part."""
    L = learner(minibatch_size=4)
    seen = []
    real = L._actor_loss

    def spy(weight, b, idx, objective=None):
        seen.append(idx.clone())
        return real(weight, b, idx, objective)

    L._actor_loss = spy
    L.update(batch(), np.random.default_rng(0))
    assert len(seen) == 3 and sorted(torch.cat(seen).tolist()) == list(range(12))
    assert _adam_steps(L.opt_actor) == 3 and _adam_steps(L.opt_critic) == 3  # one step of each per minibatch


def _adam_steps(opt) -> int:
    (steps,) = {int(state["step"]) for state in opt.state.values()}
    return steps


def test_the_teaching_preset_updates_its_rollout_in_minibatches():
    """The teaching preset's rollout (num_envs × rollout_steps transitions) is cut into
    minibatch_size parts, one actor and one critic step each; without minibatches, one step each."""
    cfg = get_preset("teaching", "det-nav")
    n = cfg.num_envs * cfg.rollout_steps
    assert cfg.minibatch_size and n > cfg.minibatch_size
    for changes, steps in (({}, -(-n // cfg.minibatch_size)), ({"minibatch_size": 0}, 1)):  # ⌈n / size⌉ parts
        c = cfg.replace(**changes)
        torch.manual_seed(0)
        L = Learner(make_agent("det-nav", c), c)
        L.update(batch(n), np.random.default_rng(0))
        assert _adam_steps(L.opt_actor) == steps and _adam_steps(L.opt_critic) == steps, changes


def test_the_agents_activation_names_are_moment_activations():
    """presets lists the agents' activations by name without importing torch; each is a moment
    activation of that name, and building the actor with it uses it."""
    from trustnav_core.agents.presets import ACTIVATIONS
    from trustnav_core.moments.activations import ACTIVATIONS as MOMENT_ACTIVATIONS

    for name in ACTIVATIONS:
        cfg = get_preset("smoke", "trust-nav").replace(activation=name)
        hidden = {type(m) for m in make_agent("trust-nav", cfg).actor.modules() if type(m) in MOMENT_ACTIVATIONS.values()}
        assert hidden == {MOMENT_ACTIVATIONS[name]}, (name, hidden)


@pytest.mark.parametrize("agent", ["trust-nav", "det-nav", "bbb"])
@pytest.mark.parametrize("advantage_norm", ["none", "running"])
def test_the_concurrent_replay_update_equals_critic_then_actor(agent, advantage_norm):
    """Learner.update on a replay batch runs the critic on a second thread beside the actor; its
    networks, optimiser states and losses must equal, bit for bit, losses() followed by the critic's
    step and then the actor's, as one thread does them (BBB: its weight draws come from torch's
    global generator, which the critic must not touch)."""
    cfg = get_preset("paper", agent).replace(advantage_norm=advantage_norm, lr_actor=1e-2, lr_critic=1e-2)
    twins = []
    for _ in range(2):
        torch.manual_seed(0)
        twins.append(Learner(make_agent(agent, cfg), cfg))
    concurrent, sequential = twins
    for k in range(3):
        b = batch(n=16, seed=k)
        b.consecutive = False  # a replay batch: 16 unrelated transitions
        torch.manual_seed(100 + k)
        got = concurrent.update(b)
        torch.manual_seed(100 + k)
        parts = sequential.losses(b)
        sequential._descend(sequential.opt_critic, sequential.agent.critic, parts["critic"])
        sequential._descend(sequential.opt_actor, sequential.agent.actor, parts["actor"])
        assert got == {name: float(parts[key].detach()) for name, key in
                       (("actor_loss", "actor"), ("critic_loss", "critic"), ("kl", "kl"))}
    for net in ("actor", "critic"):
        for p, q in zip(getattr(concurrent.agent, net).parameters(), getattr(sequential.agent, net).parameters()):
            assert torch.equal(p, q)
    assert torch.equal(concurrent.adv_var, sequential.adv_var)
    torch.manual_seed(0)
    start = make_agent(agent, cfg)
    for net in ("actor", "critic"):  # the updates did something to both networks
        assert any(not torch.equal(p, q) for p, q in zip(getattr(concurrent.agent, net).parameters(), getattr(start, net).parameters()))


def test_a_critic_that_fails_fails_the_update():
    L = learner()
    b = batch()
    b.consecutive = False
    b.next_obs = b.next_obs[:, :5]  # a wrong observation width: the critic's forward raises
    with pytest.raises(Exception):
        L.update(b)
