"""Whole-file writes and JSON that any reader takes.

Every output is written to a hidden temporary name in its own folder and renamed over the final name, so a
reader (or a run stopped by a full disk, a kill or a power cut) sees the old file or the new one, never a
part. A failed write removes its temporary file and raises an OSError that names the final path.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import re
import secrets
import threading
import time
from pathlib import Path

import numpy as np

# .NAME.PID.HEX.tmp: the temporary files of atomic_file (an output folder's clean-up recognises them)
TEMP_PATTERN = re.compile(r"\.(?P<name>.+)\.\d+\.[0-9a-f]{8}\.tmp")


def temp_name(path: Path) -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


@contextlib.contextmanager
def atomic_file(path, mode: str = "wb"):
    """Open a temporary file beside path; on a clean exit it replaces path, on an error it is removed.

    An OSError on the way (a full disk, a read-only file system) is raised again with path as its file name.
    """
    path = Path(path)
    tmp = temp_name(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    except OSError as e:
        raise OSError(e.errno, e.strerror, str(path)) from None
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as f:
            yield f
        os.replace(tmp, path)
    except OSError as e:
        _remove(tmp)
        raise OSError(e.errno, e.strerror, str(path)) from None
    except BaseException:
        _remove(tmp)
        raise


class WriteQueue:
    """File writes on a thread of their own, done one at a time in the order they were handed in.

    A run hands over its writes (callables over numpy copies: a frame's PNG, metrics.csv, a snapshot) and
    steps on while the writer encodes them; the PNG encoder and zlib release the GIL. The order is kept, so a
    file on disk means every write handed in before it is on disk too (a snapshot: the frames up to it). The
    first write that fails stops the queue: the later ones are dropped, so the folder never holds a write that
    came after a missing one, and its error is raised in the caller's thread by the next put() or drain().
    busy_s is the writer's time spent writing.
    """

    def __init__(self, depth: int = 4):
        self._jobs: queue.Queue = queue.Queue(maxsize=depth)  # at most depth writes wait: bounded memory
        self._error: BaseException | None = None
        self.busy_s = 0.0
        self._thread = threading.Thread(target=self._work, name="sph-app writer", daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            try:
                if job is None:
                    return
                if self._error is None:
                    t0 = time.perf_counter()
                    try:
                        job()
                    except BaseException as e:  # noqa: BLE001 - raised again in the caller's thread
                        self._error = e
                    self.busy_s += time.perf_counter() - t0
            finally:
                self._jobs.task_done()

    def _raise(self) -> None:
        if self._error is not None:
            raise self._error

    def put(self, job) -> None:
        """Hand over a write (a callable of no arguments); raises the error of an earlier one that failed."""
        self._raise()
        if not self._thread.is_alive():
            raise RuntimeError("the write queue is closed")
        self._jobs.put(job)

    def drain(self) -> None:
        """Wait until every write handed in is done; raise the first that failed."""
        self._jobs.join()
        self._raise()

    def close(self) -> None:
        """Finish the writes handed in (errors stay for drain()) and stop the thread."""
        if self._thread.is_alive():
            self._jobs.put(None)
            self._thread.join()


def _remove(p: Path) -> None:
    with contextlib.suppress(OSError):
        os.unlink(p)


def atomic_write_text(path, text: str) -> None:
    with atomic_file(path, "w") as f:
        f.write(text)


def atomic_savez(path, **arrays) -> None:
    """np.savez_compressed, whole or not at all."""
    with atomic_file(path, "wb") as f:
        np.savez_compressed(f, **arrays)


def save_figure(fig, path, close: bool = True, **savefig_kw) -> None:
    """A matplotlib figure written whole (format from the suffix), then closed."""
    path = Path(path)
    savefig_kw.setdefault("dpi", 110)
    try:
        with atomic_file(path, "wb") as f:
            fig.savefig(f, format=path.suffix.lstrip(".") or "png", **savefig_kw)
    finally:
        if close:
            import matplotlib.pyplot as plt
            plt.close(fig)


def json_clean(o, strict: bool = True):
    """A structure json.dumps can write: numpy scalars and arrays become plain numbers and lists, paths and
    other objects strings, keys strings; with strict, NaN and inf become null (strict JSON, as browsers and
    jq read it), else they stay (Python's json reads them back as floats)."""
    if isinstance(o, bool) or o is None or isinstance(o, (int, str)):
        return o
    if isinstance(o, float):
        return o if (math.isfinite(o) or not strict) else None
    if isinstance(o, dict):
        return {str(k): json_clean(v, strict) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_clean(v, strict) for v in o]
    if isinstance(o, np.ndarray):
        return json_clean(o.tolist(), strict)
    if isinstance(o, np.generic):
        return json_clean(o.item(), strict)
    return str(o)


def json_text(data, indent: int = 2, strict: bool = True) -> str:
    return json.dumps(json_clean(data, strict), indent=indent) + "\n"


def write_json(path, data, indent: int = 2, strict: bool = True) -> None:
    atomic_write_text(path, json_text(data, indent, strict))
