"""A run's output folder, replaced whole: the old result or the new one, never a mix.

:func:`staged_folder` gives a fresh folder to write into and swaps it in as the output folder when the run
has written everything; :func:`check_replaceable` refuses, up front, a folder that is not a previous run's.
The evaluation (``python -m baselines.evaluate``) and the comparison of trained runs (``training.compare``,
through :func:`baselines.evaluate.evaluate`) write their outputs this way.
"""

from __future__ import annotations

import glob
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from baselines.workers import process_alive

__all__ = ["staged_folder", "check_replaceable"]


def _recover(out: Path) -> None:
    """Clear what a killed run left beside ``out``: its staging folder (unless that run is still alive), and
    the previous result moved aside by an unfinished swap (put back when ``out`` is missing, else removed).
    """
    prefix = glob.escape(f".{out.name}.")
    for path in out.parent.glob(f"{prefix}tmp-*"):
        pid = path.name.rpartition("-")[2]
        if path.is_dir() and not (pid.isdigit() and int(pid) != os.getpid() and process_alive(int(pid))):
            shutil.rmtree(path, ignore_errors=True)
    for path in sorted(out.parent.glob(f"{prefix}old-*"), key=lambda p: p.stat().st_mtime, reverse=True):
        if not path.is_dir():
            continue
        if not out.exists():
            os.replace(path, out)
        else:
            shutil.rmtree(path, ignore_errors=True)


def _cache_inside(out: Path, cache: Path | None) -> tuple[str, ...] | None:
    """The path of ``cache`` relative to ``out`` when it is inside it (``()``: ``out`` itself), else None."""
    if cache is None or not Path(cache).resolve().is_relative_to(Path(out).resolve()):
        return None
    return Path(cache).resolve().relative_to(Path(out).resolve()).parts


def check_replaceable(out: Path, cache: Path | None = None) -> None:
    """Refuse an output folder that holds anything but a previous run's outputs (``results.csv``) or the cache:
    it is replaced as a whole (:func:`staged_folder`), so ``--out ~`` must not be taken.

    Raises:
        FileExistsError: naming the folder.
    """
    out = Path(out)
    if not out.exists():
        return
    if not out.is_dir():
        raise FileExistsError(f"{out} is a file, not an output folder")
    entries = {path.name for path in out.iterdir()}
    inside = _cache_inside(out, cache)
    if inside is not None:
        kept = (lambda name: name != inside[0]) if inside else (lambda name: not name.endswith(".pkl"))
        entries = set(filter(kept, entries))
    if entries and "results.csv" not in entries:
        raise FileExistsError(
            f"{out} holds {len(entries)} entries but no results.csv: it is not an evaluation's output folder, and an "
            "evaluation replaces its output folder as a whole; choose another one or empty it"
        )


@contextmanager
def staged_folder(out: Path, cache: Path | None = None) -> Iterator[Path]:
    """A fresh folder to write a run's outputs into, swapped into place as ``out`` when the block succeeds.

    The folder is the sibling ``.<name>.tmp-<pid>``; the swap is two renames (old ``out`` → ``.<name>.old-<pid>``,
    staging → ``out``) and the old one is then removed, so ``out`` holds the previous run's outputs or this
    run's, never a mix, and nothing this run did not write. A failure in the block removes the staging folder
    and leaves ``out`` as it was; a kill between the two renames is undone by the next run (:func:`_recover`).
    Episode records kept in a ``cache`` inside ``out`` are moved along, so a later run still reuses them.

    Raises:
        FileExistsError: ``out`` is not replaceable (:func:`check_replaceable`).
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    _recover(out)
    check_replaceable(out, cache)
    staging = out.parent / f".{out.name}.tmp-{os.getpid()}"
    backup = out.parent / f".{out.name}.old-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        yield staging
        inside = _cache_inside(out, cache)
        if cache is not None and inside is not None:
            kept = staging.joinpath(*inside)
            kept.mkdir(parents=True, exist_ok=True)
            for path in Path(cache).glob("*.pkl"):
                os.replace(path, kept / path.name)
        if out.exists():
            os.replace(out, backup)
        os.replace(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    shutil.rmtree(backup, ignore_errors=True)
