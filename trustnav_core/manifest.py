"""What a committed result was computed with: the manifest beside every results file.

A result counts only with its provenance (book chapters 7 and 9): the commit of the code, the
configs (and their hashes), the command, the wall time, and the **platform fingerprint** — CPU,
torch and numpy builds, threads — because floating-point kernels differ between CPUs: the same
training seed can train to another policy on another machine. :func:`same_platform` says whether a
re-run here may be expected to reproduce stored rows bit for bit, or only within their spread.
Results computed in the reproducibility mode (:mod:`trustnav_core.reproducible`, on by default)
reproduce on every CPU with its baseline, so for them the CPU model no longer decides; the manifest
records the mode's :func:`~trustnav_core.reproducible.status` under ``"reproducible"``.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
import pathlib
import platform
import subprocess
import sys

from trustnav_core import reproducible

__all__ = ["platform_fingerprint", "git_commit", "source_hash", "repository_relative", "config_hash", "write_manifest", "read_manifest",
           "same_platform", "in_mode", "state_digest", "stored_matches"]

ROOT = pathlib.Path(__file__).resolve().parents[1]
# the fields that decide whether float results can be bit-identical
FINGERPRINT_KEYS = ("cpu", "machine", "torch", "numpy", "torch_threads", "mkldnn", "python")
# ... and those that still decide when both results were computed in the reproducibility mode
MODE_KEYS = ("machine", "torch", "numpy", "torch_threads", "mkldnn", "python")


def _cpu_model() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def platform_fingerprint() -> dict:
    """CPU model and flags digest, OS, Python, torch (version, build, oneDNN), numpy, threads."""
    import numpy as np
    import torch

    flags = ""
    try:
        flags = next((ln for ln in pathlib.Path("/proc/cpuinfo").read_text().splitlines() if ln.startswith("flags")), "")
    except OSError:
        pass
    return {"cpu": _cpu_model(), "cpu_flags_sha256": hashlib.sha256(flags.encode()).hexdigest()[:16],
            "cores": os.cpu_count(), "machine": platform.machine(), "os": platform.platform(),
            "python": sys.version.split()[0], "torch": torch.__version__, "torch_threads": torch.get_num_threads(),
            "mkldnn": bool(torch.backends.mkldnn.is_available()), "numpy": np.__version__}


def git_commit(root: pathlib.Path = ROOT) -> dict:
    """``{"commit": sha or None, "dirty": bool}`` of the checkout the code runs from."""
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--", "trustnav_core"], cwd=root,
                                    capture_output=True, text=True).stdout.strip())
        return {"commit": sha, "dirty": dirty}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}


def source_hash(root: pathlib.Path = ROOT) -> str:
    """SHA-256 (first 16 hex digits) of the code of every ``trustnav_core/**/*.py`` file — its path and
    its syntax tree without docstrings (comments and layout are not in the tree): whether the code
    that produced a result is the code running now, without needing git. A reworded docstring or
    comment keeps the hash; a changed statement, constant or name moves it."""
    h = hashlib.sha256()
    for path in sorted((root / "trustnav_core").rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(_code_only(path.read_text()).encode())
    return h.hexdigest()[:16]


def _code_only(source: str) -> str:
    """``ast.dump`` of ``source`` with every module, class and function docstring removed."""
    import ast

    tree = ast.parse(source)
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if (isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and body
                and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)):
            node.body = body[1:] or [ast.Pass()]
    return ast.dump(tree)


def repository_relative(command: str, root: pathlib.Path = ROOT) -> str:
    """``command`` with every path inside the checkout written relative to its root (and the
    current directory's ``./`` prefix kept out), so a manifest reads the same on every machine."""
    for base in {str(root.resolve()), str(root)}:
        command = command.replace(base + "/", "").replace(base, ".")
    return command


def config_hash(config: dict) -> str:
    """SHA-256 (first 16 hex digits) of a config dict in canonical JSON."""
    return hashlib.sha256(json.dumps(config, sort_keys=True, default=str).encode()).hexdigest()[:16]


def state_digest(module) -> str:
    """SHA-256 (first 16 hex digits) of a torch module's state dict — every name, dtype, shape and
    byte: the weights a stored result was computed from, as a key (:func:`stored_matches`)."""
    digest = hashlib.sha256()
    for name, tensor in sorted(module.state_dict().items()):
        t = tensor.detach().cpu().contiguous()
        digest.update(f"{name}:{t.dtype}:{tuple(t.shape)}:".encode())
        digest.update(t.numpy().tobytes() if t.numel() else b"")
    return digest.hexdigest()[:16]


def stored_matches(folder, key: dict) -> bool:
    """Whether ``folder/manifest.json`` was written for exactly ``key`` (its ``"key"`` field): the
    code hash, configuration and weight digests a stored result was computed from. A chapter reads
    a stored result only under its own key, and computes it otherwise."""
    path = pathlib.Path(folder) / "manifest.json"
    return path.is_file() and json.loads(json.dumps(key, sort_keys=True, default=str)) == read_manifest(path).get("key")


def write_manifest(path, *, command: str, configs: dict, wall_s: float, extra: dict | None = None,
                   threads: int | None = None) -> dict:
    """Write ``path`` (JSON): commit, configs with hashes, command, wall time, platform, date.
    ``threads``: the torch threads the computation ran with, when that is not this process's."""
    manifest = {"created": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                **git_commit(), "source_sha256": source_hash(), "command": repository_relative(command), "wall_s": round(float(wall_s), 1),
                "configs": configs, "config_hashes": {k: config_hash(v) for k, v in configs.items()},
                "platform": {**platform_fingerprint(), **({"torch_threads": threads} if threads else {})},
                "reproducible": reproducible.status(), **(extra or {})}
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(manifest, indent=2, sort_keys=True, default=str) + "\n")
    return manifest


def read_manifest(path) -> dict:
    return json.loads(pathlib.Path(path).read_text())


def in_mode(manifest: dict) -> bool:
    """Whether the manifest's result was computed in the reproducibility mode."""
    return bool(manifest.get("reproducible", {}).get("on"))


def same_platform(manifest: dict, here: dict | None = None, mode_here: bool | None = None) -> bool:
    """Whether a re-run here can give the manifest's floats bit for bit: the same CPU model and builds
    (every field of :data:`FINGERPRINT_KEYS` and the CPU flags), or — when the result and this
    process are both in the reproducibility mode — the same builds and threads on any CPU
    (:data:`MODE_KEYS`)."""
    here = here or platform_fingerprint()
    stored = manifest.get("platform", {})
    mode_here = reproducible.status()["on"] if mode_here is None else mode_here
    if in_mode(manifest) and mode_here:
        return all(stored.get(k) == here.get(k) for k in MODE_KEYS)
    return all(stored.get(k) == here.get(k) for k in FINGERPRINT_KEYS) and \
        stored.get("cpu_flags_sha256") == here.get("cpu_flags_sha256")
