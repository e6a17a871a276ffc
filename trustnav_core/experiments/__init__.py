"""Experiments on trained agents (book chapters 7b–10b), one module per job:

- :mod:`.evaluate` — greedy episodes of one agent: clean, hooked, under a perturbation; the attack audit;
- :mod:`.sweep` — trained agents (train if missing), engines, the robustness sweep and its frames;
- :mod:`.study` — a many-seed study: the competence gate, the decisive study, its analysis;
- :mod:`.paper` — the paper's Tables 3–4 and Figs. 3–6: its numbers, ours, ``reproduce``;
- :mod:`.canonical` and :mod:`.claims` — the claims study: its design and phases, its verdicts;
- :mod:`.statistics`, :mod:`.uncertainty` — tests over seeds, the uncertainty analyses (warning,
  decomposition);
- :mod:`.cli` — the ``trustnav`` commands of the above.

Provenance (manifests, code hashes) is :mod:`trustnav_core.manifest`, below every layer that writes results.
"""
