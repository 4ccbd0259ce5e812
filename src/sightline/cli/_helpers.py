"""Helpers shared by the verb modules of :mod:`sightline.cli`.

Messages (:func:`warn`, :func:`info`, ``-v/--quiet``), progress (:func:`progress`), option types
that reject NaN, infinity and out-of-range values (:class:`Number`, :class:`Integer`, :data:`SEED`,
:class:`Numbers`, :class:`Size`), option parsing (:func:`parse_list`, :func:`wxh`), the output
guard of every verb (:func:`guard_command`, over :mod:`sightline.io.outputs`), output folders
(:func:`make_output_dir`) and the files several verbs write or read (:func:`write_calibration`,
:func:`read_rig`, :func:`write_rig`). Only click and the standard library are imported here at
module level; the library is imported inside the functions.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import math
import os
import sys
import time
from pathlib import Path

import click

#: the logger of the command line (``-v`` shows its INFO messages, ``--quiet`` only errors)
log = logging.getLogger("sightline")


class _Verbosity:
    level = 0                           # -1 quiet, 0 normal, 1 verbose


class _EchoHandler(logging.Handler):
    """Log records as lines on the stderr of the moment (``click.echo``), like the warnings."""

    def emit(self, record):
        try:
            click.echo(self.format(record), err=True)
        except Exception:                           # a logging failure never stops a verb
            self.handleError(record)


def set_verbosity(level: int):
    """Set the verbosity of the messages (``sightline -v`` / ``--quiet``).

    Parameters
    ----------
    level : int
        -1: errors only (no warnings, no progress); 0: warnings and progress; 1: also :func:`info`.
    """
    _Verbosity.level = level
    if not any(isinstance(h, _EchoHandler) for h in log.handlers):
        log.addHandler(_EchoHandler())
        log.propagate = False
    log.setLevel(logging.INFO if level > 0 else logging.WARNING if level == 0 else logging.ERROR)


def info(msg: str):
    """A verbose message (shown with ``sightline -v``), through the ``logging`` module.

    Parameters
    ----------
    msg : str
        The message.
    """
    log.info(msg)


# ---------------------------------------------------------------------------------------- messages
def _err_console():
    from rich.console import Console

    return Console(stderr=True, highlight=False)


def warn(msg: str):
    """Print ``warning: MSG`` on stderr (the verb goes on).

    Parameters
    ----------
    msg : str
        The warning, e.g. ``"view_003.png: target not found; skipped"``.
    """
    if _Verbosity.level >= 0:
        click.echo(f"warning: {msg}", err=True)


def note(msg: str):
    """Print ``note: MSG`` on stderr: advice that changes nothing in the run (hidden by ``-q``).

    Parameters
    ----------
    msg : str
        The advice.
    """
    if _Verbosity.level >= 0:
        click.echo(f"note: {msg}", err=True)


def progress(total: int | None, label: str, *, running: bool = False):
    """A progress callback ``cb(done, total[, name])``: a bar on a terminal, else a line per item.

    When stderr is not a terminal (a log file, a pipe) each step prints one line
    ``LABEL DONE/TOTAL done: NAME`` (``running: NAME`` with ``running``) at most every half second
    (and the last); ``--quiet`` prints nothing. The library's own total (the callback's second
    argument) replaces ``total``.

    Parameters
    ----------
    total : int or None
        Number of steps; None: unknown until the library's first call says.
    label : str
        Text left of the bar.
    running : bool
        The callback's ``name`` is the step now running (else the one just finished).

    Returns
    -------
    cb : callable or None
        The callback to pass to the library (None with ``--quiet`` or ``total <= 1``).
    stop : callable
        Call it when the work ends (it removes the bar).
    """
    if _Verbosity.level < 0 or (total is not None and total <= 1):
        return None, (lambda: None)
    word = "running" if running else "done"
    if not sys.stderr.isatty():
        last = [0.0]

        def line(done, n, name=""):
            now = time.monotonic()
            if done >= (n or total or 0) or now - last[0] >= 0.5 or (running and done == 0):
                last[0] = now
                click.echo(f"{label} {done}/{n or total or '?'}" + (f" {word}: {name}" if name else ""), err=True)

        return line, (lambda: None)
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    prog = Progress(TextColumn(label), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    TextColumn("{task.description}"), console=_err_console(), transient=True)
    prog.start()
    task = prog.add_task("", total=total)

    def cb(done, n, name=""):                       # the library's own total wins
        prog.update(task, completed=done, total=n or total, description=f"{word}: {name}" if name else "")

    return cb, prog.stop


# ---------------------------------------------------------------------------------------- option types
def _bounds_text(lo, hi, lo_open, hi_open) -> str:
    def fmt(v):
        return str(v) if isinstance(v, int) else f"{v:g}"

    parts = []
    if lo is not None:
        parts.append(f"{'>' if lo_open else '>='} {fmt(lo)}")
    if hi is not None:
        parts.append(f"{'<' if hi_open else '<='} {fmt(hi)}")
    return " and ".join(parts)


class Number(click.ParamType):
    """A finite float option (NaN and infinity refused), optionally bounded.

    Parameters
    ----------
    min, max : float, optional
        Bounds.
    min_open, max_open : bool
        Exclude the bound itself.
    """

    name = "number"

    def __init__(self, min=None, max=None, min_open=False, max_open=False):
        self.min, self.max, self.min_open, self.max_open = min, max, min_open, max_open

    def describe(self) -> str:
        """``"a finite number > 0"`` and the like (the messages' 'expected ...')."""
        b = _bounds_text(self.min, self.max, self.min_open, self.max_open)
        return "a finite number" + (f" {b}" if b else "")

    def check(self, v: float) -> bool:
        """Whether the float ``v`` is finite and within the bounds."""
        if not math.isfinite(v):
            return False
        if self.min is not None and (v <= self.min if self.min_open else v < self.min):
            return False
        if self.max is not None and (v >= self.max if self.max_open else v > self.max):
            return False
        return True

    def convert(self, value, param, ctx):
        """The float, or click's usage error ``expected ..., got ...``."""
        if isinstance(value, bool):
            self.fail(f"expected {self.describe()}, got {value!r}", param, ctx)
        try:
            v = float(value)
        except (TypeError, ValueError):
            self.fail(f"expected {self.describe()}, got {value!r}", param, ctx)
        if not self.check(v):
            self.fail(f"expected {self.describe()}, got {value}", param, ctx)
        return v

    def get_metavar(self, param, *args, **kwargs):       # click 8.1 and 8.2 signatures
        return "FLOAT"


class Integer(click.ParamType):
    """An integer option within bounds (``--seed -1`` refused by :data:`SEED`).

    Parameters
    ----------
    min, max : int, optional
        Inclusive bounds.
    """

    name = "integer"

    def __init__(self, min=None, max=None):
        self.min, self.max = min, max

    def describe(self) -> str:
        """``"an integer >= 0 and <= 4294967295"`` and the like."""
        b = _bounds_text(self.min, self.max, False, False)
        return "an integer" + (f" {b}" if b else "")

    def convert(self, value, param, ctx):
        """The int, or click's usage error ``expected ..., got ...``."""
        if isinstance(value, int) and not isinstance(value, bool):
            v = value
        else:
            try:
                v = int(str(value).strip())
            except ValueError:
                self.fail(f"expected {self.describe()}, got {value!r}", param, ctx)
        if (self.min is not None and v < self.min) or (self.max is not None and v > self.max):
            self.fail(f"expected {self.describe()}, got {v}", param, ctx)
        return v

    def get_metavar(self, param, *args, **kwargs):
        return "INTEGER"


#: random seeds: numpy's range, 0 .. 2**32 - 1
SEED = Integer(0, 2 ** 32 - 1)


class Numbers(click.ParamType):
    """``A,B[,...]``: a fixed count of finite numbers, each a :class:`Number`.

    Parameters
    ----------
    count : int or tuple of int
        How many numbers (or the allowed counts).
    item : Number, optional
        Bounds of each number.
    what : str
        The metavar and the message's name, e.g. ``"U0,V0"``.
    """

    name = "numbers"

    def __init__(self, count, item: Number | None = None, what: str = "A,B"):
        self.counts = (count,) if isinstance(count, int) else tuple(count)
        self.item = item or Number()
        self.what = what

    def convert(self, value, param, ctx):
        """A tuple of floats, or click's usage error."""
        if isinstance(value, tuple):
            return value
        n = " or ".join(str(c) for c in self.counts)
        expect = f"{n} comma-separated numbers {self.what}, each {self.item.describe()}"
        try:
            vals = tuple(float(x) for x in str(value).split(","))
        except ValueError:
            self.fail(f"expected {expect}, got {value!r}", param, ctx)
        if len(vals) not in self.counts or not all(self.item.check(v) for v in vals):
            self.fail(f"expected {expect}, got {value!r}", param, ctx)
        return vals

    def get_metavar(self, param, *args, **kwargs):
        return self.what


class Size(click.ParamType):
    """``WIDTHxHEIGHT`` in pixels, each side in ``[min, max]``.

    Parameters
    ----------
    min, max : int
        Bounds of each side.
    """

    name = "size"

    def __init__(self, min=8, max=16384):
        self.min, self.max = min, max

    def convert(self, value, param, ctx):
        """``(width, height)``, or click's usage error."""
        if isinstance(value, tuple):
            return value
        expect = f"WIDTHxHEIGHT, e.g. 1280x800, each side an integer from {self.min} to {self.max}"
        try:
            w, h = (int(v) for v in str(value).lower().split("x"))
        except ValueError:
            self.fail(f"expected {expect}, got {value!r}", param, ctx)
        if not (self.min <= w <= self.max and self.min <= h <= self.max):
            self.fail(f"expected {expect}, got {value!r}", param, ctx)
        return w, h

    def get_metavar(self, param, *args, **kwargs):
        return "WxH"


class RegistryHelpOption(click.Option):
    """An option whose help ends with the registered camera models, read from the registry at help time.

    ``sightline --help`` and the verbs stay free of numpy: the registry is imported only when the
    help is shown. ``help`` may hold ``{models}``, replaced by the comma-separated names.
    """

    def get_help_record(self, ctx):
        """The help line with ``{models}`` filled in from :data:`sightline.models.MODELS`."""
        from sightline.models import MODELS

        saved = self.help
        try:
            self.help = (saved or "").replace("{models}", ", ".join(MODELS))
            return super().get_help_record(ctx)
        finally:
            self.help = saved


# ---------------------------------------------------------------------------------------- the output guard
#: names of the click parameters that are outputs (files or folders); every other path is an input
OUTPUT_PARAMS = frozenset({"output", "out_dir", "report_dir", "json_out", "plot_path", "out_png"})


def _label(param) -> str:
    opts = [o for o in param.opts if o.startswith("--")] or list(param.opts)
    return max(opts, key=len) if param.param_type_name == "option" else param.human_readable_name


def _input_paths(value, limit=20000):
    """Existing paths named by a parameter value (comma-separated lists split; folders: their files)."""
    items = value if isinstance(value, (tuple, list)) else (value,)
    out = []
    for it in items:
        if not isinstance(it, str) or not it:
            continue
        for p in {it, *(s.strip() for s in it.split(",") if s.strip())}:
            if os.path.isfile(p):
                out.append(p)
            elif os.path.isdir(p):
                out.append(p)
                for root, dirs, files in os.walk(p):
                    out.extend(os.path.join(root, f) for f in files)
                    if root.count(os.sep) - p.count(os.sep) >= 2 or len(out) > limit:
                        dirs[:] = []
    return out


#: the environment variables through which a user sets BLAS threads (then left to them)
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def load_with_one_blas_thread(module: str = "numpy") -> bool:
    """Import ``module`` (numpy, or cv2, whose wheel bundles its own OpenBLAS) with OpenBLAS started on
    one thread, if nothing has loaded it yet.

    :func:`guard_command` calls it for numpy before a verb marked ``callback.one_blas_thread = True``
    (``calibrate``, ``detect``) loads anything; ``detect`` loads cv2 so too.

    A calibration's linear algebra is many small products, which the engine already runs on one
    BLAS thread (:func:`sightline.calibrate.engine.blas_threads`); the threads OpenBLAS otherwise
    starts at import only spin: ~10 % of a whole ``sightline calibrate`` process's CPU at 640 views
    (docs/benchmarks.md, §9). The detection does not use them either, and a process with them gets
    spawned ``--jobs`` workers instead of forked ones (:func:`sightline.detect.each.start_method`).
    The variable is set for the import only, so that processes this one starts (detection jobs,
    Dask workers) get their own default. Nothing is done when the module is already loaded or the
    user set a thread count.

    Parameters
    ----------
    module : str, default "numpy"
        The module to import.

    Returns
    -------
    bool
        Whether the module was loaded here with one thread.
    """
    import importlib

    if module in sys.modules or any(v in os.environ for v in BLAS_THREAD_VARIABLES):
        return False
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    try:
        importlib.import_module(module)         # OpenBLAS reads the variable when the module loads it
    finally:
        del os.environ["OPENBLAS_NUM_THREADS"]
    return True


def load_numpy_with_one_blas_thread() -> bool:
    """:func:`load_with_one_blas_thread` for numpy.

    Returns
    -------
    bool
        Whether numpy was loaded here with one thread.
    """
    return load_with_one_blas_thread("numpy")


_FROZEN_AT_EXIT = False


def freeze_objects_at_exit() -> None:
    """Have this interpreter's exit skip the cycle collector's passes over the objects alive then.

    At exit CPython clears the modules and runs the cycle collector over every object it still
    tracks (after numpy, sightline and click: hundreds of thousands of functions, classes and dicts);
    ``gc.freeze()`` in an exit handler first moves them to the permanent generation, which those
    passes skip: 30–45 ms CPU of a 0.35 s ``sightline calibrate`` of 640 views (docs/benchmarks.md,
    §9). Objects are still freed by their reference counts, exit handlers still run; what is left
    is objects in reference cycles at exit, which the system reclaims with the process (CPython
    does not promise their finalizers at exit either). Registered once per process; the verbs
    that load the library call it (``calibrate``, ``detect``).
    """
    global _FROZEN_AT_EXIT
    if not _FROZEN_AT_EXIT:
        import atexit
        import gc

        atexit.register(gc.freeze)
        _FROZEN_AT_EXIT = True


#: glibc ``mallopt`` parameters and the values :func:`keep_freed_image_memory` sets
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES = 32 << 20
TRIM_THRESHOLD_BYTES = 64 << 20


def keep_freed_image_memory() -> bool:
    """Have glibc's allocator keep the memory of freed arrays up to 32 MiB for the next image.

    By default glibc maps every block above its mmap threshold (128 KiB, raised as such blocks are
    freed) on its own and unmaps it when freed, and gives the top of its heap back above a trim
    threshold of twice that: the arrays of one image's detection (the decoded image, its float
    copies, the corner fits' windows) are then mapped, zero-filled page by page and unmapped again
    for every image. In a ``sightline detect`` of the 40 small images that was 19 500–79 000 page
    faults and a median 0.12 s of system CPU beside ≈ 1 s of user CPU (docs/benchmarks.md, §7);
    with the thresholds set here (blocks up to 32 MiB from the heap, its top kept up to 64 MiB) the
    later images reuse the pages of the first: 9 500 faults for the whole process, 0.05 s of system
    CPU. The cost is that up to 64 MiB of freed memory stays with the process until it exits. Forked workers inherit the
    setting. Nothing is done where the C library is not glibc or where the user set its
    ``MALLOC_*`` variables or ``GLIBC_TUNABLES``; the verbs that read many images call it
    (``detect``, ``calibrate`` from images).

    Returns
    -------
    bool
        Whether the thresholds were set.
    """
    if any(v.startswith("MALLOC_") or v == "GLIBC_TUNABLES" for v in os.environ):
        return False
    try:
        if not os.confstr("CS_GNU_LIBC_VERSION"):   # ValueError / OSError where the C library is not glibc
            return False
        import ctypes

        libc = ctypes.CDLL(None)
        return bool(libc.mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and \
            bool(libc.mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
    except (ValueError, OSError, AttributeError):
        return False


def guard_command(command: click.Command) -> click.Command:
    """Wrap a verb in the output guard (applied to every verb by :mod:`sightline.cli`).

    Before the verb runs: an output parameter (:data:`OUTPUT_PARAMS`) that resolves to one of its
    input paths, or two output parameters naming the same file, are refused
    (``--output: output X is also an input``), and so is one that cannot be created (a file in the
    way, no permission: :func:`sightline.io.outputs.check_writable`). While it runs, every path argument that exists is
    protected: any file write that would replace it (a file in an output folder, a report) is
    refused by :mod:`sightline.io.outputs`.

    Parameters
    ----------
    command : click.Command
        A verb (a group's commands are wrapped in turn).

    Returns
    -------
    click.Command
        ``command``, its callback wrapped.
    """
    if isinstance(command, click.Group):
        for sub in command.commands.values():
            guard_command(sub)
        return command
    callback = command.callback
    if callback is None or getattr(callback, "_guarded", False):
        return command

    @functools.wraps(callback)
    def guarded(*args, **kwargs):
        if getattr(callback, "one_blas_thread", False):       # before sightline.io loads numpy
            load_numpy_with_one_blas_thread()
        from sightline.errors import OutputIsInputError
        from sightline.io.outputs import check_output, check_writable, protect_inputs

        params = {p.name: p for p in command.params}
        outputs, inputs = [], []
        for name, value in kwargs.items():
            p = params.get(name)
            if p is None or value is None or isinstance(value, bool):
                continue
            if name in OUTPUT_PARAMS:
                if isinstance(value, str) and value != "-":
                    outputs.append((_label(p), value))
            else:
                inputs.extend(_input_paths(value))
        seen = {}
        for label, value in outputs:
            real = os.path.realpath(value)
            if real in seen:
                raise OutputIsInputError(f"{label}: output {value} is also the output of {seen[real]}; "
                                         "give each output its own path")
            seen[real] = label
        with protect_inputs(inputs):
            for label, value in outputs:
                check_output(value, label)
            for name, value in kwargs.items():       # an output that cannot be created fails before any work
                if name in OUTPUT_PARAMS and isinstance(value, str) and value not in ("", "-"):
                    check_writable(value, folder=name in ("out_dir", "report_dir"))
            info(f"{command.name}: {len(inputs)} input path(s) protected; output(s): "
                 + (", ".join(f"{label} {value}" for label, value in outputs) or "none"))
            return callback(*args, **kwargs)

    guarded._guarded = True
    command.callback = guarded
    return command


# ---------------------------------------------------------------------------------------- options, folders
def make_output_dir(path) -> Path:
    """Create an output folder now, so that an unwritable place fails before any work.

    Parameters
    ----------
    path : path-like
        The folder (parents are created).

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    OutputWriteError
        The folder cannot be created.
    """
    from sightline.errors import OutputWriteError

    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputWriteError(f"cannot create folder {p}: {exc.strerror or exc}") from None
    return p


@contextlib.contextmanager
def output_dir(path):
    """An output folder written all or nothing: created now (so an unwritable place fails before any
    work), its files replaced only when the block ends cleanly (:func:`sightline.io.outputs.deferred`),
    and removed again on an error if this call created it and it is still empty.

    Parameters
    ----------
    path : path-like
        The folder.

    Yields
    ------
    Path
        The folder.
    """
    from sightline.io.outputs import deferred

    created = not os.path.exists(path)
    out = make_output_dir(path)
    try:
        with deferred():
            yield out
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()                         # only if empty
        raise


def parse_list(text: str | None) -> list[str]:
    """The items of a comma-separated option value, stripped, empty items dropped.

    Parameters
    ----------
    text : str or None
        e.g. ``"k3, p1,p2"``.

    Returns
    -------
    list of str
        e.g. ``["k3", "p1", "p2"]``; ``[]`` for None or an empty string.
    """
    return [s.strip() for s in text.split(",") if s.strip()] if text else []


def wxh(text):
    """``(width, height)`` from ``WIDTHxHEIGHT`` (``"1280x800"``).

    Parameters
    ----------
    text : str
        The option value.

    Returns
    -------
    tuple of int
        ``(width, height)``.

    Raises
    ------
    SightlineError
        ``text`` is not two integers joined by ``x``.
    """
    from sightline.errors import SightlineError

    if isinstance(text, tuple):                     # already parsed by the option type (Size)
        return text
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise SightlineError(f"expected WIDTHxHEIGHT, e.g. 1280x800; got {text!r}") from None
    return w, h


# ---------------------------------------------------------------------------------------- files
def write_calibration(path, cal, target):
    """Write a camera calibration result as a ``sightline.camera/1`` file (``calibrate``, ``demo``).

    Parameters
    ----------
    path : path-like
        The camera JSON to write.
    cal : CalibrationResult
        The result of :func:`sightline.calibrate.calibrate_camera`.
    target : target
        The target the views saw (recorded in the file).
    """
    from sightline.calibrate.uncertainty import pose_covariance_block
    from sightline.io.results import write_calibration as _write

    return _write(path, cal, target, pose_covariance=pose_covariance_block(cal, target))


def read_rig(path):
    """Names, cameras and the optional projector of a ``sightline.rig/1`` file.

    The cameras come through :func:`sightline.io.rig_file.read_rig`, the optional calibrated
    projector through :func:`sightline.io.rig_file.read_projector`.

    Parameters
    ----------
    path : path-like
        The rig file.

    Returns
    -------
    names : list of str
        The camera names.
    cameras : list of PosedCamera
        Every camera with its ``cam_from_world`` pose.
    projector : PosedCamera or None
        The projector (pose ``proj_from_world``), if the file has one.

    Raises
    ------
    FileFormatError
        The file or its projector entry is malformed.
    """
    from sightline.io.rig_file import read_projector, read_rig as _read

    cams = _read(path)
    return [c.name for c in cams], cams, read_projector(path)


def write_rig(path, names, cameras, projector=None, extra=None):
    """Write posed cameras (renamed to ``names``) and a projector with :func:`sightline.io.rig_file.write_rig`.

    Parameters
    ----------
    path : path-like
        The rig file to write.
    names : list of str
        Camera names.
    cameras : list of PosedCamera
        The cameras, ``cam_from_world``.
    projector : PosedCamera, optional
        The projector (``proj_from_world``).
    extra : dict, optional
        More top-level entries of the file.

    Returns
    -------
    Path
        The file written.
    """
    from sightline.io.rig_file import write_rig as _write
    from sightline.models import PosedCamera

    cams = [PosedCamera(c.model, c.cam_from_world, n) for n, c in zip(names, cameras)]
    return _write(path, cams, extra=extra, projector=projector)
