"""Sphinx extension: a display equation labelled ``eq-N`` is numbered N, the paper's number.

Sphinx numbers labelled equations 1, 2, 3 … in order of appearance within each document, so a
chapter that derives the paper's Eq. 1 and Eq. 10 would show them as (1) and (2), and ``{eq}``
references would read "Eq. 2". After Sphinx has assigned its numbers (``env-get-updated``, where
the toctree collector numbers figures and equations; we run later, priority 900), this
replaces the number of every equation whose label is ``eq-<digits>`` by those digits; other
labelled equations keep Sphinx's numbering.
"""

from __future__ import annotations

import re

_PAPER_LABEL = re.compile(r"equation-eq-0*(\d+)")


def _renumber(env):
    for figtypes in env.toc_fignumbers.values():
        numbers = figtypes.get("displaymath", {})
        for node_id in numbers:
            match = _PAPER_LABEL.fullmatch(node_id)
            if match:
                numbers[node_id] = (int(match.group(1)),)
    return []


def setup(app):
    app.connect("env-get-updated", lambda app, env: _renumber(env), priority=900)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
