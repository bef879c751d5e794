"""Output directories that are complete or absent, and never replace what neuroadapt did not write.

:class:`OutputDir` is the contract behind ``neuroadapt run --out DIR`` (and ``demo``):

1. **Checked before anything is simulated** (:func:`check_out_dir`): ``DIR`` must not be empty,
   ``.``, ``/``, the home directory, or any directory that contains the current one; an existing
   ``DIR`` needs ``--overwrite`` *and* must be empty or carry the marker file :data:`MARKER` that
   every run directory gets; ``DIR``'s parent must be writable — the hidden partial directory
   ``.DIR.partial-<host>-<pid>-<n>`` is created at once, so an unwritable place fails before the run.
2. **Written in the partial directory**, each file flushed to disk, the marker written last (a
   partial directory with the marker is complete).
3. **Committed atomically**: a new ``DIR`` by one ``rename``; an existing one by exchanging the two
   directories in one ``renameat2(RENAME_EXCHANGE)`` where the system has it, then deleting the old
   content.  Where it does not, by two renames (``DIR`` → ``.DIR.old-…``, partial → ``DIR``); a crash
   between them leaves a complete partial directory, which the next run into the same ``DIR``
   promotes instead of deleting (:func:`recover`), so old and new results are never both lost.

Stale directories of killed runs are recognised by their name: only those of *this* host whose
process is gone are touched (a shared filesystem may hold other hosts' live runs), and names are
compared literally (glob characters in ``DIR`` are harmless).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import errno
import itertools
import json
import os
import shutil
import socket
import time
from pathlib import Path
from typing import Optional

from .errors import ConfigError

#: File every directory written by neuroadapt holds (its absence protects a directory from --overwrite).
MARKER = ".neuroadapt-run"

_counter = itertools.count()


def _host() -> str:
    return socket.gethostname().replace("-", "_").replace("/", "_") or "localhost"


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _parse(name: str, prefix: str):
    """``(kind, host, pid)`` of ``.DIR.partial-<host>-<pid>-<n>`` / ``.DIR.old-…``, or ``None``."""
    for kind in ("partial", "old"):
        head = f"{prefix}{kind}-"
        if name.startswith(head):
            parts = name[len(head):].rsplit("-", 2)
            if len(parts) == 3 and parts[1].isdigit() and parts[2].isdigit():
                return kind, parts[0], int(parts[1])
    return None


def _stale(parent: Path, name: str):
    """Leftovers of dead runs of this host into ``parent/name``: ``[(kind, path)]``."""
    prefix = f".{name}."
    host = _host()
    out = []
    try:
        entries = os.listdir(parent)
    except OSError:
        return out
    for entry in entries:
        parsed = _parse(entry, prefix)
        if parsed is None:
            continue
        kind, h, pid = parsed
        if h == host and not _pid_alive(pid):
            out.append((kind, parent / entry))
    return out


def recover(out: Path) -> None:
    """Tidy what killed runs into ``out`` left: promote a complete partial directory when ``out`` is
    missing (a crash between the two renames of an overwrite), then remove the rest."""
    stale = _stale(out.parent, out.name)
    if not out.exists():
        complete = [p for k, p in stale if k == "partial" and (p / MARKER).exists()]
        olds = [p for k, p in stale if k == "old"]
        if complete:
            os.replace(max(complete, key=lambda p: p.stat().st_mtime), out)
        elif olds:
            os.replace(max(olds, key=lambda p: p.stat().st_mtime), out)
    for _, p in _stale(out.parent, out.name):
        shutil.rmtree(p, ignore_errors=True)


def check_out_dir(out_dir, overwrite: bool = False) -> Path:
    """Raise :class:`ConfigError` (field ``--out``) unless ``out_dir`` may be (re)written; its absolute path.

    Refused: an empty name; ``/``; the home directory; the current directory or any directory
    containing it; an existing file; an existing directory without ``overwrite``; with ``overwrite``,
    a non-empty directory without :data:`MARKER`.
    """
    out = _check_name(out_dir)
    raw = os.fspath(out_dir)
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise ConfigError("--out", f"{raw} exists and is not a directory")
        if not overwrite:
            raise ConfigError("--out", f"{raw} already exists; choose another directory or pass --overwrite")
        if any(out.iterdir()) and not (out / MARKER).exists():
            raise ConfigError("--out", f"{raw} exists and was not written by neuroadapt (no {MARKER} file); "
                                       f"not replacing it")
    parent = out.parent
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ConfigError("--out", f"{raw}: {probe} is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ConfigError("--out", f"{raw}: cannot create it ({probe} is not writable)")
    return out


def _check_name(out_dir) -> Path:
    """The absolute path of ``out_dir`` unless it names the root, home, or the current directory or one
    containing it (:class:`ConfigError` naming ``--out``)."""
    raw = os.fspath(out_dir) if out_dir is not None else ""
    if not str(raw).strip():
        raise ConfigError("--out", f"is empty ({raw!r}); name a new directory, for example --out runs/first")
    out = Path(os.path.abspath(os.path.expanduser(raw)))
    cwd = Path(os.path.abspath(os.getcwd()))
    home = Path(os.path.abspath(os.path.expanduser("~")))
    if out == Path(out.anchor):
        raise ConfigError("--out", f"{raw!r} is the filesystem root; name a new directory")
    if out == home:
        raise ConfigError("--out", f"{raw!r} is the home directory; name a new directory inside it")
    if out == cwd or out in cwd.parents:
        raise ConfigError("--out", f"{raw!r} is the current directory or contains it; name a new directory")
    return out


# ---------------------------------------------------------------------------- atomic exchange
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100
_libc = None


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux ``renameat2``); ``False`` where the system cannot."""
    global _libc
    if _libc is None:
        try:
            _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            _libc.renameat2  # noqa: B018 - raises AttributeError without it
        except (OSError, AttributeError):
            _libc = False
    if not _libc:
        return False
    rc = _libc.renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), str(a))


class OutputDir:
    """A run directory being written: ``with OutputDir(out, overwrite) as tmp: write files into tmp``.

    Construction checks ``out`` (:func:`check_out_dir`), tidies leftovers of killed runs
    (:func:`recover`) and creates the hidden partial directory; leaving the ``with`` block normally
    commits it (module docstring), leaving it by an exception removes it and leaves ``out`` as it was.
    """

    def __init__(self, out_dir, overwrite: bool = False, command: str = "run"):
        out = _check_name(out_dir)
        if out.parent.exists():
            recover(out)
        self.out = check_out_dir(out_dir, overwrite)
        self.overwrite = overwrite
        self.command = command
        parent = self.out.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.tmp = parent / f".{self.out.name}.partial-{_host()}-{os.getpid()}-{next(_counter)}"
            self.tmp.mkdir()
        except OSError as exc:
            raise ConfigError("--out", f"{out_dir}: cannot create it ({exc.strerror or exc})") from None

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            return False
        try:
            self.commit()
        except BaseException:
            shutil.rmtree(self.tmp, ignore_errors=True)
            raise
        return False

    def _seal(self) -> None:
        for f in self.tmp.iterdir():  # flush file contents before the rename makes them visible
            if f.is_file():
                with open(f, "rb") as fh:
                    os.fsync(fh.fileno())
        from . import __version__

        with open(self.tmp / MARKER, "w", encoding="utf-8") as fh:
            json.dump({"written_by": f"neuroadapt {self.command}", "version": __version__,
                       "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}, fh)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())

    def commit(self) -> None:
        """Seal the partial directory and put it in place of ``out``."""
        self._seal()
        out, tmp = self.out, self.tmp
        if not out.exists():
            os.replace(tmp, out)
            return
        if not self.overwrite:
            raise ConfigError("--out", f"{out} appeared while the run was going; not replacing it")
        if _exchange(tmp, out):
            shutil.rmtree(tmp, ignore_errors=True)  # the old content, now at the partial path
            return
        old = out.parent / f".{out.name}.old-{_host()}-{os.getpid()}-{next(_counter)}"
        os.replace(out, old)
        self._between_renames()
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)

    def _between_renames(self) -> None:
        """Hook between the two renames of the fallback path (fault-injection tests patch it)."""


def rescue(result, metrics_doc: Optional[dict], reason: str) -> Optional[str]:
    """Save a finished run's trajectory and metrics in a new directory under the system's temporary
    directory after its output directory could not be written; the directory, or ``None``."""
    import tempfile

    try:
        d = tempfile.mkdtemp(prefix="neuroadapt-rescued-")
        result.trajectory.save(os.path.join(d, "trajectory.npz"))
        if metrics_doc is not None:
            with open(os.path.join(d, "metrics.json"), "w", encoding="utf-8") as fh:
                json.dump(metrics_doc, fh, indent=2, allow_nan=False)
        with open(os.path.join(d, "WHY.txt"), "w", encoding="utf-8") as fh:
            fh.write(f"the run's output directory could not be written: {reason}\n")
        return d
    except Exception:  # noqa: BLE001 - nothing more can be done
        return None
