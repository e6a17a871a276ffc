"""The platform fingerprint: this CPU reproduces the committed reference bit for bit, in the
reproducibility mode, and the fingerprint is sharp enough to see one ulp (the book's appendix "The same
numbers on every CPU"; ``tools/fingerprint.py``)."""

from __future__ import annotations

import csv
import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest
import torch

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import fingerprint  # noqa: E402

from trustnav_core import reproducible  # noqa: E402
from trustnav_core.manifest import platform_fingerprint  # noqa: E402


def _known_difference() -> dict | None:
    """This CPU's row in the committed table if it is recorded there as differing (a finding, with the
    knob suspected), else None."""
    here = platform_fingerprint()
    with fingerprint.CPU_TABLE.open() as f:
        rows = [r for r in csv.DictReader(f) if r["cpu_flags_sha256"] == here["cpu_flags_sha256"]
                and r["cpu"] == here["cpu"] and r["how"] == "native" and r["mode"] == "on"]
    return rows[-1] if rows and rows[-1]["result"] == "differs" else None


@pytest.mark.slow
def test_this_cpu_reproduces_the_reference_bit_for_bit():
    known = _known_difference()
    if known:
        pytest.xfail(f"{known['cpu']} is recorded as differing in {known['differs']} (suspect: {known['suspect']})")
    assert reproducible.status()["on"], f"the tests run outside the reproducibility mode: {reproducible.status()}"
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "fingerprint.py"), "--compare", str(fingerprint.REFERENCE)],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, f"this CPU does not reproduce the reference:\n{out.stderr}"


def test_the_reference_was_made_in_the_mode_and_lists_every_part():
    ref = json.loads(fingerprint.REFERENCE.read_text())
    assert ref["reproducible"]["on"] and ref["reproducible"]["mkl_branch"] in ("COMPATIBLE", None)
    assert set(ref["digests"]) == set(fingerprint.PARTS)
    assert set(ref["digests"]["train-replay"]) == set(fingerprint.AGENTS)


def _nudge_first_weight(module: torch.nn.Module) -> None:
    """Move one weight of ``module`` by one ulp (float32)."""
    with torch.no_grad():
        p = next(iter(module.parameters()))
        flat = p.view(-1)
        flat[0] = torch.nextafter(flat[0], torch.tensor(float("inf")))


def test_one_ulp_in_one_weight_changes_the_fingerprint(monkeypatch):
    ref = json.loads(fingerprint.REFERENCE.read_text())["digests"]
    clean = fingerprint.fingerprint(["moments"])["digests"]
    assert clean["moments"] == ref["moments"]  # in this process, unperturbed, the moments part is the reference's
    import trustnav_core.agents.training as training
    import trustnav_core.moments as moments

    build = moments.build_policy
    monkeypatch.setattr(moments, "build_policy", lambda *a, **k: (lambda n: (_nudge_first_weight(n), n)[1])(build(*a, **k)))
    make = training.make_agent

    def nudged_agent(agent, cfg):
        a = make(agent, cfg)
        _nudge_first_weight(a.actor)
        return a

    monkeypatch.setattr(training, "make_agent", nudged_agent)
    nudged = fingerprint.fingerprint(["moments", "train-replay"])["digests"]
    assert all(nudged["moments"][k] != ref["moments"][k] for k in ref["moments"])
    assert all(nudged["train-replay"][k] != ref["train-replay"][k] for k in ref["train-replay"])


def test_the_digest_is_exact_and_typed():
    a = {"x": np.float32(1.0), "t": torch.tensor([1.0, 2.0])}
    assert fingerprint.digest(a) == fingerprint.digest({"t": torch.tensor([1.0, 2.0]), "x": np.float32(1.0)})
    assert fingerprint.digest(a) != fingerprint.digest({"x": np.float32(1.0), "t": torch.tensor([1.0, 2.0 + 2**-22])})
    assert fingerprint.digest([1.0]) != fingerprint.digest([1])  # a float is not an int
    assert fingerprint.digest({"wall_s": 3.0, "y": 1}) == fingerprint.digest({"wall_s": 4.0, "y": 1})  # wall times skipped


def test_mode_is_on_in_the_tests_and_names_what_breaks_it():
    s = reproducible.status()
    assert s["on"] and s["mkl_branch"] in ("COMPATIBLE", None)
    env = {k: v for k, v in __import__("os").environ.items() if k not in reproducible.SETTINGS}
    out = subprocess.run([sys.executable, "-c", "import numpy, trustnav_core as t, json; "
                          "print(json.dumps(t.reproducible.status()))"], env=env, capture_output=True, text=True, check=True)
    late = json.loads(out.stdout)
    assert not late["on"] and late["imported_before"] == ["numpy"]
    off = subprocess.run([sys.executable, "-c", "import trustnav_core as t, json; print(json.dumps(t.reproducible.status()))"],
                         env={**env, "TRUSTNAV_REPRODUCIBLE": "0"}, capture_output=True, text=True, check=True)
    off = json.loads(off.stdout)
    assert not off["on"] and not off["asked"] and all(v is None for v in off["variables"].values())


def test_every_chapter_sets_the_mode_before_numpy_and_torch():
    """A reader's own Jupyter kernel has none of the mode's variables: the first import of every
    chapter's first code cell must be the package, which sets them before numpy and torch load."""
    import re

    heavy = re.compile(r"^(import|from) (numpy|torch|pandas|matplotlib|scipy|gymnasium|trustnav_core\.)")
    late = []
    for page in sorted((ROOT / "book").glob("*.md")):
        cell = re.search(r"```\{code-cell\} ipython3\n(.*?)```", page.read_text(), flags=re.S)
        if cell is None:
            continue
        imports = [ln for ln in cell.group(1).splitlines() if ln.startswith(("import ", "from "))]
        first_heavy = next((i for i, ln in enumerate(imports) if heavy.match(ln)), None)
        first_pkg = next((i for i, ln in enumerate(imports) if re.match(r"^import trustnav_core\b(?!\.)", ln)), None)
        if first_heavy is not None and (first_pkg is None or first_pkg > first_heavy):
            late.append(page.name)
    assert not late, f"chapters that load numpy or torch before trustnav_core: {late}"
