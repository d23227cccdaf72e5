"""``dualdob fleet run`` on Dask: submit the units, write their results as they arrive, resume.

Cluster. By default a :class:`distributed.LocalCluster` of ``workers`` processes (one thread
each: the per-unit work is numpy/numba code that holds the GIL part of the time, and BLAS is
pinned to one thread per worker) is started and stopped by the run; ``scheduler`` connects
to an existing cluster instead (``Client(address, timeout=connect_timeout_s)``).

Flow. At most ``2 x workers + 2`` units are in flight: the client reads a unit's sweep file
only when it submits it, so the memory of the client and the scheduler stays flat however
large the lot. Each finished unit's files are written at once, atomically, into
``<out>/<unit>/``, and ``unit.json`` last: it records the input hash and the SHA-256 of every
output, so a killed run loses at most the units in flight.

Resume. A unit is skipped when ``<out>/<unit>/unit.json`` says ``passed`` for the same input
hash (:func:`dualdob.fleet.inputs.unit_hash`: sweep bytes, platform bytes, options, dualdob
version) and every output it lists is there with the recorded SHA-256. Failed units are
run again.

Dask is imported here only, inside the functions, so no other command pays for it.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import hashlib
import json
import logging
import math
import os
import resource
import time
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from dualdob.atomic import write_json_atomic, write_text_atomic
from dualdob.errors import DualdobInputError

from .inputs import UnitInput, unit_hash
from .record import UnitOptions, UnitRecord
from .unit import UnitOutcome, UnitTask, run_unit

_log = logging.getLogger(__name__)

__all__ = ["FleetRun", "run_fleet", "unit_is_complete", "read_unit_record", "connect", "probe_handshake",
           "UNIT_RECORD"]

UNIT_RECORD = "unit.json"


@dataclass
class FleetRun:
    """What a run did.

    Attributes
    ----------
    records : dict of str to UnitRecord
        Every unit's record (``unit.json``), finished now or earlier.
    skipped, ran : list of str
        Units found complete / run now.
    wall_s : float
    workers : int
    peak_rss_mb : dict of str to float
        Peak resident memory of each worker process [MB].
    startup_s : float
        Time to start (or reach) the cluster [s].
    client_s : float
        Time the client spent reading sweeps and writing results [s].
    """

    records: dict[str, UnitRecord] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    ran: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    workers: int = 0
    peak_rss_mb: dict[str, float] = field(default_factory=dict)
    startup_s: float = 0.0
    client_s: float = 0.0

    @property
    def failed(self) -> list[str]:
        return [n for n, r in self.records.items() if not r.passed]


def _sha(text: str | bytes) -> str:
    return hashlib.sha256(text.encode("utf-8") if isinstance(text, str) else text).hexdigest()


def read_unit_record(folder: Path) -> UnitRecord | None:
    """``unit.json`` of a unit folder, or ``None`` when missing or unreadable (not JSON, or not a unit record)."""
    try:
        return UnitRecord.from_json(json.loads((folder / UNIT_RECORD).read_text(encoding="utf-8")),
                                    str(folder / UNIT_RECORD))
    except (OSError, ValueError, TypeError, DualdobInputError):
        return None


def unit_is_complete(folder: Path, input_hash: str) -> UnitRecord | None:
    """The unit's record when it passed for ``input_hash`` and its outputs are intact, else ``None``."""
    rec = read_unit_record(folder)
    if rec is None or not rec.passed or rec.input_hash != input_hash:
        return None
    outputs = rec.outputs
    if not isinstance(outputs, dict) or not outputs:
        return None
    for name, digest in outputs.items():
        try:
            if _sha((folder / name).read_bytes()) != digest:
                return None
        except OSError:
            return None
    return rec


def write_outcome(out_dir: Path, outcome: UnitOutcome) -> UnitRecord:
    """Write a unit's files, then its ``unit.json`` (all atomic); return the record."""

    folder = out_dir / outcome.name
    folder.mkdir(parents=True, exist_ok=True)
    # a run killed while it wrote this unit left the atomic writer's temporary (".<name>.*")
    for name in (*outcome.files, UNIT_RECORD):
        for stale in folder.glob(f".{name}.*"):
            stale.unlink(missing_ok=True)
    digests = {}
    for name, text in outcome.files.items():
        write_text_atomic(folder / name, text)
        digests[name] = _sha(text)
    rec = replace(outcome.record, outputs=digests)
    write_json_atomic(folder / UNIT_RECORD, _clean(rec.to_json()))
    return rec


def _clean(x: Any) -> Any:

    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):
        return _clean(x.item())
    return x


@contextlib.contextmanager
def connect(workers: int, scheduler: str | None, connect_timeout_s: float) -> Iterator[Any]:
    """A ``distributed.Client``: to ``scheduler`` if given, else to a LocalCluster of ``workers`` processes.

    Raises
    ------
    DualdobInputError
        The scheduler cannot be reached within ``connect_timeout_s``, or the address is malformed.
    """
    import dask
    from distributed import Client, LocalCluster

    if logging.getLogger().getEffectiveLevel() > logging.INFO:
        # distributed sets its loggers to INFO on import; the run prints its own progress and summary
        for name in ("distributed", "distributed.scheduler", "distributed.nanny", "distributed.core",
                     "distributed.worker", "distributed.http.proxy"):
            logging.getLogger(name).setLevel(logging.ERROR)

    # Worker processes inherit these; the lot's per-unit work is single-threaded by design.
    with dask.config.set({"distributed.comm.timeouts.connect": f"{connect_timeout_s}s",
                          "distributed.admin.tick.limit": "60s"}):
        if scheduler:
            _check_address(scheduler)
            probe_handshake(scheduler, connect_timeout_s)
            try:
                client = Client(scheduler, timeout=f"{connect_timeout_s}s", set_as_default=False)
            except (OSError, TimeoutError) as exc:
                raise DualdobInputError.on(None, f"{{scheduler}} {scheduler}: no Dask scheduler answered within "
                                           f"{connect_timeout_s:g} s ({type(exc).__name__}); check the address "
                                           "(tcp://HOST:PORT) or start one with `dask scheduler`") from None
            except ValueError as exc:
                raise DualdobInputError.on(None, f"{{scheduler}} {scheduler}: not a scheduler address ({exc}); use "
                                           "tcp://HOST:PORT") from None
            except Exception as exc:  # noqa: BLE001 - a peer that passed the handshake and then broke the protocol
                raise DualdobInputError.on(None, f"{{scheduler}} {scheduler}: the peer broke Dask's protocol after the "
                                           f"handshake ({type(exc).__name__}); check that the address is a Dask "
                                           "scheduler's") from None
            try:
                yield client
            finally:
                client.close()
            return
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.ERROR, scheduler_port=0, host="127.0.0.1",
                               env={"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"})
        try:
            client = Client(cluster, set_as_default=False)
            try:
                yield client
            finally:
                client.close()
        finally:
            cluster.close()


def probe_handshake(address: str, timeout_s: float) -> None:
    """Open a connection to ``address`` and complete Dask's handshake, all within ``timeout_s`` [s].

    ``distributed.Client`` bounds the TCP connect by its timeout but not the read of the peer's
    handshake: a peer that accepts the connection and stays silent (an HTTP server waiting for
    a request) holds it forever, and one that answers in another protocol has its first bytes
    read as a frame length (an allocation of exabytes). So, under one deadline: first whether
    anything accepts a connection there (retried: a scheduler may be starting up), then, for a
    ``tcp://`` address, Dask's own connection and handshake in the time left; whatever a non-Dask
    peer provokes is reported as that. (A ``tls://`` handshake needs the security settings the
    Client is given, so there only the connection is probed.)

    Raises
    ------
    DualdobInputError
        Nothing listens there, the peer is silent, or it does not speak Dask's protocol.

    Examples
    --------
    >>> import socket
    >>> s = socket.socket(); s.bind(("127.0.0.1", 0)); port = s.getsockname()[1]; s.close()
    >>> try:                                 # nothing listens on that port any more
    ...     probe_handshake(f"tcp://127.0.0.1:{port}", 0.5)
    ... except DualdobInputError as exc:
    ...     print("no Dask scheduler answered within 0.5 s" in str(exc))
    True
    """
    from distributed.comm import connect as comm_connect
    from distributed.comm import get_address_host_port, parse_address

    phase = {"listening": False}

    async def exchange() -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        host, port = get_address_host_port(address)
        while True:        # something listening there? (retried: a scheduler may be starting up)
            try:
                _, writer = await asyncio.wait_for(asyncio.open_connection(host, port),
                                                   max(deadline - loop.time(), 1e-3))
                writer.close()
                with contextlib.suppress(OSError):
                    await writer.wait_closed()
                break
            except (OSError, asyncio.TimeoutError):
                if loop.time() + 0.1 >= deadline:
                    raise OSError(f"nothing accepted a connection within {timeout_s:g} s") from None
                await asyncio.sleep(0.1)
        phase["listening"] = True
        if parse_address(address)[0] != "tcp":
            return
        # then Dask's own connection: TCP again, and the handshake whose read distributed leaves unbounded
        left = max(deadline - loop.time(), 1e-3)
        comm = await asyncio.wait_for(comm_connect(address, timeout=left), left)
        await comm.close()

    unreachable = (f"{{scheduler}} {address}: no Dask scheduler answered within {timeout_s:g} s; check the address "
                   "(tcp://HOST:PORT) or start one with `dask scheduler`")
    try:
        # a thread of its own: a caller inside a running event loop (a notebook) may probe too
        with concurrent.futures.ThreadPoolExecutor(1) as pool:
            pool.submit(asyncio.run, exchange()).result()
    except asyncio.TimeoutError:
        if not phase["listening"]:
            raise DualdobInputError.on(None, unreachable) from None
        raise DualdobInputError.on(None, f"{{scheduler}} {address}: something accepted the connection but gave no Dask "
                                   f"handshake within {timeout_s:g} s (another service on that port?); check the address "
                                   "(tcp://HOST:PORT of `dask scheduler`) or raise {connect_timeout_s}") from None
    except OSError as exc:
        if not (phase["listening"] and _is_protocol_error(exc)):
            raise DualdobInputError.on(None, unreachable) from None
        raise DualdobInputError.on(None, _not_dask(address, exc)) from None
    except Exception as exc:  # noqa: BLE001 - anything a peer of another protocol makes the decoder do
        raise DualdobInputError.on(None, _not_dask(address, exc)) from None


def _is_protocol_error(exc: OSError) -> bool:
    """A closed comm after the TCP connection opened (the peer hung up on the handshake)."""
    from distributed.comm.core import CommClosedError

    return isinstance(exc, CommClosedError)


def _not_dask(address: str, exc: BaseException) -> str:
    return (f"{{scheduler}} {address}: the peer answered, but not with Dask's protocol ({type(exc).__name__}); "
            "it is another service: check the host and port of the Dask scheduler (tcp://HOST:PORT)")


def _check_address(address: str) -> None:
    """Refuse a malformed scheduler address before a Client exists (a half-built one complains at exit)."""
    from distributed.comm import get_address_host_port, parse_address
    from distributed.comm.registry import get_backend

    try:
        scheme, _ = parse_address(address)    # "HOST:PORT" means tcp://HOST:PORT, as for dask itself
        get_backend(scheme)
        host, port = get_address_host_port(address)
        if not host or not port:
            raise ValueError("no host or port")
    except (ValueError, TypeError) as exc:
        raise DualdobInputError.on(None, f"{{scheduler}} {address}: not a scheduler address "
                                   f"({' '.join(str(exc).split())}); use tcp://HOST:PORT") from None


def _peak_rss() -> tuple[int, float]:

    return os.getpid(), resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _failed_outcome(name: str, task: UnitTask, reason: str) -> UnitOutcome:

    return UnitOutcome(name, "failed", reason, {}, UnitRecord(unit=name, source=task.sweep_source,
                                                              input_hash=task.input_hash, options=task.options,
                                                              status="failed", reason=reason, stage="worker"))


@dataclass
class _Ledger:
    """The client's side of a fleet run: builds each unit's task, writes each outcome, counts and reports."""

    run: FleetRun
    out_dir: Path
    platform_path: str | None
    platform_bytes: bytes
    options: UnitOptions
    n_units: int
    progress: Callable[[int, int, int], Any] | None
    done: int = 0
    failed: int = 0
    option_names: Callable[[str], Callable[[str], str | None]] | None = None

    def report(self) -> None:
        if self.progress is not None:
            self.progress(self.done, self.failed, self.n_units - self.done - self.failed)

    def task_of(self, u: UnitInput, h: str) -> UnitTask:
        t = time.perf_counter()
        try:
            data = u.path.read_bytes()
        except OSError:
            data = b""
        self.run.client_s += time.perf_counter() - t
        return UnitTask(name=u.name, sweep_name=u.path.name, sweep_source=str(u.path), sweep_bytes=data,
                        platform_bytes=self.platform_bytes, platform_name=self.platform_path or "",
                        options=self.options, input_hash=h, option_names=self.option_names)

    def finish(self, outcome: UnitOutcome) -> None:
        t = time.perf_counter()
        try:
            rec = write_outcome(self.out_dir, outcome)
        except (OSError, DualdobInputError) as exc:
            rec = replace(outcome.record, status="failed", reason=f"write: {exc}")
        self.run.client_s += time.perf_counter() - t
        self.run.records[outcome.name] = rec
        self.run.ran.append(outcome.name)
        if rec.passed:
            self.done += 1
        else:
            self.failed += 1
        self.report()


def _units_to_run(units: Sequence[UnitInput], out_dir: Path, platform_bytes: bytes, options: UnitOptions,
                  run: FleetRun) -> deque[tuple[UnitInput, str]]:
    """The units whose complete record is not already in ``out_dir`` (with their input hash); the others are
    recorded in ``run`` as skipped."""
    todo: deque[tuple[UnitInput, str]] = deque()
    for u in units:
        try:
            data = u.path.read_bytes()
        except OSError as exc:
            data = b""
            _log.info("%s: cannot read (%s)", u.path, exc)
        h = unit_hash(data, platform_bytes, options.to_json())
        rec = unit_is_complete(out_dir / u.name, h)
        if rec is not None:
            run.records[u.name] = rec
            run.skipped.append(u.name)
        else:
            todo.append((u, h))
    return todo


def _run_on_cluster(ledger: _Ledger, todo: deque[tuple[UnitInput, str]], workers: int, scheduler: str | None,
                    connect_timeout_s: float) -> None:
    """Run ``todo`` on a Dask cluster, a window of ``2 n + 2`` units in flight for ``n`` workers."""
    from distributed import as_completed

    run = ledger.run
    t_up = time.perf_counter()
    with connect(workers, scheduler, connect_timeout_s) as client:
        run.startup_s = time.perf_counter() - t_up
        n_workers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})) or workers)
        window = 2 * n_workers + 2
        in_flight: dict[Any, UnitTask] = {}

        def submit() -> Any:
            u, h = todo.popleft()
            task = ledger.task_of(u, h)
            fut = client.submit(run_unit, task, key=f"dualdob-unit-{u.name}-{h[:16]}", pure=False, retries=0)
            in_flight[fut] = task
            return fut

        ac = as_completed([submit() for _ in range(min(window, len(todo)))], loop=client.loop)
        for fut in ac:
            task = in_flight.pop(fut)
            try:
                outcome = fut.result()
            except Exception as exc:  # the worker died under the unit (KilledWorker) or could not run it
                outcome = _failed_outcome(task.name, task, f"worker: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}")
            ledger.finish(outcome)
            if todo:
                ac.add(submit())
        try:
            info = client.run(_peak_rss)
            run.peak_rss_mb = {str(addr): float(v[1]) for addr, v in info.items()}
        except Exception:  # noqa: BLE001 - a report item only
            run.peak_rss_mb = {}
        run.workers = n_workers


def run_fleet(units: Sequence[UnitInput], out_dir: Path, *, platform_path: str | None, options: UnitOptions,
              workers: int = 2, scheduler: str | None = None, connect_timeout_s: float = 10.0,
              progress: Callable[[int, int, int], Any] | None = None, serial: bool = False,
              option_names: Callable[[str], Callable[[str], str | None]] | None = None) -> FleetRun:
    """Run every unit not already complete (module docstring).

    Parameters
    ----------
    units : sequence of UnitInput
        From :func:`dualdob.fleet.inputs.discover_units`.
    out_dir : Path
        Existing, writable output folder.
    platform_path : str or None
        Platform TOML (``None``: the bundled reference).
    options : UnitOptions
        Every unit's options (the tune's :class:`dualdob.tuning.RunOptions` among them).
    workers : int
        LocalCluster size (ignored with ``scheduler``).
    scheduler : str, optional
        Address of an existing Dask scheduler.
    connect_timeout_s : float
    progress : callable, optional
        ``progress(done, failed, remaining)`` after each unit (and once at the start).
    serial : bool
        Run the units in this process, one after the other, without Dask (benchmark baseline).
    option_names : callable, optional
        Per stage, how a failed unit's reason names the options (:class:`UnitTask`).

    Returns
    -------
    FleetRun
    """
    t0 = time.perf_counter()
    platform_bytes = Path(platform_path).read_bytes() if platform_path else b""
    run = FleetRun()
    todo = _units_to_run(units, out_dir, platform_bytes, options, run)
    ledger = _Ledger(run, out_dir, platform_path, platform_bytes, options, len(units), progress, done=len(run.skipped),
                     option_names=option_names)
    ledger.report()
    if todo and serial:
        while todo:
            ledger.finish(run_unit(ledger.task_of(*todo.popleft())))
        pid, rss = _peak_rss()
        run.workers, run.peak_rss_mb = 1, {f"serial-{pid}": rss}
    elif todo:
        _run_on_cluster(ledger, todo, workers, scheduler, connect_timeout_s)
    run.wall_s = time.perf_counter() - t0
    return run
