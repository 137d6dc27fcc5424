"""Files written so that nothing is half-written: every write goes to a temporary file that is
renamed into place (a kill or a full disk leaves the old file, never a torn one), and reads of a
run's files that say what to do when one is damaged. One background writer thread takes writes
off a training loop's path, in order."""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import os
import zipfile
from pathlib import Path

import numpy as np

from warp_sro.base.config import to_jsonable


class DamagedFile(ValueError):
    """A file of a run that cannot be read as what it should be; the message says what to do."""


_WRITES = itertools.count()  # numbers each temporary file of this process


def atomic(path: Path, write):
    """write(tmp_path), then rename into place; the temporary file is removed on failure
    (a full disk leaves the old file, never a half-written one). The temporary file is this
    writer's own (process id and a count in its name), so that two processes writing one file at
    once (a sweep's driver and a trial marking the trial stopped) each rename a whole file: the
    last one wins."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}-{next(_WRITES)}.tmp{path.suffix}")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    return path


def write_json(path: str | Path, obj) -> Path:
    text = json.dumps(to_jsonable(obj), indent=2) + "\n"
    return atomic(Path(path), lambda tmp: tmp.write_text(text))


def write_text(path: str | Path, text: str) -> Path:
    return atomic(Path(path), lambda tmp: tmp.write_text(text))


def save_npz(path: str | Path, compressed: bool = True, **arrays) -> Path:
    save = np.savez_compressed if compressed else np.savez
    return atomic(Path(path), lambda tmp: save(tmp, **arrays))


def save_arrays(path: str | Path, **arrays) -> Path:
    """An npz file (compressed) whose bytes depend on the arrays only: ``np.savez`` stamps each
    member with the time of writing, this writes them with a fixed date (so that a resumed run's
    file and an uninterrupted run's are the same bytes). Read it with ``np.load``."""
    def write(tmp):
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as z:
            for name, a in arrays.items():
                buf = io.BytesIO()
                np.lib.format.write_array(buf, np.asarray(a), allow_pickle=False)
                info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
                info.compress_type = zipfile.ZIP_DEFLATED
                z.writestr(info, buf.getvalue())

    return atomic(Path(path), write)


def save_npy(path: str | Path, array) -> Path:
    return atomic(Path(path), lambda tmp: np.save(tmp, array))


def save_figure(fig, path: str | Path, **kwargs) -> Path:
    """A matplotlib figure saved atomically (the format from the suffix, which the temporary
    file keeps)."""
    return atomic(Path(path), lambda tmp: fig.savefig(tmp, **kwargs))


def read_json(path: Path, what: str, error=DamagedFile) -> dict:
    """A JSON object from a run's file; a missing, damaged or non-object file raises ``error``
    with a message that names the file and what it should have been."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except FileNotFoundError:
        raise error(f"{path.parent}: no {path.name} ({what})") from None
    except (ValueError, UnicodeDecodeError) as err:
        raise error(f"{path} is damaged ({err})") from None
    if not isinstance(d, dict):
        raise error(f"{path} is not a JSON object ({what})")
    return d


def load_npz(path: str | Path, what: str, fix: str) -> dict:
    """An npz file as a dict, with a message saying what to do when it is damaged."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise
    except Exception as err:  # BadZipFile, EOFError, ValueError (pickled or random bytes), OSError
        raise DamagedFile(f"{what} {path} is damaged ({type(err).__name__}: {err}); {fix}") from None


_writer = None
_side_writers = None
_queued: list = []  # the background writes not yet waited for by wait_background


def in_background(fn, *args, **kwargs):
    """Run a file write on the one background writer thread (in order); returns its Future."""
    global _writer
    if _writer is None:
        from concurrent.futures import ThreadPoolExecutor

        _writer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="warp_sro_writer")
    future = _writer.submit(fn, *args, **kwargs)
    _queued.append(future)
    return future


def beside(fn, *args, **kwargs):
    """Run a write that depends on no other (a file of its own, written once) on a pool of writer
    threads beside the in-order one, so that several such writes (the grids' returns.npz: zlib,
    which releases the GIL) run at once; ``wait_background`` waits for them too. Returns its Future."""
    global _side_writers
    if _side_writers is None:
        from concurrent.futures import ThreadPoolExecutor

        _side_writers = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)),
                                           thread_name_prefix="warp_sro_writer_beside")
    future = _side_writers.submit(fn, *args, **kwargs)
    _queued.append(future)
    return future


def wait_background(errors: bool = True):
    """Wait until every write queued so far on the background writers has run; re-raises the first
    that failed (e.g. a full disk), or with ``errors`` False only waits (a run that is failing
    anyway keeps its own error)."""
    done, _queued[:] = list(_queued), []
    first = None
    for future in done:
        err = future.exception()
        first = first or err
    if errors and first is not None:
        raise first
