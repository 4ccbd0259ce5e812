"""The output guard: what every file sightline writes goes through.

- **Inputs are never outputs.** :func:`protect_inputs` registers the files a command reads; a write
  whose target resolves to one of them (same inode, or same real path) raises
  :class:`sightline.errors.OutputIsInputError` before anything is written. The CLI registers
  every existing path argument of every verb (:func:`sightline.cli._helpers.guard_command`).
- **Symlinks are written through**: a symlinked output is replaced at its target, the link stays.
- **Permissions from the umask**: a new file gets ``0o666 & ~umask`` (not mkstemp's 0600); a
  replaced file keeps its mode.
- **Temporary files** live in the target's folder, named ``.sightline-tmp-PID-NAME.XXXX.tmp``;
  those of a dead process older than :data:`STALE_AFTER_S` are removed by the next write into
  that folder (:func:`clean_stale`).
- **All or nothing**: inside :func:`deferred`, writes go to temporary files that replace their
  targets only when the block ends without an exception (Ctrl-C included); otherwise they are
  removed and no output is touched.

Only the standard library is imported here.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from pathlib import Path

from sightline.errors import OutputIsInputError, OutputWriteError

#: prefix of sightline's temporary files (in the output's own folder)
TMP_PREFIX = ".sightline-tmp-"
#: a dead process's temporary file older than this (seconds) is removed by the next write there
STALE_AFTER_S = 600.0

_protected: dict[tuple[int, int], str] = {}     # (st_dev, st_ino) -> the input's path as given
_protected_real: dict[str, str] = {}            # realpath -> the input's path as given
_deferred: list[list[tuple[str, str]]] = []     # stack of [(tmp, final)] of the open deferred() blocks


# ---------------------------------------------------------------------------------------- inputs
@contextlib.contextmanager
def protect_inputs(paths):
    """Refuse, inside the block, every write whose target is one of ``paths``.

    Parameters
    ----------
    paths : iterable of path-like
        The files the command reads (paths that do not exist are ignored).

    Yields
    ------
    None
    """
    added_ino, added_real = [], []
    for p in paths:
        p = os.fspath(p)
        try:
            st = os.stat(p)
        except OSError:
            continue
        key = (st.st_dev, st.st_ino)
        if key not in _protected:
            _protected[key] = p
            added_ino.append(key)
        real = os.path.realpath(p)
        if real not in _protected_real:
            _protected_real[real] = p
            added_real.append(real)
    try:
        yield
    finally:
        for k in added_ino:
            _protected.pop(k, None)
        for r in added_real:
            _protected_real.pop(r, None)


def input_named(path) -> str | None:
    """The protected input that ``path`` resolves to, or None.

    Parameters
    ----------
    path : path-like
        A prospective output.

    Returns
    -------
    str or None
        The input as the command was given it.
    """
    p = os.fspath(path)
    real = os.path.realpath(p)
    if real in _protected_real:
        return _protected_real[real]
    try:
        st = os.stat(p)
    except OSError:
        return None
    return _protected.get((st.st_dev, st.st_ino))


def check_output(path, label: str | None = None):
    """Raise :class:`OutputIsInputError` when ``path`` resolves to a protected input.

    Parameters
    ----------
    path : path-like
        The output.
    label : str, optional
        How the user named it (``"--output"``), for the message.

    Raises
    ------
    OutputIsInputError
        ``path`` is (a link to, or a hard link of) an input of the command.
    """
    same = input_named(path)
    if same is not None:
        where = f"{label}: " if label else ""
        also = "" if os.fspath(same) == os.fspath(path) else f" ({same})"
        raise OutputIsInputError(f"{where}output {os.fspath(path)} is also an input{also}; "
                                 "choose another output path")


def check_writable(path, folder: bool = False):
    """Raise :class:`OutputWriteError` now when ``path`` cannot be created: the nearest existing
    folder above it is a file, or a place this process may not write in (before any work is done).

    Parameters
    ----------
    path : path-like
        The output (a file or, with ``folder``, a folder to create).
    folder : bool
        Word the message for a folder.

    Raises
    ------
    OutputWriteError
        A file is in the way, or no permission to write in the nearest existing folder.
    """
    what = f"cannot create folder {os.fspath(path)}" if folder else f"cannot write {os.fspath(path)}"
    p = Path(os.path.abspath(resolve_output(path)))
    if p.exists():
        return
    q = p.parent
    while not q.exists() and q != q.parent:
        q = q.parent
    if not q.is_dir():
        raise OutputWriteError(f"{what}: a file is in the way of its folder ({q})")
    if not os.access(q, os.W_OK | os.X_OK):
        raise OutputWriteError(f"{what}: no permission to write in {q}")
    if hasattr(os, "geteuid") and os.geteuid() == 0:  # access() says yes to root: try (/proc refuses even root)
        try:
            fd, probe = tempfile.mkstemp(dir=q, prefix=TMP_PREFIX + f"{os.getpid()}-probe.", suffix=".tmp")
        except OSError as exc:
            raise OutputWriteError(f"{what}: {exc.strerror or exc} ({q})") from None
        os.close(fd)
        os.unlink(probe)


# ---------------------------------------------------------------------------------------- files
def resolve_output(path) -> Path:
    """The file a write to ``path`` must replace: a symlink's final target, else ``path``.

    Parameters
    ----------
    path : path-like
        The output as given.

    Returns
    -------
    Path
    """
    p = Path(path)
    return Path(os.path.realpath(p)) if p.is_symlink() else p


def new_file_mode() -> int:
    """``0o666 & ~umask``: the mode ``open()`` would give a new file.

    Returns
    -------
    int
    """
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o666 & ~mask


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def clean_stale(folder, max_age_s: float = STALE_AFTER_S) -> list[Path]:
    """Remove sightline's temporary files in ``folder`` left by dead processes more than ``max_age_s`` ago.

    Parameters
    ----------
    folder : path-like
        The folder to tidy.
    max_age_s : float
        Minimum age (seconds since the last modification).

    Returns
    -------
    list of Path
        The files removed.
    """
    removed = []
    now = time.time()
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return removed
    for e in entries:
        if not e.name.startswith(TMP_PREFIX) or not e.name.endswith(".tmp"):
            continue
        try:
            pid = int(e.name[len(TMP_PREFIX):].split("-", 1)[0])
            if _pid_alive(pid) or now - e.stat(follow_symlinks=False).st_mtime < max_age_s:
                continue
            os.unlink(e.path)
            removed.append(Path(e.path))
        except (ValueError, OSError):
            continue
    return removed


def write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through the guard (see the module docstring).

    Parameters
    ----------
    path : path-like
        The output.
    data : bytes
        Its whole content.

    Returns
    -------
    Path
        ``path`` as given.

    Raises
    ------
    OutputIsInputError
        ``path`` is an input of the running command.
    OutputWriteError
        The folder cannot be created or the file cannot be written (the message names ``path``).
    """
    given = Path(path)
    check_output(given)
    target = resolve_output(given)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise OutputWriteError(f"cannot write {given}: a file is in the way of its folder") from None
    except OSError as exc:
        raise OutputWriteError(f"cannot write {given}: cannot create its folder ({exc.strerror or exc})") from None
    clean_stale(target.parent)
    try:
        mode = os.stat(target).st_mode & 0o7777
    except OSError:
        mode = new_file_mode()
    try:
        fd, tmp = tempfile.mkstemp(prefix=f"{TMP_PREFIX}{os.getpid()}-{target.name[:80]}.", suffix=".tmp",
                                   dir=target.parent)
    except OSError as exc:
        raise OutputWriteError(f"cannot write {given}: {exc.strerror or exc}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fchmod(f.fileno(), mode)
            os.fsync(f.fileno())
        if _deferred:
            _deferred[-1].append((tmp, str(target)))
        else:
            os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise OutputWriteError(f"cannot write {given}: {exc.strerror or exc}") from None
        raise
    return given


@contextlib.contextmanager
def deferred():
    """All or nothing: the writes inside the block replace their targets only when it ends cleanly.

    On any exception (KeyboardInterrupt included) the temporary files are removed and no output
    is touched. Blocks nest (an inner block commits into the outer one).

    Yields
    ------
    None
    """
    pending: list[tuple[str, str]] = []
    _deferred.append(pending)
    ok = False
    try:
        yield
        ok = True
    finally:
        _deferred.pop()
        if ok and _deferred:
            _deferred[-1].extend(pending)
        elif ok:
            try:
                for i, (tmp, final) in enumerate(pending):
                    os.replace(tmp, final)
            except BaseException:
                for tmp, _ in pending[i:]:
                    with contextlib.suppress(OSError):
                        os.unlink(tmp)
                raise
        else:
            for tmp, _ in pending:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
