"""Monte Carlo reference covariances of the §4.1 policy, computed once and kept by their inputs.

The rule and structure tables of book chapter 10 measure each moment rule's action-covariance error
against a reference of 2×10^4 weight samples (its own noise ≈ 1 % per entry): three references,
about a minute of CPU each, the same on every build. :func:`policy_reference` computes one, or reads
it from a folder of committed references, where each file is named by the SHA-256 of everything the
reference depends on — the network's weights (mean and ρ of every layer), the states, the number of
samples and the sampling seed. A changed policy, state or seed therefore misses the folder and is
computed afresh; a stored file can only be the reference of exactly those inputs.

``python -m trustnav_core.bench.references results/mc-references`` recomputes the chapter's three
references into a folder (with a manifest: commit, platform, mode, wall time).
"""

from __future__ import annotations

import hashlib
import pathlib
import sys
import time

REFERENCE_CHUNK = 500  # weight sets per pass of the reference's sampling (memory bound, not a result)
# (activation, weight-variance scale; None: the initialisation as it is, without the ρ round trip)
CHAPTER_REFERENCES = (("relu", 1.0), ("relu", 10.0), ("elu", None))
CHAPTER_SAMPLES = 20_000  # weight samples per reference: relative noise √(2/N) ≈ 1 % per entry
CHAPTER_STATES = 2  # synthetic scans per reference (bench.moments.synthetic_scans)


def scaled_policy(activation: str, var_scale: float | None, seed: int = 0, **kwargs):
    """The §4.1 policy (:func:`trustnav_core.moments.build_policy`, float32) initialised at ``seed``,
    with every weight variance ``var_scale`` times its initial value: ρ ← log(expm1(σ² · scale)),
    which at scale 1 moves ρ by rounding only; ``None`` leaves the initialisation untouched."""
    import torch

    from trustnav_core.moments import build_policy

    torch.manual_seed(seed)
    net = build_policy(activation=activation, dtype=torch.float32, **kwargs)
    return net if var_scale is None else net.scale_weight_variance(var_scale)


def reference_key(net, x, pose, n_samples: int, sample_seed: int) -> str:
    """SHA-256 (first 16 hex digits) of the layer types in order (the weights alone do not tell ReLU
    from ELU), the weights, the states ``x`` ``[n, 1, beams]`` and poses ``[n, 3]``, the sample count
    and the sampling seed: what a reference depends on (a moment rule is not: sampling ignores it)."""
    layers = ",".join(type(m).__name__ for m in net.modules())
    h = hashlib.sha256(f"{n_samples}:{sample_seed}:{REFERENCE_CHUNK}:{layers}".encode())
    for name, tensor in sorted(net.state_dict().items()):
        h.update(name.encode())
        h.update(tensor.detach().contiguous().cpu().numpy().tobytes())
    for t in (x, pose):
        h.update(t.detach().contiguous().cpu().numpy().tobytes())
    return h.hexdigest()[:16]


def policy_reference(net, x, pose, n_samples: int, sample_seed: int, store=None):
    """Σ_ref ``[n, 3, 3]`` (float64): the sample covariance of the action probabilities over
    ``n_samples`` weight draws of ``net`` (generator seeded ``sample_seed``), at states ``x`` with
    poses ``pose``. With ``store`` (a folder), the file ``<key>.pt`` there is read when it exists
    (:func:`reference_key`) instead of sampling."""
    import torch

    from trustnav_core.moments import streaming_moments

    path = pathlib.Path(store) / f"{reference_key(net, x, pose, n_samples, sample_seed)}.pt" if store else None
    if path is not None and path.is_file():
        return torch.load(path, weights_only=True)
    return streaming_moments(net, x, n_samples, extra=pose, generator=torch.Generator().manual_seed(sample_seed),
                             chunk_size=REFERENCE_CHUNK).cov


def chapter_references(seed: int = 0):
    """``[(activation, var_scale, net, x, pose)]``: the inputs of the chapter's three references, with
    the states and seeds that :func:`trustnav_core.bench.rules.policy_table` and
    :func:`trustnav_core.bench.structures.policy_table` use *as chapter 10 calls them*: the chapter
    runs with float64 as torch's default dtype, so its scans are drawn in float64 (then cast to
    float32) — other draws than under the float32 default, hence other keys."""
    import torch

    from trustnav_core.bench.moments import synthetic_scans
    from trustnav_core.moments.architectures import N_BEAMS

    default = torch.get_default_dtype()
    torch.set_default_dtype(torch.float64)
    try:
        x, pose = (t.to(torch.float32) for t in synthetic_scans(CHAPTER_STATES, N_BEAMS, seed))
        return [(act, vs, scaled_policy(act, vs, seed), x, pose) for act, vs in CHAPTER_REFERENCES]
    finally:
        torch.set_default_dtype(default)


def main(argv: list[str] | None = None) -> int:
    """Recompute the chapter's references into the folder ``argv[0]``, with a manifest."""
    import torch

    from trustnav_core.manifest import write_manifest

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m trustnav_core.bench.references OUT_DIR", file=sys.stderr)
        return 2
    out = pathlib.Path(args[0])
    out.mkdir(parents=True, exist_ok=True)
    t0, files = time.perf_counter(), {}
    for act, vs, net, x, pose in chapter_references():
        key = reference_key(net, x, pose, CHAPTER_SAMPLES, 1)
        torch.save(policy_reference(net, x, pose, CHAPTER_SAMPLES, 1), out / f"{key}.pt")
        files[f"{key}.pt"] = {"activation": act, "var_scale": vs, "samples": CHAPTER_SAMPLES, "states": CHAPTER_STATES,
                              "policy_seed": 0, "sample_seed": 1}
        print(f"{act} ×{vs or 1:g}: {key}.pt", flush=True)
    write_manifest(out / "manifest.json", command=f"python -m trustnav_core.bench.references {args[0]}",
                   configs={"references": files}, wall_s=time.perf_counter() - t0, threads=torch.get_num_threads())
    return 0


if __name__ == "__main__":
    sys.exit(main())
