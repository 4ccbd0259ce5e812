"""Batches for the verbs: many independent items, run here one after another or as Dask tasks.

A verb with several inputs (``scan`` over capture folders, ``calibrate`` over observation files,
``detect`` over images) hands :func:`run_items` a top-level function and one argument tuple per
item. Without ``--workers`` / ``--scheduler`` the items run in this process, in order (the
default, and what a single input always does). ``--workers N`` starts a local
``dask.distributed`` cluster of N single-threaded worker processes on the loopback interface for
the command's duration; ``--scheduler ADDRESS`` submits to a running scheduler (docs/dask.md says
how to start one and what its workers need). Each item runs as one task; the results come back
in the items' order, so a batch's outputs equal the serial run's.

An item that fails with a :class:`~sightline.errors.SightlineError` (bad input) is reported by
name and the others complete; the verb then says how many failed (exit code 2). Progress is a bar
on stderr when stderr is a terminal. Dask is an optional dependency (``pip install
'sightline[dask]'``); it is imported only when a batch asks for it.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import click

from sightline.cli._helpers import progress, warn

#: options shared by the verbs that run batches
workers_option = click.option(
    "--workers", type=click.IntRange(1, 1024), default=None,
    help="Run the items as Dask tasks on a local cluster of N worker processes (needs sightline[dask]).")
scheduler_option = click.option(
    "--scheduler", "scheduler", default=None, metavar="ADDRESS",
    help="Run the items as Dask tasks on a running scheduler, e.g. tcp://10.0.0.5:8786 (see docs/dask.md).")


@dataclass(frozen=True)
class Outcome:
    """One item's result: ``value`` where it succeeded, else ``error`` (the one-line message).

    Parameters
    ----------
    name : str
        The item's name (for messages).
    value : object
        The function's return value (None when it failed).
    error : str or None
        ``str(exc)`` of the :class:`~sightline.errors.SightlineError` it raised, or None.
    """

    name: str
    value: object = None
    error: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None


def _call(fn, args):
    """Run one item; a SightlineError becomes its message (so that nothing but plain data crosses processes)."""
    from sightline.errors import SightlineError

    try:
        return fn(*args), None
    except SightlineError as exc:
        return None, str(exc)


@contextlib.contextmanager
def dask_client(workers: int | None = None, scheduler: str | None = None):
    """A ``dask.distributed.Client``: a fresh local cluster of ``workers`` processes, or ``scheduler``'s.

    Parameters
    ----------
    workers : int, optional
        Start a ``LocalCluster`` of this many single-threaded worker processes, on 127.0.0.1, no
        dashboard; it is closed when the block ends.
    scheduler : str, optional
        Address of a running scheduler (``tcp://host:8786``).

    Yields
    ------
    distributed.Client
    """
    from sightline.errors import SightlineError

    if (workers is None) == (scheduler is None):
        raise SightlineError("give one of --workers N and --scheduler ADDRESS")
    try:
        from dask.distributed import Client, LocalCluster
    except ImportError:
        raise SightlineError("--workers and --scheduler need Dask: pip install 'sightline[dask]'") from None
    if scheduler is not None:
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise SightlineError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None, silence_logs=40) as cluster, Client(cluster) as client:
        yield client


def run_items(fn, items, names, *, workers: int | None = None, scheduler: str | None = None,
              label: str = "items", client=None) -> list[Outcome]:
    """Run ``fn(*args)`` for every ``args`` in ``items``; the outcomes in the items' order.

    Parameters
    ----------
    fn : callable
        A module-level function (Dask pickles it by name: workers must have the same sightline).
    items : sequence of tuple
        One argument tuple per item (picklable).
    names : sequence of str
        One name per item, for progress and messages.
    workers, scheduler : optional
        Where to run (see :func:`dask_client`); neither: here, in order.
    label : str
        Text left of the progress bar.
    client : distributed.Client, optional
        An open client to use instead of ``workers`` / ``scheduler``.

    Returns
    -------
    list of Outcome
        Failed items carry their error; they are not reported here (see :func:`report_failures`).
    """
    items = list(items)
    names = [str(n) for n in names]
    cb, stop = progress(len(items), label)
    out: list[Outcome | None] = [None] * len(items)
    try:
        if client is None and workers is None and scheduler is None:
            for i, (args, name) in enumerate(zip(items, names)):
                value, err = _call(fn, args)
                out[i] = Outcome(name, value, err)
                if cb:
                    cb(i + 1, len(items), name)
            return out
        with (contextlib.nullcontext(client) if client is not None else dask_client(workers, scheduler)) as c:
            from dask.distributed import as_completed

            import uuid

            run = uuid.uuid4().hex      # keys unique to this command: two commands on one scheduler never share a task
            futures = [c.submit(_call, fn, args, key=f"sightline-{label}-{run}-{i}", pure=False)
                       for i, args in enumerate(items)]
            index = {f.key: i for i, f in enumerate(futures)}
            for done, fut in enumerate(as_completed(futures), 1):
                i = index[fut.key]
                try:
                    value, err = fut.result()
                except Exception as exc:       # the task itself died (worker lost, unpicklable result, a bug)
                    value, err = None, f"task failed: {type(exc).__name__}: {exc}"
                out[i] = Outcome(names[i], value, err)
                if cb:
                    cb(done, len(items), names[i])
            return out
    finally:
        stop()


def report_failures(outcomes, what: str = "items") -> None:
    """Warn about each failed item; then raise a SightlineError saying how many failed (if any).

    Parameters
    ----------
    outcomes : list of Outcome
        From :func:`run_items`.
    what : str
        What the items are, for the final message.
    """
    from sightline.errors import SightlineError

    bad = [o for o in outcomes if not o.ok]
    for o in bad:
        warn(f"{o.name}: {o.error}")
    if bad:
        raise SightlineError(f"{len(bad)} of {len(outcomes)} {what} failed (the others were written)")
