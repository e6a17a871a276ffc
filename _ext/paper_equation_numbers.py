"""Sphinx extension: number labelled equations as the paper does.

A display equation labelled ``eq-7`` is shown as (7) and cited by ``{eq}`eq-7``` as "Eq. 7",
whatever its position in the chapter; ``eq-7-printed`` becomes "7 printed". Unmatched labels keep
Sphinx's own sequential numbers. (Sphinx numbers equations per page, 1, 2, 3 …, which would make
the paper's Eq. 7 appear as "Eq. 3" in chapter 1.)
"""

from __future__ import annotations

import re

LABEL = re.compile(r"equation-eq-(\d+)(?:-(.+))?")


def _renumber(app, env):
    for mapping in env.toc_fignumbers.values():
        equations = mapping.get("displaymath", {})
        for node_id in list(equations):
            match = LABEL.fullmatch(node_id)
            if match:
                number, suffix = match.groups()
                equations[node_id] = (f"{number} {suffix}" if suffix else int(number),)
    return []


def setup(app):
    # after the toctree collector has assigned its sequential numbers
    app.connect("env-get-updated", _renumber, priority=900)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
