"""The perturbation plug-ins of chapters 8–9 (``attacks.transforms``) on small batches: each frame
gets exactly the Gaussian noise, FGSM step (Eq. 19) or PGD iterate it asks for, with its SNR (Eq. 20)."""

from __future__ import annotations

import numpy as np
import pytest

from trustnav_core.attacks import fgsm_details, gaussian_noise, pgd_details, snr_db, snr_db_from_noise
from trustnav_core.attacks.transforms import Perturbation, apply_perturbations, make_transform

from attack_fixtures import agents, frames  # noqa: F401 (pytest fixtures)


def _rngs(n, seed=3):
    return [np.random.default_rng(seed + i) for i in range(n)]


def test_perturbation_refuses_bad_arguments():
    for kwargs, match in [(dict(kind="blur"), "perturbation"), (dict(kind="gaussian", level=0.1, part="pose"), "part"),
                          (dict(kind="none", level=0.1), "'none' takes level 0"),
                          (dict(kind="fgsm", level=1.5), "FGSM eps"), (dict(kind="pgd", level=0.1, steps=0), "steps"),
                          (dict(kind="pgd", level=0.1, samples=True), "samples"),
                          (dict(kind="pgd", level=0.1, steps=2.0), "steps")]:
        with pytest.raises(ValueError, match=match):
            Perturbation(**kwargs)
    p = Perturbation("pgd", 0.05, "ranges", steps=np.int64(3), samples=2)
    assert (p.kind, p.level, p.part, p.steps, p.samples) == ("pgd", 0.05, "ranges", 3, 2)
    assert repr(p) == "Perturbation('pgd', 0.05, part='ranges', steps=3, samples=2)"
    assert repr(Perturbation("gaussian", 0.1)) == "Perturbation('gaussian', 0.1, part='all')"
    assert Perturbation("fgsm", 1.0).level == 1.0 and Perturbation("gaussian", 2.0).level == 2.0


def test_none_leaves_every_frame_alone(frames):
    out = Perturbation().apply(None, frames, _rngs(len(frames)))
    np.testing.assert_array_equal(out.seen, frames)
    assert np.all(out.snr_db == np.inf) and np.all(out.snr_db_nominal == np.inf) and out.clean_action is None


def test_gaussian_frames_get_their_own_generators_noise_and_its_snr(frames):
    out = Perturbation("gaussian", 0.2, "ranges").apply(None, frames, _rngs(len(frames)))
    for i, (frame, rng) in enumerate(zip(frames, _rngs(len(frames)))):
        seen, noise = gaussian_noise(frame, 0.2, rng, part="ranges", return_noise=True)
        np.testing.assert_array_equal(out.seen[i], seen)
        assert out.snr_db_nominal[i] == snr_db_from_noise(frame, noise)
    np.testing.assert_array_equal(out.snr_db, snr_db(frames, out.seen))
    assert np.all(out.snr_db > out.snr_db_nominal)  # clipping to [0, 1] removes noise power
    assert out.clean_action is None
    np.testing.assert_array_equal(out.seen[:, 360:], frames[:, 360:])  # "ranges": the pose is untouched


def test_zero_mean_gaussian_is_unclipped_and_attacks_keep_their_box(frames):
    """``clip=False``: s + σn exactly as gaussian_noise(clip=False) draws it, outside [0, 1] where it
    falls there, and the applied SNR equal to the nominal one; a mixed batch keeps each frame's clip."""
    out = Perturbation("gaussian", 0.2, "ranges", clip=False).apply(None, frames, _rngs(len(frames)))
    for i, (frame, rng) in enumerate(zip(frames, _rngs(len(frames)))):
        np.testing.assert_array_equal(out.seen[i], gaussian_noise(frame, 0.2, rng, part="ranges", clip=False))
    assert (out.seen < 0).any() and (out.seen > 1).any()
    np.testing.assert_allclose(out.snr_db, out.snr_db_nominal, atol=1e-3)
    both = apply_perturbations(None, frames[:2], _rngs(2), [Perturbation("gaussian", 0.2, "ranges", clip=c) for c in (False, True)])
    np.testing.assert_array_equal(both.seen[0], out.seen[0])
    assert both.seen[1].min() >= 0 and both.seen[1].max() <= 1
    assert repr(Perturbation("gaussian", 0.1, clip=False)) == "Perturbation('gaussian', 0.1, part='all', clip=False)"
    for kind in ("fgsm", "pgd", "fgsm-common", "pgd-common"):
        with pytest.raises(ValueError, match="always clips"):
            Perturbation(kind, 0.1, clip=False)
    with pytest.raises(TypeError, match="clip"):
        Perturbation("gaussian", 0.1, clip="no")
    assert make_transform("gaussian", 0.1, clip=False).perturbation.clip is False


def test_mixed_batch_attacks_each_frame_with_its_own_kind_and_level(agents, frames):
    agent = agents["det-nav"]
    f = frames[:4]
    ps = [Perturbation("fgsm", 0.05), Perturbation("none"), Perturbation("fgsm", 0.01), Perturbation("pgd", 0.03, steps=2)]
    out = apply_perturbations(agent, f, _rngs(4), ps)
    fg = fgsm_details(agent, f[[0, 2]], np.array([0.05, 0.01]))
    np.testing.assert_array_equal(out.seen[[0, 2]], fg.adversarial)
    np.testing.assert_array_equal(out.snr_db_nominal[[0, 2]], snr_db_from_noise(f[[0, 2]], fg.step))
    pg = pgd_details(agent, f[[3]], np.array([0.03]), steps=2)
    np.testing.assert_array_equal(out.seen[3], pg.adversarial[0])
    assert out.snr_db_nominal[3] == snr_db_from_noise(f[3], pg.adversarial[0].astype(np.float64) - f[3])
    np.testing.assert_array_equal(out.seen[1], f[1])
    assert out.snr_db[1] == np.inf and out.snr_db_nominal[1] == np.inf
    np.testing.assert_array_equal(out.snr_db[[0, 2, 3]], snr_db(f[[0, 2, 3]], out.seen[[0, 2, 3]]))
    np.testing.assert_array_equal(out.clean_action, [fg.action[0], -1, fg.action[1], pg.action[0]])
    with pytest.raises(ValueError, match="one perturbation and one generator per frame"):
        apply_perturbations(agent, f, _rngs(3), ps)
    with pytest.raises(ValueError, match="one perturbation and one generator per frame"):
        apply_perturbations(agent, f, _rngs(4), ps[:3])


def test_obs_transform_records_the_snr_of_each_frame_and_resets(agents, frames):
    assert make_transform("none", 0.0) is None
    t = make_transform("fgsm", 0.02, "ranges")
    assert (t.perturbation.kind, t.perturbation.level, t.perturbation.part) == ("fgsm", 0.02, "ranges")
    seen = [t(frame, agents["det-nav"], np.random.default_rng(0)) for frame in frames[:2]]
    for frame, s in zip(frames[:2], seen):
        np.testing.assert_array_equal(s, fgsm_details(agents["det-nav"], frame, 0.02, part="ranges").adversarial[0])
    assert t.snr_db == pytest.approx(list(snr_db(frames[:2], np.stack(seen))))
    # the nominal step ε·sign(∇ℓ) is never smaller than the clipped one (up to the frame's float32 rounding)
    assert len(t.snr_db_nominal) == 2 and all(n <= s + 1e-4 for n, s in zip(t.snr_db_nominal, t.snr_db))
    t.reset()
    assert t.snr_db == [] and t.snr_db_nominal == []


# ----------------------------------------------------------------------------- FGSM and PGD details
class _Counting:
    """``agent`` behind :class:`CommonObjective`, counting every forward (policy or objective)."""

    def __init__(self, agent):
        from trustnav_core.attacks.fgsm import CommonObjective

        self.inner, self.calls = CommonObjective(agent), 0

    def policy(self, obs):
        self.calls += 1
        return self.inner.policy(obs)

    def loglik_from(self, g, action, target):
        return self.inner.loglik_from(g, action, target)

    def attack_objective(self, obs, action):
        self.calls += 1
        return self.inner.attack_objective(obs, action)


def test_common_objective_is_log_mu_of_the_action_and_forwards_the_rest(agents, frames):
    import torch

    from trustnav_core.attacks.fgsm import CommonObjective

    agent = agents["trust-nav"]
    common = CommonObjective(agent)
    assert common.agent is agent and common.config is agent.config and common.name == agent.name
    s, a = torch.tensor(frames[:3]), torch.tensor([0, 1, 2])
    with torch.no_grad():
        expected = torch.log(agent.policy(s).mean[torch.arange(3), a])
        np.testing.assert_allclose(common.attack_objective(s, a).numpy(), expected.numpy(), rtol=1e-6)


def test_fgsm_attacks_the_action_it_is_given(agents, frames):
    from trustnav_core.attacks.fgsm import objective_gradient

    agent = agents["trust-nav"]
    x = frames[:3]
    greedy = fgsm_details(agent, x, 0.02).action
    other = (greedy + 1) % 3
    res = fgsm_details(agent, x, 0.02, action=other)
    ell, grad, _ = objective_gradient(agent, x, other)
    np.testing.assert_array_equal(res.action, other)
    np.testing.assert_array_equal(res.objective, ell)
    np.testing.assert_array_equal(res.step, -0.02 * np.sign(grad))
    assert not np.array_equal(res.step, fgsm_details(agent, x, 0.02).step)  # another action, another step


def test_fgsm_result_records_eps_and_sign_and_takes_a_tensor_with_gradients(agents, frames):
    import torch

    agent = agents["det-nav"]
    x = frames[:2]
    res = fgsm_details(agent, x, 0.02)
    assert isinstance(res.eps, float) and res.eps == 0.02 and res.printed_sign is False
    assert fgsm_details(agent, x[:1], 0.02).eps == 0.02  # a batch of one: still one number
    assert fgsm_details(agent, x, np.array([0.03, 0.03])).eps == 0.03
    per_frame = fgsm_details(agent, x, np.array([0, 1]))  # integers: ε as float64 per frame
    assert per_frame.eps.dtype == np.float64 and per_frame.eps.tolist() == [0.0, 1.0]
    assert fgsm_details(agent, x, 0.02, printed_sign=True).printed_sign is True
    t = torch.tensor(x, requires_grad=True)  # a tensor from someone's graph: read, not differentiated
    np.testing.assert_array_equal(fgsm_details(agent, t, 0.02).adversarial, res.adversarial)


def test_part_mask_is_boolean():
    from trustnav_core.attacks.noise import part_mask

    for part in ("all", "ranges"):
        m = part_mask(363, part)
        assert m.dtype == np.bool_ and m.sum() == (363 if part == "all" else 360)


def test_snr_of_an_all_zero_frame_without_noise_is_inf_without_a_warning():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # 0/0 is handled, not warned about
        out = snr_db_from_noise(np.zeros((2, 4)), np.zeros((2, 4)))
    np.testing.assert_array_equal(out, np.inf)


def test_forwards_per_call_follow_steps_and_samples(agents, frames):
    """The documented defaults (PGD 10 steps, EOT 10 samples) and EOT's samples at every gradient,
    the random start's included, counted as forwards: clean + per-step gradients + the final value."""
    from trustnav_core.attacks import eot_fgsm

    x = frames[:2]
    c = _Counting(agents["det-nav"])
    res = pgd_details(c, x, 0.02)
    assert res.steps == 10 and res.trajectory.shape == (11, 2) and c.calls == 1 + 9 + 1
    c = _Counting(agents["det-nav"])
    eot_fgsm(c, x, 0.02)
    assert c.calls == 10 + 10  # the clean gradient and the final objective, each over 10 forwards
    c = _Counting(agents["det-nav"])
    res = pgd_details(c, x, 0.02, steps=2, samples=3, rng=np.random.default_rng(0))
    assert res.random_start and c.calls == 3 * (1 + 1 + 1 + 1)  # clean, start, step 1, final


def test_eot_fgsm_and_pgd_attack_the_action_they_are_given(agents, frames):
    from trustnav_core.attacks import eot_fgsm, pgd

    agent = agents["det-nav"]
    x = frames[:3]
    other = (fgsm_details(agent, x, 0.02).action + 2) % 3
    # deterministic forward: EOT's mean gradient is the gradient, and one PGD step cut to ε is FGSM
    np.testing.assert_array_equal(eot_fgsm(agent, x, 0.02, samples=2, action=other),
                                  fgsm_details(agent, x, 0.02, action=other).adversarial)
    np.testing.assert_array_equal(pgd(agent, x, 0.02, steps=1, action=other),
                                  fgsm_details(agent, x, 0.02, action=other).adversarial)


def test_pgd_random_start_is_uniform_in_the_ball_and_can_be_switched_off(agents):
    agent = agents["det-nav"]
    x = np.random.default_rng(1).uniform(0.3, 0.7, (4, 363))  # interior: the box never clips the start
    eps = 0.01
    res = pgd_details(agent, x, eps, steps=1, step_size=1e-12, rng=np.random.default_rng(2))  # α ≈ 0: s_1 ≈ s_0
    u = ((res.adversarial - x) / eps).ravel()  # U(−1, 1) offsets
    n = u.size
    z_mean = u.mean() / np.sqrt(1 / 3 / n)
    z_sq = (np.mean(u**2) - 1 / 3) / np.sqrt((1 / 5 - 1 / 9) / n)  # Var(U²) = E U⁴ − (E U²)² = 1/5 − 1/9
    assert abs(z_mean) < 5 and abs(z_sq) < 5, (z_mean, z_sq)
    assert np.abs(u).max() <= 1.0 + 1e-9
    from trustnav_core.attacks import pgd

    f = x[:2].astype(np.float32)
    np.testing.assert_array_equal(pgd(agent, f, eps, steps=2, rng=np.random.default_rng(2), random_start=False),
                                  pgd(agent, f, eps, steps=2))


def test_fgsm_perturbation_uses_the_agents_own_objective_and_common_the_shared_one(agents, frames):
    from trustnav_core.attacks.fgsm import CommonObjective

    agent = agents["trust-nav"]
    f = frames[:3]
    own = Perturbation("fgsm", 0.02).apply(agent, f, _rngs(3))
    common = Perturbation("fgsm-common", 0.02).apply(agent, f, _rngs(3))
    np.testing.assert_array_equal(own.seen, fgsm_details(agent, f, np.full(3, 0.02)).adversarial)
    np.testing.assert_array_equal(common.seen, fgsm_details(CommonObjective(agent), f, np.full(3, 0.02)).adversarial)
    assert not np.array_equal(own.seen, common.seen)  # Trust-Nav's Gaussian ℓ is not log μ_a


def test_clean_actions_from_the_mean_or_from_act(agents, frames):
    from trustnav_core.attacks.fgsm import clean_actions

    agent = agents["trust-nav"]
    x = frames[:4]
    expected = agent.action_distribution(x).mean.argmax(-1).numpy()
    a = clean_actions(agent, x)
    assert a.dtype == np.int64 and a.tolist() == expected.tolist()

    class ActOnly:  # an agent with act() alone (no action moments)
        act = staticmethod(agent.act)

    assert clean_actions(ActOnly(), x).tolist() == expected.tolist()


def test_argument_errors_name_eps_and_refuse_integer_frames():
    from trustnav_core.attacks.fgsm import _check_eps

    with pytest.raises(ValueError, match="^eps must be a finite number"):
        _check_eps(np.array([0.1, -0.1]), 2)
    with pytest.raises(TypeError, match="floating"):
        gaussian_noise(np.zeros(363, dtype=np.int64), 0.1, np.random.default_rng(0))


def test_attack_objective_values_take_any_integer_action_dtype(agents, frames):
    from trustnav_core.attacks.pgd import attack_objective_values

    agent, x = agents["det-nav"], frames[:3]
    ref = attack_objective_values(agent, x, np.array([0, 1, 2]))
    for dtype in (np.uint8, np.int32, np.int16):
        np.testing.assert_array_equal(attack_objective_values(agent, x, np.array([0, 1, 2], dtype=dtype)), ref)


def test_eot_pgd_and_pgd_pass_their_arguments_on(agents, frames):
    """eot_pgd with one sample is PGD (random start included); one frame in, one frame out; the
    documented defaults (PGD 10 steps, one forward per expected gradient) counted as forwards."""
    from trustnav_core.attacks.pgd import eot_pgd, expected_gradient, pgd

    agent = agents["det-nav"]
    x = frames[:2]
    started = eot_pgd(agent, x, 0.02, samples=1, steps=2, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(started, pgd(agent, x, 0.02, steps=2, rng=np.random.default_rng(5)))
    assert not np.array_equal(started, pgd(agent, x, 0.02, steps=2))  # the random start moved it
    one = eot_pgd(agent, x[0], 0.02, samples=1, steps=2)
    assert one.shape == x[0].shape
    np.testing.assert_array_equal(one, pgd(agent, x[:1], 0.02, steps=2)[0])
    c = _Counting(agent)
    pgd(c, x, 0.02)
    assert c.calls == 1 + 9 + 1
    c = _Counting(agent)
    expected_gradient(c, x.astype(np.float64), None)
    assert c.calls == 1


def test_gaussian_noise_on_the_ranges_part_is_sigma_times_the_generators_draws():
    """part='ranges': the noise is σ times the generator's own standard normal draws on the 360 LiDAR
    entries and exactly 0 on the pose — not the mask itself, not unscaled draws."""
    import numpy as np

    from trustnav_core.attacks.noise import gaussian_noise

    x = np.full((2, 363), 0.5, dtype=np.float32)
    out, noise = gaussian_noise(x, 0.1, np.random.default_rng(11), part="ranges", clip=False, return_noise=True)
    want = 0.1 * np.random.default_rng(11).standard_normal(x.shape)
    want[:, 360:] = 0.0
    np.testing.assert_array_equal(noise, want)
    np.testing.assert_array_equal(out, (x.astype(np.float64) + want).astype(np.float32))
