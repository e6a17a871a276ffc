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
