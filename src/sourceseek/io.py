"""Atomic file writes and the output-folder policy of every command that writes.

**Atomic writes.** Each writer writes to a temporary file in the destination's folder and then
renames it over the destination with :func:`os.replace`, which is atomic on POSIX file systems,
so an interrupted run never leaves a half-written result.

**Output folders** (:func:`output_folder`, used by ``run``, ``simulate``, ``reproduce``,
``dataset``, ``evaluate``, ``train``; sweeps too):

1. The folder is checked **before any work starts**: a path that is a file, a folder that cannot
   be created or written, gives :class:`~sourceseek.errors.OutputFolderError` naming ``out``.
2. It is **claimed with a lock** (``flock`` on ``out/.sourceseek.lock``, released by the kernel if
   the process dies, so a lock is never stale): a second writer is refused with an error naming
   the holder's pid and command. Two commands can never mix their files in one folder.
3. **Foreign files** (anything the command does not write itself) make it refuse, unless
   ``force=True`` (``--force``), which writes beside them and leaves them untouched.
4. **Stale outputs**: a fresh (non-resumable) command removes its own previous outputs when it
   claims the folder, so a rerun with fewer outputs (``run --no-animation``) leaves no earlier
   ``camera.gif`` beside the new summary. Resumable commands (``reproduce``, ``dataset``,
   ``evaluate``, ``train``) keep their finished parts and remove only their final report files.
5. **Completeness**: while the command works, ``out/INCOMPLETE`` says so (who, since when); the
   command's completeness marker (``summary.json``, ``report.html``, ``data.yaml``, ``done.json``)
   is written last, and ``INCOMPLETE`` is removed only when the command returned normally. An
   interrupted or failed command leaves ``INCOMPLETE`` with the reason.
"""

from __future__ import annotations

import contextlib
import errno
import fnmatch
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

__all__ = ["atomic_write_bytes", "atomic_write_text", "atomic_write_json", "atomic_save_npz", "atomic_write_with",
           "read_json_or_none", "output_folder", "check_output_folder", "remove_outputs", "LOCK_NAME",
           "INCOMPLETE_NAME", "read_toml_file", "new_figure", "atomic_save_figure", "md_cell"]


def md_cell(value: object) -> str:
    """``value`` as the text of a Markdown table cell: ``|`` written ``\\|`` (GitHub Markdown's escape; the
    HTML report, ``experiments.report``, reads it back) and line breaks as spaces, so a name, path or regime
    (a background file ``a|b.png``) stays one cell of its row. The one home of that escape."""
    return str(value).replace("|", "\\|").replace("\r\n", " ").replace("\n", " ").replace("\r", " ")


def read_toml_file(path: str | Path, *, field: str, what: str, error: type | None = None) -> dict:
    """Parse the TOML file ``path``; a folder, a missing file or bad TOML raises ``error`` (a
    :class:`sourceseek.errors.ConfigError` subclass; default ConfigError) naming ``field`` and the fix.
    ``what`` names the kind of file in the fixes (e.g. "scenario", "sweep spec")."""
    import tomllib

    from .errors import ConfigError

    error = error or ConfigError
    path = Path(path)
    if path.is_dir():
        raise error(field, f"{path} is a folder, not a {what} file",
                    f"pass the path of a .toml file (e.g. FOLDER/{what.replace(' ', '_')}.toml)")
    if not path.is_file():
        raise error(field, f"no such file: {path}", f"pass the path of an existing {what} .toml file")
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise error(field, f"{path} is not valid TOML ({exc})", "fix the TOML syntax") from None


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_FILE_MODE = _umask_mode()


def atomic_write_with(path: str | Path, writer: Callable[[Path], None]) -> Path:
    """Call ``writer(tmp_path)`` and move the result to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix or ".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        writer(tmp_path)
        os.chmod(tmp_path, _FILE_MODE)  # mkstemp creates 0600; results are ordinary files (0666 & ~umask)
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise
    return path


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    return atomic_write_with(path, lambda p: p.write_bytes(data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_with(path, lambda p: p.write_text(text, encoding="utf-8"))


def _json_default(obj: Any):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def atomic_write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented JSON (numpy scalars and arrays converted; NaN written as null)."""

    def clean(o):
        if isinstance(o, float) and not np.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [clean(v) for v in o]
        if isinstance(o, np.ndarray):
            return clean(o.tolist())
        if isinstance(o, np.generic):
            return clean(o.item())
        return o

    return atomic_write_text(path, json.dumps(clean(data), indent=2, default=_json_default) + "\n")


def atomic_save_npz(path: str | Path, **arrays: np.ndarray) -> Path:
    """``numpy.savez_compressed`` to ``path`` atomically."""

    def write(p: Path):
        with open(p, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    return atomic_write_with(path, write)


def new_figure(figsize: tuple[float, float], **kwargs: Any):
    """A bare ``matplotlib.figure.Figure`` with an Agg canvas of its own, for the code that writes figure
    files: pyplot is not used and no backend is set, so a user's backend (a Jupyter session's inline one)
    stays as it was. ``kwargs`` go to ``Figure`` (``constrained_layout=True``, ...)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, **kwargs)
    FigureCanvasAgg(fig)
    return fig


def atomic_save_figure(fig, path: str | Path, *, dpi: int = 110) -> Path:
    """Save ``fig`` to ``path`` atomically (format from the suffix, PNG without one) and release it: a
    figure pyplot holds is closed there (a bare :func:`new_figure` has nothing to release)."""
    path = Path(path)
    fmt = path.suffix.lstrip(".") or "png"
    out = atomic_write_with(path, lambda p: fig.savefig(p, dpi=dpi, format=fmt))
    plt = sys.modules.get("matplotlib.pyplot")  # only when pyplot is in use already: importing it picks a backend
    if plt is not None:
        plt.close(fig)
    return out


def read_json_or_none(path: str | Path):
    """The parsed JSON at ``path``, or ``None`` if it is missing or not valid JSON."""
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


# ------------------------------------------------------------------ the output-folder policy

LOCK_NAME = ".sourceseek.lock"
INCOMPLETE_NAME = "INCOMPLETE"
_HELD: dict[str, int] = {}  # resolved folder -> lock fd held by this process (claims nest)


def check_output_folder(path: str | Path, *, field: str = "out", create: bool = True) -> Path:
    """Create ``path`` if needed and check that it is a writable folder; returns it resolved.
    ``create=False`` only checks that it could be (nothing is created: for checks before any work).
    Raises :class:`~sourceseek.errors.OutputFolderError` (naming ``field``) otherwise."""
    from .errors import OutputFolderError

    path = Path(path).expanduser()
    if path.exists() and not path.is_dir():
        raise OutputFolderError(path, "is a file, not a folder", "pass a folder path (it is created if "
                                "missing), or move the file away", field=field)
    if not create:
        probe = path.absolute()
        while not probe.exists() and probe != probe.parent:
            probe = probe.parent
        if not probe.is_dir():
            raise OutputFolderError(path, f"{probe} is a file, not a folder", "pass a folder path whose "
                                    "parents are folders", field=field)
        if not os.access(probe, os.W_OK | os.X_OK):
            raise OutputFolderError(path, f"{probe} is not writable (permission denied)",
                                    "choose a folder you can write, or fix its permissions", field=field)
        return path.absolute()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputFolderError(path, "a part of this path is a file, not a folder", "pass a folder path whose "
                                "parents are folders", field=field) from None
    except OSError as exc:
        raise OutputFolderError(path, f"cannot create the folder ({exc.strerror or exc})",
                                "choose a folder you can write, e.g. under your home or the current folder",
                                field=field) from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputFolderError(path, "is not writable (permission denied)",
                                "choose a folder you can write, or fix its permissions", field=field)
    return path.resolve()


def _matches(name: str, patterns: Sequence[str]) -> bool:
    return any(fnmatch.fnmatchcase(name, p) for p in patterns)


def remove_outputs(folder: str | Path, names: Sequence[str]) -> list[str]:
    """Remove the entries of ``folder`` matching the glob ``names`` (files and folders); returns them."""
    folder = Path(folder)
    gone = []
    for entry in sorted(folder.iterdir()) if folder.is_dir() else []:
        if _matches(entry.name, names):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink(missing_ok=True)
            gone.append(entry.name)
    return gone


def _lock(folder: Path, command: str, field: str) -> int:
    import fcntl

    from .errors import OutputFolderError

    lock = folder / LOCK_NAME
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT, _FILE_MODE)
        except OSError as exc:
            raise OutputFolderError(folder, f"cannot create its lock file ({exc.strerror or exc})",
                                    "choose a folder you can write", field=field) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                os.close(fd)
                raise
            try:
                holder = json.loads(os.pread(fd, 4096, 0).decode() or "{}")
            except (OSError, ValueError):
                holder = {}
            os.close(fd)
            who = (f"pid {holder.get('pid', '?')}, `sourceseek {holder.get('command', '?')}`, since "
                   f"{holder.get('since', '?')}") if holder else "another process"
            raise OutputFolderError(folder, f"is being written by another sourceseek process ({who})",
                                    "wait until it has finished, or choose another output folder", field=field) \
                from None
        # the holder before us may have removed the file between our open and our lock: retry then
        try:
            same = os.fstat(fd).st_ino == os.stat(lock).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    info = json.dumps({"pid": os.getpid(), "command": command,
                       "since": time.strftime("%Y-%m-%d %H:%M:%S %Z")}).encode()
    os.ftruncate(fd, 0)
    os.pwrite(fd, info, 0)
    return fd


def _unlock(folder: Path, fd: int) -> None:
    try:
        (folder / LOCK_NAME).unlink(missing_ok=True)  # unlink while still holding the lock (see _lock's retry)
    finally:
        os.close(fd)


@contextlib.contextmanager
def output_folder(path: str | Path, *, command: str, outputs: Sequence[str] = (), resumable: bool = False,
                  fresh: Sequence[str] | None = None, force: bool = False, marker: str = "summary.json",
                  field: str = "out") -> Iterator[Path]:
    """Claim ``path`` for ``command`` for the duration of the ``with`` block (see the module doc).

    outputs: glob patterns of every entry the command may write (``"summary.json"``, ``"runs"``,
      ``"*.png"``); anything else in the folder is foreign and refused unless ``force``.
    resumable: keep earlier outputs (the command resumes from them); only ``fresh`` is removed.
    fresh: the outputs to remove at the start (default: all ``outputs`` unless ``resumable``).
    marker: the file written last that marks the folder complete (named in ``INCOMPLETE``).
    Claims nest: a claim of a folder this process already holds is a no-op.
    """
    from .errors import OutputFolderError

    created = not Path(path).expanduser().exists()
    folder = check_output_folder(path, field=field)
    key = str(folder)
    if key in _HELD:
        yield folder
        return
    fd = _lock(folder, command, field)
    _HELD[key] = fd
    try:
        own = (LOCK_NAME, INCOMPLETE_NAME, *outputs)
        foreign = sorted(e.name for e in folder.iterdir() if not _matches(e.name, own))
        if foreign and not force:
            shown = ", ".join(foreign[:5]) + (f", ... ({len(foreign)} in all)" if len(foreign) > 5 else "")
            raise OutputFolderError(folder, f"holds files that `{command}` does not write ({shown})",
                                    "choose an empty or new folder, or force it (--force) to write beside them "
                                    "(they are left untouched)", field=field)
        remove_outputs(folder, list(outputs if fresh is None and not resumable else (fresh or ())))
        started = time.strftime("%Y-%m-%d %H:%M:%S %Z")
        atomic_write_text(folder / INCOMPLETE_NAME, _incomplete_text(command, marker, started, "is writing it"))
        try:
            yield folder
        except BaseException as exc:
            if not [e for e in folder.iterdir() if e.name not in (LOCK_NAME, INCOMPLETE_NAME)]:
                # nothing written yet (e.g. an option refused after the claim): leave no trace
                (folder / INCOMPLETE_NAME).unlink(missing_ok=True)
                if created:
                    _unlock(folder, fd)
                    fd = -1
                    with contextlib.suppress(OSError):
                        folder.rmdir()
                raise
            reason = ("was interrupted (" + (str(exc) or exc.__class__.__name__) + ")"
                      if isinstance(exc, KeyboardInterrupt) or getattr(exc, "signal_name", None)
                      else f"failed ({exc.__class__.__name__}: {exc})")
            with contextlib.suppress(OSError):
                atomic_write_text(folder / INCOMPLETE_NAME, _incomplete_text(command, marker, started, reason))
            raise
        (folder / INCOMPLETE_NAME).unlink(missing_ok=True)
    finally:
        _HELD.pop(key, None)
        if fd >= 0:
            _unlock(folder, fd)


def _incomplete_text(command: str, marker: str, started: str, state: str) -> str:
    return (f"This folder is INCOMPLETE: `sourceseek {command}` (pid {os.getpid()}, started {started}) {state}.\n"
            f"It is complete when this file is gone and {marker} exists (written last). Run the same command "
            f"again to finish (resumable commands keep their finished parts) or to replace it.\n"
            f"command line: {' '.join(sys.argv)}\n")
