"""``sightline <verb>``: the command line (CLI.md is the contract).

Thin: parses arguments, calls the library, prints and writes. Bad input raises a
:class:`sightline.errors.SightlineError`, which :func:`main` turns into one ``error: …`` line on
stderr and exit code 2; an internal error is one line and exit code 1; ``--debug`` shows the
traceback instead; Ctrl-C is ``error: interrupted`` and exit code 130, also while the CLI loads.

The package:

- ``sightline.cli`` (this module): the click group :data:`cli`, :func:`main` and the error contract;
- :mod:`sightline.cli._helpers`: what the verbs share (``warn``, ``progress``, ``parse_list``,
  ``wxh``, ``make_output_dir``, ``write_calibration``, ``read_rig``, ``write_rig``);
- one module per verb group, each listing its click commands in ``COMMANDS``:
  :mod:`~sightline.cli.demo` (``demo``), :mod:`~sightline.cli.synth` (``synth checkerboard``,
  ``synth fringe``), :mod:`~sightline.cli.calibration` (``detect``, ``calibrate``, ``export``),
  :mod:`~sightline.cli.reproduce` (``reproduce``), :mod:`~sightline.cli.echigo`
  (``calibrate-lines``, ``tsai``), :mod:`~sightline.cli.fringe` (``patterns``, ``scan``,
  ``refine-rig``, ``calibrate-projector``), :mod:`~sightline.cli.scheimpflug` (``calibrate-rig``,
  ``convert-model``, the ``calibrate --model scheimpflug`` route), :mod:`~sightline.cli.tomasi_zhang`
  (``center``, ``misalignment-curves``), :mod:`~sightline.cli.laser` (``calibrate-laser``,
  ``measure-laser``), :mod:`~sightline.cli.quality` (``uncertainty``, ``diff``, ``next-view``),
  :mod:`~sightline.cli.stereo` (``calibrate-stereo``, ``decode``, ``calibrate-procam``),
  :mod:`~sightline.cli.lens` (``undistort``, ``rectify``),
  :mod:`~sightline.cli.response` (``calibrate-response``).

Every verb is registered through :func:`sightline.cli._helpers.guard_command` (the output guard:
an output parameter named in :data:`sightline.cli._helpers.OUTPUT_PARAMS` -- ``output``,
``out_dir``, ``report_dir``, ``json_out``, ``plot_path``, ``out_png`` -- that resolves to an input
is refused, and no write may replace an input while the verb runs) and gets its one-line summary
from :data:`SUMMARIES`. Numeric options use the types of :mod:`sightline.cli._helpers`
(:class:`~sightline.cli._helpers.Number`, ``Integer``, ``SEED``, ``Numbers``, ``Size``), whose
refusals print ``error: --option: expected ..., got ...``. ``-v`` / ``-q`` on the group set the
verbosity of warnings, progress and the ``logging`` messages.

A new verb: a click command in the module of its group (or a new module added to
:data:`VERB_MODULES`), listed in that module's ``COMMANDS``; name its output parameters from
``OUTPUT_PARAMS`` (or add the name there) and give it a line in :data:`SUMMARIES`. Verb modules import only click, the
standard library and :mod:`sightline.cli._helpers` at module level, and the library inside the
command functions, so ``sightline --help`` and ``--version`` load neither numpy nor scipy
(tests/test_architecture.py checks it; the start-up time is in docs/benchmarks.md).
"""

from __future__ import annotations

import sys

EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130


def _interrupted() -> int:
    sys.stderr.write("error: interrupted\n")
    return EXIT_INTERRUPTED


try:                                    # Ctrl-C while the CLI loads: the same one line and exit code
    import click

    from sightline import __version__
    from sightline.cli._helpers import guard_command
    from sightline.cli import (calibration, demo, echigo, fringe, laser, lens, quality, reproduce, response,
                               scheimpflug, stereo, synth, tomasi_zhang)
except KeyboardInterrupt:
    raise SystemExit(_interrupted()) from None

#: the verb modules whose ``COMMANDS`` make up the ``sightline`` group
VERB_MODULES = (demo, synth, calibration, reproduce, echigo, fringe, scheimpflug, tomasi_zhang, laser, quality, stereo,
                lens, response)


#: the one-line summaries ``sightline --help`` lists (complete sentences that fit its column; a verb
#: not listed here shows the first sentence of its docstring, which should then be short)
SUMMARIES = {
    "demo": "Calibrate a rendered chessboard set; compare.",
    "synth": "Render synthetic images with exact ground truth.",
    "synth checkerboard": "Render chessboard views and their truth.",
    "synth fringe": "Render a four-camera fringe capture.",
    "detect": "Find the target in images; write observations.",
    "calibrate": "Calibrate a camera from images or observations.",
    "export": "Export a camera JSON for other tools.",
    "reproduce": "Re-run a paper's experiment beside its table.",
    "calibrate-lines": "Echigo 1990: pose and f from a line grid.",
    "tsai": "Tsai 1987 from Willson's point file.",
    "patterns": "Write the projector fringe images.",
    "scan": "Triangulate a fringe capture into a PLY cloud.",
    "refine-rig": "Refine the rig's extrinsics over scans.",
    "calibrate-projector": "Calibrate the projector from scanned points.",
    "calibrate-rig": "Put calibrated cameras in one world frame.",
    "convert-model": "Fit one camera model to another.",
    "center": "Tomasi-Zhang: eccentricity from the stage axis.",
    "misalignment-curves": "Tomasi & Zhang's figure 2 curves.",
    "calibrate-laser": "Calibrate a camera + line-laser sensor.",
    "measure-laser": "3D points of laser stripes, as a PLY cloud.",
    "uncertainty": "Projection uncertainty over the image.",
    "diff": "Difference of two calibrations of one camera.",
    "next-view": "Board placements that lower the uncertainty most.",
    "calibrate-stereo": "Calibrate N >= 2 devices jointly from one board.",
    "decode": "Decode a structured-light capture per pixel.",
    "calibrate-procam": "Calibrate a camera and a projector (Gray code).",
    "undistort": "Undistort images through a camera model.",
    "rectify": "Rectify a stereo pair of images.",
    "calibrate-response": "Fit the projector-camera intensity response.",
}


def _summarize(command, path=""):
    name = f"{path}{command.name}"
    if command.short_help is None and name in SUMMARIES:
        command.short_help = SUMMARIES[name]
    for sub in getattr(command, "commands", {}).values():
        _summarize(sub, f"{name} ")
    return command


class _State:
    debug = False


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="sightline")
@click.option("--debug", is_flag=True, help="Show tracebacks instead of one-line errors.")
@click.option("-v", "--verbose", is_flag=True, help="Also print verbose messages (the logging module's INFO).")
@click.option("-q", "--quiet", is_flag=True, help="Print errors only: no warnings, no progress.")
def cli(debug, verbose=False, quiet=False):
    """Geometric calibration of cameras, projectors and line-laser sensors, and 3D measurement."""
    from sightline.cli._helpers import set_verbosity

    _State.debug = debug
    set_verbosity(-1 if quiet else 1 if verbose else 0)


for _module in VERB_MODULES:
    for _command in _module.COMMANDS:
        cli.add_command(_summarize(guard_command(_command)))  # the output guard (sightline.cli._helpers)
del _module, _command


def _label(param) -> str:
    from sightline.cli._helpers import _label as label

    return label(param)


def _one_line(text: str) -> str:
    """``text`` on one line: line breaks (from a file's names or values quoted in a message) written ``\\n``.

    Every character :meth:`str.splitlines` breaks at counts (``\\v``, ``\\f``, ``\\x1c``–``\\x1e``,
    ``\\x85``, ``\\u2028``, ``\\u2029`` besides ``\\r`` and ``\\n``): those others are written as
    their ``\\x``/``\\u`` escapes.
    """
    s = str(text).replace("\r\n", "\\n").replace("\n", "\\n").replace("\r", "\\n")
    return s.translate(_OTHER_BREAKS)


#: the line boundaries of str.splitlines other than CR and LF -> their escapes
_OTHER_BREAKS = {c: ascii(chr(c))[1:-1] for c in (0x0B, 0x0C, 0x1C, 0x1D, 0x1E, 0x85, 0x2028, 0x2029)}


def main(argv=None) -> int:
    """Entry point of the ``sightline`` console script.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit code: 0 success, 2 bad input, 1 internal error, 130 interrupted.
    """
    from sightline.errors import SightlineError

    import warnings

    try:
        with warnings.catch_warnings():
            if "--debug" not in (sys.argv[1:] if argv is None else [str(a) for a in argv]):
                # numpy's overflow/invalid-value and scipy's singular-matrix warnings on extreme input are
                # not the user's message (sightline's own warnings are 'warning: ...' lines, not the
                # warnings module): the one-line error, or the result's own checks, say what went wrong
                warnings.simplefilter("ignore")
            cli.main(args=argv, prog_name="sightline", standalone_mode=False)
        return 0
    except click.exceptions.Exit as e:
        return e.exit_code
    except click.exceptions.Abort as e:
        if isinstance(e.__cause__, KeyboardInterrupt):  # click turns Ctrl-C into Abort
            return _interrupted()
        click.echo("error: aborted", err=True)
        return EXIT_BAD_INPUT
    except click.BadParameter as e:             # an option's value: "--opt: expected ..., got ..."
        where = f"{_label(e.param)}: " if e.param is not None else ""
        click.echo("error: " + _one_line(f"{where}{e.message}"), err=True)
        return EXIT_BAD_INPUT
    except click.UsageError as e:
        hint = f" (see '{e.ctx.command_path} --help')" if e.ctx else ""
        click.echo("error: " + _one_line(f"{e.format_message()}{hint}"), err=True)
        return EXIT_BAD_INPUT
    except click.ClickException as e:
        click.echo("error: " + _one_line(f"{e.format_message()}"), err=True)
        return EXIT_BAD_INPUT
    except SightlineError as e:
        if _State.debug:
            raise
        click.echo("error: " + _one_line(f"{e}"), err=True)
        return EXIT_BAD_INPUT
    except OSError as e:  # a file or folder that cannot be read or written (e.g. -o /proc/x.json): bad input
        if _State.debug:
            raise
        where = f"{e.filename}: " if e.filename else ""
        click.echo("error: " + _one_line(f"{where}{e.strerror or e}"), err=True)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return _interrupted()
    except Exception as e:  # an internal error: still one line unless --debug
        if _State.debug:
            raise
        if type(e).__name__ == "LinAlgError" and type(e).__module__.startswith("numpy"):
            # a linear-algebra routine failed on the numbers given (e.g. 1e308 coordinates): the input's fault
            click.echo("error: " + _one_line(f"the input's numbers make the solve fail ({e}); check them for "
                                             "extreme or degenerate values"), err=True)
            return EXIT_BAD_INPUT
        click.echo("error: " + _one_line(f"internal error: {type(e).__name__}: {e} (rerun with --debug for a traceback; "
                   "please report it)"), err=True)
        return EXIT_INTERNAL
