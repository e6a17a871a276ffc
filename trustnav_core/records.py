"""Result folders that know what they hold: one lock, one record, atomic appends, strict reads.

Every writer of a result folder (a training run, a competence gate, a sweep) goes through here:

- :func:`folder_lock` — one lock per folder (``.lock``, the pinned ``filelock``), held while a
  writer works in it; a second writer fails at once with :class:`FolderBusyError` (or waits, for
  ``ensure_trained``, which two chapters may call side by side); re-entrant in one process;
- :func:`write_record` / :func:`check_record` — ``run.json``, what a folder holds (agent, preset,
  seed, config hash, code hash), written once and checked by every later writer;
- :func:`append_rows` — one CSV append: one ``write``, flush, fsync, then the file's size checked;
  it refuses a file whose last line is torn (:func:`repair_tail` is the writer's repair on resume);
- :func:`read_table` — a CSV read strictly: the header, the field count of every row, no empty
  field (NaN is written ``nan``), numbers where numbers are expected; a torn last line is an error
  for a reader and dropped only by the writer that owns the file (``torn_tail="drop"``);
- :func:`remove_temporaries` — what a kill during an atomic write leaves (``*.tmp``).

Errors are :class:`RecordError` (a ``ValueError``) naming the file, the row, the field, what was
expected, what was found, and what to do.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import io
import json
import os
import pathlib

__all__ = ["code_hash", "require_writable", "RecordError", "FolderBusyError", "RECORD", "LOCK", "folder_lock", "read_record", "write_record",
           "check_record", "append_rows", "repair_tail", "read_table", "remove_temporaries"]

RECORD = "run.json"  # what a folder holds, written once by the writer that starts it
LOCK = ".lock"  # the folder's lock file (kept: deleting a lock file others wait on races)
FORMAT = "trustnav-record"
# columns that hold text whatever they look like (a hash such as "1234e567..." parses as a number)
TEXT_COLUMNS = ("agent", "arm", "preset", "snapshot", "perturbation", "config_sha256", "source_sha256")


class RecordError(ValueError):
    """A result file or folder that does not hold what it should (or holds something else)."""


class FolderBusyError(RecordError):
    """Another process is writing into the folder (it holds the folder's lock)."""


@functools.lru_cache(maxsize=1)
def code_hash() -> str:
    """This checkout's code hash (:func:`~trustnav_core.manifest.source_hash`), once per
    process: hashing every module's syntax tree takes about 0.4 s."""
    from trustnav_core.manifest import source_hash

    return source_hash()


@contextlib.contextmanager
def folder_lock(folder, wait: bool = False):
    """Hold ``folder/.lock`` exclusively while the block runs. ``wait=False``: raise
    :class:`FolderBusyError` at once if another process holds it; ``wait=True``: wait for it.
    Re-entrant within a process (``ensure_trained`` holds it around ``train``)."""
    import filelock

    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    lock = filelock.FileLock(str(folder.resolve() / LOCK), is_singleton=True, preserve_lock_file=True)
    try:
        lock.acquire(timeout=-1 if wait else 0)
    except filelock.Timeout:
        raise FolderBusyError(f"{folder} is being written by another process (it holds {folder / LOCK}); "
                              "wait for it to finish or use another output folder") from None
    try:
        yield
    finally:
        lock.release()


def require_writable(path, option: str = "the output folder") -> None:
    """Refuse, before any work, an output folder that cannot be made or written (``RecordError``
    naming ``option``, e.g. ``"--out"``): found only after hours of training otherwise."""
    path = pathlib.Path(path)
    probe = next((p for p in (path, *path.parents) if p.exists()), pathlib.Path("."))
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise RecordError(f"{option} {path}: {probe} is {'not a folder' if not probe.is_dir() else 'not writable'}; "
                          f"choose another {option}")


# ---------------------------------------------------------------------------------- the record
def read_record(folder) -> dict | None:
    """``folder/run.json`` as a dict, or ``None`` where the folder has none."""
    path = pathlib.Path(folder) / RECORD
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise RecordError(f"{path} is not readable JSON ({err}); delete the folder or use another output folder") from None
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise RecordError(f"{path} is not a trustnav run record (expected format {FORMAT!r}); "
                          "delete the folder or use another output folder")
    return record


def write_record(folder, **fields) -> dict:
    """Write ``folder/run.json`` atomically with ``fields`` (e.g. agent, preset, seed,
    config_sha256, source_sha256); returns the record."""
    record = {"format": FORMAT, **fields}
    path = pathlib.Path(folder) / RECORD
    tmp = path.with_name(RECORD + ".tmp")
    tmp.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)
    return record


def check_record(folder, **expected) -> list[str]:
    """``"field: there vs now"`` for every field of ``expected`` the folder's record disagrees on
    (empty where it agrees, or where there is no record)."""
    record = read_record(folder) or {}
    return [f"{k}: {record.get(k)!r} there, {v!r} now" for k, v in expected.items()
            if record and record.get(k) != v]


# ---------------------------------------------------------------------------------- appends
def _ends_torn(path: pathlib.Path) -> bool:
    size = path.stat().st_size
    if size == 0:
        return False
    with open(path, "rb") as f:
        f.seek(size - 1)
        return f.read(1) != b"\n"


def append_rows(path, columns, rows, *, header: bool = True, sync: bool = True) -> None:
    """Append ``rows`` (dicts; fields not in ``columns`` ignored) to the CSV ``path`` in one write,
    flushed and fsynced (``sync``), and check that the file grew by exactly what was written. A new
    file gets the header first (``header``). Refuses a file whose last line is torn (a kill during
    an earlier append): the writer that owns it repairs it on resume (:func:`repair_tail`)."""
    path = pathlib.Path(path)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n", extrasaction="ignore")
    new = not path.is_file() or path.stat().st_size == 0
    if new and header:
        writer.writeheader()
    writer.writerows(rows)
    data = buf.getvalue().encode()
    if not new and _ends_torn(path):
        raise RecordError(f"{path} ends in a torn line (a kill during a write?); resume the run that writes it, "
                          "which repairs it, rather than appending")
    with open(path, "ab") as f:
        before = f.seek(0, os.SEEK_END)
        f.write(data)
        f.flush()
        if sync:
            os.fsync(f.fileno())
        after = f.tell()
    if after - before != len(data):
        raise RecordError(f"{path}: appended {after - before} bytes of {len(data)} (disk full?)")


def repair_tail(path) -> bool:
    """Cut a torn last line (one without its newline) off ``path``; True if there was one. Only the
    writer holding the folder's lock may call it (on resume)."""
    path = pathlib.Path(path)
    if not path.is_file() or not _ends_torn(path):
        return False
    data = path.read_bytes()
    with open(path, "r+b") as f:
        f.truncate(data.rfind(b"\n") + 1)
        f.flush()
        os.fsync(f.fileno())
    return True


def remove_temporaries(folder) -> list[pathlib.Path]:
    """Delete the ``*.tmp`` files a kill during an atomic write left in ``folder`` (only the writer
    holding its lock may call this); returns them."""
    folder = pathlib.Path(folder)
    stray = sorted(folder.glob("*.tmp")) if folder.is_dir() else []
    for p in stray:
        p.unlink(missing_ok=True)
    return stray


# ---------------------------------------------------------------------------------- strict reads
def _number(text: str):
    """``int`` where ``text`` is an integer, else ``float`` (``nan``/``inf`` included), else ``None``."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return None


def read_table(path, *, required=(), numeric=(), integer=(), columns=None, torn_tail: str = "error",
               missing_ok: bool = False, empty_nan: bool = False) -> tuple[list[str], list[dict]]:
    """``(header, rows)`` of the CSV ``path``, read strictly; rows are dicts of typed values.

    ``columns``: the exact header expected (else any header with the ``required`` columns, no
    column twice). Every row has one field per column and no empty field (``empty_nan``: an empty
    field of a number column is NaN, as pandas writes it — files a reader saved with ``to_csv``). A column of
    ``integer`` must hold integers, one of ``numeric`` numbers (``nan``/``inf`` are numbers). Each
    column is typed as a whole, as pandas would: int if every value is, else float if every value
    is a number, else str (and always str for :data:`TEXT_COLUMNS`). ``torn_tail="drop"``: a last line without its newline is dropped (the
    writer's resume); ``"error"`` (readers): it is an error. ``missing_ok``: ``([], [])`` for a
    file that does not exist. :class:`RecordError` names the file, the row (1 = the header's line)
    and the field.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        if missing_ok:
            return [], []
        raise FileNotFoundError(f"no {path.name} in {path.parent}")
    text = path.read_text()
    if text and not text.endswith("\n"):
        if torn_tail != "drop":
            last = text.count("\n") + 1
            raise RecordError(f"{path}, line {last}: the last line is torn (no newline: a kill during a write?); "
                              "resume the run that wrote it, which repairs the file")
        text = text[:text.rfind("\n") + 1]
    lines = list(csv.reader(io.StringIO(text)))
    if not lines:
        if missing_ok:
            return [], []
        raise RecordError(f"{path} is empty (expected a header line)")
    header = lines[0]
    if columns is not None and tuple(header) != tuple(columns):
        raise RecordError(f"{path}: header {header} is not the expected {list(columns)}; "
                          "it was written by another version or is another file: use another output folder")
    absent = [c for c in required if c not in header]
    if absent or len(set(header)) != len(header):
        raise RecordError(f"{path}: header {header} lacks {absent} or repeats a column; is it the right file?")
    raw = []
    for i, fields in enumerate(lines[1:], start=2):
        if len(fields) != len(header):
            raise RecordError(f"{path}, line {i}: {len(fields)} fields, expected {len(header)} ({','.join(fields)[:80]!r})")
        empty = [c for c, v in zip(header, fields) if v == ""]
        if empty and empty_nan:
            fields = ["nan" if v == "" else v for v in fields]
        elif empty:
            raise RecordError(f"{path}, line {i}: empty field {empty[0]!r} (a missing value is written 'nan')")
        raw.append(fields)
    typed = {}
    for j, col in enumerate(header):
        values = [f[j] for f in raw]
        nums = [_number(v) for v in values]
        bad = next((i for i, n in enumerate(nums) if n is None), None)
        if col in integer or col in numeric:
            if bad is not None:
                raise RecordError(f"{path}, line {bad + 2}, field {col!r}: expected a number, found {values[bad]!r}")
            if col in integer:
                frac = next((i for i, n in enumerate(nums) if not isinstance(n, int)), None)
                if frac is not None:
                    raise RecordError(f"{path}, line {frac + 2}, field {col!r}: expected an integer, found {values[frac]!r}")
        if bad is not None or col in TEXT_COLUMNS:
            typed[col] = values  # a text column
        elif any(isinstance(n, float) for n in nums):
            typed[col] = [float(n) for n in nums]
        else:
            typed[col] = nums
    rows = [{c: typed[c][i] for c in header} for i in range(len(raw))]
    return header, rows
